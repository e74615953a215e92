"""How the commands reach the robot, one set of options for every scenario (spec §9).

:class:`Actuation` names the actuator set (``ideal``, the thesis's and the
default, or ``t200``), the allocation method (``pinv`` or ``qp``) and the
sampled control (``control_rate`` in Hz, ``delay_samples``); the scenarios
(:func:`~usm_dyn.experiments.thesis_motion.thesis_motion`,
:func:`~usm_dyn.experiments.thesis_valve.thesis_valve`) and the command line
(``--actuators``, ``--allocation``, ``--control-rate``, ``--delay-samples``)
pass it to :class:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop`, which validates the values.

Sampled control: at each sample ``k / control_rate`` the controller and the
allocation run once; their command is held (zero-order) until the next
sample, ``delay_samples`` samples late (the actuators receive nothing
before the first delayed command). The controller's own states (the
reference filter, the desired configuration, the adaptive estimates and
integrators, the outer loop) advance between samples with their derivatives
held from the sample: forward Euler at the control rate, the discretisation
an embedded controller runs. The plant, the contact, the sensor and the
actuators stay continuous, and the integration restarts at every sample, so
no solver step crosses a jump.
"""

from __future__ import annotations

from dataclasses import dataclass

from usm_dyn.controllers.gain_sets import LoopTiming
from usm_dyn.controllers.loop.allocation import ThrustAllocation
from usm_dyn.plant.actuators import Actuators


@dataclass(frozen=True)
class Actuation:
    """Attributes:
    actuators: Actuator set of ``urdf/usm_params.toml`` (spec §9): ``ideal`` or ``t200``.
    allocation: ``pinv`` (thesis 4.3) or ``qp`` (spec §9, DAQP).
    control_rate: Controller sample rate [Hz]; None: continuous control (the default).
    delay_samples: Samples of computational delay (needs a ``control_rate``).
    """

    actuators: str = "ideal"
    allocation: str = "pinv"
    control_rate: float | None = None
    delay_samples: int = 0

    def timing(self, plant) -> LoopTiming:
        """What the loop's gains must survive on ``plant`` (:class:`~usm_dyn.controllers.gain_sets.LoopTiming`)."""
        return LoopTiming.of(Actuators.of(plant, self.actuators), self.control_rate, self.delay_samples)

    def loop_options(self, plant) -> dict:
        """The :class:`~usm_dyn.controllers.loop.closed_loop.ClosedLoop` arguments for ``plant``."""
        return {
            "actuators": Actuators.of(plant, self.actuators),
            "allocation": ThrustAllocation(method=self.allocation),
            "control_rate": self.control_rate,
            "delay_samples": self.delay_samples,
        }
