"""Figures of motion-control runs: PNG equivalents of thesis figures 4.2-4.18.

| thesis | here |
|---|---|
| 4.2, 4.7, 4.13 | ``{run}_eta_ee.png``: eta_ee against eta_ee_d |
| 4.3, 4.8, 4.14 | ``{run}_s.png`` (with +-alpha_m for STA) |
| 4.4, 4.9, 4.16 | ``{run}_y_tilde.png`` |
| 4.5 | ``aidc_theta_hat.png``: theta_hat against theta, both theta sets |
| 4.6 | ``aidc_D.png``: phi theta_hat against D zeta_r |
| 4.10-4.11, 4.17-4.18 | ``{run}_inputs.png``: u_J, u_T against AIDC's |
| 4.12 | ``sta_alpha_beta.png`` |
| 4.15 | ``nrac_theta_hat.png`` |
| (spec §9) | ``{run}_actuation.png``: applied against commanded thrust and torque, power and energy |
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from usm_dyn.experiments.figures.base import save_figure, subplots
from usm_dyn.simulation.result import SimulationResult

_POSE = ("x [m]", "y [m]", "z [m]", "roll phi [rad]", "pitch theta [rad]", "yaw psi [rad]")


def _colours(nv: int):
    # Thesis style: x, y, z (position / orientation) in three colours, joints in one.
    base = ["tab:blue", "tab:red", "tab:green"] * 2
    return base + ["goldenrod"] * (nv - 6)


def plot_eta_ee(result: SimulationResult, title: str, path: Path) -> Path:
    t, S = result.t, result.signals
    fig, axes = subplots(2, 1, figsize=(9, 6), sharex=True)
    for k in range(6):
        ax = axes[k // 3]
        c = ["tab:blue", "tab:red", "tab:green"][k % 3]
        ax.plot(t, S["eta_ee"][:, k], color=c, label=_POSE[k])
        ax.plot(t, S["eta_ee_d"][:, k], color=c, ls="--", lw=1)
    axes[0].set(ylabel="eta_1,ee [m]", title=f"{title}: eta_ee (solid) and eta_ee_d (dashed)")
    axes[1].set(ylabel="eta_2,ee [rad]", xlabel="t [s]")
    for ax in axes:
        ax.legend(loc="best", fontsize=8)
    return save_figure(fig, path)


def plot_components(t, values, title: str, ylabel: str, path: Path, bound: float | None = None) -> Path:
    fig, ax = subplots(figsize=(9, 4.5))
    for i, c in enumerate(_colours(values.shape[1])):
        ax.plot(t, values[:, i], color=c, lw=0.8)
    if bound is not None:
        for b in (bound, -bound):
            ax.axhline(b, color="k", ls="--", lw=1)
    ax.set(title=title, xlabel="t [s]", ylabel=ylabel)
    return save_figure(fig, path)


def plot_inputs(
    result: SimulationResult, label: str, path: Path, aidc: SimulationResult | None = None, extra=None
) -> Path:
    """u_J and u_T of a run, with AIDC's (and an extra labelled run) for comparison."""
    fig, axes = subplots(2, 1, figsize=(9, 7), sharex=True)
    runs = [(label, result, "-", 0.8)]
    if extra is not None:
        runs.append((extra[0], extra[1], "-", 0.8))
    if aidc is not None and aidc is not result:
        runs.append(("AIDC", aidc, "--", 1.2))
    for (name, run, ls, lw), colour in zip(runs, ["tab:blue", "tab:orange", "k"]):
        for k, key in enumerate(("u_J", "u_T")):
            axes[k].plot(
                run.t,
                run.signals[key],
                color=colour,
                ls=ls,
                lw=lw,
                label=[name] + [None] * (run.signals[key].shape[1] - 1),
            )
    axes[0].set(ylabel="u_J [N m]", title=f"{label}: joint torques and thruster inputs")
    axes[1].set(ylabel="u_T [N]", xlabel="t [s]")
    for ax in axes:
        ax.legend(loc="best", fontsize=8)
    return save_figure(fig, path)


def plot_theta_hat(runs: list[tuple[str, SimulationResult, np.ndarray | None]], title: str, path: Path) -> Path:
    """Estimates against the true values (None: no true value, NRAC)."""
    n = runs[0][1].signals["theta_hat"].shape[1]
    names = ("C_d1", "C_d4", "C_dC", "C_dL") if n == 4 else tuple(f"theta_hat_{i + 1}" for i in range(n))
    fig, axes = subplots(n, 1, figsize=(9, 1.8 * n + 1), sharex=True)
    for (label, run, theta), colour in zip(runs, ["tab:blue", "tab:green", "tab:orange"]):
        for i, ax in enumerate(np.atleast_1d(axes)):
            ax.plot(run.t, run.signals["theta_hat"][:, i], color=colour, label=f"estimate, {label}")
            if theta is not None:
                ax.axhline(theta[i], color=colour, ls="--", lw=1, label=f"true, {label}")
            ax.set_ylabel(names[i])
    axes[0].set_title(title)
    axes[0].legend(loc="best", fontsize=7)
    axes[-1].set_xlabel("t [s]")
    return save_figure(fig, path)


def plot_damping(runs: list[tuple[str, SimulationResult]], path: Path) -> Path:
    """phi theta_hat (solid) against D zeta_r (dashed), per generalized coordinate."""
    nv = runs[0][1].signals["D_hat"].shape[1]
    cols = 4
    fig, axes = subplots(int(np.ceil(nv / cols)), cols, figsize=(13, 9), sharex=True)
    for (label, run), colour in zip(runs, ["tab:blue", "tab:green"]):
        for i, ax in enumerate(axes.flat[:nv]):
            ax.plot(run.t, run.signals["D_hat"][:, i], color=colour, lw=0.9, label=f"phi theta_hat, {label}")
            ax.plot(
                run.t,
                run.signals["D_true"][:, i],
                color="k",
                ls="--",
                lw=0.7,
                label="D zeta_r" if colour == "tab:blue" else None,
            )
            ax.set_title(f"D_{i + 1}", fontsize=9)
    for ax in axes.flat[nv:]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=6)
    fig.suptitle("AIDC: estimated damping phi(q, zeta, zeta_r) theta_hat against D(q, zeta) zeta_r")
    fig.tight_layout()
    return save_figure(fig, path)


def plot_alpha_beta(result: SimulationResult, path: Path) -> Path:
    fig, ax = subplots(figsize=(9, 4))
    ax.plot(result.t, result.signals["alpha"][:, 0], label="alpha_1")
    ax.plot(result.t, result.signals["beta"][:, 0], label="beta_1")
    ax.set(title="STA: adaptive gains alpha_1 and beta_1 (thesis fig. 4.12)", xlabel="t [s]")
    ax.legend()
    return save_figure(fig, path)


def realistic_actuation(result: SimulationResult) -> bool:
    """Whether a run's commands reach the robot other than at once and
    unlimited (non-ideal actuators or sampled control, spec §9)."""
    meta = result.meta
    return (meta.get("actuators") or {}).get("name", "ideal") != "ideal" or bool(
        (meta.get("control") or {}).get("sampled")
    )


def plot_actuation(result: SimulationResult, label: str, path: Path) -> Path:
    """Applied (solid) against commanded (dashed) thrust and joint torque,
    with the limits, and the power and cumulative energy (spec §9)."""
    t, S = result.t, result.signals
    act = result.meta.get("actuators") or {}
    fig, axes = subplots(3, 1, figsize=(9, 9), sharex=True)
    for name, ax, unit in (("u_T", axes[0], "N"), ("u_J", axes[1], "N m")):
        for i in range(S[name].shape[1]):
            (line,) = ax.plot(t, S[name][:, i], lw=0.9)
            ax.plot(t, S[name + "_cmd"][:, i], color=line.get_color(), ls="--", lw=0.7)
        ax.set(ylabel=f"{name} [{unit}]")
    for limit in (act.get("thrust_max"), act.get("thrust_min")):
        if limit is not None and np.isfinite(limit):
            axes[0].axhline(limit, color="k", lw=1, ls=":")
    torque = act.get("joint_torque_max")
    if torque is not None and np.isfinite(torque):
        for b in (torque, -torque):
            axes[1].axhline(b, color="k", lw=1, ls=":")
    axes[0].set_title(f"{label}: applied (solid) and commanded (dashed), actuators {act.get('name', '?')}")
    axes[2].plot(t, S["power"], color="tab:red", lw=0.9)
    axes[2].set(ylabel="power [W]", xlabel="t [s]")
    energy = axes[2].twinx()
    energy.plot(t, S["energy"], color="k", lw=1.2)
    energy.set_ylabel("energy [J] (black)")
    return save_figure(fig, path)


def plot_run(
    result: SimulationResult, out_dir: str | Path, tag: str | None = None, aidc: SimulationResult | None = None
) -> list[Path]:
    """Every single-run figure of one thesis-motion run."""
    out = Path(out_dir)
    ctrl = result.meta["controller"]
    tag = tag or ctrl["name"]
    label = ctrl["label"]
    S, t = result.signals, result.t
    bound = ctrl["gains"].get("alpha_m") if ctrl["name"] == "sta" else None
    paths = [
        plot_eta_ee(result, label, out / f"{tag}_eta_ee.png"),
        plot_components(t, S["s"], f"{label}: error variable s", "s", out / f"{tag}_s.png", bound),
        plot_components(t, S["y_tilde"], f"{label}: y_tilde (thesis 4.73)", "y_tilde", out / f"{tag}_y_tilde.png"),
        plot_inputs(result, label, out / f"{tag}_inputs.png", aidc=aidc),
    ]
    if "theta_hat" in S:
        theta = np.array(result.meta["model"]["theta"]) if ctrl["name"] == "aidc" else None
        paths.append(plot_theta_hat([(tag, result, theta)], f"{label}: estimates", out / f"{tag}_theta_hat.png"))
    if "D_hat" in S:
        paths.append(plot_damping([(tag, result)], out / f"{tag}_D.png"))
    if "alpha" in S:
        paths.append(plot_alpha_beta(result, out / f"{tag}_alpha_beta.png"))
    if realistic_actuation(result):
        paths.append(plot_actuation(result, label, out / f"{tag}_actuation.png"))
    return paths
