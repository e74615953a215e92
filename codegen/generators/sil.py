"""The simulated robot of software in the loop, as casadi Functions: the closed loop's own plant side on symbols.

For a :class:`~usm_dyn.controllers.loop.step.ControllerStep` with sampled
control, two functions complete the generated controller step into a closed
loop that runs in C (:mod:`usm_dyn.codegen.sil`):

- ``<name>_plant(xa, u_T_cmd, u_J_cmd, plant_params) -> (xa_dot, u_T, u_J)``:
  the robot's own states ``xa = [x, h_m, actuators, contact]`` (the loop's
  state without the controller's: the plant's state ``x``, with a contact the
  sensor's filtered wrench and the contact's own states, and the lagged
  actuators' states) and their rates under a held command: the actuators of
  spec §9 (dead band, limits, lags; :class:`~usm_dyn.plant.actuators.Actuators`,
  written against ``ops``), thesis (2.48) and, with a contact, its wrench and
  the sensor's filter, through :func:`~usm_dyn.controllers.loop.wiring.plant_side`,
  the Python loop's own. ``u_T``, ``u_J``: what the robot receives [N, N m].
  ``plant_params``: the plant's ``theta`` (4) and ``current`` [m/s] (3), the
  actuators' :meth:`~usm_dyn.plant.actuators.Actuators.parameters`, with a contact
  its parameters, its time inputs (constant over a run here) and the sensor's
  ``tau_s`` [s], packed (:attr:`SilLayout.plant_layout`). The controller
  measures ``xa``'s first :attr:`SilLayout.n_meas` entries, ``[x, h_m]``.
- ``<name>_signals(xa_row, applied, measurement, reference, state, params, plant_params)``:
  what a run records at an output time: the signals of the controller's
  sample (:func:`~usm_dyn.controllers.loop.wiring.controller_update`'s, from
  the sample's ``measurement`` and ``state``), the plant side's at the row's
  own state ``xa_row`` under the command ``applied`` there (the contact's wrench,
  the sensor's output), the extras of the row's plant state
  (:func:`~usm_dyn.controllers.loop.wiring.recorded_extras`), and ``B`` (nv x m)
  at the sample's state, for the allocation's records.

The plant's masses, inertias and geometry are constants of the generated
code (the plant's variant); its drag, current, actuator limits and contact
numbers are inputs. A contact that switches (spec §12's grasp: its events are
located by scipy's solvers), one whose inputs change during a run (a valve that
sticks), a noisy sensor, a gust or a supervised outer loop have no generated
robot: :func:`~usm_dyn.controllers.loop.compiled.sil_unsupported` says which.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import casadi as ca
import numpy as np

from usm_dyn.codegen.generators.closed_loop import SymbolicTerms
from usm_dyn.codegen.generators.controller_step import densified_function, slices, step_symbols, step_update
from usm_dyn.codegen.generators.symbolic import CASADI, SymbolicModel, SymbolicUsm
from usm_dyn.controllers.loop.compiled import sil_unsupported
from usm_dyn.controllers.loop.step import ControllerStep, PackedEntry, pack, pack_layout
from usm_dyn.controllers.loop.wiring import LoopParts, plant_side, recorded_extras
from usm_dyn.errors import CodegenError


@dataclass(frozen=True, eq=False)
class SilLayout:
    """The sizes and packed inputs of a step's simulated robot.

    Args:
        step: The controller step (its loop one that
            :func:`~usm_dyn.controllers.loop.compiled.sil_unsupported` accepts).
    """

    step: ControllerStep

    def __post_init__(self) -> None:
        why = sil_unsupported(self.step.loop)
        if why is not None:
            raise CodegenError(f"software in the loop has no generated robot for this loop: {why}")

    @property
    def n_x(self) -> int:
        return self.step.loop.plant.layout.size

    @property
    def n_meas(self) -> int:
        """What the controller measures: ``[x, h_m]`` (``h_m`` with a contact only)."""
        return self.n_x + self.step.loop.layout.n_sensor

    @property
    def n_actuators(self) -> int:
        return self.step.loop.actuators.n_states

    @property
    def n_xa(self) -> int:
        """``[x, h_m, actuators, contact]``: the loop's states without the controller's."""
        L = self.step.loop.layout
        return L.size - (L.controller.stop - L.controller.start)

    def robot_state(self, z: np.ndarray) -> np.ndarray:
        """``xa`` of the loop's state ``z``."""
        c = self.step.loop.layout.controller
        return np.concatenate([z[: c.start], z[c.stop :]])

    @cached_property
    def plant_parameters(self) -> dict:
        """The plant's inputs by name: ``theta``, ``current`` [m/s], the actuators' parameters,
        with a contact its parameters, its time inputs and ``tau_s`` [s]."""
        loop = self.step.loop
        out = {"theta": loop.plant.theta, "current": loop.plant.current, **loop.actuators.parameters()}
        if loop.contact is not None:
            out.update(loop.contact.parameters(), **loop.contact.time_inputs(0.0, loop.contact.new_state()))
            out["tau_s"] = np.array(loop.sensor.params.time_constant)
        return out

    @cached_property
    def plant_layout(self) -> tuple[PackedEntry, ...]:
        return pack_layout(self.plant_parameters)

    def packed_plant_parameters(self) -> np.ndarray:
        return pack(self.plant_layout, self.plant_parameters)


def _plant_side(sil: SilLayout, xa, command, p: dict, signals: dict):
    """``xa_dot`` of the robot under ``command`` (:func:`~usm_dyn.controllers.loop.wiring.plant_side`),
    from the packed plant parameters ``p`` by name; ``signals`` gains what the plant side records."""
    loop = sil.step.loop
    L = loop.layout
    sym = SymbolicUsm(loop.plant)
    plant = SymbolicModel(sym, p["theta"], p["current"])
    i = {**p, "gamma": loop.quaternion_gain}
    E = SymbolicTerms(sym, loop.plant.layout, plant, plant, i, loop.actuators)
    x_raw = xa[: sil.n_x]
    h_m = xa[sil.n_x : sil.n_meas]
    act = xa[sil.n_meas : sil.n_meas + sil.n_actuators]
    xs = xa[sil.n_meas + sil.n_actuators :]
    parts = LoopParts(x_raw, None, None, None, CASADI.empty(), h_m, act, xs if L.n_contact else None)
    u = {}
    if loop.contact is not None:
        u = {k: p[k] for k in loop.contact.input_names()}
        u["noise"] = ca.SX.zeros(6)
    x_dot, _, h_m_dot, act_dot, contact_dot = plant_side(
        E, None, loop.contact, parts, x_raw, E.normalised(x_raw), command, None, u, i, signals
    )
    return ca.vertcat(x_dot, h_m_dot, act_dot, contact_dot)


def plant_function(sil: SilLayout, name: str) -> ca.Function:
    """``name(xa, u_T_cmd, u_J_cmd, plant_params) -> (xa_dot, u_T, u_J)`` (the module docstring)."""
    loop = sil.step.loop
    m, n = loop.plant.n_thrusters, loop.plant.n_joints
    inputs = {
        "xa": ca.SX.sym("xa", sil.n_xa),
        "u_T_cmd": ca.SX.sym("u_T_cmd", m),
        "u_J_cmd": ca.SX.sym("u_J_cmd", n),
        "plant_params": ca.SX.sym("plant_params", ControllerStep.size_of(sil.plant_layout)),
    }
    p = slices(sil.plant_layout, inputs["plant_params"])
    signals: dict = {}
    xa_dot = _plant_side(sil, inputs["xa"], (inputs["u_T_cmd"], inputs["u_J_cmd"]), p, signals)
    return densified_function(name, inputs, {"xa_dot": xa_dot, "u_T": signals["u_T"], "u_J": signals["u_J"]})


def signals_function(sil: SilLayout, name: str) -> ca.Function:
    """``name(xa_row, applied, measurement, reference, state, params, plant_params) -> signals``
    (the module docstring)."""
    step = sil.step
    loop = step.loop
    controller = loop.controller
    m, n = loop.plant.n_thrusters, loop.plant.n_joints
    step_inputs, meas, i = step_symbols(step)
    inputs = {
        "xa_row": ca.SX.sym("xa_row", sil.n_xa),
        "applied": ca.SX.sym("applied", m + n),
        **step_inputs,
        "plant_params": ca.SX.sym("plant_params", ControllerStep.size_of(sil.plant_layout)),
    }
    p_plant = slices(sil.plant_layout, inputs["plant_params"])
    _, _, _, signals = step_update(step, inputs, meas, i)
    plant_signals: dict = {}
    applied = inputs["applied"]
    _plant_side(sil, inputs["xa_row"], (applied[:m], applied[m:]), p_plant, plant_signals)
    for k in ("u_T", "u_J"):  # what the robot receives is a record of the run (rec_u)
        plant_signals.pop(k)
    sym_plant = SymbolicUsm(loop.plant)
    plant = SymbolicModel(sym_plant, p_plant["theta"], p_plant["current"])
    x_row = inputs["xa_row"][: sil.n_x]
    x_row = ca.vertcat(x_row[:3], x_row[3:7] / ca.norm_2(x_row[3:7]), x_row[7:])
    x_sample = ca.vertcat(meas["x"][:3], meas["x"][3:7] / ca.norm_2(meas["x"][3:7]), meas["x"][7:])
    outputs = {
        **signals,
        **plant_signals,
        **recorded_extras(controller, plant, x_row, signals),
        "B": sym_plant.thrust_matrix(x_sample),
    }
    return densified_function(name, inputs, outputs)
