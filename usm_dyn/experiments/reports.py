"""The thesis-motion report: every controller, the figures of thesis 4.2-4.18
and the comparison table, written into one folder (``usm report thesis-motion``)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from usm_dyn.experiments.figures.motion import plot_damping, plot_inputs, plot_run, plot_theta_hat
from usm_dyn.experiments.metrics import markdown_table, run_metrics, write_tables
from usm_dyn.experiments.thesis_motion import thesis_motion

#: (tag, controller, plant theta, initial estimate): the runs of thesis 4.5,
#: each on its controller's default solver (its class's ``solver``).
RUNS = (
    ("id", "id", None, None),
    ("aidc", "aidc", None, None),
    ("aidc_theta05", "aidc", (0.5, 0.5, 0.5, 0.5), None),
    ("sta", "sta", None, None),
    ("nrac", "nrac", None, None),
    ("nrac_theta0", "nrac", None, (1.0, 2.0, 50.0, 2.0, 2.0)),
)


def thesis_motion_report(
    out_dir: str | Path,
    t_final: float = 100.0,
    controllers=("id", "aidc", "sta", "nrac"),
    log: Callable[[str], None] = lambda m: None,
    backend: str = "numpy",
) -> list[Path]:
    """Run :data:`RUNS` of the chosen controllers, save each run, write the
    figures and the tables. AIDC is always run: the others are compared with it.
    ``backend="compiled"`` runs every closed loop as generated C
    (:mod:`usm_dyn.codegen.generators.closed_loop`).

    Returns:
        Every path written.
    """
    out = Path(out_dir)
    results, written = {}, []
    wanted = set(controllers) | {"aidc"}
    for tag, controller, theta, theta0 in RUNS:
        if controller not in wanted:
            continue
        log(f"running {tag} ...")
        res = thesis_motion(controller, theta=theta, theta0=theta0, t_final=t_final, backend=backend)
        log(f"  {t_final:g} s in {res.meta['wall_time_s']:.1f} s wall, {res.meta['solver']['nfev']} evaluations")
        results[tag] = res
        written.append(res.save(out / f"{tag}.npz"))
    aidc = results["aidc"]
    for tag in ("id", "aidc", "sta", "nrac"):
        if tag in results:
            written += plot_run(results[tag], out, tag=tag, aidc=aidc)
    theta_default = np.array(aidc.meta["model"]["theta"])
    theta_05 = np.array(results["aidc_theta05"].meta["model"]["theta"])
    written.append(
        plot_theta_hat(
            [
                ("theta = " + str(theta_default.tolist()), aidc, theta_default),
                ("theta = 0.5", results["aidc_theta05"], theta_05),
            ],
            "AIDC: theta_hat against theta (thesis fig. 4.5)",
            out / "aidc_theta_hat.png",
        )
    )
    written.append(
        plot_damping([("theta default", aidc), ("theta = 0.5", results["aidc_theta05"])], out / "aidc_D.png")
    )
    if "nrac" in results:
        written.append(
            plot_inputs(
                results["nrac"],
                "NRAC, theta_hat(0) = 0",
                out / "nrac_inputs.png",
                aidc=aidc,
                extra=("NRAC, theta_hat(0) = [1, 2, 50, 2, 2]", results["nrac_theta0"]),
            )
        )
        written.append(
            plot_theta_hat(
                [
                    ("theta_hat(0) = 0", results["nrac"], None),
                    ("theta_hat(0) = [1,2,50,2,2]", results["nrac_theta0"], None),
                ],
                "NRAC: bound estimates (thesis fig. 4.15)",
                out / "nrac_theta_hat.png",
            )
        )
    rows = [run_metrics(tag, res) for tag, res in results.items()]
    log(markdown_table(rows))
    written += write_tables(rows, out, stem="comparison")
    return written


#: (tag, controller, options of :func:`~usm_dyn.experiments.thesis_valve.thesis_valve`,
#: duration or None for the report's): the runs of thesis 5.5 with the spec §6
#: defaults (rate-form FC, projected AIDC update, elastic lock), then the two
#: runs that show why those defaults: the thesis's unprojected update under IC
#: (its drift and oscillation) and the pose form (5.5) with the gains (5.8),
#: unstable on this valve: its oscillation grows from the moment command at
#: 10 s until the thrust is thousands of newtons and the solver crawls at
#: microsecond steps, so it runs to 10.5 s;
#: and IC and FC with the valve in AIDC's model (``adapt_valve``), the
#: alternative to the box that keeps the estimates true.
VALVE_RUNS = (
    ("aidc", "aidc", {}, None),
    ("ic", "ic", {}, None),
    ("fc", "fc", {}, None),
    ("ic_no_valve", "ic", {"with_valve": False}, None),
    ("ic_stuck", "ic", {"stuck": True}, None),
    ("fc_stuck", "fc", {"stuck": True}, None),
    ("ic_unprojected", "ic", {"projection": None}, None),
    ("fc_position", "fc", {"fc_law": "position"}, 10.5),
    ("ic_valve_model", "ic", {"adapt_valve": True}, None),
    ("fc_valve_model", "fc", {"adapt_valve": True}, None),
)


def _valve_run(case: tuple) -> tuple:
    """One of :data:`VALVE_RUNS` (module-level, so a process pool can run it):
    ``(tag, result or None, failure message or None)``."""
    from usm_dyn.errors import UsmError
    from usm_dyn.experiments.thesis_valve import ValveTask, thesis_valve

    tag, controller, options, t_final, backend = case
    options = dict(options)
    task = ValveTask(fc_law=options.pop("fc_law", "rate"))
    try:
        return tag, thesis_valve(controller, task=task, t_final=t_final, backend=backend, **options), None
    except UsmError as exc:  # an unstable case is a result too: keep the others
        return tag, None, str(exc)


#: The grid of the gain rule (spec §6): ``k_mu K_P`` and ``k_mu K_I`` of the
#: rate form's moment channels, around the chosen 1 and 4.5 /s.
GAIN_RULE_GRID = ((0.5, 1.0, 2.0, 3.0, 4.0), (2.25, 4.5, 9.0, 13.5, 18.0))


def fc_gain_rule(out_dir: str | Path, log: Callable[[str], None] = lambda m: None) -> Path:
    """Write ``fc_gain_rule.md``: the rule of spec §6 for the rate-form gains,
    checked on the grid :data:`GAIN_RULE_GRID` (the largest real part of the
    loop linearised at rest, on the free valve and on the lock, leaving out the
    zero modes of the integrators and the adaptation), and the step responses
    of the chosen gains (a constant 6 N m command from rest, both valves)."""
    from usm_dyn.controllers.interaction.force import RATE_FORM_GAINS, ConstantWrench, ForceGains
    from usm_dyn.controllers.loop.linearization import eigenvalues_at_rest
    from usm_dyn.experiments.thesis_valve import ValveTask, valve_loop
    from usm_dyn.storage import write_text_atomic

    k_mu = 450.0
    kp_grid, ki_grid = GAIN_RULE_GRID
    lines = [
        "# The rate-form force gains of thesis-valve (spec §6)",
        "",
        "Written by `usm report thesis-valve`. Moment channels: `K_P = kp / k_mu`, `K_I = ki / k_mu` "
        "(k_mu = 450 N m s/rad); force channels as `RATE_FORM_GAINS`. Each cell is the largest real part "
        "[1/s] of an eigenvalue of the closed loop linearised at rest (`eigenvalues_at_rest`), leaving out "
        "|lambda| < 1e-6 (the integrators' and the adaptation's zero modes); -0.130 is the reference filter's "
        "slowest mode, so a cell at -0.130 means every mode of the force loop is faster.",
        "",
    ]
    for stuck in (False, True):
        title = "Locked valve (k_lock = 1000 N m/rad, linearised at 40 s)" if stuck else "Free valve (at 25 s)"
        lines += [
            f"## {title}",
            "",
            "| kp \\ ki | " + " | ".join(f"{ki:g}" for ki in ki_grid) + " |",
            "|---|" + "---|" * len(ki_grid),
        ]
        for kp in kp_grid:
            cells = []
            for ki in ki_grid:
                gains = ForceGains(
                    K_P=np.append(RATE_FORM_GAINS.K_P.diagonal()[:3], [kp / k_mu] * 3),
                    K_I=np.append(RATE_FORM_GAINS.K_I.diagonal()[:3], [ki / k_mu] * 3),
                )
                loop, x0 = valve_loop("fc", stuck=stuck, task=ValveTask(fc_gains=gains))
                ev = eigenvalues_at_rest(loop, x0, 40.0 if stuck else 25.0)
                top = ev[np.abs(ev) > 1e-6][0]
                cells.append(f"{top.real:+.3f}" + (f" ± {abs(top.imag):.1f}j" if abs(top.imag) > 1e-6 else ""))
            lines.append(f"| {kp:g} | " + " | ".join(cells) + " |")
        lines.append("")
    log("fc gain rule: eigenvalues done; step responses ...")
    lines += [
        "## Step responses of the chosen gains (kp = 1, ki = 4.5)",
        "",
        "A constant 6 N m command from rest (the lock engaged from t = 0 on the locked valve), BDF at "
        "rtol 1e-6: when the moment enters and stays in the 2 % band.",
        "",
        "| valve | settled within 2 % at [s] | peak / command | moment at 10 s [N m] |",
        "|---|---|---|---|",
    ]
    for stuck in (False, True):
        loop, x0 = valve_loop("fc", stuck=stuck, task=ValveTask(stuck_time=0.0))
        loop.outer.wrench = ConstantWrench((0.0, 0.0, 0.0, 6.0, 0.0, 0.0))
        run = loop.run(x0, 12.0, method="BDF", rtol=1e-6, atol=1e-8, atol_velocity=1e-6, dt_out=0.01)
        moment = run.signals["h_ee"][:, 3]
        outside = np.flatnonzero(np.abs(moment - 6.0) > 0.12)
        settled = run.t[outside[-1] + 1] if outside.size else 0.0
        lines.append(
            f"| {'locked' if stuck else 'free'} | {settled:.2f} | {moment.max() / 6.0:.3f} | "
            f"{moment[np.argmin(np.abs(run.t - 10.0))]:.4f} |"
        )
    return write_text_atomic(Path(out_dir) / "fc_gain_rule.md", "\n".join(lines) + "\n")


def thesis_valve_report(
    out_dir: str | Path,
    t_final: float = 100.0,
    log: Callable[[str], None] = lambda m: None,
    jobs: int = 1,
    backend: str = "numpy",
) -> list[Path]:
    """Run :data:`VALVE_RUNS`, save each run, write the figures of thesis
    5.5-5.13, the stuck-valve figure, the force-gain rule (:func:`fc_gain_rule`)
    and the summary table (with a row per failed run saying why).

    Args:
        out_dir: Output folder.
        t_final: Duration of the runs without their own [s].
        log: Progress messages.
        jobs: Runs in parallel (processes); each run is single-threaded.
        backend: ``"numpy"`` or ``"compiled"`` (the model as generated C).

    Returns:
        Every path written.
    """
    from concurrent.futures import ProcessPoolExecutor

    from usm_dyn.experiments.figures.valve import plot_inputs_with_without, plot_stuck, plot_valve_run
    from usm_dyn.experiments.metrics import valve_markdown, valve_metrics, write_valve_tables
    from usm_dyn.storage import write_text_atomic

    out = Path(out_dir)
    cases = [(tag, c, options, t_final if t is None else min(t, t_final), backend) for tag, c, options, t in VALVE_RUNS]
    results, failures, written = {}, {}, []
    log(f"running {', '.join(c[0] for c in cases)} ({jobs} at a time) ...")
    with ProcessPoolExecutor(max_workers=max(1, int(jobs))) as pool:
        for tag, res, failure in pool.map(_valve_run, cases):
            if res is None:
                log(f"  {tag}: failed: {failure}")
                failures[tag] = failure
                continue
            log(
                f"  {tag}: {res.t[-1]:g} s in {res.meta['wall_time_s']:.1f} s wall, "
                f"{res.meta['solver']['nfev']} evaluations"
            )
            results[tag] = res
            written.append(res.save(out / f"{tag}.npz"))
    for tag, res in results.items():
        if tag != "ic_no_valve":
            written += plot_valve_run(res, out, tag=tag)
    if {"ic", "ic_no_valve"} <= set(results):
        written.append(
            plot_inputs_with_without(results["ic"], results["ic_no_valve"], out / "inputs_with_without_valve.png")
        )
    if {"ic_stuck", "fc_stuck"} <= set(results):
        written.append(plot_stuck(results["ic_stuck"], results["fc_stuck"], out / "stuck_valve.png"))
    written.append(fc_gain_rule(out, log))
    rows = [valve_metrics(tag, res) for tag, res in results.items()]
    log(valve_markdown(rows))
    written += write_valve_tables(rows, out, stem="summary")
    if failures:
        text = "".join(f"- {tag}: {message}\n" for tag, message in failures.items())
        written.append(write_text_atomic(out / "failed_runs.md", "# Runs that failed\n\n" + text))
    return written


#: The reports by scenario (``usm report SCENARIO``).
REPORTS = {"thesis-motion": thesis_motion_report, "thesis-valve": thesis_valve_report}
