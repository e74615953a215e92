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

from functools import partial

from usm_dyn.controllers.base import Controller
from usm_dyn.controllers.interaction.force import PositionForceControl, RateForceControl
from usm_dyn.controllers.interaction.impedance import ImpedanceControl
from usm_dyn.controllers.interaction.outer_loop import OuterLoop
from usm_dyn.controllers.motion.aidc import AIDC
from usm_dyn.controllers.motion.aidc_full import AIDCFull
from usm_dyn.controllers.motion.inverse_dynamics import InverseDynamics
from usm_dyn.controllers.motion.nrac import NRAC
from usm_dyn.controllers.motion.sta import STA
from usm_dyn.controllers.predictive.nmpc import NMPC
from usm_dyn.errors import VariantError
from usm_dyn.plant.contact import Contact, thesis_valve_contact
from usm_dyn.plant.grasp import Grasp

#: The motion controllers of thesis ch. 4, spec §10's complete AIDC and the NMPC on the whole model
#: (thesis 6.2), in the order the docs list them.
MOTION: tuple[type[Controller], ...] = (InverseDynamics, AIDC, STA, NRAC, AIDCFull, NMPC)

#: The outer loops of thesis ch. 5, every form of each (force control has two laws).
OUTER: tuple[type[OuterLoop], ...] = (ImpedanceControl, RateForceControl, PositionForceControl)

#: ``{"id": InverseDynamics, "aidc": AIDC, "sta": STA, "nrac": NRAC, "aidc-full": AIDCFull, "nmpc": NMPC}``.
MOTION_CONTROLLERS: dict[str, type[Controller]] = {c.name: c for c in MOTION}

#: Outer-loop factories with their default (spec §6) gains, by the generated loops' key:
#: ``ic``, ``fc_rate``, ``fc_position``, and each with spec §12's supervisor
#: (:mod:`~usm_dyn.controllers.interaction.supervisor`): ``ic_supervised``, ...
OUTER_LOOPS = {
    loop.key: partial(c.with_default_gains, supervised)
    for c in OUTER
    for supervised in (False, True)
    for loop in (c.with_default_gains(supervised),)
}

#: The contact a supervised outer loop runs on: its supervisor models spec §12's grasp.
SUPERVISED_CONTACT = "grasp"

#: The outer loops' command-line names (``ic``, ``fc``), each once.
OUTER_NAMES: tuple[str, ...] = tuple(dict.fromkeys(c.name for c in OUTER))

#: Contacts by ``Contact.key``: spec §6's valve and wall, spec §12's realistic grasp, and free motion.
CONTACTS = {"valve_wall": thesis_valve_contact, "grasp": lambda: Contact([Grasp()]), "": lambda: Contact([])}


def outer_fits_contact(outer_key: str | None, contact_key: str) -> bool:
    """Whether the outer loop ``outer_key`` (None: none) can run on the contact ``contact_key``:
    a supervised one only on :data:`SUPERVISED_CONTACT`."""
    return outer_key is None or OUTER_LOOPS[outer_key]().supervisor is None or contact_key == SUPERVISED_CONTACT


#: The generated motion loops by name (``aidc_loop``), each with its controller's name.
GENERATED_LOOPS: dict[str, str] = {c.loop: c.name for c in MOTION if c.generated}


def motion_controller(name: str) -> type[Controller]:
    """The motion controller called ``name``, or a :class:`~usm_dyn.errors.VariantError` listing them."""
    try:
        return MOTION_CONTROLLERS[name]
    except (KeyError, TypeError):
        raise VariantError(f"unknown controller {name!r}; expected one of {list(MOTION_CONTROLLERS)}") from None
