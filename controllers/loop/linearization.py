"""Linearisation of a closed loop about a state: its Jacobian and eigenvalues.

The Jacobian of :meth:`ClosedLoop.rhs <usm_dyn.controllers.loop.closed_loop.ClosedLoop.rhs>`
by central differences, column by column, with the step ``h_j = rel_step
max(1, |z_j|)``. Its eigenvalues decide the local stability of the loop
(the adaptation's integrators and the free pose directions give eigenvalues
at zero, up to rounding). This is how the force gains of thesis-valve were
chosen (spec §6, ``docs/thesis-valve.md``).
"""

from __future__ import annotations

import numpy as np


def closed_loop_jacobian(loop, t: float, z: np.ndarray, rel_step: float = 1e-7, run=None) -> np.ndarray:
    """``d z_dot / d z`` of ``loop`` at time ``t`` [s] and state ``z``, by central
    differences, with what ``run`` latched (a :class:`~usm_dyn.controllers.loop.closed_loop.LoopRun`;
    default a new one)."""
    z = np.asarray(z, dtype=float)
    run = run if run is not None else loop.new_run()
    J = np.empty((z.size, z.size))
    for j in range(z.size):
        h = rel_step * max(1.0, abs(z[j]))
        zp, zm = z.copy(), z.copy()
        zp[j] += h
        zm[j] -= h
        J[:, j] = (run.rhs(t, zp) - run.rhs(t, zm)) / (2 * h)
    return J


def eigenvalues_at_rest(loop, x0: np.ndarray, t: float) -> np.ndarray:
    """Eigenvalues of ``loop`` linearised at its initial state for the plant
    state ``x0`` (at rest), evaluated at time ``t`` [s]: largest real part first.

    ``t`` selects the phase of the task (e.g. after a valve has locked); the
    contact latches what it needs at that state first (a stuck valve's lock
    angle), as at a breakpoint of a run.
    """
    z = loop.initial_state(x0)
    run = loop.new_run()
    run.begin_segment(t, z)
    ev = np.linalg.eigvals(closed_loop_jacobian(loop, t, z, run=run))
    return ev[np.argsort(-ev.real)]
