"""The thesis-motion report: every controller, the figures of thesis 4.2-4.18
and the comparison table, written into one folder (``usm report thesis-motion``)."""

from __future__ import annotations

from pathlib import Path
from typing import Callable

import numpy as np

from controllers.figures import plot_damping, plot_inputs, plot_run, plot_theta_hat
from controllers.metrics import markdown_table, run_metrics, write_tables
from controllers.scenario import thesis_motion

#: (tag, controller, plant theta, initial estimate): the runs of thesis 4.5,
#: each on its controller's default solver (controllers.scenario.SOLVERS).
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
            [("theta = " + str(theta_default.tolist()), aidc, theta_default), ("theta = 0.5", results["aidc_theta05"], theta_05)],
            "AIDC: theta_hat against theta (thesis fig. 4.5)",
            out / "aidc_theta_hat.png",
        )
    )
    written.append(plot_damping([("theta default", aidc), ("theta = 0.5", results["aidc_theta05"])], out / "aidc_D.png"))
    if "nrac" in results:
        written.append(
            plot_inputs(results["nrac"], "NRAC, theta_hat(0) = 0", out / "nrac_inputs.png", aidc=aidc,
                        extra=("NRAC, theta_hat(0) = [1, 2, 50, 2, 2]", results["nrac_theta0"]))
        )
        written.append(
            plot_theta_hat(
                [("theta_hat(0) = 0", results["nrac"], None), ("theta_hat(0) = [1,2,50,2,2]", results["nrac_theta0"], None)],
                "NRAC: bound estimates (thesis fig. 4.15)",
                out / "nrac_theta_hat.png",
            )
        )
    rows = [run_metrics(tag, res) for tag, res in results.items()]
    log(markdown_table(rows))
    written += write_tables(rows, out, stem="comparison")
    return written
