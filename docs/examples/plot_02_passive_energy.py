"""
A passive run and its energy
============================

The robot released from rest with its thrusters off (scenario ``passive``). Without drag the
kinetic energy (with the added mass) plus the potential energy of weight and buoyancy is
constant: Kirchhoff's added-mass form conserves it, so this checks M, C and g together. With
the drag of spec §3 it only decreases.
"""

import matplotlib.pyplot as plt
import numpy as np

import usm_dyn
from usm_dyn.experiments.registry import get_scenario


def energy(usm, result):
    """Kinetic plus potential energy along a run [J]."""
    return np.array([usm.kinetic_energy(x) + usm.potential_energy(x) for x in result.x])


fig, ax = plt.subplots(figsize=(7, 3.5))
for label, theta in (("no drag", [0, 0, 0, 0]), ("drag of spec §3", None)):
    usm = usm_dyn.load("thesis", theta=theta)
    x0 = get_scenario("passive").initial_state(usm)
    x0[usm.layout.zeta] += 0.3 * np.random.default_rng(0).normal(size=usm.nv)
    run = usm_dyn.simulate(usm, x0, 10.0, method="DOP853", rtol=1e-9, atol=1e-11, dt_out=0.05)
    E = energy(usm, run)
    print(f"{label}: E(0) = {E[0]:.3f} J, largest drift {np.abs(E - E[0]).max():.2e} J")
    ax.plot(run.t, E - E[0], label=label)
ax.set_xlabel("t [s]")
ax.set_ylabel("E(t) - E(0) [J]")
ax.legend()
fig.tight_layout()
