"""The controllers by name: the motion controllers of thesis ch. 4 (``Controller.name``),
the outer loops of ch. 5 and the contacts they act on (by the keys of the
generated loops' names, :func:`usm_dyn.codegen.generators.closed_loop.loop_name`)."""

from __future__ import annotations

from usm_dyn.controllers.interaction.force import PositionForceControl, RateForceControl, WrenchProfile
from usm_dyn.controllers.interaction.impedance import ImpedanceControl
from usm_dyn.controllers.motion.aidc import AIDC
from usm_dyn.controllers.motion.aidc_full import AIDCFull
from usm_dyn.controllers.motion.inverse_dynamics import InverseDynamics
from usm_dyn.controllers.motion.nrac import NRAC
from usm_dyn.controllers.motion.sta import STA
from usm_dyn.plant.contact import Contact, thesis_valve_contact

#: ``{"id": InverseDynamics, "aidc": AIDC, "sta": STA, "nrac": NRAC, "aidc-full": AIDCFull}``.
MOTION_CONTROLLERS = {c.name: c for c in (InverseDynamics, AIDC, STA, NRAC, AIDCFull)}


def _force_law(cls):
    def make():
        # The desired wrench is a time-dependent input of the generated loop: any profile gives its shape.
        return cls(WrenchProfile((0.0, 0.0, 0.0, 1.0, 0.0, 0.0), 0.0, 1.0, 1.0, 1.0))

    return make


#: Outer loops by ``OuterLoop.key``, each made with its default (spec §6) gains.
OUTER_LOOPS = {
    "ic": ImpedanceControl,
    "fc_rate": _force_law(RateForceControl),
    "fc_position": _force_law(PositionForceControl),
}

#: Contacts by ``Contact.key``: spec §6's valve and wall, and free motion.
CONTACTS = {"valve_wall": thesis_valve_contact, "": lambda: Contact([])}
