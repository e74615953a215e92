"""The box projection of AIDC's update (spec §6): it keeps every estimate in its
box, and it keeps the Lyapunov function (4.22) non-increasing where the model
is exact (thesis-motion, where the unprojected C_dC_hat leaves [0, 1.2])."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from usm_dyn.controllers.motion.aidc import DRAG_BOX, AIDCGains, lyapunov
from usm_dyn.controllers.projection import ParameterBox, project_update
from usm_dyn.errors import ParameterError
from usm_dyn.experiments.thesis_motion import thesis_motion


def test_projection_fades_only_outward_components_across_the_boundary_layer():
    lower, upper, width = np.zeros(6), np.full(6, 1.2), np.full(6, 0.01)
    theta_hat = np.array([1.2, 1.205, 1.21, -0.0025, 0.0, 0.5])
    update = np.array([1.0, 2.0, -1.0, -4.0, 2.0, -3.0])
    # on the upper face (nothing removed yet); half through the layer pushing
    # out (half removed); through it pushing in (kept); a quarter through the
    # lower layer pushing out (a quarter removed); on the lower face pushing
    # in; inside
    expected = np.array([1.0, 1.0, -1.0, -3.0, 2.0, -3.0])
    np.testing.assert_allclose(project_update(theta_hat, update, lower, upper, width), expected, rtol=1e-12)
    # at or past the layer's outer edge the outward component is gone
    np.testing.assert_array_equal(
        project_update(np.array([1.21, 1.3]), np.ones(2), [0.0] * 2, [1.2] * 2, [0.01] * 2), [0.0, 0.0]
    )
    # open sides: the unprojected update, with no nan from the infinities
    np.testing.assert_array_equal(project_update(theta_hat, update, *ParameterBox.open_bounds(6)), update)


def test_the_projection_is_continuous_across_the_face_and_the_sign_of_the_update():
    """A discontinuous switch makes an implicit integrator crawl along a face."""
    lo, up, w = [0.0], [1.2], [0.01]
    for th in (1.2, 1.2 + 1e-9, 1.205, 1.21 - 1e-9):
        left = project_update(np.array([th - 1e-10]), np.array([1.0]), lo, up, w)
        right = project_update(np.array([th + 1e-10]), np.array([1.0]), lo, up, w)
        assert abs(left[0] - right[0]) < 1e-6
    small = [project_update(np.array([1.205]), np.array([u]), lo, up, w)[0] for u in (-1e-9, 1e-9)]
    assert abs(small[0] - small[1]) < 1e-8


def test_the_same_projection_evaluates_casadi_expressions():
    from usm_dyn.codegen.generators.symbolic import CASADI

    th, u = ca.SX.sym("th", 6), ca.SX.sym("u", 6)
    f = ca.Function(
        "p", [th, u], [project_update(th, u, ca.DM.zeros(6), ca.DM.ones(6) * 1.2, ca.DM.ones(6) * 0.01, CASADI)]
    )
    theta_hat = np.array([1.2, 1.205, 1.21, -0.0025, 0.0, 0.5])
    update = np.array([1.0, 2.0, -1.0, -4.0, 2.0, -3.0])
    np.testing.assert_allclose(np.array(f(theta_hat, update)).ravel(), [1.0, 1.0, -1.0, -3.0, 2.0, -3.0], rtol=1e-12)
    g = ca.Function(
        "q", [th, u], [project_update(th, u, -ca.inf * ca.DM.ones(6), ca.inf * ca.DM.ones(6), ca.DM.ones(6), CASADI)]
    )
    np.testing.assert_array_equal(np.array(g(theta_hat, update)).ravel(), update)


def test_bad_boxes_are_refused_with_the_reason():
    with pytest.raises(ParameterError, match="lower bound 2 is not below upper bound 1"):
        ParameterBox((0.0, 2.0), (1.0, 1.0))
    with pytest.raises(ParameterError, match="same number"):
        ParameterBox((0.0,), (1.0, 1.0))
    with pytest.raises(ParameterError, match="nan"):
        ParameterBox((float("nan"),), (1.0,))
    with pytest.raises(ParameterError, match="layer"):
        ParameterBox((0.0,), (1.0,), layer=0.0)
    with pytest.raises(ParameterError, match="outside the parameter box"):
        AIDCGains.thesis(8, theta_hat0=(0.0, 0.0, 2.0, 0.0), projection=DRAG_BOX)
    g = AIDCGains.thesis(8)
    with pytest.raises(ParameterError, match="diagonal K_theta"):
        AIDCGains(
            K_D=g.K_D,
            K_P=g.K_P,
            Lambda=g.Lambda,
            K_theta=g.K_theta + 1e-5 * (np.ones((4, 4)) - np.eye(4)),
            projection=DRAG_BOX,
        )
    with pytest.raises(ParameterError, match="4 drag coefficients"):
        AIDCGains.thesis(8, projection=ParameterBox.uniform(0, 1, 5))


@pytest.fixture(scope="module")
def projected_run():
    """thesis-motion AIDC with the box of spec §6, step at 1 s, on the compiled
    backend (the projection is part of the generated closed loop too)."""
    return thesis_motion("aidc", t_final=12.0, backend="compiled", projection=DRAG_BOX, dt_out=0.02)


def test_projection_keeps_every_estimate_in_its_box(projected_run):
    theta_hat = projected_run.signals["theta_hat"]
    # within the boundary layer (1e-3 of the span: 1.2e-3) past a face, to
    # the integrator's error (measured: 2e-5 past the layer's outer edge)
    layer = DRAG_BOX.width.max()
    assert DRAG_BOX.contains(theta_hat, tol=1.1 * layer)
    assert not DRAG_BOX.contains(theta_hat + np.array([0, 0, 2 * layer, 0]), tol=1.1 * layer)  # the check can fail
    # and the box does act: C_dC_hat sits on a face for a while (unprojected it leaves [0, 1.2])
    on_face = (theta_hat[:, 2] <= layer) | (theta_hat[:, 2] >= 1.2 - layer)
    assert on_face.sum() >= 10


def test_unprojected_update_leaves_the_box():
    run = thesis_motion("aidc", t_final=12.0, backend="compiled", dt_out=0.02)
    assert run.signals["theta_hat"][:, 2].min() < -0.1


def test_lyapunov_function_is_non_increasing_with_the_projection(projected_run):
    """V of (4.22), with the true theta inside the box: the projected update
    only removes terms of sign <= 0 from its derivative."""
    import usm_dyn

    usm = usm_dyn.load("thesis")
    gains = AIDCGains.thesis(8, projection=DRAG_BOX)
    run, S = projected_run, projected_run.signals
    assert DRAG_BOX.contains(usm.theta)
    V = np.array(
        [
            lyapunov(usm, gains, x, s, y, th, usm.theta)
            for x, s, y, th in zip(run.x, S["s"], S["y_tilde"], S["theta_hat"])
        ]
    )
    assert np.all(np.diff(V) <= 1e-6 * V[0])
    assert V[-1] < 0.5 * V[0]


def test_lyapunov_function_is_non_increasing_along_a_valve_run_once_the_valve_is_modelled():
    """A short IC valve run (the compressed timeline of test_valve.py) with the
    projected update and the valve in AIDC's model (its inertia known, its
    viscosity adapted on [0, 1e4]): the model is exact again, and (4.22) with
    the valve's term does not grow. The projection acts: C_d1_hat stays on its
    lower face. (With the box alone the valve is outside the model, and V grows
    by two orders of magnitude as C_dL_hat absorbs the valve: docs/thesis-valve.md.)"""
    from conftest import FAST_VALVE_TASK as FAST

    import usm_dyn
    from usm_dyn.controllers.motion.aidc import ValveAdaptation
    from usm_dyn.experiments.thesis_valve import thesis_valve

    usm = usm_dyn.load("gripper")
    gains, valve = AIDCGains.thesis(9, projection=DRAG_BOX), ValveAdaptation(J_v=3.0)
    run = thesis_valve("ic", task=FAST, t_final=8.0, dt_out=0.02, adapt_valve=valve, rtol=1e-7, atol=1e-9)
    S = run.signals
    V = np.array(
        [
            lyapunov(usm, gains, x, s, y, th, usm.theta, valve, k, 450.0)
            for x, s, y, th, k in zip(run.x, S["s"], S["y_tilde"], S["theta_hat"], S["k_mu_hat"])
        ]
    )
    assert np.all(np.diff(V) <= 1e-6 * V[0])
    assert V[-1] < 1e-2 * V[0]
    assert DRAG_BOX.contains(S["theta_hat"], tol=1.1 * DRAG_BOX.width.max()) and np.all(S["k_mu_hat"] >= -10.0)
    assert S["theta_hat"][:, 0].min() < 0 and S["theta_hat"][:, 0].max() < 1e-3  # held at the lower face
    assert S["k_mu_hat"][-1] == pytest.approx(450.0, rel=0.01)  # the viscosity is learnt
    assert abs(S["valve_angle"][-1] - np.pi / 4) < 0.05
