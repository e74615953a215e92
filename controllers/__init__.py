"""Control of a USM (thesis ch. 3-5): the motion and interaction laws, the framework around them, the closed loop.

- :mod:`~usm_dyn.controllers.motion`: ID, AIDC, the complete AIDC, STA, NRAC (thesis ch. 4);
- :mod:`~usm_dyn.controllers.interaction`: impedance and force control (thesis ch. 5), and the
  supervisor of a grasp that can be lost (spec §12);
- :mod:`~usm_dyn.controllers.loop`: the reference filter, the IK, the allocation, the closed loop (fig. 3.4);
- :mod:`~usm_dyn.controllers.predictive`: the NMPC on the whole model (thesis 6.2), which plans the
  thrusts and torques within their limits, and the multiple shooting it solves;
- the controller base (:mod:`~usm_dyn.controllers.base`), gain validation,
  the named gain sets and the rule behind ``realistic`` (:mod:`~usm_dyn.controllers.gain_sets`,
  spec §11), the box projection of an adaptation law, and the registry of every
  controller by its command-line name (:mod:`~usm_dyn.controllers.registry`).

The names below are attributes of this package (imported on first use), e.g.
``from usm_dyn.controllers import AIDC, ClosedLoop``.

Layer: controllers may import the core, the plant and simulation; codegen
evaluates their laws on casadi symbols, so they never import codegen.
"""

from __future__ import annotations

import importlib

#: Public name -> the module that defines it.
_EXPORTS = {
    **dict.fromkeys(("Controller", "ControlContext", "ControlOutput"), "base"),
    "ParameterBox": "projection",
    **dict.fromkeys(("GAIN_SETS", "LoopTiming", "crossover_rate", "read_gain_file"), "gain_sets"),
    **dict.fromkeys(("MOTION_CONTROLLERS", "OUTER_LOOPS", "CONTACTS"), "registry"),
    **dict.fromkeys(("InverseDynamics", "InverseDynamicsGains"), "motion.inverse_dynamics"),
    **dict.fromkeys(("AIDC", "AIDCGains", "ValveAdaptation", "DRAG_BOX"), "motion.aidc"),
    **dict.fromkeys(("AIDCFull", "AIDCFullGains"), "motion.aidc_full"),
    **dict.fromkeys(("STA", "STAGains"), "motion.sta"),
    **dict.fromkeys(("NRAC", "NRACGains"), "motion.nrac"),
    **dict.fromkeys(("NMPC", "NMPCGains", "UsmPrediction"), "predictive.nmpc"),
    **dict.fromkeys(("MultipleShooting", "ShootingCost", "ShootingSolution"), "predictive.shooting"),
    **dict.fromkeys(("OuterLoop", "CommandFilterGains"), "interaction.outer_loop"),
    **dict.fromkeys(("ImpedanceControl", "ImpedanceGains"), "interaction.impedance"),
    **dict.fromkeys(("ContactSupervisor", "SupervisorParameters"), "interaction.supervisor"),
    **dict.fromkeys(("RateForceControl", "PositionForceControl", "ForceGains", "WrenchProfile"), "interaction.force"),
    **dict.fromkeys(("ReferenceFilter", "ReferenceFilterGains", "StepReference", "RampReference"), "loop.reference"),
    **dict.fromkeys(("DifferentialIK", "IKOptions"), "loop.kinematics"),
    "ThrustAllocation": "loop.allocation",
    "Actuation": "loop.actuation",
    "ClosedLoop": "loop.closed_loop",
    **dict.fromkeys(("sampled_spectrum", "SampledSpectrum", "eigenvalues_at_rest"), "loop.linearization"),
}


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"usm_dyn.controllers.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'usm_dyn.controllers' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_EXPORTS])


__all__ = sorted(_EXPORTS)
