"""Named simulation scenarios (spec §5-6), runnable from ``usm simulate NAME``.

Each :class:`Scenario` builds its plant and initial state; controllers and
references are added by the scenarios that use them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import pinocchio as pin

from usm_dyn.errors import VariantError
from usm_dyn.plant.model import UsmModel
from usm_dyn.plant.poses import state_with_ee_at, thesis_initial_joints


@dataclass(frozen=True)
class Scenario:
    """A named run.

    Attributes:
        name: Command-line name.
        summary: One line for ``usm scenarios``.
        variant: Robot variant.
        t_final: Default duration [s].
        initial_state: ``initial_state(usm) -> x0``.
        controllers: Controller names the scenario accepts (empty: passive).
        default_controller: The one run when none is named.
    """

    name: str
    summary: str
    variant: str
    t_final: float
    initial_state: Callable[[UsmModel], np.ndarray]
    controllers: tuple[str, ...] = ()
    default_controller: str | None = None


def _passive_initial_state(usm: UsmModel) -> np.ndarray:
    # The thesis-motion shape, released with the base rolled by 0.5 rad about
    # its own axis and a 0.3 m/s surge: the restoring moment (centre of
    # gravity r/2 below the centre of buoyancy) swings the body back and drag
    # damps the swing and the glide.
    x = state_with_ee_at(usm, thesis_initial_joints(usm))
    L = usm.layout
    roll = pin.Quaternion(pin.AngleAxis(0.5, np.array([1.0, 0.0, 0.0])))
    w, v = x[L.p][0], x[L.p][1:]
    base = pin.Quaternion(w, *v) * roll
    x[L.p] = [base.w, base.x, base.y, base.z]
    x[L.nq] = 0.3  # surge u, the first entry of zeta
    return x


def _thesis_initial_state(usm: UsmModel) -> np.ndarray:
    return state_with_ee_at(usm, thesis_initial_joints(usm))


SCENARIOS: dict[str, Scenario] = {
    "passive": Scenario(
        name="passive",
        summary="thesis robot released rolled by 0.5 rad with 0.3 m/s surge, no inputs: restoring swing and drag decay",
        variant="thesis",
        t_final=10.0,
        initial_state=_passive_initial_state,
    ),
    "thesis-motion": Scenario(
        name="thesis-motion",
        summary="spec 5 / thesis 4.5: end-effector step to [2, 0, 3, 0, 0, -0.5] at t = 10 s, 100 s",
        variant="thesis",
        t_final=100.0,
        initial_state=_thesis_initial_state,
        controllers=("id", "aidc", "sta", "nrac", "aidc-full"),
        default_controller="aidc",
    ),
    "thesis-valve": Scenario(
        name="thesis-valve",
        summary="spec 6 / thesis 5.5: gripper variant turns a valve by pi/4 against a wall "
        "(AIDC alone, IC or FC), 100 s",
        variant="gripper",
        t_final=100.0,
        initial_state=_thesis_initial_state,
        controllers=("aidc", "ic", "fc"),
        default_controller="ic",
    ),
}


def get_scenario(name: str) -> Scenario:
    """The scenario called ``name``, or a :class:`VariantError` listing them."""
    try:
        return SCENARIOS[name]
    except KeyError:
        raise VariantError(f"unknown scenario {name!r}; expected one of {sorted(SCENARIOS)}") from None
