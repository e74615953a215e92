"""The simulated robot of software in the loop, as casadi Functions: the closed loop's own plant side on symbols.

For a :class:`~usm_dyn.controllers.loop.step.ControllerStep` (a motion loop
with sampled control), two functions complete the generated controller step
into a closed loop that runs in C (:mod:`usm_dyn.codegen.sil`):

- ``<name>_plant(xa, u_T_cmd, u_J_cmd, plant_params) -> (xa_dot, u_T, u_J)``:
  the plant's state ``x`` and the lagged actuators' states (``xa = [x,
  actuators]``) and their rates under a held command: the actuators of spec
  §9 (dead band, limits, lags; :class:`~usm_dyn.plant.actuators.Actuators`,
  written against ``ops``) and thesis (2.48), through
  :func:`~usm_dyn.controllers.loop.wiring.plant_side`, the Python loop's
  own. ``u_T``, ``u_J``: what the robot receives [N, N m].
  ``plant_params``: the plant's ``theta`` (4) and ``current`` [m/s] (3), then
  the actuators' :meth:`~usm_dyn.plant.actuators.Actuators.parameters`, packed
  (:attr:`SilLayout.plant_layout`).
- ``<name>_signals(x_row, measurement, reference, state, params, plant_params)``:
  what a run records at an output time: the signals of the controller's
  sample (:func:`~usm_dyn.controllers.loop.wiring.controller_update`'s, from
  the sample's ``measurement`` and ``state``), the extras of the row's own
  plant state ``x_row`` (:func:`~usm_dyn.controllers.loop.wiring.recorded_extras`),
  and ``B`` (nv x m) at the sample's state, for the allocation's records.

The plant's masses, inertias and geometry are constants of the generated
code (the plant's variant); its drag, current and actuator limits are inputs.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from usm_dyn.codegen.generators.closed_loop import SymbolicTerms
from usm_dyn.codegen.generators.controller_step import densified_function, slices, step_symbols
from usm_dyn.codegen.generators.symbolic import CASADI, SymbolicModel, SymbolicUsm
from usm_dyn.controllers.loop.step import ControllerStep, PackedEntry, pack, pack_layout
from usm_dyn.controllers.loop.wiring import LoopParts, controller_update, plant_side, recorded_extras
from usm_dyn.errors import CodegenError


@dataclass(frozen=True, eq=False)
class SilLayout:
    """The sizes and packed inputs of a step's simulated robot.

    Args:
        step: The controller step (a motion loop: no contact, no outer loop).
    """

    step: ControllerStep

    def __post_init__(self) -> None:
        loop = self.step.loop
        if loop.contact is not None or loop.outer is not None:
            raise CodegenError(
                "software in the loop simulates free motion (thesis-motion): a loop with a contact or an "
                "outer loop is not generated for it"
            )

    @property
    def n_x(self) -> int:
        return self.step.loop.plant.layout.size

    @property
    def n_actuators(self) -> int:
        return self.step.loop.actuators.n_states

    @property
    def n_xa(self) -> int:
        """``[x, actuators]``."""
        return self.n_x + self.n_actuators

    @cached_property
    def plant_parameters(self) -> dict:
        """The plant's inputs by name: ``theta``, ``current`` [m/s], the actuators' parameters."""
        loop = self.step.loop
        return {"theta": loop.plant.theta, "current": loop.plant.current, **loop.actuators.parameters()}

    @cached_property
    def plant_layout(self) -> tuple[PackedEntry, ...]:
        return pack_layout(self.plant_parameters)

    def packed_plant_parameters(self) -> np.ndarray:
        return pack(self.plant_layout, self.plant_parameters)


def plant_function(sil: SilLayout, name: str) -> ca.Function:
    """``name(xa, u_T_cmd, u_J_cmd, plant_params) -> (xa_dot, u_T, u_J)`` (the module docstring)."""
    loop = sil.step.loop
    sym = SymbolicUsm(loop.plant)
    m, n = loop.plant.n_thrusters, loop.plant.n_joints
    inputs = {
        "xa": ca.SX.sym("xa", sil.n_xa),
        "u_T_cmd": ca.SX.sym("u_T_cmd", m),
        "u_J_cmd": ca.SX.sym("u_J_cmd", n),
        "plant_params": ca.SX.sym("plant_params", ControllerStep.size_of(sil.plant_layout)),
    }
    p = slices(sil.plant_layout, inputs["plant_params"])
    plant = SymbolicModel(sym, p["theta"], p["current"])
    i = {"theta": p["theta"], "current": p["current"], "gamma": loop.quaternion_gain}
    i.update({k: p[k] for k in loop.actuators.parameters()})
    E = SymbolicTerms(sym, loop.plant.layout, plant, plant, i, loop.actuators)
    xa = inputs["xa"]
    x_raw = xa[: sil.n_x]
    parts = LoopParts(x_raw, None, None, None, CASADI.empty(), CASADI.empty(), xa[sil.n_x :])
    signals: dict = {}
    x = E.normalised(x_raw)
    command = (inputs["u_T_cmd"], inputs["u_J_cmd"])
    x_dot, _, _, act_dot, _ = plant_side(E, None, None, parts, x_raw, x, command, None, {}, {}, signals)
    return densified_function(
        name, inputs, {"xa_dot": ca.vertcat(x_dot, act_dot), "u_T": signals["u_T"], "u_J": signals["u_J"]}
    )


def signals_function(sil: SilLayout, name: str) -> ca.Function:
    """``name(x_row, measurement, reference, state, params, plant_params) -> signals`` (the module docstring)."""
    step = sil.step
    loop = step.loop
    controller = loop.controller
    step_inputs, meas, i = step_symbols(step)
    inputs = {
        "x_row": ca.SX.sym("x_row", sil.n_x),
        **step_inputs,
        "plant_params": ca.SX.sym("plant_params", ControllerStep.size_of(sil.plant_layout)),
    }
    p_plant = slices(sil.plant_layout, inputs["plant_params"])
    sym_model = SymbolicUsm(controller.usm)
    model = SymbolicModel(sym_model, i["theta_model"], i["current_model"], i["pi_model"])
    E = SymbolicTerms(sym_model, controller.usm.layout, model, model, i)
    law_p = {k: i[k] for k in controller.parameters}
    _, _, signals = controller_update(
        E, controller, None, loop.layout, meas["x"], None, inputs["state"], i, i, law_p, 1.0 / step.rate
    )
    sym_plant = SymbolicUsm(loop.plant)
    plant = SymbolicModel(sym_plant, p_plant["theta"], p_plant["current"])
    x_row = inputs["x_row"]
    x_row = ca.vertcat(x_row[:3], x_row[3:7] / ca.norm_2(x_row[3:7]), x_row[7:])
    x_sample = ca.vertcat(meas["x"][:3], meas["x"][3:7] / ca.norm_2(meas["x"][3:7]), meas["x"][7:])
    outputs = {**signals, **recorded_extras(controller, plant, x_row, signals), "B": sym_plant.thrust_matrix(x_sample)}
    return densified_function(name, inputs, outputs)
