"""The measurements of ``docs/actuators.md`` (spec §9).

- :func:`allocation_comparison`: ``qp`` against ``pinv`` with clipping on
  seeded random wrenches at random states: how often the T200 limits are hit
  and the base wrench each misses by.
- :func:`eigenvalues_with_lags`: the thesis-motion closed loop linearised at
  rest with each part of the T200's dynamics, the actuators at their steady
  state: the largest real parts.
- :data:`STUDY_RUNS`, :func:`study_table` and :func:`study_figures`: the
  thesis-motion runs of the four motion controllers on each actuation of
  :data:`ACTUATIONS` (a :class:`~usm_dyn.experiments.sweep.definition.Batch`
  run by the sweeps' runner, :func:`~usm_dyn.experiments.sweep.runner.run_batch`),
  their table and figures.

``python -m usm_dyn.experiments.studies.actuators`` prints the first two
tables; ``... runs DIR [--jobs K]`` makes the runs that are not in ``DIR``
yet (each watched by a wall-time budget: a run that diverges or runs out
of time keeps what it got to), and ``... table DIR [--figures FIGDIR]``
prints the table of what is there and draws the figures.
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from usm_dyn.controllers.loop.actuation import Actuation
from usm_dyn.controllers.loop.allocation import ThrustAllocation
from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.sweep.definition import Batch, NamedRun
from usm_dyn.experiments.sweep.runner import load_run, run_batch
from usm_dyn.plant.actuators import Actuators
from usm_dyn.plant.state import random_state


def allocation_comparison(
    usm, actuators: Actuators, scales=(20.0, 50.0, 100.0, 200.0), draws: int = 200, seed: int = 0
) -> list[dict]:
    """Per wrench scale [N, N m] (the standard deviation of each component of
    ``tau``): the share of draws where ``pinv`` exceeds a thrust limit, and
    there the base-wrench error ``|B_b u_T - tau_b|`` of ``qp`` and of ``pinv``
    with clipping [N, N m, mixed]."""
    rng = np.random.default_rng(seed)
    qp, pinv = ThrustAllocation(method="qp"), ThrustAllocation()
    rows = []
    for scale in scales:
        e_qp, e_pinv, hit = [], [], []
        for _ in range(draws):
            B = usm.thrust_matrix(random_state(usm.layout, rng))
            tau = rng.normal(0.0, scale, usm.nv)
            a, b = qp.allocate(B, tau, actuators), pinv.allocate(B, tau, actuators)
            e_qp.append(np.linalg.norm(a.slack))
            e_pinv.append(np.linalg.norm(b.slack))
            hit.append(bool(b.active[: usm.n_thrusters].any()))
        e_qp, e_pinv, hit = np.array(e_qp), np.array(e_pinv), np.array(hit)
        rows.append(
            {
                "scale": scale,
                "hit_pct": 100 * hit.mean(),
                "qp_mean": e_qp[hit].mean(),
                "qp_max": e_qp[hit].max(),
                "pinv_mean": e_pinv[hit].mean(),
                "pinv_max": e_pinv[hit].max(),
                "qp_smaller_pct": 100 * np.mean(e_qp[hit] < e_pinv[hit] - 1e-9),
            }
        )
    return rows


def eigenvalues_with_lags(controller: str = "aidc") -> list[tuple[str, np.ndarray]]:
    """The three eigenvalues of largest real part of thesis-motion with
    ``controller`` linearised at rest at its initial state, for the ideal
    actuators and for the T200's thrust lag, joint lag and both (no limits,
    no dead band: the linear part), the lag states at their steady state."""
    from usm_dyn.api import load
    from usm_dyn.controllers.loop.closed_loop import ClosedLoop
    from usm_dyn.controllers.loop.linearization import closed_loop_jacobian
    from usm_dyn.controllers.loop.reference import StepReference
    from usm_dyn.experiments.thesis_motion import THESIS_TARGET, make_controller
    from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints

    plant = load("thesis")
    x0 = state_with_ee_at(plant, thesis_initial_joints(plant))
    t200 = plant.params.actuator_set("t200")
    linear = dict(thrust_max=np.inf, thrust_min=-np.inf, dead_band=0.0, joint_torque_max=np.inf)
    cases = (
        ("ideal", plant.params.actuator_set("ideal")),
        ("thrust lag 0.1 s", dataclasses.replace(t200, **linear, joint_time_constant=0.0)),
        ("joint lag 0.02 s", dataclasses.replace(t200, **linear, thrust_time_constant=0.0)),
        ("both lags (t200)", dataclasses.replace(t200, **linear)),
    )
    out = []
    for label, spec in cases:
        act = Actuators(spec, plant.n_thrusters, plant.n_joints)
        loop = ClosedLoop(plant, make_controller(controller, plant), StepReference(THESIS_TARGET, 1e9), actuators=act)
        z = loop.initial_state(x0)
        if act.n_states:
            _, _, sig = loop.evaluate(0.0, z)
            targets = [act.thrust_target(sig["u_T_cmd"])] if spec.thrust_time_constant > 0 else []
            targets += [act.torque_target(sig["u_J_cmd"])] if spec.joint_time_constant > 0 else []
            z[-act.n_states :] = np.concatenate(targets)
        ev = np.linalg.eigvals(closed_loop_jacobian(loop, 0.0, z))
        out.append((label, ev[np.argsort(-ev.real)][:3]))
    return out


#: The actuations of the study (spec §9), by label: the thesis's, the T200
#: set with each allocation, and the T200 set with ``qp`` sampled at 100 Hz
#: with one sample of computational delay.
ACTUATIONS = {
    "ideal": Actuation(),
    "t200-qp": Actuation("t200", "qp"),
    "t200-pinv": Actuation("t200", "pinv"),
    "t200-qp-100Hz-d1": Actuation("t200", "qp", control_rate=100.0, delay_samples=1),
}

#: The four motion controllers (AIDC with spec §6's box projection of its
#: drag estimate, an option of AIDC everywhere, spec §6).
CONTROLLERS = (("id", False), ("aidc", True), ("sta", False), ("nrac", False))

#: Duration of the study's runs [s]: spec §5's 100 s on the ideal actuators
#: (compiled loops); 60 s on the others, which run the Python loop.
IDEAL_T_FINAL, REALISTIC_T_FINAL = 100.0, 60.0

#: Fixed step of the realistic runs [s]: the lagged loop's fastest mode is
#: about 318 rad/s (:func:`eigenvalues_with_lags`), so ``|lambda h| = 0.64``,
#: well inside RK23's stability region; the 100 Hz samples fall on steps.
REALISTIC_STEP = 2e-3


def t200_gains(n_joints: int = 8):
    """AIDC gains for the T200 set: ``K_D = 50 I`` and ``Lambda = 4 I``, the
    thesis's ``K_P`` and ``K_theta``, spec §6's box projection.

    The rule: a PD loop on an inertia ``M`` through a first-order lag of time
    constant ``tau`` has the characteristic polynomial ``tau M s^3 + M s^2 +
    (M Lambda + K_D) s + K_D Lambda``, stable (Routh) if and only if ``tau <
    1 / Lambda + M / K_D``; at the light joint modules (``M / K_D`` small) that
    is ``tau Lambda < 1``. The thesis's ``Lambda = 40`` gives ``tau_T Lambda =
    4``; ``Lambda = 4`` gives 0.4. ``K_D = 50`` puts the fastest mode of ``s``
    at ``K_D / lambda_min(M) = 198 1/s``, ten times below the thesis's.
    """
    from usm_dyn.controllers.motion.aidc import DRAG_BOX, AIDCGains

    thesis = AIDCGains.thesis(n_joints)
    nv = 6 + n_joints
    return AIDCGains(
        K_D=50.0 * np.eye(nv), K_P=thesis.K_P, Lambda=4.0 * np.eye(nv), K_theta=thesis.K_theta, projection=DRAG_BOX
    )


#: Wall-time budget of one run of the study [s].
BUDGET_S = 600.0


def _run(controller: str, projected: bool, actuation: str, t200: bool = False) -> NamedRun:
    from usm_dyn.controllers.registry import motion_controller

    act = ACTUATIONS[actuation]
    options = dict(
        controller=controller,
        t_final=IDEAL_T_FINAL if actuation == "ideal" else REALISTIC_T_FINAL,
        backend="compiled",
        actuators=act.actuators,
        allocation=act.allocation,
        control_rate=act.control_rate,
        delay_samples=act.delay_samples or None,
        projection=True if projected or t200 else None,
        gain_set="thesis",  # the study is of the thesis's gains (and t200_gains' fields on them)
    )
    if t200:  # t200_gains as the fields it replaces (with the projection above)
        gains = t200_gains()
        options["gains"] = {"K_D": gains.K_D, "Lambda": gains.Lambda}
    # The T200's dead band makes the right-hand side discontinuous, and BDF
    # resolves every crossing of it: 25 s of AIDC's run in 10 min of wall
    # time. A sampled loop restarts the integrator at every sample, where an
    # implicit method rebuilds its Jacobian. So the realistic runs step at a
    # fixed REALISTIC_STEP with RK23, as STA always does (it keeps its own 1 ms).
    if actuation != "ideal" and motion_controller(controller).solver.fixed_step is None:
        options.update(method="RK23", fixed_step=REALISTIC_STEP)
    tag = controller + ("-t200gains" if t200 else "-unprojected" if controller == "aidc" and not projected else "")
    label = controller + (" (T200 gains)" if t200 else " (unprojected)" if tag != controller else "")
    return NamedRun(
        f"{tag}_{actuation}", "thesis-motion", RunOptions(**options), {"controller": label, "case": actuation}
    )


#: Every run of the study: each controller on each actuation, AIDC with the
#: thesis's unprojected update on the ideal and ``t200-qp`` actuators (what
#: saturation does to it), and AIDC with :func:`t200_gains`; in the order the
#: study needs them most.
STUDY = Batch(
    "the actuator study (docs/actuators.md)",
    (
        tuple(_run(c, p, "ideal") for c, p in CONTROLLERS)
        + (_run("aidc", False, "ideal"),)
        + tuple(_run("aidc", True, a, t200=True) for a in ("t200-qp", "t200-pinv", "t200-qp-100Hz-d1", "ideal"))
        + tuple(_run(c, c == "aidc", a) for c in ("aidc", "sta") for a in ("t200-qp", "t200-pinv"))
        + (_run("id", False, "t200-qp"), _run("nrac", False, "t200-qp"), _run("aidc", False, "t200-qp"))
        + tuple(_run(c, p, "t200-qp-100Hz-d1") for c, p in CONTROLLERS)
        + (_run("id", False, "t200-pinv"), _run("nrac", False, "t200-pinv"))
    ),
)


#: The actuations of the study at full length (spec §9, §11), by label.
FULL_ACTUATIONS = {
    "ideal": Actuation(),
    "t200-qp": Actuation("t200", "qp"),
    "t200-qp-100Hz-d1": Actuation("t200", "qp", control_rate=100.0, delay_samples=1),
    "t200-qp-1kHz-d1": Actuation("t200", "qp", control_rate=1000.0, delay_samples=1),
}

#: The five motion controllers of the study at full length.
FULL_CONTROLLERS = ("id", "aidc", "aidc-full", "sta", "nrac")


def _full_run(controller: str, actuation: str, gain_set: str | None = None) -> NamedRun:
    """A 100 s run: the default gain set of its timing (spec §9: ``thesis`` on ``ideal``, else
    ``realistic`` where the controller has one) unless ``gain_set`` says otherwise; AIDC with
    spec §6's box projection; the continuous ``t200`` runs at :data:`REALISTIC_STEP` with RK23."""
    from usm_dyn.controllers.registry import motion_controller

    act = FULL_ACTUATIONS[actuation]
    options = dict(
        controller=controller,
        t_final=IDEAL_T_FINAL,
        backend="compiled",
        actuators=act.actuators,
        allocation=act.allocation,
        control_rate=act.control_rate,
        delay_samples=act.delay_samples or None,
        projection=True if controller == "aidc" else None,
        gain_set=gain_set,
    )
    if (
        act.actuators != "ideal"
        and act.control_rate is None
        and motion_controller(controller).solver.fixed_step is None
    ):
        options.update(method="RK23", fixed_step=REALISTIC_STEP)  # the dead band: see _run
    tag = controller + (f"-{gain_set}" if gain_set else "")
    return NamedRun(
        f"{tag}_{actuation}",
        "thesis-motion",
        RunOptions(**options),
        {"controller": controller + (f" ({gain_set} gains)" if gain_set else ""), "case": actuation},
    )


#: The study at full length: every controller on every actuation with its default set, and the
#: thesis's gains on ``t200`` where a realistic set replaces them (the failures the sets fix).
FULL_STUDY = Batch(
    "the actuator study at full length (docs/actuators.md)",
    tuple(_full_run(c, a) for a in FULL_ACTUATIONS for c in FULL_CONTROLLERS)
    + tuple(_full_run(c, a, "thesis") for a in ("t200-qp", "t200-qp-100Hz-d1") for c in ("id", "aidc", "aidc-full")),
)

#: After this the study's errors count [s] (spec §5's step at 10 s, 30 s to settle).
T_AFTER = 40.0


def _estimate_box(controller: str, usm) -> tuple[str, tuple | None]:
    """``(signal, (lower, upper) or None)``: the estimate a controller adapts and its box."""
    from usm_dyn.controllers.motion.aidc import DRAG_BOX
    from usm_dyn.controllers.registry import motion_controller

    if controller == "aidc":
        return "theta_hat", (np.asarray(DRAG_BOX.lower), np.asarray(DRAG_BOX.upper))
    if controller == "aidc-full":
        ctrl = motion_controller(controller).with_thesis_gains(usm)
        return "pi_hat", ctrl.state_box(ctrl.law_parameters())
    return {"sta": "alpha", "nrac": "theta_hat"}.get(controller), None


def full_rows(out_dir: str | Path) -> list[dict]:
    """Per run of :data:`FULL_STUDY` in ``out_dir``: RMS position and angle errors after
    :data:`T_AFTER` against the filtered reference, the final error against the target,
    energy, the largest applied thrust, the time saturated, TV(u_T), and the largest
    estimate with how far it left its box (0: inside); or where it failed."""
    from usm_dyn.api import load
    from usm_dyn.experiments.metrics import run_metrics
    from usm_dyn.experiments.thesis_motion import THESIS_TARGET

    usm, rows = load("thesis"), []
    for run in FULL_STUDY.runs:
        row = {"name": run.name, "controller": run.labels["controller"], "actuation": run.labels["case"]}
        saved = load_run(out_dir, run.name)
        if saved is None:
            continue
        if isinstance(saved, dict):
            rows.append({**row, **{k: saved[k] for k in ("status", "error", "t_reached_s", "wall_time_s")}})
            continue
        t, S = saved.t, saved.signals
        m = run_metrics(run.name, saved)
        err = S["eta_ee"] - S["eta_ee_d"]
        after = t >= T_AFTER
        final = S["eta_ee"][-1] - np.asarray(THESIS_TARGET)
        key, box = _estimate_box(run.options.controller, usm)
        estimate = S.get(key)
        outside = None
        if estimate is not None and box is not None:
            lower, upper = (np.asarray(b, dtype=float) for b in box)
            outside = float(np.max(np.maximum(lower - estimate, estimate - upper).clip(min=0.0)))
        rows.append(
            {
                **row,
                "status": "ok",
                "set": saved.meta.get("gain_set"),
                "rms_position_m": float(np.sqrt(np.mean(np.sum(err[after, :3] ** 2, axis=1)))),
                "rms_angle_rad": float(np.sqrt(np.mean(np.max(err[after, 3:] ** 2, axis=1)))),
                "final_position_m": float(np.linalg.norm(final[:3])),
                "final_angle_rad": float(np.abs(final[3:]).max()),
                "energy_J": m.energy_J,
                "max_u_T_N": m.max_abs_u_T_N,
                "time_saturated_s": m.time_saturated_s,
                "tv_u_T_N": m.chattering_thrusters_N,
                "estimate": key,
                "largest_estimate": None if estimate is None else float(np.abs(estimate).max()),
                "outside_box": outside,
                "wall_time_s": m.wall_time_s,
            }
        )
    return rows


def full_table(rows: list[dict]) -> str:
    """The markdown table of :func:`full_rows`."""
    lines = [
        "| controller | actuation | set | RMS pos. / angle err t >= 40 s [m, rad] | final pos. / angle err [m, rad] | "
        r"energy [J] | max applied \|u_T\| [N] | saturated [s] | TV(u_T) [N] | largest estimate (beyond its box) | "
        "wall [s] |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---|---:|",
    ]
    for r in rows:
        if r["status"] != "ok":
            what = "not done in the budget" if "budget" in r["error"] else "diverged"
            lines.append(
                f"| {r['controller']} | {r['actuation']} | | {what} at t = {r['t_reached_s']:.2f} s | - | - | - | - | "
                f"- | - | {r['wall_time_s']:.0f} |"
            )
            continue
        est = "-" if r["largest_estimate"] is None else f"{r['estimate']} {r['largest_estimate']:.3g}"
        if r["outside_box"] is not None:
            est += f" ({r['outside_box']:.1e})"
        lines.append(
            f"| {r['controller']} | {r['actuation']} | {r['set']} | "
            f"{r['rms_position_m']:.2e} / {r['rms_angle_rad']:.2e} | "
            f"{r['final_position_m']:.1e} / {r['final_angle_rad']:.1e} | {r['energy_J']:.4g} | {r['max_u_T_N']:.3g} | "
            f"{r['time_saturated_s']:.2f} | {r['tv_u_T_N']:.4g} | {est} | {r['wall_time_s']:.0f} |"
        )
    return "\n".join(lines)


def full_figures(out_dir: str | Path, fig_dir: str | Path) -> list[Path]:
    """Applied against commanded thrust, and the estimates, of AIDC and STA on ``t200`` + ``qp``
    at 100 Hz with one sample of delay."""
    from usm_dyn.experiments.figures.motion import plot_actuation, plot_alpha_beta, plot_theta_hat

    figs = Path(fig_dir)
    figs.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in ("aidc_t200-qp-100Hz-d1", "sta_t200-qp-100Hz-d1", "aidc_t200-qp", "sta_t200-qp"):
        saved = load_run(out_dir, name)
        if saved is None or isinstance(saved, dict):
            continue
        paths.append(plot_actuation(saved, name, figs / f"{name}_actuation.png"))
        if name.startswith("aidc"):
            paths.append(plot_theta_hat([(name, saved, None)], f"{name}: drag estimate", figs / f"{name}_theta.png"))
        else:
            paths.append(plot_alpha_beta(saved, figs / f"{name}_alpha_beta.png"))
    return paths


def study_rows(out_dir: str | Path) -> list[dict]:
    """Per run of :data:`STUDY` found in ``out_dir``: its metrics
    (:func:`usm_dyn.experiments.metrics.run_metrics`, the final end-effector
    error against the target, the largest applied thrust), or where it failed."""
    from usm_dyn.experiments.metrics import run_metrics
    from usm_dyn.experiments.thesis_motion import THESIS_TARGET

    rows = []
    for run in STUDY.runs:
        row = {
            "name": run.name,
            "controller": run.labels["controller"],
            "actuation": run.labels["case"],
            "t_final": run.options.t_final,
        }
        saved = load_run(out_dir, run.name)
        if saved is None:
            continue
        if isinstance(saved, dict):
            rows.append(
                {
                    **row,
                    "status": saved["status"],
                    "error": saved["error"],
                    "t_reached_s": saved["t_reached_s"],
                    "wall_time_s": saved["wall_time_s"],
                }
            )
            continue
        m = run_metrics(run.name, saved)
        final = saved.signals["eta_ee"][-1] - np.asarray(THESIS_TARGET)
        rows.append(
            {
                **row,
                "status": "ok",
                **dataclasses.asdict(m),
                "final_position_error_m": float(np.linalg.norm(final[:3])),
                "final_orientation_error_rad": float(np.abs(final[3:]).max()),
            }
        )
    return rows


def allocation_error(out_dir: str | Path, name: str) -> dict | None:
    """Over a saved run: the base-wrench error of the allocation ``|allocation_slack|``
    [N, N m, mixed] while any actuator is saturated (mean and largest), and the
    largest and smallest applied thrust [N] (the limits hold by construction)."""
    saved = load_run(out_dir, name)
    if saved is None or isinstance(saved, dict):
        return None
    S = saved.signals
    sat = np.any(S["saturated"], axis=1)
    err = np.linalg.norm(S["allocation_slack"], axis=1)
    return {
        "mean_error_saturated": float(err[sat].mean()) if sat.any() else 0.0,
        "max_error": float(err.max()),
        "u_T_max": float(S["u_T"].max()),
        "u_T_min": float(S["u_T"].min()),
        "theta_hat_end": S["theta_hat"][-1].tolist() if "theta_hat" in S else None,
    }


def study_table(rows: list[dict]) -> str:
    """The markdown table of :func:`study_rows`."""
    lines = [
        "| controller | actuation | RMS pos. err t >= 40 s [m] | final pos. / orient. err [m, rad] | "
        r"energy [J] | max applied \|u_T\| [N] | saturated [s] | TV(u_T) [N] | wall [s] |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        if r["status"] != "ok":
            what = "not done in the budget" if "budget" in r["error"] else "diverged"
            lines.append(
                f"| {r['controller']} | {r['actuation']} | {what} at t = {r['t_reached_s']:.2f} s | "
                f"- | - | - | - | - | {r['wall_time_s']:.0f} |"
            )
            continue
        lines.append(
            f"| {r['controller']} | {r['actuation']} | {r['rms_position_error_m']:.2e} | "
            f"{r['final_position_error_m']:.1e} / {r['final_orientation_error_rad']:.1e} | "
            f"{r['energy_J']:.4g} | {r['max_abs_u_T_N']:.3g} | {r['time_saturated_s']:.2f} | "
            f"{r['chattering_thrusters_N']:.4g} | {r['wall_time_s']:.0f} |"
        )
    return "\n".join(lines)


def study_figures(out_dir: str | Path, fig_dir: str | Path) -> list[Path]:
    """Applied against commanded thrust, torque and the power of AIDC and STA
    on ``t200-qp`` (:func:`usm_dyn.experiments.figures.motion.plot_actuation`)."""
    from usm_dyn.experiments.figures.motion import plot_actuation

    figs = Path(fig_dir)
    figs.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in ("aidc-t200gains_t200-qp", "aidc-t200gains_t200-pinv", "aidc_t200-qp", "sta_t200-qp", "sta_t200-pinv"):
        saved = load_run(out_dir, name)
        if saved is not None and not isinstance(saved, dict):
            paths.append(plot_actuation(saved, name, figs / f"{name}_actuation.png"))
    return paths


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(
        prog="python -m usm_dyn.experiments.studies.actuators",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command")
    runs = sub.add_parser("runs", help="make the study's runs missing from DIR")
    runs.add_argument("dir")
    runs.add_argument("--jobs", type=int, default=1, help="runs at once (default 1)")
    runs.add_argument("--only", nargs="*", default=(), help="run names (default: all)")
    runs.add_argument(
        "--budget", type=float, default=BUDGET_S, help="wall-time budget of each run [s] (default %(default)s)"
    )
    full = sub.add_parser("full", help="make the study at full length (100 s) into DIR, then its table")
    full.add_argument("dir")
    full.add_argument("--jobs", type=int, default=1, help="runs at once (default 1)")
    full.add_argument("--only", nargs="*", default=(), help="run names (default: all)")
    full.add_argument("--budget", type=float, default=BUDGET_S, help="wall-time budget of each run [s]")
    full.add_argument("--figures", default=None, help="draw the figures into this folder")
    table = sub.add_parser("table", help="the table of the runs in DIR")
    table.add_argument("dir")
    table.add_argument("--figures", default=None, help="draw the figures into this folder")
    args = parser.parse_args(argv)
    if args.command == "runs":
        run_batch(STUDY, args.dir, jobs=args.jobs, only=tuple(args.only), budget_s=args.budget)
        return
    if args.command == "full":
        run_batch(FULL_STUDY, args.dir, jobs=args.jobs, only=tuple(args.only), budget_s=args.budget)
        print(full_table(full_rows(args.dir)))
        for path in full_figures(args.dir, args.figures) if args.figures else ():
            print(f"wrote {path}")
        return
    if args.command == "table":
        print(study_table(study_rows(args.dir)))
        if args.figures:
            for path in study_figures(args.dir, args.figures):
                print(f"wrote {path}")
        return
    static_tables()


def static_tables() -> None:
    """The allocation and eigenvalue tables."""
    from usm_dyn.api import load

    usm = load("thesis")
    print("| wrench scale | pinv hits a limit | qp error mean / max | pinv+clip error mean / max | qp smaller |")
    print("|---:|---:|---:|---:|---:|")
    for r in allocation_comparison(usm, Actuators.of(usm, "t200")):
        print(
            f"| {r['scale']:g} | {r['hit_pct']:.0f} % | {r['qp_mean']:.2f} / {r['qp_max']:.2f} | "
            f"{r['pinv_mean']:.2f} / {r['pinv_max']:.2f} | {r['qp_smaller_pct']:.0f} % |"
        )
    for controller in ("id", "aidc", "nrac"):
        for label, ev in eigenvalues_with_lags(controller):
            print(f"| {controller} | {label} | " + ", ".join(f"{e.real:+.3g}{e.imag:+.3g}j" for e in ev) + " |")


if __name__ == "__main__":
    main()
