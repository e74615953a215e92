"""The measurements of ``docs/actuators.md`` that need no long run (issue 15).

- :func:`allocation_comparison`: ``qp`` against ``pinv`` with clipping on
  seeded random wrenches at random states: how often the T200 limits are hit
  and the base wrench each misses by.
- :func:`eigenvalues_with_lags`: the thesis-motion closed loop linearised at
  rest with each part of the T200's dynamics, the actuators at their steady
  state: the largest real parts.

``python -m usm_dyn.controllers.actuator_study`` prints both tables.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from usm_dyn.actuators import Actuators
from usm_dyn.controllers.allocation import ThrustAllocation
from usm_dyn.state import random_state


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


def main() -> None:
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
