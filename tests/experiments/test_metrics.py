"""The metrics and tables behind every number in docs/: synthetic signals with
known answers (steps, ramps, sines), and tables checked cell by cell."""

from __future__ import annotations

import csv
import io

import numpy as np
import pytest

from usm_dyn.experiments.metrics import (
    csv_table,
    markdown_table,
    run_metrics,
    settling_time,
    valve_metrics,
    write_tables,
    write_valve_tables,
)
from usm_dyn.plant.state import StateLayout
from usm_dyn.simulation.result import SimulationResult

N_JOINTS = 8
LAYOUT = StateLayout(N_JOINTS)


def result(t, meta=None, **signals) -> SimulationResult:
    x = np.zeros((t.size, LAYOUT.size))
    x[:, 3] = 1.0
    return SimulationResult(t, x, LAYOUT, meta or {"wall_time_s": 1.5}, signals)


def motion_run(t):
    """A reference at rest and an end-effector with known errors:
    position error (0.3, 0.4, 0) [m] (norm 0.5) until 5 s, then a sine of
    amplitude 0.1 in x; orientation errors (0.02, -0.05, 0.01) [rad]; s a
    step from 1 to 0.01 at 3 s; u_T a sine of amplitude 2 on thruster 0,
    u_J constant 3 on joint 0."""
    nv, m = 6 + N_JOINTS, 10
    eta_ee_d = np.zeros((t.size, 6))
    eta_ee = np.zeros((t.size, 6))
    early = t < 5.0
    eta_ee[early, 0], eta_ee[early, 1] = 0.3, 0.4
    eta_ee[~early, 0] = 0.1 * np.sin(2 * np.pi * t[~early])
    eta_ee[:, 3:] = [0.02, -0.05, 0.01]
    s = np.where(t[:, None] < 3.0, 1.0, 0.01) * np.ones((t.size, nv))
    u_T = np.zeros((t.size, m))
    u_T[:, 0] = 2.0 * np.sin(2 * np.pi * t)
    u_J = np.zeros((t.size, N_JOINTS))
    u_J[:, 0] = 3.0
    return result(t, eta_ee=eta_ee, eta_ee_d=eta_ee_d, s=s, u_T=u_T, u_J=u_J)


@pytest.fixture
def t():
    return np.linspace(0.0, 10.0, 10001)


def test_settling_time_of_a_step_and_of_a_signal_that_never_settles(t):
    s = np.where(t < 3.0, 1.0, 0.01)
    assert settling_time(t, s >= 0.02) == pytest.approx(3.0, abs=1e-3)
    assert settling_time(t, s >= 0.02, t_from=1.0) == pytest.approx(2.0, abs=1e-3)  # counted from the step
    assert np.isnan(settling_time(t, np.ones(t.size, bool)))
    assert settling_time(t, np.zeros(t.size, bool)) == 0.0


def test_the_ee_settling_time_of_a_first_order_step_is_its_closed_form(t):
    """p(t) = L (1 - exp(-(t - 1) / T)) after a step at 1 s enters the 2 % band at T ln 50."""
    T, L = 0.5, 3.0
    p = np.where(t < 1.0, 0.0, L * (1 - np.exp(-(t - 1.0) / T)))
    eta_ee = np.zeros((t.size, 6))
    eta_ee[:, 0] = p
    eta_ee_d = np.zeros((t.size, 6))
    eta_ee_d[:, 0] = np.where(t < 1.0, 0.0, L)
    run = result(
        t,
        eta_ee=eta_ee,
        eta_ee_d=eta_ee_d,
        s=np.zeros((t.size, 2)),
        u_T=np.zeros((t.size, 10)),
        u_J=np.zeros((t.size, N_JOINTS)),
    )
    m = run_metrics("first order", run, t_step=1.0)
    assert m.ee_settling_time_s == pytest.approx(T * np.log(50), abs=2e-3)
    assert m.settling_time_s == 0.0 and m.error_window_from_s == 5.0  # a 10 s run: half of it


def test_motion_metrics_of_known_errors_and_inputs(t):
    m = run_metrics("synthetic", motion_run(t), t_transient=2.0, s_threshold=0.02)
    after = t >= 2.0
    # position: 0.5 over [2, 5), then |0.1 sin(2 pi t)| over [5, 10]: RMS^2 = (3 * 0.25 + 5 * 0.005) / 8
    assert m.rms_position_error_m == pytest.approx(np.sqrt((3 * 0.25 + 5 * 0.005) / 8), rel=1e-3)
    assert m.max_position_error_m == pytest.approx(0.5)
    assert m.rms_orientation_error_rad == pytest.approx(0.05) and m.max_orientation_error_rad == pytest.approx(0.05)
    assert m.settling_time_s == pytest.approx(3.0, abs=1e-3)
    # effort: int (2 sin)^2 over 10 s = 20 N^2 s; int 3^2 = 90
    assert m.effort_thrusters_N2s == pytest.approx(20.0, rel=1e-6)
    assert m.effort_joints_N2m2s == pytest.approx(90.0, rel=1e-9)
    # total variation of 2 sin(2 pi t) over 10 periods: 10 * 4 * 2 = 80 N
    assert m.chattering_thrusters_N == pytest.approx(80.0, rel=1e-6)
    assert m.max_abs_u_T_N == pytest.approx(2.0, rel=1e-6)
    assert m.wall_time_s == 1.5
    assert after.any()


def test_transient_window_falls_back_to_half_a_short_run():
    t = np.linspace(0, 4, 401)
    m = run_metrics("short", motion_run(t), t_transient=40.0)
    assert m.max_position_error_m == pytest.approx(0.5)  # the window [2, 4] still holds the 0.5 m error


def valve_run(t, command=True):
    """A valve that turns at a ramp to pi/4 by 7 s and holds; its moment
    follows a 6 N m plateau command (3-6 s) with a 0.06 N m error, and rises
    at 2 N m/s over the last 2 s."""
    angle = np.minimum(t / 7.0, 1.0) * np.pi / 4
    h_d = np.zeros((t.size, 6))
    h_d[(t >= 3) & (t <= 6), 3] = 6.0
    h = np.zeros((t.size, 6))
    h[:, 3] = h_d[:, 3] + 0.06 * (h_d[:, 3] > 0) + np.where(t > 8, 2.0 * (t - 8), 0.0)
    signals = dict(
        valve_angle=angle,
        h_ee=h,
        h_ee_m=h,
        eta_ee=np.zeros((t.size, 6)),
        eta_ee_d_star=np.zeros((t.size, 6)),
        u_T=np.ones((t.size, 10)),
        u_J=np.zeros((t.size, 9)),
        theta_hat=np.tile([0.0, 0.0, 0.0, 1.2], (t.size, 1)),
    )
    if command:
        signals["h_ee_d"] = h_d
    x = np.zeros((t.size, StateLayout(9).size))
    x[:, 3] = 1.0
    return SimulationResult(t, x, StateLayout(9), {"wall_time_s": 2.0}, signals)


def test_valve_metrics_of_a_known_run(t):
    m = valve_metrics("synthetic", valve_run(t), tail=2.0)
    assert m.final_valve_angle_rad == pytest.approx(np.pi / 4)
    # |angle - pi/4| <= 0.02 from angle >= pi/4 - 0.02, i.e. t = 7 (1 - 0.02 / (pi/4))
    assert m.time_within_2cRad_of_target_s == pytest.approx(7 * (1 - 0.02 / (np.pi / 4)), abs=2e-3)
    assert m.peak_moment_Nm == pytest.approx(6.06)
    assert m.moment_slope_end_Nm_per_s == pytest.approx(2.0, rel=1e-6)
    assert m.max_plateau_moment_error_pct == pytest.approx(1.0)  # 0.06 of 6
    assert m.max_half_command_moment_error_pct == pytest.approx(1.0)
    assert m.peak_moment_over_command == pytest.approx(6.06 / 6.0)  # the late rise reaches only 4 N m
    assert m.max_step_change_u_T_N == 0.0 and m.final_C_dL_hat == 1.2
    assert m.effort_thrusters_N2s == pytest.approx(10 * 10.0)


def test_valve_metrics_without_a_command_are_nan(t):
    m = valve_metrics("ic", valve_run(t, command=False))
    for value in (m.rms_moment_tracking_error_Nm, m.max_plateau_moment_error_pct, m.peak_moment_over_command):
        assert np.isnan(value)


def test_markdown_and_csv_tables_hold_the_values(t, tmp_path):
    rows = [run_metrics("first", motion_run(t), 2.0), run_metrics("second|pipe", motion_run(t), 5.0)]
    md = markdown_table(rows)
    lines = md.splitlines()
    assert lines[0].startswith("| run | RMS pos. err [m] |") and lines[1].startswith("|---|")
    first = [c.strip() for c in lines[2].strip("|").split("|")]
    assert first[0] == "first" and first[2] == "5.00e-01" and first[7] == "20" and first[9] == "80"
    assert "t >= 2 or 5 s" in md  # the windows the rows used, stated
    back = list(csv.DictReader(io.StringIO(csv_table(rows))))
    assert [r["label"] for r in back] == ["first", "second|pipe"]
    assert float(back[0]["effort_joints_N2m2s"]) == pytest.approx(90.0)
    md_path, csv_path = write_tables(rows, tmp_path, stem="cmp")
    assert md_path.read_text() == md and csv_path.read_bytes().decode() == csv_table(rows)
    valve = write_valve_tables([valve_metrics("v", valve_run(t), tail=2.0)], tmp_path, stem="valve", tail=2.0)
    text = valve[0].read_text()
    cells = [c.strip() for c in text.splitlines()[2].strip("|").split("|")]
    assert cells[0] == "v" and cells[1] == "0.7854" and "last 2 s" in text
