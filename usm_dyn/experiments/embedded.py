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


def recorded_measurements(step: ControllerStep, t_start: float, samples: int, backend: str = "compiled"):
    """What the step would measure on thesis-motion's continuous AIDC run (spec §5, ideal
    actuators), at its samples from ``t_start`` [s]: ``(t, measurements, references)``.

    A recorded run drives the step open loop (each step then propagates its own
    states), whatever its gains would do in closed loop at its rate.
    """
    from usm_dyn.experiments.thesis_motion import thesis_motion

    if step.loop.outer is not None:
        raise ParameterError("recorded_measurements: thesis-motion records no wrench; give a motion controller's step")
    period = 1.0 / step.rate
    t_final = t_start + samples * period
    result = thesis_motion("aidc", t_final=t_final, dt_out=period, backend=backend)
    first = int(round(t_start / period))
    t = result.t[first : first + samples]
    return t, result.x[first : first + samples], np.stack([step.reference(ti) for ti in t])


def write_example_data(step: ControllerStep, t: np.ndarray, measurements, references, path):
    """``example_data.h`` of the bare-metal example (``codegen/example/baremetal``): the
    parameters and every sample's measurement and reference, as static const arrays of the
    step's precision (the example makes its initial states in C, from the first measurement)."""
    from usm_dyn.codegen.embedded import c_array, step_name
    from usm_dyn.storage import write_text_atomic

    real = "float" if path_precision(path) == "float" else "double"
    name = step_name(step)
    P = name.upper()
    generic = [
        f"#define STEP {name}",
        f"#define STEP_INITIAL_STATE {name}_initial_state",
        f"#define STEP_REAL {name}_real",
    ]
    generic += [f"#define STEP_{k} {P}_{k}" for k in ("RATE_HZ", "N_MEASUREMENT", "N_REFERENCE", "N_STATE")]
    generic += [f"#define STEP_{k} {P}_{k}" for k in ("N_U_T", "N_U_J", "WORK")]
    lines = [
        "/* example_data.h: GENERATED by usm-dyn (usm_dyn.experiments.embedded) - DO NOT EDIT.",
        f" * {len(t)} samples of thesis-motion's AIDC run from t = {t[0]:g} s at {step.rate:g} Hz,",
        " * and the step's generic names for codegen/example/baremetal/main.c. */",
        "#ifndef EXAMPLE_DATA_H",
        "#define EXAMPLE_DATA_H",
        "#include <math.h>",
        f'#include "{name}.h"',
        *generic,
        f"#define EXAMPLE_SAMPLES {len(t)}",
        c_array("example_params", step.packed_parameters(), real),
        c_array("example_measurements", measurements, real),
        c_array("example_references", references, real),
        "#endif",
    ]
    write_text_atomic(path, "\n".join(lines) + "\n")


def path_precision(path) -> str:
    """The precision of the step written beside ``path`` (its folder's manifest)."""
    import json
    from pathlib import Path

    return json.loads((Path(path).parent / "manifest.json").read_text())["precision"]


def main(argv=None) -> int:
    """``python -m usm_dyn.experiments.embedded --out DIR [--controller aidc] [--rate 100] [--allocation qp]
    [--precision double] [--samples 200] [--t-start 9] [--no-stack]``: a step, and beside it the
    bare-metal example's data."""
    import argparse

    from usm_dyn.codegen.embedded import PRECISIONS, write_controller

    parser = argparse.ArgumentParser(prog="python -m usm_dyn.experiments.embedded", description=main.__doc__)
    parser.add_argument("--out", required=True)
    parser.add_argument("--controller", default="aidc")
    parser.add_argument("--rate", type=float, default=100.0)
    parser.add_argument("--allocation", default="qp")
    parser.add_argument("--precision", choices=PRECISIONS, default="double")
    parser.add_argument("--samples", type=int, default=200)
    parser.add_argument("--t-start", type=float, default=9.0)
    parser.add_argument("--no-stack", action="store_true", help="do not measure the stack (a test's quick build)")
    args = parser.parse_args(argv)
    step, _ = controller_step(args.controller, None, rate=args.rate, allocation=args.allocation)
    manifest = write_controller(step, args.out, args.precision, measure=not args.no_stack)
    t, y, r = recorded_measurements(step, args.t_start, args.samples)
    write_example_data(step, t, y, r, f"{args.out}/example_data.h")
    print(f"wrote {args.out}: {manifest['step']} and example_data.h ({len(t)} samples from t = {t[0]:g} s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
