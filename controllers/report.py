"""The thesis-motion report: every controller, the figures of thesis 4.2-4.18
and the comparison table, written into one folder (``usm report thesis-motion``)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from usm_dyn.controllers.figures import plot_damping, plot_inputs, plot_run, plot_theta_hat
from usm_dyn.controllers.metrics import markdown_table, run_metrics, write_tables
from usm_dyn.controllers.scenario import thesis_motion

#: (tag, controller, plant theta, initial estimate): the runs of thesis 4.5,
#: each on its controller's default solver (usm_dyn.controllers.scenario.SOLVERS).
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
) -> list[Path]:
    """Run :data:`RUNS` of the chosen controllers, save each run, write the
    figures and the tables. AIDC is always run: the others are compared with it.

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
        res = thesis_motion(controller, theta=theta, theta0=theta0, t_final=t_final)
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
            plot_inputs(results["nrac"], "NRAC, theta_hat(0) = 0", out / "nrac_inputs.png", aidc=aidc,
                        extra=("NRAC, theta_hat(0) = [1, 2, 50, 2, 2]", results["nrac_theta0"]))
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


#: (tag, controller, stuck, with valve, duration): the runs of thesis 5.5, and
#: the stuck valve. The stuck runs stop 2 s after the valve sticks (at 30 s):
#: by then IC's moment is two orders of magnitude past the free valve's and
#: FC oscillates (docs/thesis-valve.md). Both are stiff and fast there: the
#: integration advances about 1 s of simulated time per minute, so 70 more
#: seconds would cost over an hour for nothing new.
VALVE_RUNS = (
    ("aidc", "aidc", False, True, None),
    ("ic", "ic", False, True, None),
    ("fc", "fc", False, True, None),
    ("ic_no_valve", "ic", False, False, None),
    ("ic_stuck", "ic", True, True, 32.0),
    ("fc_stuck", "fc", True, True, 32.0),
)


def _valve_run(case: tuple) -> tuple:
    """One of :data:`VALVE_RUNS` (module-level, so a process pool can run it):
    ``(tag, result or None, failure message or None)``."""
    from usm_dyn.controllers.valve import thesis_valve
    from usm_dyn.errors import UsmError

    tag, controller, stuck, with_valve, t_final = case
    try:
        return tag, thesis_valve(controller, stuck=stuck, with_valve=with_valve, t_final=t_final), None
    except UsmError as exc:  # an unstable case is a result too: keep the others
        return tag, None, str(exc)


def thesis_valve_report(out_dir: str | Path, t_final: float = 100.0, log: Callable[[str], None] = lambda m: None,
                        jobs: int = 1) -> list[Path]:
    """Run :data:`VALVE_RUNS`, save each run, write the figures of thesis
    5.5-5.13, the stuck-valve figure and the summary table (with a row per
    failed run saying why).

    Args:
        out_dir: Output folder.
        t_final: Duration of the runs without their own [s].
        log: Progress messages.
        jobs: Runs in parallel (processes); each run is single-threaded.

    Returns:
        Every path written.
    """
    from concurrent.futures import ProcessPoolExecutor

    from usm_dyn.controllers.metrics import valve_markdown, valve_metrics, write_valve_tables
    from usm_dyn.controllers.valve_figures import plot_inputs_with_without, plot_stuck, plot_valve_run
    from usm_dyn.storage import write_text_atomic

    out = Path(out_dir)
    cases = [
        (tag, c, stuck, valve, t_final if t is None else min(t, t_final)) for tag, c, stuck, valve, t in VALVE_RUNS
    ]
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
    rows = [valve_metrics(tag, res) for tag, res in results.items()]
    log(valve_markdown(rows))
    written += write_valve_tables(rows, out, stem="summary")
    if failures:
        text = "".join(f"- {tag}: {message}\n" for tag, message in failures.items())
        written.append(write_text_atomic(out / "failed_runs.md", "# Runs that failed\n\n" + text))
    return written
