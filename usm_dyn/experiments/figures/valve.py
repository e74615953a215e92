"""Figures of thesis-valve runs: PNG equivalents of thesis figures 5.5-5.13.

| thesis | here |
|---|---|
| 5.5 | ``{run}_wrench.png``: the wrench on the end-effector, ``-h_ee`` |
| 5.6, 5.7 | ``inputs_with_without_valve.png``: u_T and u_J with and without the valve |
| 5.8, 5.10, 5.13 | ``{run}_eta_ee.png``: eta_ee against eta*_ee_d (position, roll, pitch and yaw) |
| 5.9, 5.11 | ``{run}_valve_angle.png`` (with pi/4) |
| 5.12 | ``{run}_wrench_tracking.png``: h_ee_m against h_ee_d |
| (stuck valve) | ``stuck_valve.png``: the valve moment of IC and FC with a stuck valve |
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from usm_dyn.experiments.figures.base import save_figure, subplots
from usm_dyn.experiments.figures.motion import plot_actuation, realistic_actuation
from usm_dyn.simulation.result import SimulationResult


def _label(result: SimulationResult) -> str:
    outer = result.meta.get("outer_loop")
    label = outer["label"] if outer else "AIDC alone"
    return label + (", stuck valve" if result.meta.get("stuck") else "")


def _stuck_line(ax, result: SimulationResult) -> None:
    if result.meta.get("stuck"):
        for term in result.meta.get("contact", []):
            if term.get("stuck_time") is not None:
                ax.axvline(term["stuck_time"], color="k", ls=":", lw=1, label="valve sticks")


def plot_wrench(result: SimulationResult, path: Path) -> Path:
    """Force and moment on the end-effector from the valve and wall, ``-h_ee`` (thesis fig. 5.5)."""
    t, h = result.t, -result.signals["h_ee"]
    fig, axes = subplots(2, 1, figsize=(9, 6), sharex=True)
    for k, name in enumerate("xyz"):
        axes[0].plot(t, h[:, k], label=f"f_{name}")
        axes[1].plot(t, h[:, 3 + k], label=f"mu_{name}")
    axes[0].set(ylabel="force [N]", title=f"{_label(result)}: wrench on the end-effector (-h_ee, inertial frame)")
    axes[1].set(ylabel="moment [N m]", xlabel="t [s]")
    for ax in axes:
        _stuck_line(ax, result)
        ax.legend(loc="best", fontsize=8)
    return save_figure(fig, path)


def plot_valve_angle(result: SimulationResult, path: Path, target: float = np.pi / 4) -> Path:
    """Valve angle with a line at the target (thesis figs. 5.9, 5.11)."""
    fig, ax = subplots(figsize=(9, 4))
    ax.plot(result.t, result.signals["valve_angle"], label="valve angle")
    ax.axhline(target, color="k", ls="--", lw=1, label=f"{target:.4f} rad (pi/4)")
    _stuck_line(ax, result)
    ax.set(title=f"{_label(result)}: valve angle", xlabel="t [s]", ylabel="angle [rad]")
    ax.legend(loc="best")
    return save_figure(fig, path)


def plot_eta_ee(result: SimulationResult, path: Path) -> Path:
    """eta_ee against the desired pose eta*_ee_d: position, roll, pitch and yaw
    (thesis figs. 5.8, 5.10, 5.13)."""
    t, S = result.t, result.signals
    eta, ref = S["eta_ee"], S["eta_ee_d_star"]
    fig, axes = subplots(3, 1, figsize=(9, 8), sharex=True)
    colours = ["tab:blue", "tab:red", "tab:green"]
    for k, name in enumerate(("x", "y", "z")):
        axes[0].plot(t, eta[:, k], color=colours[k], label=name)
        axes[0].plot(t, ref[:, k], color=colours[k], ls="--", lw=1)
    axes[1].plot(t, eta[:, 3], color="tab:blue", label="roll phi")
    axes[1].plot(t, ref[:, 3], color="tab:blue", ls="--", lw=1)
    for k, name in ((4, "pitch theta"), (5, "yaw psi")):
        axes[2].plot(t, eta[:, k], color=colours[k - 3], label=name)
        axes[2].plot(t, ref[:, k], color=colours[k - 3], ls="--", lw=1)
    axes[0].set(ylabel="eta_1,ee [m]", title=f"{_label(result)}: eta_ee (solid) and eta*_ee_d (dashed)")
    axes[1].set(ylabel="roll [rad]")
    axes[2].set(ylabel="pitch, yaw [rad]", xlabel="t [s]")
    for ax in axes:
        ax.legend(loc="best", fontsize=8)
    return save_figure(fig, path)


def plot_wrench_tracking(result: SimulationResult, path: Path) -> Path:
    """Measured ``h_ee_m`` against desired ``h_ee_d``: x force and roll moment (thesis fig. 5.12)."""
    t, S = result.t, result.signals
    fig, axes = subplots(2, 1, figsize=(9, 6), sharex=True)
    for ax, k, unit, name in ((axes[0], 0, "N", "force x"), (axes[1], 3, "N m", "moment about x")):
        ax.plot(t, S["h_ee_m"][:, k], label=f"h_ee_m({k + 1}), measured")
        ax.plot(t, S["h_ee"][:, k], lw=0.8, alpha=0.7, label=f"h_ee({k + 1}), true")
        ax.plot(t, S["h_ee_d"][:, k], "k--", lw=1, label=f"h_ee_d({k + 1}), desired")
        ax.set(ylabel=f"{name} [{unit}]")
        _stuck_line(ax, result)
        ax.legend(loc="best", fontsize=8)
    axes[0].set_title(f"{_label(result)}: wrench exerted by the end-effector")
    axes[1].set_xlabel("t [s]")
    return save_figure(fig, path)


def plot_inputs_with_without(with_valve: SimulationResult, without: SimulationResult, path: Path) -> Path:
    """u_T and u_J turning the valve against only rotating the end-effector (thesis figs. 5.6-5.7)."""
    fig, axes = subplots(2, 1, figsize=(9, 7), sharex=True)
    for run, colour, ls, name in ((with_valve, "tab:blue", "-", "with valve"), (without, "k", "--", "without valve")):
        for ax, key in zip(axes, ("u_T", "u_J")):
            values = run.signals[key]
            ax.plot(run.t, values, color=colour, ls=ls, lw=0.8, label=[name] + [None] * (values.shape[1] - 1))
    axes[0].set(
        ylabel="u_T [N]", title=f"{_label(with_valve)}: thruster inputs and joint torques, with and without the valve"
    )
    axes[1].set(ylabel="u_J [N m]", xlabel="t [s]")
    for ax in axes:
        ax.legend(loc="best", fontsize=8)
    return save_figure(fig, path)


def plot_stuck(ic: SimulationResult, fc: SimulationResult, path: Path) -> Path:
    """The valve moment with a stuck valve: IC's builds up, FC's holds its command."""
    fig, axes = subplots(2, 1, figsize=(9, 6.5), sharex=True)
    axes[0].plot(ic.t, ic.signals["h_ee"][:, 3], label="IC, h_ee(4)")
    axes[0].plot(fc.t, fc.signals["h_ee"][:, 3], label="FC, h_ee(4)")
    axes[0].plot(fc.t, fc.signals["h_ee_d"][:, 3], "k--", lw=1, label="FC command h_ee_d(4)")
    axes[0].set(ylabel="valve moment [N m]", yscale="symlog", title="Stuck valve: moment exerted on the valve")
    axes[1].plot(ic.t, ic.signals["valve_angle"], label="IC")
    axes[1].plot(fc.t, fc.signals["valve_angle"], label="FC")
    axes[1].set(ylabel="valve angle [rad]", xlabel="t [s]")
    for ax in axes:
        _stuck_line(ax, ic)
        ax.legend(loc="best", fontsize=8)
    return save_figure(fig, path)


def plot_valve_run(result: SimulationResult, out_dir: str | Path, tag: str | None = None) -> list[Path]:
    """Every single-run figure of one thesis-valve run."""
    out = Path(out_dir)
    tag = tag or (result.meta.get("outer_loop") or {"name": "aidc"})["name"] + (
        "_stuck" if result.meta.get("stuck") else ""
    )
    paths = [plot_eta_ee(result, out / f"{tag}_eta_ee.png")]
    if "valve_angle" in result.signals:
        paths += [
            plot_valve_angle(result, out / f"{tag}_valve_angle.png"),
            plot_wrench(result, out / f"{tag}_wrench.png"),
        ]
    if "h_ee_d" in result.signals:
        paths.append(plot_wrench_tracking(result, out / f"{tag}_wrench_tracking.png"))
    if realistic_actuation(result):
        paths.append(plot_actuation(result, tag, out / f"{tag}_actuation.png"))
    return paths
