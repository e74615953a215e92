"""The measurements of ``docs/nmpc.md``: the NMPC on the whole model against AIDC with realistic gains.

100 s of thesis-motion (spec §5) on the compiled backend, each run a
:class:`~usm_dyn.experiments.sweep.definition.Batch` run that the sweeps' runner makes and keeps:

- the NMPC (its ``realistic`` set: the real-time iteration, 20 intervals at 20 Hz) and AIDC with its
  ``realistic`` gains (spec §11, continuous control), on ``ideal`` and on ``t200`` + ``qp``;
- the NMPC and aidc-full with spec §10's model error (``--model-error 0.3 --seed 0``), ideal actuators.

The solve times per sample are measured apart, in ``benchmarks/nmpc.md`` (``python -m benchmarks.nmpc``).

``python -m usm_dyn.experiments.studies.nmpc runs DIR [--jobs K]`` makes the runs missing from
``DIR``; ``... page DIR [--out docs/nmpc.md]`` writes the page's tables and figures from them.
"""

from __future__ import annotations

import datetime
import json
from pathlib import Path

import numpy as np

from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.studies.batch import batch_main
from usm_dyn.experiments.sweep.definition import Batch, NamedRun
from usm_dyn.experiments.sweep.runner import load_run
from usm_dyn.storage import write_text_atomic

OUT = Path(__file__).resolve().parents[3] / "docs" / "nmpc.md"
#: The runs' duration [s] (spec §5).
T_FINAL = 100.0
#: Wall-time budget of one run [s].
BUDGET_S = 1800.0


def _run(name: str, controller: str, case: str, **options) -> NamedRun:
    return NamedRun(
        name,
        "thesis-motion",
        RunOptions(controller=controller, t_final=T_FINAL, backend="compiled", **options),
        {"controller": controller, "case": case},
    )


#: The study's runs, in the page's order.
STUDY = Batch(
    "the NMPC on the whole model against AIDC (docs/nmpc.md)",
    (
        _run("nmpc_ideal", "nmpc", "ideal, 20 Hz"),
        _run("aidc_ideal", "aidc", "ideal, continuous, realistic gains", gain_set="realistic"),
        _run("nmpc_t200", "nmpc", "t200, 20 Hz", actuators="t200", allocation="qp"),
        _run("aidc_t200", "aidc", "t200 + qp, continuous, realistic gains", actuators="t200", allocation="qp"),
        _run("nmpc_model_error", "nmpc", "model error 0.3, seed 0, ideal, 20 Hz", model_error=0.3, seed=0),
        _run(
            "aidc-full_model_error", "aidc-full", "model error 0.3, seed 0, ideal, continuous", model_error=0.3, seed=0
        ),
    ),
)


def run_row(result) -> dict:
    """What the page reports of one run."""
    from usm_dyn.experiments.metrics import run_metrics
    from usm_dyn.experiments.thesis_motion import THESIS_STEP_TIME, THESIS_TARGET

    m = run_metrics("", result, t_step=THESIS_STEP_TIME)
    S = result.signals
    final = S["eta_ee"][-1] - np.asarray(THESIS_TARGET)
    row = {
        "final_position_error_m": float(np.linalg.norm(final[:3])),
        "final_orientation_error_rad": float(np.abs(final[3:]).max()),
        "rms_position_error_m": m.rms_position_error_m,
        "max_position_error_m": m.max_position_error_m,
        "max_abs_u_T_N": m.max_abs_u_T_N,
        "max_abs_u_T_cmd_N": float(np.abs(S["u_T_cmd"]).max()),
        "energy_J": m.energy_J,
        "time_saturated_s": m.time_saturated_s,
        "max_slack": float(np.abs(S["allocation_slack"]).max()),
        "wall_time_s": m.wall_time_s,
    }
    if "nmpc_solve_time" in S:
        row["solve_median_ms"] = float(np.median(S["nmpc_solve_time"]) * 1e3)
        row["solve_p99_ms"] = float(np.percentile(S["nmpc_solve_time"], 99) * 1e3)
        row["failed_qps"] = int(S["nmpc_failed"].sum())
    return row


def failed_row(saved: dict) -> dict:
    """A failed run's row, with its errors from 40 s to 5 s before it failed (its partial samples)."""
    from usm_dyn.experiments.thesis_motion import THESIS_TARGET

    row = {k: v for k, v in saved.items() if k != "partial"}
    partial = saved.get("partial")
    if partial is not None and "eta_ee" in partial:
        t = np.asarray(partial["t"])
        until = float(saved["t_reached_s"]) - 5.0
        window = (t >= 40.0) & (t <= until)
        if window.any():
            err = np.asarray(partial["eta_ee"])[window] - np.asarray(THESIS_TARGET)
            pos = np.linalg.norm(err[:, :3], axis=1)
            row["before"] = {
                "until_s": until,
                "position_m": [float(pos.min()), float(pos.max())],
                "orientation_rad": float(np.abs(err[:, 3:]).max()),
                "max_abs_u_T_N": float(np.abs(np.asarray(partial["u_T"])[window]).max()),
            }
    return row


def _table(rows: list[tuple[NamedRun, dict | None]]) -> list[str]:
    lines = [
        "| controller | case | final pos. err [m] | final orient. err [rad] | RMS pos. err t >= 40 s [m] | "
        "max \\|u_T\\| cmd / applied [N] | saturated [s] | max slack [N, N m] | energy [J] | wall [s] |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for run, r in rows:
        label = f"| {run.labels['controller']} | {run.labels['case']} |"
        if r is None:
            lines.append(f"{label} not run | | | | | | | |")
        elif "status" in r:
            before = r.get("before")
            said = f"{r['status']} at t = {r['t_reached_s']:.2f} s ({r['error'].split(':')[0]})"
            if before:
                said += (
                    f"; from 40 s to {before['until_s']:.0f} s: pos. err {before['position_m'][0]:.2g} to "
                    f"{before['position_m'][1]:.2g} m, orient. err up to {before['orientation_rad']:.2g} rad, "
                    f"largest thrust {before['max_abs_u_T_N']:.3g} N"
                )
            lines.append(f"{label} {said} | | | | | | | |")
        else:
            lines.append(
                f"{label} {r['final_position_error_m']:.2e} | {r['final_orientation_error_rad']:.2e} | "
                f"{r['rms_position_error_m']:.2e} | {r['max_abs_u_T_cmd_N']:.3g} / {r['max_abs_u_T_N']:.3g} | "
                f"{r['time_saturated_s']:.2f} | {r['max_slack']:.2e} | {r['energy_J']:.4g} | {r['wall_time_s']:.0f} |"
            )
    return lines


def _figures(results: dict, out_dir: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from usm_dyn.experiments.thesis_motion import THESIS_TARGET

    out_dir.mkdir(parents=True, exist_ok=True)
    names = []
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for name, style in (("nmpc_t200", "-"), ("aidc_t200", "--")):
        r = results.get(name)
        if r is None or isinstance(r, dict):
            continue
        err = r.signals["eta_ee"] - np.asarray(THESIS_TARGET)
        axes[0].semilogy(r.t, np.linalg.norm(err[:, :3], axis=1) + 1e-6, style, label=name.replace("_", " "))
        axes[1].plot(r.t, np.abs(r.signals["u_T_cmd"]).max(axis=1), style, label=name.replace("_", " "))
    axes[0].axhline(0.01, color="k", lw=0.5)
    axes[0].set_ylabel("|p_ee - p_target| [m]")
    axes[1].axhline(51.4, color="k", lw=0.5)
    axes[1].set_ylabel("max |u_T,cmd| [N]")
    axes[1].set_xlabel("t [s]")
    axes[0].legend()
    fig.tight_layout()
    path = out_dir / "tracking_t200.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    names.append(path.name)
    r = results.get("nmpc_t200")
    if r is not None and not isinstance(r, dict):
        fig, ax = plt.subplots(figsize=(8, 3))
        ax.plot(r.t, r.signals["nmpc_solve_time"] * 1e3, lw=0.7)
        ax.axhline(50.0, color="k", lw=0.5)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("solve time [ms]")
        fig.tight_layout()
        path = out_dir / "solve_time_t200.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        names.append(path.name)
    return names


def page(out_dir, out: Path = OUT) -> None:
    """Write ``out``'s measured part (between its markers) and its figures from the runs in ``out_dir``."""
    results, rows = {}, []
    for run in STUDY.runs:
        saved = load_run(out_dir, run.name)
        results[run.name] = saved
        rows.append((run, None if saved is None else failed_row(saved) if isinstance(saved, dict) else run_row(saved)))
    figures = _figures(results, out.parent / "nmpc")
    measured = [
        f"Measured on {datetime.date.today().isoformat()} by `python -m usm_dyn.experiments.studies.nmpc` "
        "(100 s of thesis-motion each, the compiled backend; errors against spec §5's target).",
        "",
        *_table(rows),
        "",
        *(f"![{name}](nmpc/{name})" for name in figures),
    ]
    solves = {run.name: r for run, r in rows if r and "solve_median_ms" in r}
    if solves:
        measured += [
            "",
            "The NMPC's solve time per sample in these runs (the real-time iteration, 20 intervals, from Python): "
            + "; ".join(
                f"{name}: median {r['solve_median_ms']:.1f} ms, 99th percentile {r['solve_p99_ms']:.1f} ms, "
                f"{r['failed_qps']} failed QPs"
                for name, r in solves.items()
            )
            + ".",
        ]
    text = out.read_text()
    begin, end = "<!-- measured: begin -->", "<!-- measured: end -->"
    head, _, rest = text.partition(begin)
    _, _, tail = rest.partition(end)
    write_text_atomic(out, head + begin + "\n" + "\n".join(measured) + "\n" + end + tail)
    sidecar = {run.name: r for run, r in rows}
    write_text_atomic(out.with_suffix(".json"), json.dumps(sidecar, indent=1, default=float) + "\n")


def main(argv=None) -> None:
    batch_main(
        argv,
        "python -m usm_dyn.experiments.studies.nmpc",
        __doc__,
        STUDY,
        BUDGET_S,
        "page",
        "write the page's measured part from the runs in DIR",
        lambda args: page(args.dir, args.out),
        lambda parser: parser.add_argument("--out", type=Path, default=OUT),
    )


if __name__ == "__main__":
    main()
