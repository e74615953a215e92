"""Every controller by its command-line name: the one declaration the rest reads.

The scenarios' lists of controllers, the solver defaults (each class's
``solver``), the generated loops (``codegen`` builds one for each class with
``generated = True``), the reports and the command line's help all come from
:data:`MOTION` and :data:`OUTER` below.

**Adding a controller** is one file and one line: write its module (a
:class:`~usm_dyn.controllers.base.Controller` subclass with ``name``,
``label``, ``generated``, ``solver``, a frozen gains dataclass,
``with_thesis_gains`` and its :meth:`~usm_dyn.controllers.base.Controller.law`
against :mod:`usm_dyn.ops`), then add the class to :data:`MOTION` (a motion
law) or :data:`OUTER` (an outer loop of thesis ch. 5, with its
``with_default_gains``).
"""

from __future__ import annotations

from usm_dyn.controllers.base import Controller
from usm_dyn.controllers.interaction.force import PositionForceControl, RateForceControl
from usm_dyn.controllers.interaction.impedance import ImpedanceControl
from usm_dyn.controllers.interaction.outer_loop import OuterLoop
from usm_dyn.controllers.motion.aidc import AIDC
from usm_dyn.controllers.motion.aidc_full import AIDCFull
from usm_dyn.controllers.motion.inverse_dynamics import InverseDynamics
from usm_dyn.controllers.motion.nrac import NRAC
from usm_dyn.controllers.motion.sta import STA
from usm_dyn.errors import VariantError
from usm_dyn.plant.contact import Contact, thesis_valve_contact
from usm_dyn.plant.grasp import Grasp

#: The motion controllers of thesis ch. 4 (and spec §10's complete AIDC), in the order the docs list them.
MOTION: tuple[type[Controller], ...] = (InverseDynamics, AIDC, STA, NRAC, AIDCFull)

#: The outer loops of thesis ch. 5, every form of each (force control has two laws).
OUTER: tuple[type[OuterLoop], ...] = (ImpedanceControl, RateForceControl, PositionForceControl)

#: ``{"id": InverseDynamics, "aidc": AIDC, "sta": STA, "nrac": NRAC, "aidc-full": AIDCFull}``.
MOTION_CONTROLLERS: dict[str, type[Controller]] = {c.name: c for c in MOTION}

#: Outer-loop factories with their default (spec §6) gains, by the generated loops' key
#: (``ic``, ``fc_rate``, ``fc_position``).
OUTER_LOOPS = {c.key: c.with_default_gains for c in OUTER}

#: The outer loops' command-line names (``ic``, ``fc``), each once.
OUTER_NAMES: tuple[str, ...] = tuple(dict.fromkeys(c.name for c in OUTER))

#: Contacts by ``Contact.key``: spec §6's valve and wall, spec §12's realistic grasp, and free motion.
CONTACTS = {"valve_wall": thesis_valve_contact, "grasp": lambda: Contact([Grasp()]), "": lambda: Contact([])}

#: The generated motion loops by name (``aidc_loop``), each with its controller's name.
GENERATED_LOOPS: dict[str, str] = {c.loop: c.name for c in MOTION if c.generated}


def motion_controller(name: str) -> type[Controller]:
    """The motion controller called ``name``, or a :class:`~usm_dyn.errors.VariantError` listing them."""
    try:
        return MOTION_CONTROLLERS[name]
    except (KeyError, TypeError):
        raise VariantError(f"unknown controller {name!r}; expected one of {list(MOTION_CONTROLLERS)}") from None
