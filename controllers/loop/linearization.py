"""Linearisation of a closed loop about a state: its Jacobian and eigenvalues.

The Jacobian of :meth:`ClosedLoop.rhs <usm_dyn.controllers.loop.closed_loop.ClosedLoop.rhs>`
by central differences, column by column, with the step ``h_j = rel_step
max(1, |z_j|)``. Its eigenvalues decide the local stability of the loop
(the adaptation's integrators and the free pose directions give eigenvalues
at zero, up to rounding). This is how the force gains of thesis-valve were
chosen (spec §6, ``docs/thesis-valve.md``).

With sampled control the loop is a map from one sample to the next
(:func:`period_map`: the controller's sample, the hold, the delay line, the
plant and its lagged actuators over the period); :func:`sampled_spectrum`
linearises it, whose eigenvalues inside the unit circle are spec §11's rule
for gains at an embedded rate (:mod:`usm_dyn.controllers.gain_sets`,
``docs/embedded-rate.md``).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from usm_dyn.errors import ParameterError


def closed_loop_jacobian(loop, t: float, z: np.ndarray, rel_step: float = 1e-7, run=None) -> np.ndarray:
    """``d z_dot / d z`` of ``loop`` at time ``t`` [s] and state ``z``, by central
    differences, with what ``run`` latched (a :class:`~usm_dyn.controllers.loop.closed_loop.LoopRun`;
    default a new one)."""
    run = run if run is not None else loop.new_run()
    return central_differences(lambda v: run.rhs(t, v), z, rel_step)


def central_differences(f, w: np.ndarray, rel_step: float) -> np.ndarray:
    """``d f / d w`` by central differences, column by column, with the step ``rel_step max(1, |w_j|)``."""
    w = np.asarray(w, dtype=float)
    J = np.empty((w.size, w.size))
    for j in range(w.size):
        h = rel_step * max(1.0, abs(w[j]))
        wp, wm = w.copy(), w.copy()
        wp[j] += h
        wm[j] -= h
        J[:, j] = (f(wp) - f(wm)) / (2 * h)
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


# ------------------------------------------------------------------ the sampled loop (spec §11)
@dataclass(frozen=True, eq=False)
class SampledSpectrum:
    """The eigenvalues of a sampled closed loop's period map, linearised at an equilibrium.

    Attributes:
        eigenvalues: Every eigenvalue, largest modulus first (complex).
        marginal: How many lie at 1 (within ``tol``): the loop's integrators,
            which no gain moves (an adaptation's estimates at rest, the
            desired configuration's integration of the reference's rate).
        radius: The largest modulus of the others [-] but the reference
            filter's own modes (``1 + p T`` for the roots ``p`` of thesis
            (3.1), which feed the loop and are not fed by it: no gain moves
            them either): the loop is stable at this point when it is below 1.
        filter_radius: The largest modulus of the reference filter's modes [-].
        rate: The sample rate [Hz].
        delay_samples: Samples of delay of the command.
    """

    eigenvalues: np.ndarray
    marginal: int
    radius: float
    filter_radius: float
    rate: float
    delay_samples: int

    @property
    def continuous_rates(self) -> np.ndarray:
        """``log(mu) rate`` [1/s] of each eigenvalue ``mu`` (the continuous-time mode it
        samples; a negative real part decays)."""
        with np.errstate(divide="ignore"):
            return np.log(self.eigenvalues.astype(complex)) * self.rate


def period_map(loop, t: float, w: np.ndarray, steps: int) -> np.ndarray:
    """One sample period of ``loop`` with sampled control, from the sample at ``t`` [s].

    ``w = [z, c_1, ..., c_d]``: the loop's state and the ``d = delay_samples``
    commands ``(u_T, u_J)`` still in the delay line, oldest first. At the sample
    the controller reads ``z`` (:meth:`ClosedLoop.controller_update`), the robot
    receives ``c_1`` (its own command when ``d = 0``) for the whole period, the
    controller's states advance with the rates held from the sample, and the
    plant, its actuators and its sensor move continuously, here by ``steps``
    classic Runge-Kutta steps: the map a run with sampled control makes
    (:class:`~usm_dyn.controllers.loop.closed_loop.LoopRun`), up to the integrator's error.
    """
    period = 1.0 / loop.control_rate
    nz, d = loop.layout.size, loop.delay_samples
    nu = loop.plant.n_thrusters + loop.plant.n_joints
    z, line = w[:nz], w[nz:].reshape(d, nu)
    sample, _, _ = loop.controller_update(t, z)
    own = np.concatenate([np.asarray(c, dtype=float) for c in sample.command])
    applied = line[0] if d else own
    m = loop.plant.n_thrusters
    hold = dataclasses.replace(sample, command=(applied[:m], applied[m:]))
    h = period / steps

    def f(s, y):
        return loop.evaluate(s, y, hold)[0]

    for k in range(steps):
        s = t + k * h
        k1 = f(s, z)
        k2 = f(s + h / 2, z + h / 2 * k1)
        k3 = f(s + h / 2, z + h / 2 * k2)
        k4 = f(s + h, z + h * k3)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.concatenate([z, line[1:].ravel(), own if d else np.zeros(0)])


def sampled_spectrum(
    loop,
    x0: np.ndarray,
    t: float,
    steps: int | None = None,
    rel_step: float = 1e-6,
    tol: float = 1e-6,
) -> SampledSpectrum:
    """The eigenvalues of ``loop``'s period map (:func:`period_map`) linearised at the
    equilibrium its initial state for the plant state ``x0`` (at rest) makes, at time
    ``t`` [s] (the reference there must equal the end-effector's pose in ``x0``).

    The Jacobian is by central differences; at the point the commands in the
    delay line are the controller's own (the equilibrium's). The allocation and
    the limits are linearised where they are (``qp`` is ``pinv`` within the
    limits, spec §9). The thrusters' dead band is taken out: at rest the
    commands lie inside it, where it opens the loop (no gain at all, so every
    direction the thrusters hold would count as an integrator); outside it
    the command passes with gain 1, which is what the gains must survive. What
    the band does at rest (the robot drifts until the command leaves it) no
    gain set changes.

    Args:
        loop: A closed loop with sampled control.
        x0: The plant state at rest.
        t: The time of the sample [s].
        steps: Runge-Kutta steps per period (default: of at most 1 ms).
        rel_step: The differences' step relative to ``max(1, |w_j|)``.
        tol: The distance from 1 within which an eigenvalue counts as an integrator.
    """
    if loop.control_rate is None:
        raise ParameterError("sampled_spectrum: the loop needs a control_rate [Hz] (sampled control)")
    period = 1.0 / loop.control_rate
    steps = steps or max(1, int(np.ceil(period / 1e-3 - 1e-9)))
    act = loop.actuators
    if np.any(act.dead_band > 0):
        spec = dataclasses.replace(act.spec, dead_band=0.0)
        loop = dataclasses.replace(loop, actuators=type(act)(spec, act.n_thrusters, act.n_joints))
    z = loop.initial_state(x0)
    sample, _, _ = loop.controller_update(t, z)
    own = np.concatenate([np.asarray(c, dtype=float) for c in sample.command])
    w = np.concatenate([z, np.tile(own, loop.delay_samples)])
    ev = np.linalg.eigvals(central_differences(lambda v: period_map(loop, t, v, steps), w, rel_step))
    ev = ev[np.argsort(-np.abs(ev))]
    at_one = np.abs(ev - 1.0) < tol
    own = _filter_modes(loop.ref_filter.gains, period)
    taken = np.zeros(ev.size, bool)
    for mode in own:  # each of the filter's modes once, the closest of the loop's eigenvalues
        free = np.flatnonzero(~taken & ~at_one)
        taken[free[np.argmin(np.abs(ev[free] - mode))]] = True
    rest = np.abs(ev[~at_one & ~taken])
    radius = float(rest.max()) if rest.size else 0.0
    return SampledSpectrum(
        ev, int(at_one.sum()), radius, float(np.abs(own).max()), loop.control_rate, loop.delay_samples
    )


def _filter_modes(gains, period: float) -> np.ndarray:
    """``1 + p T`` for the 12 roots ``p`` of the reference filter (thesis 3.1): the sampled
    controller advances its states by their held rates (forward Euler, spec §11); the
    acceleration limit does not act at rest."""
    M_inv = np.linalg.inv(gains.M_d)
    A = np.block([[np.zeros((6, 6)), np.eye(6)], [-M_inv @ gains.G_d, -M_inv @ gains.D_d]])
    return 1.0 + np.linalg.eigvals(A) * period
