"""The measurements of ``docs/contact-loss.md`` (spec §12): thesis-valve on a grasp that can be lost.

Every run is 100 s of thesis-valve on the compiled backend with ideal actuators:

- IC and FC on the thesis's ideal grasp (the reference) and on spec §12's
  realistic one (:class:`~usm_dyn.plant.grasp.Grasp`), which must reproduce it;
- the stuck valve on the realistic grasp, whose moment the grip's slip bounds;
- the gripper fault at 40 s, which opens the grip whatever the controller does;
- the current gust of 0.6 m/s along inertial -x from 40 s to 46 s, unknown to the controller.

For each: the final valve angle, the peak moment on the valve, the largest
thrust (and the largest before 40 s), the handle's largest offset, the time
slipping, when the grip opened and closed, and the wall time; and a figure
of the grip's state, the valve's angle against the end-effector's roll, the
measured against the true moment, and the largest thrust.

``python -m usm_dyn.experiments.studies.contact_loss [--out docs/contact-loss.md] [--only NAME ...]``
writes the page and its figures (``docs/contact-loss/``); a run not made is
kept from the page's JSON sidecar. About 10 min on 2 cores.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from usm_dyn.storage import write_text_atomic

OUT = Path("docs/contact-loss.md")

#: The runs: name -> (controller, thesis_valve's options).
CASES: dict[str, tuple[str, dict]] = {
    "ic_ideal": ("ic", {"grasp": "ideal"}),
    "fc_ideal": ("fc", {"grasp": "ideal"}),
    "ic": ("ic", {"grasp": "realistic"}),
    "fc": ("fc", {"grasp": "realistic"}),
    "ic_stuck": ("ic", {"grasp": "realistic", "stuck": True}),
    "fc_stuck": ("fc", {"grasp": "realistic", "stuck": True}),
    "ic_fault": ("ic", {"grasp": "realistic", "grip_fault": True}),
    "fc_fault": ("fc", {"grasp": "realistic", "grip_fault": True}),
    "ic_gust": ("ic", {"grasp": "realistic", "gust": True}),
    "fc_gust": ("fc", {"grasp": "realistic", "gust": True}),
}


def row(name: str, controller: str, options: dict, result, wall_s: float) -> dict:
    """The table's row of one run (see the module docstring)."""
    from usm_dyn.experiments.metrics import valve_metrics
    from usm_dyn.plant.grasp import FAULT_TIME, GRIP_SLIPPING

    S, t = result.signals, result.t
    m = valve_metrics(controller, result)
    u_T = np.abs(S["u_T"]).max(axis=1)
    realistic = options.get("grasp") == "realistic"
    contact = result.meta["contact"][0] if realistic else {}
    dt = float(np.diff(t).mean())
    return {
        "name": name,
        "controller": controller,
        "options": options,
        "final_valve_angle_rad": m.final_valve_angle_rad,
        "peak_moment_Nm": m.peak_moment_Nm,
        "max_abs_u_T_N": float(u_T.max()),
        "max_abs_u_T_before_fault_N": float(u_T[t < FAULT_TIME].max()),
        "max_grip_offset_m": float(S["grip_offset"].max()) if realistic else None,
        "slipping_s": float(np.sum(S["grip_state"] == GRIP_SLIPPING) * dt) if realistic else None,
        "final_relative_roll_rad": float(abs(S["eta_ee"][-1, 3] - S["valve_angle"][-1])),
        "openings_s": contact.get("openings", []),
        "closings_s": contact.get("closings", []),
        "wall_s": wall_s,
    }


def figure(name: str, result, out_dir: Path) -> Path:
    """The run's figure: grip state, valve angle against the end-effector's roll, the moments, the thrust."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    S, t = result.signals, result.t
    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    if "grip_state" in S:
        axes[0].step(t, S["grip_state"], where="post")
    axes[0].set_yticks([0, 1, 2], ["open", "engaged", "slipping"])
    axes[0].set_ylabel("grip")
    axes[1].plot(t, S["valve_angle"], label="valve")
    axes[1].plot(t, S["eta_ee"][:, 3], "--", label="end-effector roll")
    axes[1].set_ylabel("angle [rad]")
    axes[1].legend(fontsize="small")
    axes[2].plot(t, S["h_ee"][:, 3], label="true")
    axes[2].plot(t, S["h_ee_m"][:, 3], "--", label="measured")
    if "h_ee_d" in S:
        axes[2].plot(t, S["h_ee_d"][:, 3], ":", label="commanded")
    axes[2].set_ylabel("moment [N m]")
    axes[2].legend(fontsize="small")
    axes[3].plot(t, np.abs(S["u_T"]).max(axis=1))
    axes[3].set_ylabel("max |u_T| [N]")
    axes[3].set_xlabel("t [s]")
    fig.suptitle(name)
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{name}.png"
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=90)
    plt.close(fig)
    tmp.replace(path)
    return path


def measure(names, figures: Path, log=print) -> dict[str, dict]:
    """Run the cases ``names`` (100 s each, compiled), their rows by name; the figures into ``figures``."""
    from usm_dyn.experiments.thesis_valve import thesis_valve

    rows = {}
    for name in names:
        controller, options = CASES[name]
        start = time.perf_counter()
        try:
            result = thesis_valve(controller, backend="compiled", **options)
        except Exception as exc:  # noqa: BLE001 - a run that fails is a row that says why
            # the error's first clause: where it stopped (the rest names the state beyond its scale)
            error = str(exc).split(" (its last accepted step)")[0].split("\n")[0]
            rows[name] = {"name": name, "controller": controller, "options": options, "error": error}
            log(f"{name}: {rows[name]['error']}")
            continue
        rows[name] = row(name, controller, options, result, time.perf_counter() - start)
        figure(name, result, figures)
        log(f"{name}: valve {rows[name]['final_valve_angle_rad']:.4f} rad, {rows[name]['wall_s']:.0f} s")
    return rows


def _cell(value, fmt: str) -> str:
    return "-" if value is None else format(value, fmt)


def _times(values) -> str:
    return ", ".join(f"{v:.2f}" for v in values) or "-"


def table(rows: dict[str, dict]) -> list[str]:
    lines = [
        "| run | final valve angle [rad] | peak moment [N m] | max \\|u_T\\| [N] | before 40 s [N] | "
        "max handle offset [m] | slipping [s] | opened at [s] | closed at [s] | wall [s] |",
        "|---|---:|---:|---:|---:|---:|---:|---|---|---:|",
    ]
    for name in CASES:
        r = rows.get(name)
        if r is None:
            continue
        if "error" in r:
            lines.append(f"| {name} | {r['error']} |||||||||")
            continue
        lines.append(
            f"| {name} | {r['final_valve_angle_rad']:.4f} | {r['peak_moment_Nm']:.2f} | {r['max_abs_u_T_N']:.2f} | "
            f"{r['max_abs_u_T_before_fault_N']:.2f} | {_cell(r['max_grip_offset_m'], '.4f')} | "
            f"{_cell(r['slipping_s'], '.2f')} | {_times(r['openings_s'])} | {_times(r['closings_s'])} | "
            f"{r['wall_s']:.0f} |"
        )
    return lines


def findings(rows: dict[str, dict]) -> list[str]:
    """What the table says against spec §12's targets, computed from the rows."""
    out = []

    def ok(name):
        return name in rows and "error" not in rows[name]

    for c in ("ic", "fc"):
        if ok(c) and ok(f"{c}_ideal"):
            r, ref = rows[c], rows[f"{c}_ideal"]
            d_angle = r["final_valve_angle_rad"] - ref["final_valve_angle_rad"]
            d_peak = r["peak_moment_Nm"] / ref["peak_moment_Nm"] - 1
            verdict = "within" if abs(d_angle) <= 0.01 and abs(d_peak) <= 0.10 else "outside"
            out.append(
                f"- {c.upper()} on the realistic grasp ends {d_angle:+.4f} rad from the ideal grasp's final angle and "
                f"its peak moment is {100 * d_peak:+.1f} % of the ideal's: {verdict} spec §12's 0.01 rad and 10 %."
            )
    for c in ("ic", "fc"):
        name = f"{c}_stuck"
        if ok(name):
            r = rows[name]
            out.append(
                f"- {c.upper()} on the stuck valve: the moment on the valve peaks at {r['peak_moment_Nm']:.2f} N m "
                f"(the grip's slip bounds it at 10 N m), slipping for {r['slipping_s']:.1f} s."
            )
    for c in ("ic", "fc"):
        name = f"{c}_fault"
        if ok(name):
            r = rows[name]
            ratio = r["max_abs_u_T_N"] / max(r["max_abs_u_T_before_fault_N"], 1e-12)
            closed = (
                f"closes again at {_times(r['closings_s'])} s"
                if r["closings_s"]
                else f"does not close again (the end-effector's roll ends {r['final_relative_roll_rad']:.3f} rad "
                "from the valve's, beyond the re-grasp condition's 0.02 rad)"
            )
            out.append(
                f"- {c.upper()} with the gripper fault: the grip opens at {_times(r['openings_s'])} s and {closed}; "
                f"the handle's offset reaches {r['max_grip_offset_m']:.4f} m and the largest thrust is {ratio:.2f} "
                f"times the largest before the fault; the valve ends at {r['final_valve_angle_rad']:.4f} rad."
            )
        elif name in rows:
            out.append(f"- {c.upper()} with the gripper fault: {rows[name]['error']}.")
    for c in ("ic", "fc"):
        name = f"{c}_gust"
        if ok(name):
            r = rows[name]
            ratio = r["max_abs_u_T_N"] / max(r["max_abs_u_T_before_fault_N"], 1e-12)
            lost = f"the grip opens at {_times(r['openings_s'])} s" if r["openings_s"] else "the grip holds"
            out.append(
                f"- {c.upper()} in the gust: {lost} (the handle's offset reaches {r['max_grip_offset_m']:.4f} m); the "
                f"largest thrust is {ratio:.1f} times the largest before it; the valve ends at "
                f"{r['final_valve_angle_rad']:.4f} rad."
            )
        elif name in rows:
            out.append(f"- {c.upper()} in the gust: {rows[name]['error']}.")
    return out or ["- No run has been made yet."]


def report(data: dict) -> str:
    rows = data["rows"]
    figures = "\n".join(f"![{n}](contact-loss/{n}.png)" for n in CASES if n in rows and "error" not in rows[n])
    return "\n".join(
        [
            "# Contact that can be lost: the realistic grasp (spec §12)",
            "",
            f"Made by `python -m usm_dyn.experiments.studies.contact_loss` ({data['machine']}; {data['date']}).",
            "Every run is 100 s of thesis-valve on the compiled backend, ideal actuators, no sensor noise.",
            "`_ideal` is the thesis's grip and wall; the others hold the valve with spec §12's grasp",
            "(`--grasp realistic`: the valve a body of its own, a grip of 200 N m/rad and 2000 N/m that slips",
            "at 10 N m and opens 3 cm off the handle). FC's gains on the grip come from spec §6's rule on the",
            "grip's stiffness (`rate_form_gains`): the wall's, on the grip, leave a pair of eigenvalues at",
            "+26 +- 62j 1/s at rest. `_stuck` locks the valve at 30 s; `_fault` opens the grip at 40 s, and",
            "it may close again from 41 s once the end-effector has stayed within 5 mm and 0.02 rad of the",
            "handle, slower than 2 cm/s, for 0.2 s. `_gust` meets a current of 0.6 m/s along inertial -x",
            "from 40 s to 46 s, which the controller's model does not know.",
            "",
            *table(rows),
            "",
            "## What the runs show",
            "",
            *findings(rows),
            "",
            "## Figures",
            "",
            "Per run: the grip's state; the valve's angle against the end-effector's roll; the moment about",
            "the valve axis, true, measured and (FC) commanded; the largest thrust.",
            "",
            figures,
            "",
            "## What is missing",
            "",
            "- The supervisor of spec §12 (detect the loss from the measured wrench and the pose error,",
            "  freeze the force integrator and AIDC's update, hold near the handle, re-approach, resume) is",
            "  not built: the fault runs above are the controllers as they are, without it. IC keeps turning",
            "  the end-effector away from the valve it let go of, so the grip never closes again; FC's force",
            "  integrator integrates the moment it no longer measures, and its loop diverges.",
            "- The runs with `--sensor-noise 0.5` are not made yet (without a supervisor there is no detection to",
            "  trigger falsely).",
            "- The realistic grasp's runs take about a minute each: the grip's damper on the light roll",
            "  joint is a mode of about 4e4 1/s, which BDF resolves with a finite-difference Jacobian.",
            "",
        ]
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m usm_dyn.experiments.studies.contact_loss")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument("--only", nargs="*", default=None, choices=list(CASES), help="runs to make (default: all)")
    args = parser.parse_args(argv)
    sidecar = args.out.with_suffix(".json")
    data = json.loads(sidecar.read_text()) if sidecar.exists() else {"rows": {}}
    names = args.only or list(CASES)
    data["rows"].update(measure(names, args.out.with_suffix(""), log=lambda m: print(m, file=sys.stderr)))
    data["date"] = datetime.date.today().isoformat()
    data["machine"] = f"{platform.machine()}, Python {platform.python_version()}"
    write_text_atomic(sidecar, json.dumps(data, indent=1) + "\n")
    write_text_atomic(args.out, report(data))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
