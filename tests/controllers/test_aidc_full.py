"""The complete AIDC (thesis 6.2, spec §10): its Lyapunov function, its bounds, and its law written once."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

import usm_dyn
from usm_dyn.codegen.generators.symbolic import CASADI, SymbolicModel, SymbolicUsm
from usm_dyn.controllers.loop.closed_loop import ClosedLoop
from usm_dyn.controllers.loop.reference import StepReference
from usm_dyn.controllers.loop.tracking import TrackingErrors
from usm_dyn.controllers.motion.aidc_full import AIDCFull, AIDCFullGains, lyapunov
from usm_dyn.experiments.thesis_motion import THESIS_TARGET
from usm_dyn.ops import NUMPY
from usm_dyn.plant.model_error import ModelMismatch
from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints


def test_the_lyapunov_function_is_non_increasing_and_the_estimates_stay_in_their_bounds(thesis):
    """Along a short run with a reference step, V of the (4.22) analogue never
    grows (to the solver's tolerance), it starts at the drag's
    ``1/2 theta^T K theta`` summed over the links (rest, drag estimates 0), and
    every estimate stays within its box; the rigid-body estimates move. On
    numpy: 11 s of run against about a minute to generate and compile the
    thesis's complete-AIDC loop, whose agreement with this Python loop
    ``tests/codegen`` checks on a small chain."""
    plant = thesis
    ctrl = AIDCFull(plant, AIDCFullGains.thesis(plant.n_joints))
    x0 = state_with_ee_at(plant, thesis_initial_joints(plant))
    loop = ClosedLoop(plant, ctrl, StepReference(THESIS_TARGET, 0.05))
    result = loop.run(x0, 0.25, rtol=1e-8, atol=1e-10, dt_out=0.01)
    S = result.signals
    V = np.array([lyapunov(plant, ctrl, x, s, y, p) for x, s, y, p in zip(result.x, S["s"], S["y_tilde"], S["pi_hat"])])
    drag = plant.parameter_layout.indices("drag")
    assert V[0] == pytest.approx(0.5 * np.sum(ctrl.weights[drag] * plant.dynamic_parameters()[drag] ** 2), rel=1e-12)
    assert np.all(np.diff(V) <= 1e-8 * V[0]) and V[-1] < V[0]
    assert all(ctrl.contains(p, tol=1e-9) for p in S["pi_hat"])
    rigid = plant.parameter_layout.indices("rigid")
    assert np.abs(S["pi_hat"][-1, rigid] - S["pi_hat"][0, rigid]).max() > 1e-6


def test_the_law_is_one_definition_for_numpy_and_casadi(thesis, rng):
    """The same ``law`` on the numpy model and on casadi symbols of the symbolic model agrees."""
    ctrl = AIDCFull.with_thesis_gains(thesis)
    nv = thesis.nv
    x = state_with_ee_at(thesis, thesis_initial_joints(thesis))
    x[thesis.layout.zeta] = 0.1 * rng.normal(size=nv)
    errors = TrackingErrors(*(rng.normal(size=nv) * 0.1 for _ in range(5)), 1.0, np.zeros(3))
    xc = ctrl.initial_state() + 0.01 * rng.normal(size=ctrl.n_states)
    out = ctrl.law(thesis, x, errors, xc, ctrl.parameters, NUMPY)
    sym = SymbolicUsm(thesis)
    xs = ca.SX.sym("x", x.size)
    model = SymbolicModel(sym, ca.DM(thesis.theta), ca.DM(thesis.current))
    sym_out = ctrl.law(model, xs, errors, ca.DM(xc), ctrl.parameters, CASADI)
    f = ca.Function("law", [xs], [sym_out.tau, sym_out.xc_dot])
    tau, xc_dot = (np.array(v).ravel() for v in f(x))
    np.testing.assert_allclose(tau, out.tau, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(xc_dot, out.xc_dot, rtol=1e-10, atol=1e-9)


def test_it_starts_from_the_controllers_wrong_model(thesis):
    model = ModelMismatch(0.3, seed=2).controller_model(thesis)
    ctrl = AIDCFull.with_thesis_gains(model)
    layout = model.parameter_layout
    expected = model.dynamic_parameters()
    expected[layout.indices("drag")] = 0.0
    np.testing.assert_array_equal(ctrl.initial_state(), expected)
    assert np.abs(ctrl.initial_state() - thesis.dynamic_parameters())[layout.indices("rigid")].max() > 0.1


def test_bad_gains_are_refused(thesis):
    with pytest.raises(usm_dyn.UsmError, match="k_rigid"):
        AIDCFullGains.thesis(thesis.n_joints, k_rigid=0.0)
    with pytest.raises(usm_dyn.UsmError, match="K_theta"):
        AIDCFullGains.thesis(thesis.n_joints, K_theta=np.ones((4, 4)))
