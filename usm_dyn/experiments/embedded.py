"""The closed loops whose controllers ``usm codegen --controller`` generates as embedded C steps.

A motion controller alone is thesis-motion's controller (spec §5: the
``thesis`` variant, the thesis's gains, reference filter and IK); inside an
outer loop (``ic``, ``fc``) it is thesis-valve's (spec §6: the ``gripper``
variant, its IK weights and filter, the outer loop's default gains; AIDC with
spec §6's projection box), with the motion controller's thesis gains. The
sample rate, the allocation and the actuators' limits (which the QP reads)
are the step's own (:class:`~usm_dyn.controllers.loop.step.ControllerStep`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from usm_dyn.controllers.loop.actuation import Actuation
from usm_dyn.controllers.loop.closed_loop import ClosedLoop
from usm_dyn.controllers.loop.step import ControllerStep
from usm_dyn.controllers.registry import OUTER_NAMES, motion_controller
from usm_dyn.errors import ParameterError


def controller_loop(
    controller: str = "aidc",
    outer: str | None = None,
    *,
    rate: float = 100.0,
    allocation: str = "pinv",
    actuators: str | None = None,
) -> tuple[ClosedLoop, np.ndarray]:
    """The closed loop of a generated controller step and its initial plant state.

    Args:
        controller: A motion controller (:data:`~usm_dyn.controllers.registry.MOTION_CONTROLLERS`).
        outer: ``ic``, ``fc`` or None (the motion controller alone).
        rate: Sample rate [Hz].
        allocation: ``pinv`` or ``qp``.
        actuators: The actuator set whose limits the QP reads (default ``t200``
            with ``qp``, else ``ideal``).
    """
    from usm_dyn.experiments.thesis_motion import THESIS_STEP_TIME, THESIS_TARGET
    from usm_dyn.experiments.thesis_valve import valve_loop

    cls = motion_controller(controller)
    if outer is not None and outer not in OUTER_NAMES:
        raise ParameterError(f"outer loop: expected one of {list(OUTER_NAMES)} or none, got {outer!r}")
    if actuators is None:
        actuators = "t200" if allocation == "qp" else "ideal"
    actuation = Actuation(actuators=actuators, allocation=allocation, control_rate=rate)
    if outer is None:
        from usm_dyn.api import load
        from usm_dyn.controllers.loop.reference import StepReference
        from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints

        plant = load("thesis")
        loop = ClosedLoop(
            plant,
            cls.with_thesis_gains(plant),
            StepReference(THESIS_TARGET, THESIS_STEP_TIME),
            **actuation.loop_options(plant),
        )
        return loop, state_with_ee_at(plant, thesis_initial_joints(plant))
    loop, x0 = valve_loop(outer, actuation=actuation)
    if cls.name != loop.controller.name:
        loop = dataclasses.replace(loop, controller=cls.with_thesis_gains(loop.controller.usm))
    return loop, x0


def controller_step(controller: str = "aidc", outer: str | None = None, **options) -> tuple[ControllerStep, np.ndarray]:
    """The :class:`~usm_dyn.controllers.loop.step.ControllerStep` of :func:`controller_loop`, and the start."""
    loop, x0 = controller_loop(controller, outer, **options)
    return ControllerStep(loop), x0
