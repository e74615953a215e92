"""The measurements of ``docs/embedded-rate.md`` (spec §11): the gain rule's eigenvalues, and the runs it allows.

1. **The eigenvalues.** thesis-motion's sampled closed loop, linearised at
   rest at its start and at its target
   (:func:`~usm_dyn.controllers.loop.linearization.sampled_spectrum`), for
   the ``thesis`` and ``realistic`` gain sets, on ``ideal`` and ``t200``, at
   100 Hz and 1 kHz, with no delay and with one sample: the largest modulus
   apart from the loop's integrators (inside the unit circle: stable), and the
   same with one more sample of delay than the run has (the rule's margin).
2. **The runs.** 100 s of thesis-motion on ``t200`` + ``qp`` at 100 Hz and 1 kHz
   with one sample of delay, on the compiled backend: the realistic set of
   every controller that has one, and the thesis's set, which fails.

3. **The reference.** Every controller's ideal run with and without the
   filtered reference's acceleration limit (``--reference-limit``): the largest thrust.
4. **A wrong model.** aidc and aidc-full, realistic, with spec §10's model error.
5. **STA.** Why it has no realistic set: its chattering at rest and its 100 s runs for a few gains.
6. **Interaction.** thesis-valve's IC and FC on ``t200`` + ``qp`` with one sample of delay, at 100 Hz
   and 1 kHz with their realistic sets, and at 100 Hz the rows that show why the rule has its parts.

``python -m usm_dyn.experiments.studies.embedded_rate [--out docs/embedded-rate.md] [--part PART]``
writes the page, ``PART`` one of ``eigen``, ``runs``, ``reference``, ``model-error``, ``sta``, ``valve``
or ``all`` (the default; a part not measured is kept from the file's JSON sidecar). About 30 min in
all; the interaction runs are the compiled sampled loop, a few seconds each.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import platform
import sys
import time
from pathlib import Path

import numpy as np
import pinocchio as pin

from usm_dyn.controllers.gain_sets import LoopTiming, crossover_rate
from usm_dyn.controllers.loop.actuation import Actuation
from usm_dyn.controllers.loop.linearization import sampled_spectrum
from usm_dyn.errors import UsmError
from usm_dyn.storage import write_text_atomic

OUT = Path(__file__).resolve().parents[3] / "docs" / "embedded-rate.md"
#: The controllers whose sets the eigenvalue tables compare (the rule's family).
RULE_CONTROLLERS = ("id", "aidc", "aidc-full")
#: The runs' controllers.
RUN_CONTROLLERS = ("id", "aidc", "aidc-full", "sta", "nrac")
RATES = (100.0, 1000.0)
T_FINAL = 100.0
#: After this the runs must hold the target [s] (issue's "stays there after 60 s").
T_HOLD = 60.0


def target_state(loop):
    """The plant at rest with its end-effector at spec §5's target (the start's joints)."""
    from usm_dyn.experiments.thesis_motion import THESIS_TARGET
    from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints

    r = np.asarray(THESIS_TARGET, dtype=float)
    ee = pin.SE3(pin.rpy.rpyToMatrix(*r[3:]), r[:3])
    return state_with_ee_at(loop.plant, thesis_initial_joints(loop.plant), ee)


def spectrum_row(controller: str, actuators: str, rate: float, delay: int, gain_set: str) -> dict:
    """One row of the eigenvalue table (the module docstring)."""
    from usm_dyn.experiments.thesis_motion import thesis_motion_loop

    row = {"controller": controller, "actuators": actuators, "rate": rate, "delay": delay, "set": gain_set}
    for d, suffix in ((delay, ""), (delay + 1, "_plus_one")):
        loop, x0 = thesis_motion_loop(controller, actuation=Actuation(actuators, "pinv", rate, d), gain_set=gain_set)
        if not suffix:
            row["k_s"] = float(loop.controller.gains.k_s)
        for t, x, where in ((0.0, x0, "start"), (50.0, target_state(loop), "target")):
            sp = sampled_spectrum(loop, x, t)
            row[f"radius_{where}{suffix}"] = sp.radius
            if not suffix:
                row[f"marginal_{where}"] = sp.marginal
                row["filter_radius"] = sp.filter_radius
    return row


def measure_spectra(log=print) -> list[dict]:
    rows = []
    for controller in RULE_CONTROLLERS:
        for actuators in ("ideal", "t200"):
            for rate in RATES:
                for delay in (0, 1):
                    for gain_set in ("thesis", "realistic"):
                        start = time.perf_counter()
                        rows.append(spectrum_row(controller, actuators, rate, delay, gain_set))
                        log(
                            f"{controller} {actuators} {rate:g} Hz delay {delay} {gain_set}: "
                            f"{rows[-1]['radius_start']:.4f} ({time.perf_counter() - start:.0f} s)"
                        )
    return rows


def run_row(controller: str, rate: float, gain_set: str | None, reference_limit: bool = False) -> dict:
    """One 100 s run on ``t200`` + ``qp`` at ``rate`` with one sample of delay (with
    ``reference_limit``, the filtered reference's acceleration limited: ``--reference-limit``)."""
    from usm_dyn.experiments.thesis_motion import THESIS_TARGET, thesis_motion

    row = {"controller": controller, "rate": rate, "set": gain_set, "reference_limit": reference_limit}

    def run(t_final):
        return thesis_motion(
            controller,
            t_final=t_final,
            backend="compiled",
            actuation=Actuation("t200", "qp", rate, 1),
            gain_set=gain_set,
            reference_limit=reference_limit,
        )

    run(0.1)  # the build (first use of the step's library), outside the timing
    start = time.perf_counter()
    try:
        result = run(T_FINAL)
    except UsmError as exc:
        row.update(failed=str(exc).split(";")[0][:160], wall_s=time.perf_counter() - start)
        return row
    t, S = result.t, result.signals
    err = S["eta_ee"] - np.asarray(THESIS_TARGET)
    pos, ori = np.linalg.norm(err[:, :3], axis=1), np.abs(err[:, 3:]).max(axis=1)
    hold = t >= T_HOLD
    estimate = next((S[k] for k in ("theta_hat", "pi_hat") if k in S), None)
    row.update(
        set=result.meta["gain_set"],
        final_position_m=float(pos[-1]),
        final_angle_rad=float(ori[-1]),
        held_position_m=float(pos[hold].max()),
        held_angle_rad=float(ori[hold].max()),
        max_u_T_N=float(np.abs(S["u_T"]).max()),
        max_u_J_Nm=float(np.abs(S["u_J"]).max()),
        max_slack=float(np.abs(S["allocation_slack"]).max()),
        time_saturated_s=float(np.trapezoid(np.any(S["saturated"], axis=1).astype(float), t)),
        largest_estimate=None if estimate is None else float(np.abs(estimate).max()),
        wall_s=time.perf_counter() - start,
        in_c_s=float(result.meta["wall_time_s"]),
    )
    return row


def measure_runs(log=print) -> list[dict]:
    from usm_dyn.controllers.registry import motion_controller

    rows = []
    for rate in RATES:
        for controller in RUN_CONTROLLERS:
            sets = [("thesis", False)]
            if motion_controller(controller).has_realistic_gains():
                sets += [("realistic", False), ("realistic", True)]
            for gain_set, limit in sets:
                rows.append(run_row(controller, rate, gain_set, limit))
                r = rows[-1]
                log(
                    f"{controller} {rate:g} Hz {gain_set}{' limited' if limit else ''}: "
                    + (r.get("failed") or f"{r['final_position_m']:.4f} m")
                )
    return rows


def measure_reference(log=print) -> list[dict]:
    """Every controller's ideal run (thesis gains, continuous) with and without the reference's
    acceleration limit: the largest thrust it asks for, against the T200's limits."""
    from usm_dyn.experiments.thesis_motion import THESIS_TARGET, thesis_motion

    rows = []
    for controller in RUN_CONTROLLERS:
        for limit in (False, True):
            result = thesis_motion(controller, t_final=T_FINAL, backend="compiled", reference_limit=limit)
            u_T = result.signals["u_T"]
            err = result.signals["eta_ee"][-1] - np.asarray(THESIS_TARGET)
            rows.append(
                {
                    "controller": controller,
                    "limit": limit,
                    "max_forward_N": float(u_T.max()),
                    "max_reverse_N": float(u_T.min()),
                    "final_position_m": float(np.linalg.norm(err[:3])),
                }
            )
            log(f"{controller} limit {limit}: {rows[-1]['max_forward_N']:.1f} N")
    return rows


#: Spec §10's model error of the comparison (``--model-error 0.3 --seed 0``), and its window [s].
MODEL_ERROR, T_AFTER = 0.3, 40.0


def measure_model_error(log=print) -> list[dict]:
    """aidc and aidc-full with their realistic sets on ``t200`` + ``qp`` at 100 Hz with one sample of
    delay, on spec §10's wrong model: the RMS end-effector error after :data:`T_AFTER`."""
    from usm_dyn.experiments.thesis_motion import THESIS_TARGET, thesis_motion
    from usm_dyn.plant.model_error import ModelMismatch

    rows = []
    for controller in ("aidc", "aidc-full"):
        result = thesis_motion(
            controller,
            t_final=T_FINAL,
            backend="compiled",
            actuation=Actuation("t200", "qp", 100.0, 1),
            model_error=ModelMismatch(MODEL_ERROR, 0),
        )
        t, S = result.t, result.signals
        err = S["eta_ee"] - S["eta_ee_d"]
        after = t >= T_AFTER
        pos = np.linalg.norm(err[after, :3], axis=1)
        ori = np.abs(err[after, 3:]).max(axis=1)
        final = S["eta_ee"][-1] - np.asarray(THESIS_TARGET)
        rows.append(
            {
                "controller": controller,
                "set": result.meta["gain_set"],
                "rms_position_m": float(np.sqrt(np.mean(pos**2))),
                "rms_angle_rad": float(np.sqrt(np.mean(ori**2))),
                "final_position_m": float(np.linalg.norm(final[:3])),
            }
        )
        log(f"{controller} model error: {rows[-1]['rms_position_m']:.3g} m")
    return rows


#: The STA gains the study tries on t200 + qp at 100 Hz with one sample of delay: ``(label, overrides
#: of the thesis set)``. None is the thesis's set itself.
STA_TRIALS = (
    ("the thesis's (beta = 2 eps alpha + lambda + 4 eps^2, lambda = 15)", None),
    (
        "a slower surface, beta still tied to lambda",
        {"lambda_": 0.83, "epsilon": 0.05, "alpha0": 0.1, "alpha_m": 0.01, "omega": 0.02},
    ),
    (
        "beta untied (beta0 = 0), alpha small",
        {"lambda_": 0.83, "epsilon": 0.01, "alpha0": 0.15, "alpha_m": 0.01, "omega": 0.02, "beta0": 0.0},
    ),
    (
        "the same, lambda = 0.4 s",
        {"lambda_": 0.4, "epsilon": 0.01, "alpha0": 0.15, "alpha_m": 0.01, "omega": 0.02, "beta0": 0.0},
    ),
    (
        "beta untied, alpha three times larger",
        {"lambda_": 0.83, "epsilon": 0.01, "alpha0": 0.5, "alpha_m": 0.05, "omega": 0.005, "beta0": 0.01},
    ),
)


def measure_sta(log=print) -> list[dict]:
    """STA on ``t200`` + ``qp`` at 100 Hz with one sample of delay, for each of :data:`STA_TRIALS`:
    the thrust's chattering at rest (before the step) and the 100 s run."""
    from usm_dyn.experiments.thesis_motion import THESIS_STEP_TIME, THESIS_TARGET, thesis_motion

    rows = []
    for label, overrides in STA_TRIALS:
        result = thesis_motion(
            "sta",
            t_final=T_FINAL,
            backend="compiled",
            actuation=Actuation("t200", "qp", 100.0, 1),
            gain_set="thesis",
            gains=overrides,
            dt_out=0.01,
        )
        t, S = result.t, result.signals
        err = S["eta_ee"] - np.asarray(THESIS_TARGET)
        pos, ori = np.linalg.norm(err[:, :3], axis=1), np.abs(err[:, 3:]).max(axis=1)
        rest = (t >= THESIS_STEP_TIME / 2) & (t < THESIS_STEP_TIME)
        moving = t >= THESIS_STEP_TIME
        tracking = np.abs(S["eta_ee"] - S["eta_ee_d"])[moving, 3:].max()
        rows.append(
            {
                "label": label,
                "gains": overrides,
                "rest_thrust_ptp_N": float(np.ptp(S["u_T"][rest], axis=0).max()),
                "largest_angle_error_rad": float(tracking),
                "final_position_m": float(pos[-1]),
                "held_position_m": float(pos[t >= T_HOLD].max()),
                "held_angle_rad": float(ori[t >= T_HOLD].max()),
                "time_saturated_s": float(np.trapezoid(np.any(S["saturated"], axis=1).astype(float), t)),
                "largest_alpha": float(S["alpha"].max()),
                "largest_beta": float(S["beta"].max()),
            }
        )
        log(f"sta {label}: rest {rows[-1]['rest_thrust_ptp_N']:.1f} N, final {rows[-1]['final_position_m']:.3g} m")
    return rows


def _sta_table(rows: list[dict]) -> list[str]:
    lines = [
        "| gains | thrust chatter at rest, peak to peak [N] | largest angle off the reference [rad] | "
        "final [m] | largest after 60 s [m, rad] | saturated [s] | largest alpha, beta |",
        "|---|---:|---:|---:|---|---:|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['label']} | {r['rest_thrust_ptp_N']:.1f} | {r['largest_angle_error_rad']:.2f} | "
            f"{r['final_position_m']:.2e} | {r['held_position_m']:.2e}, {r['held_angle_rad']:.2e} | "
            f"{r['time_saturated_s']:.1f} | {r['largest_alpha']:.2f}, {r['largest_beta']:.2f} |"
        )
    return lines


def valve_row(controller: str, case: str, rate: float, result, wall_s: float) -> dict:
    """One row of the interaction table: :func:`~usm_dyn.experiments.metrics.valve_metrics` of a run."""
    from usm_dyn.experiments.metrics import valve_metrics

    m = valve_metrics(controller, result)
    return {
        "controller": controller,
        "set": case,
        "rate_hz": rate,
        "final_valve_angle_rad": m.final_valve_angle_rad,
        "peak_moment_Nm": m.peak_moment_Nm,
        "max_plateau_moment_error_pct": m.max_plateau_moment_error_pct,
        "rms_position_error_m": m.rms_position_error_m,
        "max_abs_u_T_N": m.max_abs_u_T_N,
        "time_saturated_s": m.time_saturated_s,
        "largest_estimate": float(np.abs(result.signals["theta_hat"]).max()),
        "wall_s": wall_s,
        "in_c_s": float(result.meta["wall_time_s"]),
    }


#: The interaction runs: (label, rate [Hz], variant). ``realistic`` is the rule's sets (the default on
#: t200 at a rate); the others keep the rows that show what the rule's parts are for.
VALVE_CASES = (
    ("realistic", 100.0, None),
    ("realistic", 1000.0, None),
    ("thesis", 100.0, "thesis"),
    ("realistic AIDC, spec §6 outer loop", 100.0, "thesis_outer"),
    ("realistic, no contact damping", 100.0, "no_damping"),
)


def valve_case_loop(controller: str, rate: float, variant: str | None):
    """``(loop, x0)`` of one of :data:`VALVE_CASES` on ``t200`` + ``qp`` with one sample of delay."""
    import dataclasses

    from usm_dyn.controllers.motion.aidc import AIDC
    from usm_dyn.experiments.thesis_valve import valve_loop

    actuation = Actuation("t200", "qp", rate, 1)
    loop, x0 = valve_loop(controller, backend="compiled", actuation=actuation, gain_set=variant and "thesis")
    if variant == "thesis":
        return loop, x0
    realistic, _ = valve_loop(controller, backend="compiled", actuation=actuation)
    if variant == "thesis_outer":
        return dataclasses.replace(realistic, outer=loop.outer), x0
    if variant == "no_damping":
        ctrl = realistic.controller
        gains = dataclasses.replace(ctrl.gains, K_D=0.0 * ctrl.gains.K_D)
        return dataclasses.replace(realistic, controller=AIDC(ctrl.usm, gains, valve=ctrl.valve)), x0
    return realistic, x0


def measure_valve(log=print) -> list[dict]:
    """thesis-valve IC and FC on ``t200`` + ``qp`` with one sample of delay, :data:`VALVE_CASES`,
    each 100 s in the compiled sampled loop (the whole run in C)."""
    from usm_dyn.errors import DivergedError

    rows = []
    for controller in ("ic", "fc"):
        for case, rate, variant in VALVE_CASES:
            loop, x0 = valve_case_loop(controller, rate, variant)
            loop.run(x0, 0.1, method="RK23", fixed_step=loop.sampled_fixed_step, dt_out=0.05)  # the build, untimed
            start = time.perf_counter()
            try:
                result = loop.run(x0, 100.0, method="RK23", fixed_step=loop.sampled_fixed_step, dt_out=0.05)
            except DivergedError as exc:  # a run that fails is a row that says where
                rows.append({"controller": controller, "set": case, "rate_hz": rate, "error": _where_diverged(exc)})
                log(f"{controller} {case} {rate:g} Hz: {rows[-1]['error']}")
                continue
            rows.append(valve_row(controller, case, rate, result, time.perf_counter() - start))
            log(f"{controller} {case} {rate:g} Hz: valve {rows[-1]['final_valve_angle_rad']:.4f} rad")
    return rows


def measure_valve_radius() -> dict:
    """The spectral radius of thesis-valve IC's sampled loop linearised at rest in contact (``t200`` +
    ``qp``, 100 Hz, one sample of delay), by the impedance set inside the realistic AIDC."""
    import dataclasses

    from usm_dyn.controllers.interaction.impedance import ImpedanceControl, ImpedanceGains
    from usm_dyn.experiments.thesis_valve import valve_loop

    loop, x0 = valve_loop("ic", actuation=Actuation("t200", "qp", 100.0, 1))
    thesis = dataclasses.replace(
        loop, outer=ImpedanceControl(ImpedanceGains(), command_filter=loop.outer.command_filter.gains)
    )
    return {name: sampled_spectrum(lp, x0, 0.0).radius for name, lp in (("realistic", loop), ("thesis", thesis))}


def _valve_radius_lines(radius: dict) -> list[str]:
    if not radius:
        return []
    return [
        "IC's sampled loop linearised at rest in contact (100 Hz, one sample of delay) has the spectral radius",
        f"{radius['realistic']:.4f} with the realistic sets and {radius['thesis']:.4f} with spec §6's (5.7) inside the",
        "realistic AIDC (`tests/controllers/test_gain_sets.py` checks both sides of 1).",
    ]


def _where_diverged(exc) -> str:
    """``diverged at t = ... s: <what the last accepted step broke>``, from a divergence's message."""
    text = str(exc)
    head = text.split(" (its last accepted step)")[0].replace("the closed loop ", "")
    cause = text.split("; then ", 1)[1].split(";")[0] if "; then " in text else ""
    return f"{head}: {cause}" if cause else head


def _nrac_lines() -> list[str]:
    """Why nrac has no realistic set: the span of the inertia its one scalar gain acts across."""
    from usm_dyn.experiments.thesis_motion import thesis_motion_loop

    loop, x0 = thesis_motion_loop("id")
    eig = np.linalg.eigvalsh(loop.plant.mass_matrix(x0))
    k = crossover_rate(LoopTiming(0.1, 100.0, 1))
    slow = k * eig.min() / eig.max()
    return [
        "nrac has no realistic set and runs its thesis set. Thesis (4.75) puts one scalar gain on every",
        f"component of `s`, and the inertia at the start spans {eig.min():.3g} to {eig.max():.4g}",
        f"({eig.max() / eig.min():.0f} times): a gain that keeps the lightest mode at the rule's `k_s` ({k:.2f} 1/s",
        f"at 100 Hz with a delay) leaves the heaviest at {slow:.2g} 1/s (a time constant of {1 / slow:.0f} s), and a",
        "larger one puts the light modes beyond the loop's crossover. Measured on 2026-12-25 (scans, not",
        "rerun by this page): none of 54 sets of the thesis's law got within 1.05 m after 60 s (the joints'",
        "torques at their limits for about 70 s); a",
        "weighted variant that is not (4.75) (the torque times the inertia at the start, a linear region over",
        "the transient, no model terms) ended 0.72 to 4.2 m off, saturated for 80 to 100 s.",
    ]


def _valve_table(rows: list[dict]) -> list[str]:
    lines = [
        "| controller | gains | rate [Hz] | final valve angle [rad] | peak moment [N m] | plateau moment error [%] | "
        "RMS pose error [m] | max \\|u_T\\| [N] | saturated [s] | largest estimate | wall [s] (in C) |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        head = f"| {r['controller']} | {r['set']} | {r.get('rate_hz', 100.0):g} |"
        if "error" in r:
            lines.append(f"{head} {r['error']} ||||||||")
            continue
        lines.append(
            f"{head} {r['final_valve_angle_rad']:.4f} | {r['peak_moment_Nm']:.2f} | "
            f"{r['max_plateau_moment_error_pct']:.2f} | {r['rms_position_error_m']:.2e} | {r['max_abs_u_T_N']:.1f} | "
            f"{r['time_saturated_s']:.1f} | {r['largest_estimate']:.3g} | {r['wall_s']:.1f} ({r['in_c_s']:.2f}) |"
        )
    return lines


def _model_error_lines(rows: list[dict]) -> list[str]:
    lines = [
        "| controller | set | RMS position error after 40 s [m] | RMS angle error after 40 s [rad] | final [m] |",
        "|---|---|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['controller']} | {r['set']} | {r['rms_position_m']:.3g} | {r['rms_angle_rad']:.3g} | "
            f"{r['final_position_m']:.3g} |"
        )
    if len(rows) == 2:
        lines += [
            "",
            f"aidc-full's RMS position error is {rows[0]['rms_position_m'] / rows[1]['rms_position_m']:.1f} "
            "times below aidc's.",
        ]
    return lines


def _reference_table(rows: list[dict]) -> list[str]:
    lines = [
        "| controller | reference | largest forward thrust [N] | largest reverse thrust [N] | final error [m] |",
        "|---|---|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['controller']} | {'limited' if r['limit'] else 'the thesis'} | {r['max_forward_N']:.1f} | "
            f"{r['max_reverse_N']:.1f} | {r['final_position_m']:.2e} |"
        )
    return lines


def _spectra_table(rows: list[dict]) -> list[str]:
    lines = [
        "| controller | actuators | rate [Hz] | delay | set | k_s [1/s] | start | target | start, delay + 1 | "
        "target, delay + 1 | integrators |",
        "|---|---|---:|---:|---|---:|---:|---:|---:|---:|---:|",
    ]

    def cell(v):
        return f"**{v:.6f}**" if v >= 1 else f"{v:.6f}"  # six places: the slowest are within 1e-5 of 1

    for r in rows:
        lines.append(
            f"| {r['controller']} | {r['actuators']} | {r['rate']:g} | {r['delay']} | {r['set']} | "
            f"{r['k_s']:.3g} | {cell(r['radius_start'])} | {cell(r['radius_target'])} | "
            f"{cell(r['radius_start_plus_one'])} | {cell(r['radius_target_plus_one'])} | {r['marginal_start']} |"
        )
    return lines


def _runs_table(rows: list[dict]) -> list[str]:
    lines = [
        "| controller | rate [Hz] | set | final [m] | final [rad] | largest after 60 s [m, rad] | max \\|u_T\\| [N] | "
        "max \\|u_J\\| [N m] | max slack | saturated [s] | largest estimate | wall [s] (in C) |",
        "|---|---:|---|---:|---:|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        name = r["set"] + (", limited reference" if r.get("reference_limit") else "")
        if "failed" in r:
            lines.append(
                f"| {r['controller']} | {r['rate']:g} | {name} | fails: {r['failed']} | | | | | | | | "
                f"{r['wall_s']:.2f} |"
            )
            continue
        est = "" if r["largest_estimate"] is None else f"{r['largest_estimate']:.3g}"
        lines.append(
            f"| {r['controller']} | {r['rate']:g} | {name} | {r['final_position_m']:.2e} | "
            f"{r['final_angle_rad']:.2e} | {r['held_position_m']:.2e}, {r['held_angle_rad']:.2e} | "
            f"{r['max_u_T_N']:.1f} | {r['max_u_J_Nm']:.1f} | {r['max_slack']:.1e} | {r['time_saturated_s']:.2f} | "
            f"{est} | {r['wall_s']:.2f} ({r['in_c_s']:.2f}) |"
        )
    return lines


def report(data: dict) -> str:
    from usm_dyn.controllers.gain_sets import PHASE_MARGIN_DEG, POSE_RATIO, THESIS_RATE
    from usm_dyn.controllers.loop.reference import THRUSTER_FOLLOWABLE

    lines = [
        "# Controllers at an embedded rate: the gain rule and its numbers",
        "",
        f"Regenerated by `python -m usm_dyn.experiments.studies.embedded_rate` ({data['date']}, "
        f"{data['machine']}, Python {data['python']}). Spec §11; the rule is "
        "`usm_dyn.controllers.gain_sets`, the linearisation `usm_dyn.controllers.loop.linearization`.",
        "",
        "## The rule",
        "",
        "With the derivative gain scaled by the model's inertia, `K_D(q) = k_s M(q)`, every component of",
        "`s` follows `s_dot = -k_s s` however the inertia spans its three decades, so one scalar loop stands",
        "for all of them: an integrator `k_s / p` behind the slowest actuator lag `1 / (1 + p tau)` and the",
        "dead time `T_d = (d + 1/2) / f` (the delay and the hold's half sample). `k_s` is the rate where",
        f"that loop's phase leaves {PHASE_MARGIN_DEG:g} deg of margin, `atan(k_s tau) + k_s T_d = pi/2 - "
        f"{PHASE_MARGIN_DEG:g} deg` (the crossover of `k_s / p` alone; the lag lowers the true crossover, so",
        f"the true margin is at least {PHASE_MARGIN_DEG:g} deg); `Lambda = k_s / {POSE_RATIO:g}`, `K_P = 0`,",
        "`K_D = 0`. An adaptation's",
        f"weight grows with the square of the slow-down, `K = K_thesis (r)^2`, `r = {THESIS_RATE:g} / k_s`.",
        "",
        "The Lyapunov argument of thesis (4.22) keeps: `K_D` enters `V_dot` only as `-s^T K_D(q) s`, and",
        "`M(q)` is positive definite at every `q`, so `V_dot <= -k_s s^T M s - ...` (the law evaluates",
        "`k_s M s` through the model's own inverse dynamics at the acceleration `zeta_r_dot + k_s s`; in",
        "aidc-full through the regressor whose update is the same, which gives `-k_s s^T M s` with the true",
        "`M`). With `K_P = 0` the term `1/2 y^T K_P y` drops out of `V`; `s -> 0` then gives `y -> 0` at",
        "the rate `Lambda` through `y_dot = -Lambda y + s`.",
        "",
        "Saturation stops the law's states (spec §11, conditional integration): while any command lies at",
        "or beyond its actuator's limit, the estimates and integrators of the motion law and of the outer",
        "loops (IC's, FC's) do not move.",
        "",
        "## The eigenvalues",
        "",
        "The sampled closed loop's period map (controller sample, hold, delay line, the plant with its",
        "lagged actuators between samples), linearised by central differences at rest at the start (t = 0)",
        "and at the target (t = 50 s) of thesis-motion. Each cell is the largest eigenvalue modulus apart",
        "from what no gain moves: the loop's integrators (the desired configuration integrates the",
        "reference's rate: one per velocity; and an adaptation's estimates at rest) and the reference",
        "filter's own modes (thesis 3.1: 0.25 and 0.5 1/s, moduli 0.9975 and 0.995 at 100 Hz; they feed the",
        "loop and are not fed by it). **Bold** is outside the unit circle. The thrusters' dead band is taken",
        "out (inside it the loop is open). The columns 'delay + 1' are the rule's margin: the same gains with",
        "one more sample of delay than the run has.",
        "",
        *_spectra_table(data["spectra"]),
        "",
        "## The runs",
        "",
        f"{T_FINAL:g} s of thesis-motion on `t200` + `qp` with one sample of delay, compiled backend (the whole",
        "run in C, `usm_dyn.codegen.sil`). 'final': the end-effector's distance to the target; 'largest",
        f"after {T_HOLD:g} s': the worst after that; slack: the allocation's base wrench not met [N, N m];",
        "largest estimate: of AIDC's drag coefficients or aidc-full's parameters; wall: the call from",
        "Python, its build done before (in C: the run's own time in the generated driver). 'limited reference':",
        "with `--reference-limit` (below). sta's realistic set is below.",
        "",
        *_nrac_lines(),
        "",
        *_runs_table(data["runs"]),
        "",
        "## A reference the thrusters can follow",
        "",
        "`--reference-limit` clips the filtered reference's acceleration to "
        f"{THRUSTER_FOLLOWABLE[0]:g} m/s^2 and {THRUSTER_FOLLOWABLE[3]:g} rad/s^2 per component",
        "(`THRUSTER_FOLLOWABLE`, `controllers/loop/reference.py`; the run's metadata `reference_limit`). Chosen",
        "on the ideal runs (the thesis's gains, ideal actuators, continuous control): without it the filtered step",
        "asks more than the T200's +51.4 N / -39.9 N of a thruster; with it, no controller asks more than below.",
        "",
        *_reference_table(data.get("reference", [])),
        "",
        "## On a wrong model",
        "",
        f"Spec §10's model error ({MODEL_ERROR:g}, seed 0: a 2 kg payload at the end-effector, masses, inertias and",
        "added mass off by up to 30 %), the realistic sets on `t200` + `qp` at 100 Hz with one sample of delay.",
        "AIDC adapts the drag only and has no stiffness (`K_P = 0`) against the payload's weight; aidc-full adapts",
        "every parameter. Neither reaches 1 cm in 100 s: the rule's slow, stiffness-free gains leave what the",
        "model gets wrong to the adaptation.",
        "",
        *_model_error_lines(data.get("model_error", [])),
        "",
        "## STA's realistic set, and why the thesis's cannot be one",
        "",
        "`STAGains.realistic` (`controllers/motion/sta.py`): `beta0 = 0`, `epsilon = 0.2`, the surface's",
        "`lambda = 10 / k_s` (a tenth of the rate the lag and the dead time allow), `alpha0 = 0.5`,",
        "`omega = 0.05 /s`, `alpha_m = 0.1`. Behind a lag `tau` the relay's sign integral moves the commanded",
        "acceleration `u_ST / lambda` by about `beta tau / lambda`; the thesis's `beta >= 19` makes that tens of",
        "newtons of thrust, `beta = 2 eps alpha + 4 eps^2` (0.36 at `alpha = 0.5`) a few. It holds the target",
        "within 1 cm and 0.01 rad after 60 s with `--reference-limit` (the runs above; without it the step",
        "saturates the thrusters and alpha winds the cycle up), for ratios `k_s lambda` of 9 to 11 at both",
        "100 Hz and 1 kHz; at 8 and 12 the 1 kHz run fails, so the set has that much margin and no more.",
        "What follows is why the thesis's set, and sets near it, cannot be made realistic:",
        "",
        "STA's law (thesis 4.39-4.44) is discontinuous: `sgn(s)` in `v_dot` and `|s|^(1/2) sgn(s)` in `u_ST`.",
        "It has no linearisation at `s = 0`, so the eigenvalue rule above does not apply. Behind a lag and a",
        "sampled, delayed command it has a limit cycle instead (a describing-function fact: Boiko and Fridman",
        "2005), and two properties of the thesis's law make that cycle large or the loop weak:",
        "",
        "1. Spec §7 ties beta to the surface's lambda, `beta = 2 eps alpha + lambda + 4 eps^2`. The torque is",
        "   `M (... - u_ST) / lambda`, so the sign integral `v` acts with `beta / lambda >= 1` in units of",
        "   acceleration, whatever lambda is: the chattering at rest is tens of newtons of thrust (first two",
        "   rows). `beta0` (the gains' own constant term, None: lambda as spec §7) unties them; the rows below",
        "   use it.",
        "2. alpha only grows (4.41), while `|s| > alpha_m`. A limit cycle's amplitude grows with alpha (as",
        "   alpha^2), so an alpha that grows past the point where the cycle leaves the band keeps growing.",
        "   With alpha small enough to be quiet at rest (third row), the law is too weak in the transient: the",
        "   saturated thrusters let the orientation swing far from the reference before it recovers.",
        "",
        "100 s of thesis-motion on `t200` + `qp` at 100 Hz with one sample of delay (compiled backend). Chatter: the",
        "largest thruster's peak-to-peak command over 5-10 s, at rest before the step:",
        "",
        *_sta_table(data.get("sta", [])),
        "",
        "A gain set does not fix either property. A law that does would need a linear term next to the",
        "super-twisting terms (the generalised super-twisting of Moreno 2009) or an alpha that can also fall",
        "(dual-layer adaptation, Edwards and Shtessel 2016). Both change the thesis's law, so they are left as",
        "new controllers. NRAC is model-free: its gains act alike on every component of `s`, over inertias",
        "three decades apart, so no one rate serves the light joint modules and the heavy base (spec §11).",
        "",
        "## Interaction at an embedded rate",
        "",
        "thesis-valve (spec §6, 100 s) on `t200` + `qp` with one sample of delay: AIDC inside IC and FC. The",
        "realistic sets (`controllers/gain_sets.py`, interaction): AIDC's rule with a share 0.3 of the valve's",
        "damping in its derivative gain, IC's integral at half the inner crossover `k_s` (`K_S = K_I / k_s`,",
        "`K_D = K_I / k_s^2`), FC's moment integral at `k_s / 3`. Spec §6's results: IC within 0.02 rad of pi/4",
        "with a peak moment of 3 to 12 N m, FC's moment within 5 % of its command on the plateau and the valve",
        "between 0.80 and 0.90 rad. Each run is the compiled sampled loop, the whole run in C (wall: the call",
        "from Python with the results' signals, its build done before; in C: the run in the generated driver).",
        *_valve_radius_lines(data.get("valve_radius", {})),
        "",
        *_valve_table(data.get("valve", [])),
        "",
        *_valve_findings(data.get("valve", [])),
    ]
    return "\n".join(lines)


def _valve_findings(rows: list[dict]) -> list[str]:
    """Each interaction row against spec §6's results."""
    out = []
    for r in rows:
        name = f"{r['controller'].upper()} ({r['set']}, {r.get('rate_hz', 100.0):g} Hz)"
        if "error" in r:
            out.append(f"- {name} {r['error']}.")
        elif r["controller"] == "ic":
            miss = abs(r["final_valve_angle_rad"] - math.pi / 4)
            met = miss <= 0.02 and 3.0 <= r["peak_moment_Nm"] <= 12.0
            out.append(
                f"- {name} ends {miss:.4f} rad from pi/4, its peak moment {r['peak_moment_Nm']:.2f} N m, a thruster "
                f"at its limit for {r['time_saturated_s']:.1f} s: {'meets' if met else 'misses'} spec §6."
            )
        else:
            met = 0.80 <= r["final_valve_angle_rad"] <= 0.90 and r["max_plateau_moment_error_pct"] <= 5.0
            out.append(
                f"- {name} ends at {r['final_valve_angle_rad']:.4f} rad, its moment within "
                f"{r['max_plateau_moment_error_pct']:.2f} % of its command on the plateau: "
                f"{'meets' if met else 'misses'} spec §6."
            )
    if out:
        out += [
            "",
            "Why the other rows fail: spec §5's AIDC (`K_D = 500 I`) is far beyond a 100 Hz loop with a delay;",
            "spec §6's IC (`K_S = 30`) is a loop gain of 30 around an inner loop of gain one; without the",
            "contact's damping the inertia-scaled derivative gain of the gripper's last joint is hundredths of",
            "a newton metre per rad/s against the valve's 450 N m s/rad, so the valve hardly turns.",
        ]
    return out + [""] if out else []


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m usm_dyn.experiments.studies.embedded_rate")
    parser.add_argument("--out", type=Path, default=OUT)
    parser.add_argument(
        "--part", choices=("eigen", "runs", "reference", "model-error", "sta", "valve", "all"), default="all"
    )
    args = parser.parse_args(argv)
    sidecar = args.out.with_suffix(".json")
    data = json.loads(sidecar.read_text()) if sidecar.is_file() else {"spectra": [], "runs": []}
    if args.part in ("eigen", "all"):
        data["spectra"] = measure_spectra()
    if args.part in ("runs", "all"):
        data["runs"] = measure_runs()
    if args.part in ("reference", "all"):
        data["reference"] = measure_reference()
    if args.part in ("model-error", "all"):
        data["model_error"] = measure_model_error()
    if args.part in ("sta", "all"):
        data["sta"] = measure_sta()
    if args.part in ("valve", "all"):
        data["valve"] = measure_valve()
        data["valve_radius"] = measure_valve_radius()
    data.update(
        date=datetime.date.today().isoformat(),
        machine=platform.processor() or platform.machine(),
        python=sys.version.split()[0],
    )
    write_text_atomic(sidecar, json.dumps(data, indent=1) + "\n")
    write_text_atomic(args.out, report(data))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
