"""The measurements of ``docs/full-aidc.md`` (spec §10): model-based controllers on a wrong model.

thesis-motion with spec §10's model error (``--model-error 0.3 --seed 0``)
for ID, AIDC (drag only), aidc-full and NRAC, and AIDC and aidc-full with
``--model-error 0`` (the payload alone), on the compiled backend
(a :class:`~usm_dyn.experiments.sweep.definition.Batch` that the sweeps' runner makes and keeps).

``python -m usm_dyn.experiments.studies.full_aidc runs DIR [--jobs K]`` makes the
runs missing from ``DIR``; ``... table DIR`` prints the tables.
"""

from __future__ import annotations

import numpy as np

from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.studies.batch import batch_main
from usm_dyn.experiments.sweep.definition import Batch, NamedRun
from usm_dyn.experiments.sweep.runner import load_run
from usm_dyn.plant.model_error import ModelMismatch

#: Duration of the runs [s] (spec §5's scenario).
T_FINAL = 100.0
#: Start of the "after the transient" window [s] (``docs/full-aidc.md``: after 40 s).
T_AFTER = 40.0


#: Wall-time budget of one run of the study [s].
BUDGET_S = 600.0


def _run(controller: str, error: float | None) -> NamedRun:
    options = RunOptions(
        controller=controller, t_final=T_FINAL, backend="compiled", model_error=error, seed=None if error is None else 0
    )
    if error is None:
        return NamedRun(
            f"{controller}_exact",
            "thesis-motion",
            options,
            {"controller": controller, "case": "exact model (no payload)"},
        )
    return NamedRun(
        f"{controller}_e{error:g}",
        "thesis-motion",
        options,
        {"controller": controller, "case": f"model error {error:g}, seed 0"},
    )


#: The study's runs, in order: spec §10's error at 0.3 and at 0 (the payload
#: alone), and the exact model of the thesis.
STUDY = Batch(
    "the complete AIDC on a wrong model (docs/full-aidc.md)",
    tuple(_run(c, 0.3) for c in ("aidc-full", "aidc", "id", "nrac"))
    + tuple(_run(c, e) for e in (0.0, None) for c in ("aidc-full", "aidc")),
)


def run_metrics(result) -> dict:
    """Tracking after :data:`T_AFTER`, inputs and energy of one run."""
    t, S = result.t, result.signals
    after = t >= T_AFTER
    err = S["eta_ee"] - S["eta_ee_d"]
    pos = np.linalg.norm(err[after, :3], axis=1)
    ori = np.abs(err[after, 3:]).max(axis=1)
    u_T, u_J = S["u_T"], S["u_J"]
    return {
        "rms_position_error_m": float(np.sqrt(np.mean(pos**2))),
        "max_position_error_m": float(pos.max()),
        "rms_orientation_error_rad": float(np.sqrt(np.mean(ori**2))),
        "max_abs_u_T_N": float(np.abs(u_T).max()),
        "rms_u_T_N": float(np.sqrt(np.mean(u_T**2))),
        "max_abs_u_J_Nm": float(np.abs(u_J).max()),
        "rms_u_J_Nm": float(np.sqrt(np.mean(u_J**2))),
        "energy_J": float(S["energy"][-1]),
        "wall_time_s": float(result.meta.get("wall_time_s", np.nan)),
    }


def estimate_motion(result, plant) -> dict:
    """How aidc-full's estimates moved: the error of the identifiable
    combinations ``beta (pi - pi_hat)`` at the end against the start, and the
    estimates' displacement in the unidentifiable directions (the null space
    of the stacked regressor) against their whole displacement."""
    base = plant.base_parameters()
    pi = plant.dynamic_parameters()
    P = result.signals["pi_hat"]
    beta = base.beta
    start, end = np.linalg.norm(beta @ (pi - P[0])), np.linalg.norm(beta @ (pi - P[-1]))
    # The null space of Y: pi -> Y pi is beta's null space (Y pi = Y_B beta pi).
    _, sv, Vt = np.linalg.svd(beta)
    null = Vt[np.sum(sv > 1e-9 * sv[0]) :]
    move = P[-1] - P[0]
    return {
        "identifiable_error_start": float(start),
        "identifiable_error_end": float(end),
        "moved": float(np.linalg.norm(move)),
        "moved_unidentifiable": float(np.linalg.norm(null @ move)),
    }


def lyapunov_along(result, error: float, seed: int = 0) -> np.ndarray:
    """aidc-full's Lyapunov function (:func:`usm_dyn.controllers.motion.aidc_full.lyapunov`)
    at every output time of a thesis-motion run with that model error."""
    from usm_dyn.api import load
    from usm_dyn.controllers.motion.aidc_full import AIDCFull, lyapunov

    me = ModelMismatch(error, seed=seed)
    base = load("thesis")
    plant, ctrl = me.plant(base), AIDCFull.with_thesis_gains(me.controller_model(base))
    S = result.signals
    return np.array(
        [lyapunov(plant, ctrl, x, s, y, p) for x, s, y, p in zip(result.x, S["s"], S["y_tilde"], S["pi_hat"])]
    )


def study_table(out_dir) -> str:
    rows = [
        "| controller | case | RMS pos. err t >= 40 s [m] | max pos. err [m] | RMS orient. err [rad] | "
        "max / RMS \\|u_T\\| [N] | max / RMS \\|u_J\\| [N m] | energy [J] | wall [s] |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for run in STUDY.runs:
        label, case = run.labels["controller"], run.labels["case"]
        saved = load_run(out_dir, run.name)
        if saved is None:
            continue
        if isinstance(saved, dict):
            rows.append(
                f"| {label} | {case} | {saved['status']} at t = {saved['t_reached_s']:.2f} s | - | - "
                f"| - | - | - | {saved['wall_time_s']:.0f} |"
            )
            continue
        m = run_metrics(saved)
        rows.append(
            f"| {label} | {case} | {m['rms_position_error_m']:.2e} | {m['max_position_error_m']:.2e} "
            f"| {m['rms_orientation_error_rad']:.2e} | {m['max_abs_u_T_N']:.3g} / {m['rms_u_T_N']:.3g} | "
            f"{m['max_abs_u_J_Nm']:.3g} / {m['rms_u_J_Nm']:.3g} | {m['energy_J']:.4g} | "
            f"{m['wall_time_s']:.1f} |"
        )
    return "\n".join(rows)


def main(argv=None) -> None:
    batch_main(
        argv,
        "python -m usm_dyn.experiments.studies.full_aidc",
        __doc__,
        STUDY,
        BUDGET_S,
        "table",
        "the table of the runs in DIR",
        lambda args: print(study_table(args.dir)),
    )


if __name__ == "__main__":
    main()
