"""Comparison metrics of motion-control runs (issue 3 table), as markdown and CSV.

Definitions (stated in every table):

- end-effector errors are ``eta_ee - eta_ee_d`` (the filtered reference),
  over ``t >= t_transient``; position is the Euclidean norm [m], orientation
  the largest Euler-angle error [rad];
- settling time: first time after which ``max_i |s_i|`` stays below
  ``s_threshold`` (each controller's own ``s``);
- effort: trapezoidal integrals of ``|u_T|^2`` [N^2 s] and ``|u_J|^2`` [N^2 m^2 s];
- chattering: total variation of ``u_T`` at the output times, summed over
  thrusters [N].
"""

from __future__ import annotations

import csv
import io
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from usm_dyn.simulation import SimulationResult
from usm_dyn.storage import write_text_atomic

#: Default start of the "after the transient" window [s] (step at 10 s, the
#: thesis's slowest controller, NRAC, settles after about 25 s).
T_TRANSIENT = 40.0
#: Default settling threshold on max |s_i| (the STA's boundary alpha_m).
S_THRESHOLD = 0.02


@dataclass(frozen=True)
class RunMetrics:
    label: str
    rms_position_error_m: float
    max_position_error_m: float
    rms_orientation_error_rad: float
    max_orientation_error_rad: float
    settling_time_s: float
    effort_thrusters_N2s: float
    effort_joints_N2m2s: float
    chattering_thrusters_N: float
    max_abs_u_T_N: float
    wall_time_s: float


def settling_time(t: np.ndarray, s: np.ndarray, threshold: float) -> float:
    """First time from which ``max_i |s_i| < threshold`` holds to the end (nan if never)."""
    above = np.flatnonzero(np.abs(s).max(axis=1) >= threshold)
    if above.size == 0:
        return float(t[0])
    return float("nan") if above[-1] == t.size - 1 else float(t[above[-1] + 1])


def run_metrics(label: str, result: SimulationResult, t_transient: float = T_TRANSIENT, s_threshold: float = S_THRESHOLD) -> RunMetrics:
    """Metrics of one run; ``t_transient`` falls back to half the run if longer."""
    t, S = result.t, result.signals
    if t_transient >= t[-1]:
        t_transient = t[-1] / 2
    err = S["eta_ee"] - S["eta_ee_d"]
    after = t >= t_transient
    pos = np.linalg.norm(err[after, :3], axis=1)
    ori = np.abs(err[after, 3:]).max(axis=1)
    u_T, u_J = S["u_T"], S["u_J"]
    return RunMetrics(
        label=label,
        rms_position_error_m=float(np.sqrt(np.mean(pos**2))),
        max_position_error_m=float(pos.max()),
        rms_orientation_error_rad=float(np.sqrt(np.mean(ori**2))),
        max_orientation_error_rad=float(ori.max()),
        settling_time_s=settling_time(t, S["s"], s_threshold),
        effort_thrusters_N2s=float(np.trapezoid(np.sum(u_T**2, axis=1), t)),
        effort_joints_N2m2s=float(np.trapezoid(np.sum(u_J**2, axis=1), t)),
        chattering_thrusters_N=float(np.abs(np.diff(u_T, axis=0)).sum()),
        max_abs_u_T_N=float(np.abs(u_T).max()),
        wall_time_s=float(result.meta.get("wall_time_s", float("nan"))),
    )


_HEADERS = [
    ("label", "run", "{}"),
    ("rms_position_error_m", "RMS pos. err [m]", "{:.2e}"),
    ("max_position_error_m", "max pos. err [m]", "{:.2e}"),
    ("rms_orientation_error_rad", "RMS orient. err [rad]", "{:.2e}"),
    ("max_orientation_error_rad", "max orient. err [rad]", "{:.2e}"),
    ("settling_time_s", "max|s_i| < thr. from [s]", "{:.1f}"),
    ("effort_thrusters_N2s", "int |u_T|^2 [N^2 s]", "{:.4g}"),
    ("effort_joints_N2m2s", "int |u_J|^2 [N^2 m^2 s]", "{:.4g}"),
    ("chattering_thrusters_N", "TV(u_T) [N]", "{:.4g}"),
    ("max_abs_u_T_N", "max |u_T| [N]", "{:.3g}"),
    ("wall_time_s", "wall [s]", "{:.1f}"),
]


def markdown_table(rows: list[RunMetrics], t_transient: float = T_TRANSIENT, s_threshold: float = S_THRESHOLD) -> str:
    head = "| " + " | ".join(h for _, h, _ in _HEADERS) + " |"
    rule = "|" + "|".join("---" for _ in _HEADERS) + "|"
    body = ["| " + " | ".join(fmt.format(getattr(r, k)) for k, _, fmt in _HEADERS) + " |" for r in rows]
    note = (
        f"\nErrors against the filtered reference for t >= {t_transient:g} s; settling threshold "
        f"max|s_i| < {s_threshold:g} (each controller's own s); TV = total variation at the output times.\n"
    )
    return "\n".join([head, rule, *body]) + "\n" + note


def csv_table(rows: list[RunMetrics]) -> str:
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(asdict(rows[0])))
    writer.writeheader()
    for r in rows:
        writer.writerow(asdict(r))
    return buf.getvalue()


def write_tables(rows: list[RunMetrics], out_dir: str | Path, stem: str = "summary") -> list[Path]:
    """Write ``stem.md`` and ``stem.csv`` atomically; return their paths."""
    out = Path(out_dir)
    return [write_text_atomic(out / f"{stem}.md", markdown_table(rows)), write_text_atomic(out / f"{stem}.csv", csv_table(rows))]
