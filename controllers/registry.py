"""The motion controllers of thesis ch. 4, by command-line name (``Controller.name``)."""

from __future__ import annotations

from usm_dyn.controllers.aidc import AIDC
from usm_dyn.controllers.inverse_dynamics import InverseDynamics
from usm_dyn.controllers.nrac import NRAC
from usm_dyn.controllers.sta import STA

#: ``{"id": InverseDynamics, "aidc": AIDC, "sta": STA, "nrac": NRAC}``.
MOTION_CONTROLLERS = {c.name: c for c in (InverseDynamics, AIDC, STA, NRAC)}
