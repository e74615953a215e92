"""The report figures hold what their titles say: the lines, their data and
their axes (read off the matplotlib objects before the figure is saved)."""

from __future__ import annotations

import numpy as np
import pytest
from test_metrics import motion_run, valve_run

import usm_dyn
from usm_dyn.experiments.figures import motion as figures
from usm_dyn.experiments.figures import passive as plotting
from usm_dyn.experiments.figures import valve as valve_figures


@pytest.fixture
def drawn(monkeypatch):
    """``{file name: [(title, ylabel, [(x, y, linestyle, label), ...]) per axis]}``
    of every figure saved while the test runs (the files are still written)."""
    record = {}

    def capture(fig, path):
        record[path.name] = [
            (
                ax.get_title(),
                ax.get_ylabel(),
                [
                    (line.get_xdata(), line.get_ydata(), line.get_linestyle(), line.get_label())
                    for line in ax.get_lines()
                ],
            )
            for ax in fig.axes
        ]
        return save(fig, path)

    save = plotting.save_figure
    for module in (plotting, figures, valve_figures):
        monkeypatch.setattr(module, "save_figure", capture)
    return record


def test_eta_ee_figure_draws_the_pose_and_its_reference(drawn, tmp_path):
    t = np.linspace(0, 10, 501)
    run = motion_run(t)
    path = figures.plot_eta_ee(run, "AIDC", tmp_path / "eta.png")
    assert path.stat().st_size > 0
    (title0, ylabel0, lines0), (_, ylabel1, lines1) = drawn["eta.png"]
    assert "eta_ee (solid) and eta_ee_d (dashed)" in title0 and ylabel0.endswith("[m]") and ylabel1.endswith("[rad]")
    for k, lines in ((0, lines0), (3, lines1)):
        solid = [ln for ln in lines if ln[2] == "-"]
        dashed = [ln for ln in lines if ln[2] == "--"]
        assert len(solid) == 3 and len(dashed) == 3
        for j in range(3):
            np.testing.assert_array_equal(solid[j][1], run.signals["eta_ee"][:, k + j])
            np.testing.assert_array_equal(dashed[j][1], run.signals["eta_ee_d"][:, k + j])
            np.testing.assert_array_equal(solid[j][0], t)


def test_components_figure_draws_every_component_and_the_bound(drawn, tmp_path):
    t = np.linspace(0, 1, 11)
    values = np.outer(t, np.arange(14))
    figures.plot_components(t, values, "s", "s [-]", tmp_path / "s.png", bound=0.02)
    ((_, ylabel, lines),) = drawn["s.png"]
    assert ylabel == "s [-]" and len(lines) == 14 + 2
    for i in range(14):
        np.testing.assert_array_equal(lines[i][1], values[:, i])
    assert [tuple(ln[1]) for ln in lines[14:]] == [(0.02, 0.02), (-0.02, -0.02)]


def test_valve_figures_draw_the_angle_the_wrench_and_its_command(drawn, tmp_path):
    t = np.linspace(0, 10, 1001)
    run = valve_run(t)
    paths = valve_figures.plot_valve_run(run, tmp_path, tag="fc")
    assert {p.name for p in paths} == {"fc_eta_ee.png", "fc_valve_angle.png", "fc_wrench.png", "fc_wrench_tracking.png"}
    ((title, _, lines),) = drawn["fc_valve_angle.png"]
    assert "valve angle" in title
    np.testing.assert_array_equal(lines[0][1], run.signals["valve_angle"])
    assert tuple(lines[1][1]) == (np.pi / 4, np.pi / 4)  # the target line
    forces, moments = drawn["fc_wrench.png"]
    np.testing.assert_array_equal(moments[2][0][0], t)
    for k in range(3):  # the wrench on the end-effector is -h_ee
        np.testing.assert_array_equal(forces[2][k][1], -run.signals["h_ee"][:, k])
        np.testing.assert_array_equal(moments[2][k][1], -run.signals["h_ee"][:, 3 + k])
    _, moment_axis = drawn["fc_wrench_tracking.png"]
    labels = [ln[3] for ln in moment_axis[2]]
    assert labels == ["h_ee_m(4), measured", "h_ee(4), true", "h_ee_d(4), desired"]
    np.testing.assert_array_equal(moment_axis[2][2][1], run.signals["h_ee_d"][:, 3])


def test_passive_figure_draws_pose_joints_and_energy(drawn, tmp_path):
    usm = usm_dyn.load("thesis")
    from usm_dyn.experiments.registry import get_scenario

    run = usm_dyn.simulate(usm, get_scenario("passive").initial_state(usm), 0.5, dt_out=0.1)
    plotting.plot_passive(usm, run, tmp_path)
    axes = drawn["passive.png"]
    assert len(axes) == 4
    np.testing.assert_array_equal(axes[0][2][2][1], run.positions[:, 2])  # z
    assert len(axes[2][2]) == usm.n_joints
    energy = axes[3][2][0][1]
    assert energy[0] == 0.0 and energy[-1] < 0  # E - E(0): drag dissipates it
