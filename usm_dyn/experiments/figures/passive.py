"""The figure of a passive run: base position, orientation, joints and energy (``usm simulate passive --plot``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from usm_dyn.experiments.figures.base import save_figure, subplots
from usm_dyn.plant.model import UsmModel
from usm_dyn.plant.state import euler_xyz, quaternion_to_rotation
from usm_dyn.simulation.result import SimulationResult


def plot_passive(usm: UsmModel, result: SimulationResult, out_dir: str | Path) -> list[Path]:
    """Base pose, joint angles and mechanical energy of an unforced run.

    Writes ``passive.png`` into ``out_dir``; returns the written paths.
    """
    t = result.t
    # Unwrapped so that a yaw near +-pi does not draw as a jump of 2 pi.
    euler = np.unwrap(np.array([euler_xyz(quaternion_to_rotation(p)) for p in result.quaternions]), axis=0)
    energy = np.array([usm.kinetic_energy(x) + usm.potential_energy(x) for x in result.x])
    kinetic = np.array([usm.kinetic_energy(x) for x in result.x])

    fig, axes = subplots(2, 2, figsize=(11, 7), sharex=True)
    ax = axes[0, 0]
    for k, name in enumerate("xyz"):
        ax.plot(t, result.positions[:, k], label=name)
    ax.set(ylabel="base position eta1 [m]", title="Base position (inertial frame)")
    ax.legend()
    ax = axes[0, 1]
    for k, name in enumerate(("roll phi", "pitch theta", "yaw psi")):
        ax.plot(t, euler[:, k], label=name)
    ax.set(ylabel="[rad]", title="Base orientation, Euler XYZ (thesis 2.5)")
    ax.legend()
    ax = axes[1, 0]
    ax.plot(t, result.joints)
    ax.set(xlabel="t [s]", ylabel="q [rad]", title=f"Joint angles q1..q{usm.n_joints}")
    ax = axes[1, 1]
    ax.plot(t, energy - energy[0], label="E - E(0), kinetic + potential")
    ax.plot(t, kinetic, label="kinetic (with added mass)")
    ax.set(xlabel="t [s]", ylabel="[J]", title="Mechanical energy: drag dissipates it")
    ax.legend()
    fig.suptitle(f"Passive USM ({usm.variant}, theta = {np.round(usm.theta, 3).tolist()})")
    fig.tight_layout()
    return [save_figure(fig, Path(out_dir) / "passive.png")]
