"""The discrete-time controller step as casadi Functions: the sampled loop's own update on symbols.

For a :class:`~usm_dyn.controllers.loop.step.ControllerStep`, the function
``<name>_core(measurement, reference, state, params)`` evaluates the same
update that the Python sampled loop holds at each sample (the reference
filter, the outer loop's rates, the IK, the law, the states' update over the
period fixed at generation), with every packed input sliced by the step's own
layouts. Its outputs:

- ``pinv`` allocation (thesis 4.3): ``u_T`` [N], ``u_J`` [N m], ``state_next``.
- ``qp`` allocation (spec §9): ``u_T_pinv`` (the least-norm thrusts, which
  the lexicographic QP returns when they lie within the limits), ``tau_J``
  (the joints' part of the commanded force), ``B_J`` (n x m), the QP's
  ``H`` (m x m) and ``f`` (m) of
  :func:`~usm_dyn.controllers.loop.allocation.qp_data`, and ``state_next``:
  the C wrapper (:mod:`usm_dyn.codegen.embedded`) solves the QP with DAQP's C
  library, as the Python allocation solves it with DAQP's Python binding.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from usm_dyn.codegen.generators.closed_loop import SymbolicTerms
from usm_dyn.codegen.generators.symbolic import CASADI, SymbolicModel, SymbolicUsm
from usm_dyn.controllers.loop.allocation import allocate_full_rank, qp_data
from usm_dyn.controllers.loop.step import ControllerStep, PackedEntry
from usm_dyn.controllers.loop.wiring import controller_update
from usm_dyn.errors import CodegenError


def slices(layout: tuple[PackedEntry, ...], vector: ca.SX) -> dict:
    """The entries of a packed symbol by name, reshaped column-major (casadi's own order)."""
    return {e.name: ca.reshape(vector[e.offset : e.offset + e.size], e.rows, e.cols) for e in layout}


class _StepTerms(SymbolicTerms):
    """The symbolic terms of the step: the controller's model alone; the
    allocation keeps ``B`` and ``tau`` for the QP's data."""

    def allocate(self, B, tau):
        self.B, self.tau = B, tau
        return super().allocate(B, tau)


def step_symbols(step: ControllerStep) -> tuple[dict, dict, dict]:
    """``(inputs, measurement, named)``: the step's packed inputs as symbols (``measurement``,
    ``reference``, ``state``, ``params``), the measurement's entries by name, and the
    reference's and the parameters' entries by name, sliced by the step's own layouts."""
    size = ControllerStep.size_of
    inputs = {
        "measurement": ca.SX.sym("measurement", size(step.measurement_layout)),
        "reference": ca.SX.sym("reference", size(step.reference_layout)),
        "state": ca.SX.sym("state", size(step.state_layout)),
        "params": ca.SX.sym("params", size(step.parameter_layout)),
    }
    meas = slices(step.measurement_layout, inputs["measurement"])
    named = {**slices(step.reference_layout, inputs["reference"]), **slices(step.parameter_layout, inputs["params"])}
    return inputs, meas, named


def step_update(step: ControllerStep, inputs: dict, meas: dict, named: dict, terms=SymbolicTerms):
    """``(E, sample, state_next, signals)``: :func:`~usm_dyn.controllers.loop.wiring.controller_update`
    of ``step`` on its symbols (:func:`step_symbols`), the controller's model its terms ``E`` (a
    ``terms`` class)."""
    loop = step.loop
    controller = loop.controller
    sym = SymbolicUsm(controller.usm)
    i = named
    model = SymbolicModel(sym, i["theta_model"], i["current_model"], i["pi_model"])
    E = terms(sym, controller.usm.layout, model, model, i)
    law_p = {k: i[k] for k in controller.parameters}
    sample, state_next, signals = controller_update(
        E,
        controller,
        loop.outer,
        loop.layout,
        meas["x"],
        meas.get("h_m"),
        inputs["state"],
        i,
        i,
        law_p,
        1.0 / step.rate,
    )
    return E, sample, state_next, signals


def step_core_function(step: ControllerStep, name: str) -> ca.Function:
    """``name(measurement, reference, state, params)`` of ``step`` (see the module docstring)."""
    inputs, meas, i = step_symbols(step)
    E, sample, state_next, _ = step_update(step, inputs, meas, i, _StepTerms)
    if step.qp:
        u_T, _, _ = allocate_full_rank(E.B, E.tau, CASADI)
        H, f = qp_data(E.B[:6, :], E.tau[:6], i["q_s"], ca.SX.eye(E.B.shape[1]))
        outputs = {"u_T_pinv": u_T, "tau_J": E.tau[6:], "B_J": E.B[6:, :], "H": H, "f": f, "state_next": state_next}
    else:
        u_T, u_J = sample.command
        outputs = {"u_T": u_T, "u_J": u_J, "state_next": state_next}
    return densified_function(name, inputs, outputs)


def densified_function(name: str, inputs: dict, outputs: dict) -> ca.Function:
    """``name(*inputs) -> outputs`` by name, every output dense (the C writes each entry), with
    casadi's common subexpressions merged."""
    return ca.Function(
        name,
        list(inputs.values()),
        [ca.densify(ca.SX(v)) for v in outputs.values()],
        list(inputs),
        list(outputs),
        {"cse": True},
    )


def _affine(f, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(A, b)`` with ``f(e) = A e + b`` for an affine ``f`` of ``n`` numbers (checked at a second point)."""
    b = np.asarray(f(np.zeros(n)), dtype=float)
    A = np.column_stack([np.asarray(f(e), dtype=float) - b for e in np.eye(n)])
    probe = np.linspace(-0.7, 0.9, n)
    if not np.allclose(f(probe), A @ probe + b, rtol=1e-12, atol=1e-12):
        raise CodegenError("the outer loop's initial state is not affine in the end-effector pose")
    return A, b


def initial_state_function(step: ControllerStep, name: str) -> ca.Function:
    """``name(measurement) -> state``: the controller's states at the start, from the first
    measurement, as :meth:`ControllerStep.initial_state <usm_dyn.controllers.loop.step.ControllerStep.initial_state>`
    (:meth:`ClosedLoop.initial_state <usm_dyn.controllers.loop.closed_loop.ClosedLoop.initial_state>`) makes them:
    the filter at rest at the end-effector's pose, the desired configuration the measured one,
    the law's initial estimates, and the outer loop bumpless at the pose. The estimates and the
    outer loop's map come from the gains the step is generated with."""
    loop = step.loop
    controller = loop.controller
    sym = SymbolicUsm(controller.usm)
    meas = ca.SX.sym("measurement", ControllerStep.size_of(step.measurement_layout))
    x = slices(step.measurement_layout, meas)["x"]
    x = ca.vertcat(x[:3], x[3:7] / ca.norm_2(x[3:7]), x[7:])
    eta_ee = SymbolicModel(sym, ca.SX.zeros(4), ca.SX.zeros(3)).ee_pose(x)
    parts = [eta_ee, ca.SX.zeros(6), x[: sym.nq], ca.SX(ca.DM(controller.initial_state()))]
    if loop.outer is not None:
        A, b = _affine(loop.outer.initial_state, 6)
        parts.append(ca.SX(ca.DM(A)) @ eta_ee + ca.SX(ca.DM(b)))
    return ca.Function(name, [meas], [ca.densify(ca.vertcat(*parts))], ["measurement"], ["state"], {"cse": True})
