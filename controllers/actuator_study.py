"""The measurements of ``docs/actuators.md`` (issue 15).

- :func:`allocation_comparison`: ``qp`` against ``pinv`` with clipping on
  seeded random wrenches at random states: how often the T200 limits are hit
  and the base wrench each misses by.
- :func:`eigenvalues_with_lags`: the thesis-motion closed loop linearised at
  rest with each part of the T200's dynamics, the actuators at their steady
  state: the largest real parts.
- :data:`STUDY_RUNS`, :func:`run_study` and :func:`study_table`: the 100 s
  thesis-motion runs of the four motion controllers on each actuation of
  :data:`ACTUATIONS`, saved one result file per run (a run that fails is
  kept as a JSON record of its error and the time it reached), and their
  table and figures.

``python -m usm_dyn.controllers.actuator_study`` prints the first two
tables; ``... runs DIR [--jobs K]`` makes the runs that are not in ``DIR``
yet, and ``... table DIR [--figures FIGDIR]`` prints the table of what is
there and draws the figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from usm_dyn.actuators import Actuators
from usm_dyn.controllers.actuation import Actuation
from usm_dyn.controllers.allocation import ThrustAllocation
from usm_dyn.errors import UsmError
from usm_dyn.observer import RunObserver
from usm_dyn.state import random_state
from usm_dyn.storage import write_text_atomic


def allocation_comparison(usm, actuators: Actuators, scales=(20.0, 50.0, 100.0, 200.0), draws: int = 200,
                          seed: int = 0) -> list[dict]:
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
        rows.append({"scale": scale, "hit_pct": 100 * hit.mean(), "qp_mean": e_qp[hit].mean(),
                     "qp_max": e_qp[hit].max(), "pinv_mean": e_pinv[hit].mean(), "pinv_max": e_pinv[hit].max(),
                     "qp_smaller_pct": 100 * np.mean(e_qp[hit] < e_pinv[hit] - 1e-9)})
    return rows


def eigenvalues_with_lags(controller: str = "aidc") -> list[tuple[str, np.ndarray]]:
    """The three eigenvalues of largest real part of thesis-motion with
    ``controller`` linearised at rest at its initial state, for the ideal
    actuators and for the T200's thrust lag, joint lag and both (no limits,
    no dead band: the linear part), the lag states at their steady state."""
    from usm_dyn.backends import load
    from usm_dyn.controllers.closed_loop import ClosedLoop
    from usm_dyn.controllers.linearization import closed_loop_jacobian
    from usm_dyn.controllers.reference import StepReference
    from usm_dyn.controllers.scenario import THESIS_TARGET, make_controller
    from usm_dyn.scenarios import state_with_ee_at, thesis_initial_joints

    plant = load("thesis")
    x0 = state_with_ee_at(plant, thesis_initial_joints(plant))
    t200 = plant.params.actuator_set("t200")
    linear = dict(thrust_max=np.inf, thrust_min=-np.inf, dead_band=0.0, joint_torque_max=np.inf)
    cases = (("ideal", plant.params.actuator_set("ideal")),
             ("thrust lag 0.1 s", dataclasses.replace(t200, **linear, joint_time_constant=0.0)),
             ("joint lag 0.02 s", dataclasses.replace(t200, **linear, thrust_time_constant=0.0)),
             ("both lags (t200)", dataclasses.replace(t200, **linear)))
    out = []
    for label, spec in cases:
        act = Actuators(spec, plant.n_thrusters, plant.n_joints)
        loop = ClosedLoop(plant, make_controller(controller, plant), StepReference(THESIS_TARGET, 1e9), actuators=act)
        z = loop.initial_state(x0)
        if act.n_states:
            _, _, sig = loop.evaluate(0.0, z)
            targets = [act.thrust_target(sig["u_T_cmd"])] if spec.thrust_time_constant > 0 else []
            targets += [act.torque_target(sig["u_J_cmd"])] if spec.joint_time_constant > 0 else []
            z[-act.n_states:] = np.concatenate(targets)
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

#: Every run of the study: ``(name, controller, projected, actuation label)``:
#: each controller on each actuation, and AIDC with the thesis's unprojected
#: update on the ideal and ``t200-qp`` actuators, to show what saturation does
#: to it. In order of what the study needs most (the runs go in this order).
STUDY_RUNS = (
    tuple((f"{c}_ideal", c, p, "ideal") for c, p in CONTROLLERS)
    + (("aidc-unprojected_ideal", "aidc", False, "ideal"),)
    + tuple((f"{c}_{a}", c, p, a) for c in ("aidc", "sta") for a in ("t200-qp", "t200-pinv") for p in (c == "aidc",))
    + (("id_t200-qp", "id", False, "t200-qp"), ("nrac_t200-qp", "nrac", False, "t200-qp"),
       ("aidc-unprojected_t200-qp", "aidc", False, "t200-qp"))
    + tuple((f"{c}_t200-qp-100Hz-d1", c, p, "t200-qp-100Hz-d1") for c, p in CONTROLLERS)
    + (("id_t200-pinv", "id", False, "t200-pinv"), ("nrac_t200-pinv", "nrac", False, "t200-pinv"))
)

#: Duration of the study's runs [s]: spec §5's 100 s on the ideal actuators;
#: 60 s on the others, whose Python loop resolves every crossing of the
#: T200's dead band (minutes per simulated second once the robot holds still).
STUDY_T_FINAL = {"ideal": 100.0}
REALISTIC_T_FINAL = 60.0


def study_t_final(actuation: str) -> float:
    """Duration of a study run on ``actuation`` [s]."""
    return STUDY_T_FINAL.get(actuation, REALISTIC_T_FINAL)


#: Wall-time budget of one study run [s]: a run still going then is stopped
#: and recorded as such, with the simulated time it reached.
STUDY_BUDGET_S = 600.0


class StudyBudgetExceeded(UsmError):
    """A study run used up its wall-time budget."""


class _LastTime(RunObserver):
    """The time of the last accepted step [s] (where a failed run got to), and
    the run's wall-time budget."""

    def __init__(self, budget_s: float):
        self.t, self.budget_s, self.start = 0.0, budget_s, time.perf_counter()

    def update(self, t, x, signals) -> None:
        self.t = float(t)
        if time.perf_counter() - self.start > self.budget_s:
            raise StudyBudgetExceeded(f"stopped after its wall-time budget of {self.budget_s:g} s")


def _run_one(name: str, controller: str, projected: bool, actuation: str, out_dir: str, backend: str,
             budget_s: float) -> str:
    from usm_dyn.controllers.aidc import DRAG_BOX
    from usm_dyn.controllers.scenario import SOLVERS, thesis_motion

    last = _LastTime(budget_s)
    start = time.perf_counter()
    act = ACTUATIONS[actuation]
    # A sampled loop restarts its integrator at every sample; an implicit
    # method would rebuild its Jacobian each time, so the sampled runs step
    # explicitly (STA keeps its fixed step).
    method = "RK23" if act.control_rate is not None and SOLVERS[controller].fixed_step is None else None
    try:
        result = thesis_motion(controller, t_final=study_t_final(actuation), backend=backend, actuation=act,
                               method=method, projection=DRAG_BOX if projected else None, observers=(last,))
    except UsmError as exc:
        # A run that diverges is a result of the study: keep where and why it stopped.
        record = {"name": name, "status": "stopped" if isinstance(exc, StudyBudgetExceeded) else "failed",
                  "t_reached_s": last.t, "error": str(exc), "wall_time_s": time.perf_counter() - start}
        write_text_atomic(Path(out_dir) / f"{name}.json", json.dumps(record, indent=1))
        return f"{name}: {record['status']} at t = {last.t:.2f} s ({exc})"
    result.save(Path(out_dir) / f"{name}.npz")
    return f"{name}: done in {time.perf_counter() - start:.0f} s"


def _done(out_dir: Path, name: str) -> bool:
    return (out_dir / f"{name}.npz").exists() or (out_dir / f"{name}.json").exists()


def run_study(out_dir: str | Path, jobs: int = 1, backend: str = "compiled", only: tuple[str, ...] = (),
              budget_s: float = STUDY_BUDGET_S) -> None:
    """Make the study's runs missing from ``out_dir``, ``jobs`` at a time (one process each).

    Args:
        out_dir: Folder of the result files (``<name>.npz``; ``<name>.json`` for a failed run).
        jobs: Runs at once.
        backend: Model evaluation (``compiled``: the generated model functions).
        only: Run names to make (default all of :data:`STUDY_RUNS`).
        budget_s: Wall-time budget of each run [s].
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    todo = [r for r in STUDY_RUNS if not _done(out, r[0]) and (not only or r[0] in only)]
    with ProcessPoolExecutor(max_workers=max(int(jobs), 1)) as pool:
        futures = [pool.submit(_run_one, *r, str(out), backend, budget_s) for r in todo]
        for f in futures:
            print(f.result(), flush=True)


def study_rows(out_dir: str | Path) -> list[dict]:
    """Per run of :data:`STUDY_RUNS` found in ``out_dir``: its metrics
    (:func:`usm_dyn.controllers.metrics.run_metrics`, the final end-effector
    error against the target, the largest applied thrust), or where it failed."""
    from usm_dyn.controllers.metrics import run_metrics
    from usm_dyn.controllers.scenario import THESIS_TARGET
    from usm_dyn.simulation import load_result

    out, rows = Path(out_dir), []
    for name, controller, projected, actuation in STUDY_RUNS:
        row = {"name": name, "controller": controller + ("" if projected or controller != "aidc" else
                                                         " (unprojected)"), "actuation": actuation}
        if (out / f"{name}.json").exists():
            rows.append({**row, **json.loads((out / f"{name}.json").read_text())})
            continue
        if not (out / f"{name}.npz").exists():
            continue
        result = load_result(out / f"{name}.npz")
        m = run_metrics(name, result)
        final = result.signals["eta_ee"][-1] - np.asarray(THESIS_TARGET)
        rows.append({**row, "status": "ok", **dataclasses.asdict(m),
                     "final_position_error_m": float(np.linalg.norm(final[:3])),
                     "final_orientation_error_rad": float(np.abs(final[3:]).max())})
    return rows


def study_table(rows: list[dict]) -> str:
    """The markdown table of :func:`study_rows`."""
    lines = ["| controller | actuation | RMS pos. err t >= 40 s [m] | final pos. / orient. err [m, rad] | "
             r"energy [J] | max applied \|u_T\| [N] | saturated [s] | TV(u_T) [N] | wall [s] |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        if r["status"] != "ok":
            what = "diverged" if r["status"] == "failed" else "not done in the budget"
            lines.append(f"| {r['controller']} | {r['actuation']} | {what} at t = {r['t_reached_s']:.2f} s | "
                         f"- | - | - | - | - | {r['wall_time_s']:.0f} |")
            continue
        lines.append(f"| {r['controller']} | {r['actuation']} | {r['rms_position_error_m']:.2e} | "
                     f"{r['final_position_error_m']:.1e} / {r['final_orientation_error_rad']:.1e} | "
                     f"{r['energy_J']:.4g} | {r['max_abs_u_T_N']:.3g} | {r['time_saturated_s']:.2f} | "
                     f"{r['chattering_thrusters_N']:.4g} | {r['wall_time_s']:.0f} |")
    return "\n".join(lines)


def study_figures(out_dir: str | Path, fig_dir: str | Path) -> list[Path]:
    """Applied against commanded thrust, torque and the power of AIDC and STA
    on ``t200-qp`` (:func:`usm_dyn.controllers.figures.plot_actuation`)."""
    from usm_dyn.controllers.figures import plot_actuation
    from usm_dyn.simulation import load_result

    out, figs = Path(out_dir), Path(fig_dir)
    figs.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in ("aidc_t200-qp", "sta_t200-qp", "aidc_t200-pinv", "sta_t200-pinv"):
        if (out / f"{name}.npz").exists():
            paths.append(plot_actuation(load_result(out / f"{name}.npz"), name, figs / f"{name}_actuation.png"))
    return paths


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m usm_dyn.controllers.actuator_study", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command")
    runs = sub.add_parser("runs", help="make the study's runs missing from DIR")
    runs.add_argument("dir")
    runs.add_argument("--jobs", type=int, default=1, help="runs at once (default 1)")
    runs.add_argument("--only", nargs="*", default=(), help="run names (default: all)")
    runs.add_argument("--budget", type=float, default=STUDY_BUDGET_S,
                      help="wall-time budget of each run [s] (default %(default)s)")
    table = sub.add_parser("table", help="the table of the runs in DIR")
    table.add_argument("dir")
    table.add_argument("--figures", default=None, help="draw the figures into this folder")
    args = parser.parse_args(argv)
    if args.command == "runs":
        run_study(args.dir, jobs=args.jobs, only=tuple(args.only), budget_s=args.budget)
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
    from usm_dyn.backends import load

    usm = load("thesis")
    print("| wrench scale | pinv hits a limit | qp error mean / max | pinv+clip error mean / max | qp smaller |")
    print("|---:|---:|---:|---:|---:|")
    for r in allocation_comparison(usm, Actuators.of(usm, "t200")):
        print(f"| {r['scale']:g} | {r['hit_pct']:.0f} % | {r['qp_mean']:.2f} / {r['qp_max']:.2f} | "
              f"{r['pinv_mean']:.2f} / {r['pinv_max']:.2f} | {r['qp_smaller_pct']:.0f} % |")
    for controller in ("id", "aidc", "nrac"):
        for label, ev in eigenvalues_with_lags(controller):
            print(f"| {controller} | {label} | " + ", ".join(f"{e.real:+.3g}{e.imag:+.3g}j" for e in ev) + " |")


if __name__ == "__main__":
    main()
