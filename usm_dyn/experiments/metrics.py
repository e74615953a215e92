"""Comparison metrics of motion-control runs (``docs/thesis-motion.md``'s table), as markdown and CSV.

Definitions (stated in every table):

- end-effector errors are ``eta_ee - eta_ee_d`` (the filtered reference),
  over ``t >= t_transient`` (``t >= t_final / 2`` for a run that ends
  before ``t_transient``; the table states the window it used); position is
  the Euclidean norm [m], orientation the largest Euler-angle error [rad];
- settling times, measured from the reference step: until ``max_i |s_i|``
  stays below ``s_threshold`` (each controller's own ``s``; 0 when it never
  leaves the band), and until the end-effector's distance to the final
  reference position stays within 2 % of the step's length (the usual 2 %
  settling time of a step response);
- effort: trapezoidal integrals of ``|u_T|^2`` [N^2 s] and ``|u_J|^2`` [N^2 m^2 s];
- chattering: total variation of ``u_T`` at the output times, summed over
  thrusters [N];
- energy: the run's electrical (thrusters) plus mechanical (joints) energy
  [J] (spec §9, :class:`usm_dyn.plant.actuators.Actuators`); time saturated: the
  time during which any actuator's command lay at or beyond its limit [s].
"""

from __future__ import annotations

import csv
import io
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from usm_dyn.simulation.result import SimulationResult
from usm_dyn.storage import write_text_atomic

#: Default start of the "after the transient" window [s] (step at 10 s, the
#: thesis's slowest controller, NRAC, settles after about 25 s).
T_TRANSIENT = 40.0
#: Default settling threshold on max |s_i| (the STA's boundary alpha_m).
S_THRESHOLD = 0.02
#: Band of the end-effector's settling time, as a share of the step's length.
SETTLING_BAND = 0.02


@dataclass(frozen=True)
class RunMetrics:
    label: str
    rms_position_error_m: float
    max_position_error_m: float
    rms_orientation_error_rad: float
    max_orientation_error_rad: float
    error_window_from_s: float
    settling_time_s: float
    ee_settling_time_s: float
    effort_thrusters_N2s: float
    effort_joints_N2m2s: float
    chattering_thrusters_N: float
    max_abs_u_T_N: float
    energy_J: float
    time_saturated_s: float
    wall_time_s: float


def actuation_metrics(result: SimulationResult) -> tuple[float, float]:
    """``(energy [J], time saturated [s])`` of a run (nan for a run saved without them)."""
    t, S = result.t, result.signals
    energy = float(S["energy"][-1]) if "energy" in S else float("nan")
    saturated = (
        float(np.trapezoid(np.any(S["saturated"], axis=1).astype(float), t)) if "saturated" in S else float("nan")
    )
    return energy, saturated


def settling_time(t: np.ndarray, outside: np.ndarray, t_from: float | None = None) -> float:
    """Time after ``t_from`` (default ``t[0]``) from which ``outside`` is False to the end [s].

    Args:
        t: Sample times [s].
        outside: Per sample, whether the signal is outside its band.
        t_from: The step's time [s]; samples before it are not looked at.

    Returns:
        The settling time counted from ``t_from`` (0 when the signal never
        leaves the band after it; nan when it is outside at the end).
    """
    t_from = float(t[0]) if t_from is None else float(t_from)
    above = np.flatnonzero(outside & (t >= t_from))
    if above.size == 0:
        return 0.0
    return float("nan") if above[-1] == t.size - 1 else float(t[above[-1] + 1]) - t_from


def run_metrics(
    label: str,
    result: SimulationResult,
    t_transient: float = T_TRANSIENT,
    s_threshold: float = S_THRESHOLD,
    t_step: float | None = None,
) -> RunMetrics:
    """Metrics of one run (definitions in this module's docstring).

    Args:
        label: Row name.
        result: A closed-loop run with ``eta_ee``, ``eta_ee_d``, ``s``, ``u_T``, ``u_J``.
        t_transient: Start of the error window [s]; half the run if the run is shorter.
        s_threshold: Band of ``max_i |s_i|`` for the settling time.
        t_step: Time of the reference step [s] the settling times count from
            (default: the run's start).
    """
    t, S = result.t, result.signals
    if t_transient >= t[-1]:
        t_transient = t[-1] / 2
    t_step = float(t[0]) if t_step is None else min(float(t_step), float(t[-1]))
    err = S["eta_ee"] - S["eta_ee_d"]
    after = t >= t_transient
    pos = np.linalg.norm(err[after, :3], axis=1)
    ori = np.abs(err[after, 3:]).max(axis=1)
    u_T, u_J = S["u_T"], S["u_J"]
    energy, saturated = actuation_metrics(result)
    return RunMetrics(
        label=label,
        rms_position_error_m=float(np.sqrt(np.mean(pos**2))),
        max_position_error_m=float(pos.max()),
        rms_orientation_error_rad=float(np.sqrt(np.mean(ori**2))),
        max_orientation_error_rad=float(ori.max()),
        error_window_from_s=float(t_transient),
        settling_time_s=settling_time(t, np.abs(S["s"]).max(axis=1) >= s_threshold, t_step),
        ee_settling_time_s=_ee_settling_time(t, S["eta_ee"][:, :3], S["eta_ee_d"][:, :3], t_step),
        effort_thrusters_N2s=float(np.trapezoid(np.sum(u_T**2, axis=1), t)),
        effort_joints_N2m2s=float(np.trapezoid(np.sum(u_J**2, axis=1), t)),
        chattering_thrusters_N=float(np.abs(np.diff(u_T, axis=0)).sum()),
        max_abs_u_T_N=float(np.abs(u_T).max()),
        energy_J=energy,
        time_saturated_s=saturated,
        wall_time_s=float(result.meta.get("wall_time_s", float("nan"))),
    )


def _ee_settling_time(t, p_ee, p_ee_d, t_step: float) -> float:
    """2 % settling time of the end-effector position after the step [s] (nan: no step to settle)."""
    at_step = int(np.searchsorted(t, t_step))
    length = np.linalg.norm(p_ee_d[-1] - p_ee[min(at_step, t.size - 1)])
    if length == 0:
        return float("nan")
    return settling_time(t, np.linalg.norm(p_ee - p_ee_d[-1], axis=1) > SETTLING_BAND * length, t_step)


_HEADERS = [
    ("label", "run", "{}"),
    ("rms_position_error_m", "RMS pos. err [m]", "{:.2e}"),
    ("max_position_error_m", "max pos. err [m]", "{:.2e}"),
    ("rms_orientation_error_rad", "RMS orient. err [rad]", "{:.2e}"),
    ("max_orientation_error_rad", "max orient. err [rad]", "{:.2e}"),
    ("settling_time_s", "s settled after step [s]", "{:.2f}"),
    ("ee_settling_time_s", "2 % settled after step [s]", "{:.2f}"),
    ("effort_thrusters_N2s", "int |u_T|^2 [N^2 s]", "{:.4g}"),
    ("effort_joints_N2m2s", "int |u_J|^2 [N^2 m^2 s]", "{:.4g}"),
    ("chattering_thrusters_N", "TV(u_T) [N]", "{:.4g}"),
    ("max_abs_u_T_N", "max |u_T| [N]", "{:.3g}"),
    ("energy_J", "energy [J]", "{:.4g}"),
    ("time_saturated_s", "saturated [s]", "{:.2f}"),
    ("wall_time_s", "wall [s]", "{:.1f}"),
]


def _motion_note(rows, s_threshold: float = S_THRESHOLD) -> str:
    windows = sorted({getattr(r, "error_window_from_s", T_TRANSIENT) for r in rows})
    window = " or ".join(f"{w:g}" for w in windows) if windows else f"{T_TRANSIENT:g}"
    return (
        f"Errors against the filtered reference for t >= {window} s ({T_TRANSIENT:g} s, or half of a shorter run); "
        f"settling times from the reference step: until max|s_i| stays below {s_threshold:g} (each controller's "
        f"own s; 0: never above it), and until the end-effector stays within {100 * SETTLING_BAND:g} % of the "
        "step's length of its final reference; TV = total variation at the output times; energy "
        "electrical plus mechanical (spec 9); saturated: time with any actuator command at or beyond its limit."
    )


def markdown_table(rows: list, headers=None, note: str | None = None) -> str:
    """Rows of :class:`RunMetrics` (default headers and note) or of another
    metrics dataclass with its ``(field, title, format)`` headers."""
    headers = headers or _HEADERS
    note = _motion_note(rows) if note is None else note
    head = "| " + " | ".join(h.replace("|", "\\|") for _, h, _ in headers) + " |"  # a bare | would split the cell
    rule = "|" + "|".join("---" for _ in headers) + "|"
    body = ["| " + " | ".join(fmt.format(getattr(r, k)) for k, _, fmt in headers) + " |" for r in rows]
    return "\n".join([head, rule, *body]) + "\n\n" + note + "\n"


def csv_table(rows: list) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(asdict(rows[0])))
    writer.writeheader()
    for r in rows:
        writer.writerow(asdict(r))
    return buf.getvalue()


def write_tables(
    rows: list, out_dir: str | Path, stem: str = "summary", headers=None, note: str | None = None
) -> list[Path]:
    """Write ``stem.md`` and ``stem.csv`` atomically; return their paths."""
    out = Path(out_dir)
    return [
        write_text_atomic(out / f"{stem}.md", markdown_table(rows, headers, note)),
        write_text_atomic(out / f"{stem}.csv", csv_table(rows)),
    ]


# ------------------------------------------------------------------ valve
@dataclass(frozen=True)
class ValveMetrics:
    """Summary of one thesis-valve run (definitions in :func:`valve_note`)."""

    label: str
    final_valve_angle_rad: float
    max_valve_angle_rad: float
    time_within_2cRad_of_target_s: float
    peak_moment_Nm: float
    final_moment_Nm: float
    moment_slope_end_Nm_per_s: float
    rms_moment_tracking_error_Nm: float
    max_plateau_moment_error_pct: float
    max_half_command_moment_error_pct: float
    peak_moment_over_command: float
    rms_position_error_m: float
    max_position_error_m: float
    max_pitch_yaw_error_rad: float
    max_abs_u_T_N: float
    max_abs_u_J_Nm: float
    max_step_change_u_T_N: float
    effort_thrusters_N2s: float
    effort_joints_N2m2s: float
    final_C_dL_hat: float
    energy_J: float
    time_saturated_s: float
    wall_time_s: float


def valve_note(t_from: float, target: float, tail: float) -> str:
    return (
        "Valve angle and moment from the simulated valve (true h_ee(4), not the sensor). "
        "Time within 2 cRad: first time "
        f"|valve angle - {target:.4f}| <= 0.02 rad (nan: never). "
        "Moment slope: least-squares slope of h_ee(4) over the last "
        f"{tail:g} s. Moment tracking (FC): RMS of h_ee_m(4) - h_ee_d(4) (nan without a command); on the plateau "
        "(h_ee_d(4) >= 0.99 of its largest value), max |h_ee(4) - h_ee_d(4)| over that value; where the command "
        "exceeds half of its largest value, max |h_ee(4) - h_ee_d(4)| / h_ee_d(4); peak/command: max |h_ee(4)| over "
        "max |h_ee_d(4)|. End-effector errors: "
        f"eta_ee - eta*_ee_d for t >= {t_from:g} s, position as the Euclidean norm, "
        "orientation as the largest pitch or "
        "yaw error. Max step of u_T: largest change of any thrust between output samples (an oscillation shows "
        "here). Effort, energy and time saturated as in the motion table. C_dL_hat: AIDC's linear drag estimate at the "
        "end (true 0.1)."
    )


_VALVE_HEADERS = [
    ("label", "run", "{}"),
    ("final_valve_angle_rad", "final angle [rad]", "{:.4f}"),
    ("max_valve_angle_rad", "max angle [rad]", "{:.4f}"),
    ("time_within_2cRad_of_target_s", "within 0.02 of pi/4 at [s]", "{:.1f}"),
    ("peak_moment_Nm", "peak moment [N m]", "{:.4g}"),
    ("final_moment_Nm", "final moment [N m]", "{:.4g}"),
    ("moment_slope_end_Nm_per_s", "moment slope at end [N m/s]", "{:.3g}"),
    ("rms_moment_tracking_error_Nm", "RMS moment tracking err [N m]", "{:.3g}"),
    ("max_plateau_moment_error_pct", "max plateau moment err [%]", "{:.2f}"),
    ("max_half_command_moment_error_pct", "max moment err, cmd > half [%]", "{:.2f}"),
    ("peak_moment_over_command", "peak / command", "{:.3g}"),
    ("rms_position_error_m", "RMS pos. err [m]", "{:.2e}"),
    ("max_position_error_m", "max pos. err [m]", "{:.2e}"),
    ("max_pitch_yaw_error_rad", "max pitch/yaw err [rad]", "{:.2e}"),
    ("max_abs_u_T_N", "max |u_T| [N]", "{:.3g}"),
    ("max_abs_u_J_Nm", "max |u_J| [N m]", "{:.3g}"),
    ("max_step_change_u_T_N", "max step of u_T [N]", "{:.3g}"),
    ("effort_thrusters_N2s", "int |u_T|^2 [N^2 s]", "{:.4g}"),
    ("effort_joints_N2m2s", "int |u_J|^2 [N^2 m^2 s]", "{:.4g}"),
    ("final_C_dL_hat", "C_dL_hat at end", "{:.3g}"),
    ("energy_J", "energy [J]", "{:.4g}"),
    ("time_saturated_s", "saturated [s]", "{:.2f}"),
    ("wall_time_s", "wall [s]", "{:.1f}"),
]


def _command_errors(moment: np.ndarray, command: np.ndarray) -> tuple[float, float, float]:
    """(plateau error %, error where the command exceeds half %, peak over command) of a moment command."""
    peak = float(np.max(np.abs(command)))
    if peak == 0:
        return float("nan"), float("nan"), float("nan")
    plateau, half = command >= 0.99 * peak, command > 0.5 * peak
    return (
        float(100 * np.max(np.abs(moment[plateau] - command[plateau])) / peak),
        float(100 * np.max(np.abs(moment[half] - command[half]) / command[half])),
        float(np.max(np.abs(moment)) / peak),
    )


def valve_metrics(
    label: str, result: SimulationResult, t_from: float = 10.0, target: float = np.pi / 4, tail: float = 10.0
) -> ValveMetrics:
    """Metrics of one thesis-valve run; see :func:`valve_note`."""
    t, S = result.t, result.signals
    nan = float("nan")
    angle = S["valve_angle"] if "valve_angle" in S else np.full(t.size, nan)
    moment = S["h_ee"][:, 3] if "h_ee" in S else np.full(t.size, nan)
    within = np.flatnonzero(np.abs(angle - target) <= 0.02)
    end = t >= t[-1] - tail
    slope = float(np.polyfit(t[end], moment[end], 1)[0]) if end.sum() > 1 and np.all(np.isfinite(moment)) else nan
    tracking = float(np.sqrt(np.mean((S["h_ee_m"][:, 3] - S["h_ee_d"][:, 3]) ** 2))) if "h_ee_d" in S else nan
    plateau_err, half_err, over = _command_errors(moment, S["h_ee_d"][:, 3]) if "h_ee_d" in S else (nan,) * 3
    err = S["eta_ee"] - S["eta_ee_d_star"]
    after = t >= min(t_from, t[-1] / 2)
    pos = np.linalg.norm(err[after, :3], axis=1)
    u_T, u_J = S["u_T"], S["u_J"]
    energy, saturated = actuation_metrics(result)
    return ValveMetrics(
        label=label,
        final_valve_angle_rad=float(angle[-1]),
        max_valve_angle_rad=float(np.max(angle)),
        time_within_2cRad_of_target_s=float(t[within[0]]) if within.size else nan,
        peak_moment_Nm=float(np.max(np.abs(moment))),
        final_moment_Nm=float(moment[-1]),
        moment_slope_end_Nm_per_s=slope,
        rms_moment_tracking_error_Nm=tracking,
        max_plateau_moment_error_pct=plateau_err,
        max_half_command_moment_error_pct=half_err,
        peak_moment_over_command=over,
        rms_position_error_m=float(np.sqrt(np.mean(pos**2))),
        max_position_error_m=float(pos.max()),
        max_pitch_yaw_error_rad=float(np.abs(err[after, 4:]).max()),
        max_abs_u_T_N=float(np.abs(u_T).max()),
        max_abs_u_J_Nm=float(np.abs(u_J).max()),
        max_step_change_u_T_N=float(np.abs(np.diff(u_T, axis=0)).max()) if t.size > 1 else nan,
        effort_thrusters_N2s=float(np.trapezoid(np.sum(u_T**2, axis=1), t)),
        effort_joints_N2m2s=float(np.trapezoid(np.sum(u_J**2, axis=1), t)),
        final_C_dL_hat=float(S["theta_hat"][-1, 3]) if "theta_hat" in S else nan,
        energy_J=energy,
        time_saturated_s=saturated,
        wall_time_s=float(result.meta.get("wall_time_s", nan)),
    )


def write_valve_tables(
    rows: list[ValveMetrics], out_dir: str | Path, stem: str = "summary", t_from: float = 10.0, tail: float = 10.0
) -> list[Path]:
    """``stem.md`` and ``stem.csv`` of valve runs."""
    return write_tables(rows, out_dir, stem, _VALVE_HEADERS, valve_note(t_from, np.pi / 4, tail))


def valve_markdown(rows: list[ValveMetrics], t_from: float = 10.0, tail: float = 10.0) -> str:
    return markdown_table(rows, _VALVE_HEADERS, valve_note(t_from, np.pi / 4, tail))
