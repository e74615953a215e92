"""Reference cases for the C harness in ``codegen/example``, computed by the numpy backend.

The generated C is checked against values it did not produce: the drag
regressor of :meth:`usm_dyn.UsmModel.drag_regressor` and one step of the
Python AIDC controller (:class:`usm_dyn.controllers.motion.aidc.AIDC` with the thesis gains)
followed by :class:`usm_dyn.controllers.loop.allocation.ThrustAllocation`, at seeded
random states.

Regenerate with ``python -m usm_dyn.experiments.c_example`` (writes
``codegen/example/reference_thesis.txt``); a test checks the file is current.

File format, one number list per line (``%.17g``)::

    case <function>
    in <name> <count> <values...>      (manifest order, column-major)
    out <name> <count> <values...>
    end
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from usm_dyn.api import load
from usm_dyn.controllers.base import ControlContext
from usm_dyn.controllers.loop.allocation import ThrustAllocation
from usm_dyn.controllers.loop.tracking import tracking_errors
from usm_dyn.controllers.motion.aidc import AIDC, DRAG_BOX, AIDCGains
from usm_dyn.plant.model import UsmModel
from usm_dyn.plant.state import random_state
from usm_dyn.storage import write_text_atomic

DEFAULT_PATH = Path(__file__).resolve().parents[2] / "codegen" / "example" / "reference_thesis.txt"
SEED = 20181


def cases(usm: UsmModel, n: int = 3, seed: int = SEED) -> list[dict]:
    """``n`` cases of ``phi`` and of ``aidc_step``, each ``{function, inputs, outputs}``
    with ``(name, array)`` lists in the generated functions' order."""
    rng = np.random.default_rng(seed)
    # The box of thesis-valve, with estimates on its faces, so the C checks the projection too.
    gains = AIDCGains.thesis(usm.n_joints, projection=DRAG_BOX)
    controller = AIDC(usm, gains)
    allocation = ThrustAllocation()
    out = []
    for _ in range(n):
        x, zeta_r = random_state(usm.layout, rng), rng.normal(size=usm.nv)
        out.append(
            {
                "function": "phi",
                "inputs": [("x", x), ("zeta_r", zeta_r), ("current", np.zeros(3))],
                "outputs": [("phi", usm.drag_regressor(x, zeta_r))],
            }
        )
    for _ in range(n):
        x, x_d = random_state(usm.layout, rng), random_state(usm.layout, rng, speed=0.2)
        x_d[usm.layout.eta1] = x[usm.layout.eta1] + 0.1 * rng.normal(size=3)
        zeta_d_dot, theta_hat = 0.1 * rng.normal(size=usm.nv), rng.uniform(0, 1, 4)
        # two estimates inside the boundary layers past the faces
        theta_hat[rng.integers(4)] = DRAG_BOX.upper[0] + 0.5 * DRAG_BOX.width[0]
        theta_hat[rng.integers(4)] = DRAG_BOX.lower[0] - 0.3 * DRAG_BOX.width[0]
        errors = tracking_errors(usm.layout, x, x_d, zeta_d_dot)
        ctrl = controller.control(ControlContext(0.0, x, x_d, zeta_d_dot, errors), theta_hat)
        a = allocation.allocate(usm.thrust_matrix(x), ctrl.tau)
        u_T, u_J, tau_c = a.u_T, a.u_J, a.tau_c
        out.append(
            {
                "function": "aidc_step",
                "inputs": [
                    ("x", x),
                    ("x_d", x_d),
                    ("zeta_d_dot", zeta_d_dot),
                    ("theta_hat", theta_hat),
                    ("current", np.zeros(3)),
                    *controller.parameters.items(),  # the law's parameters, in the signature's order
                ],
                "outputs": [
                    ("tau_c", tau_c),
                    ("u_T", u_T),
                    ("u_J", u_J),
                    ("theta_hat_dot", ctrl.xc_dot),
                    ("s", ctrl.s),
                    ("zeta_r", ctrl.signals["zeta_r"]),
                ],
            }
        )
    return out


def render(case_list: list[dict]) -> str:
    lines = []
    for case in case_list:
        lines.append(f"case {case['function']}")
        for tag, items in (("in", case["inputs"]), ("out", case["outputs"])):
            for name, value in items:
                flat = np.asarray(value, dtype=float).ravel(order="F")
                lines.append(f"{tag} {name} {flat.size} " + " ".join(f"{v:.17g}" for v in flat))
        lines.append("end")
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    path = Path(argv[0]) if argv else DEFAULT_PATH
    print(f"wrote {write_text_atomic(path, render(cases(load('thesis'))))}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
