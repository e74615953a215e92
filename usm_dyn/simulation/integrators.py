"""Time integration with the ``scipy.integrate`` solvers, restarted at breakpoints, sampled at the output times.

The solvers are stepped here rather than through ``solve_ivp`` so that an
observer sees every accepted step; a generated right-hand side can instead
be stepped with no Python in the loop (:mod:`usm_dyn.simulation.native`).
"""

from __future__ import annotations

import bisect
import time

import numpy as np
from scipy.integrate import BDF, DOP853, LSODA, RK23, RK45, Radau

from usm_dyn.errors import IntegrationError, ParameterError
from usm_dyn.plant.events import StateEvent
from usm_dyn.plant.model import QUATERNION_GAIN
from usm_dyn.plant.parameters import positive_number
from usm_dyn.plant.state import as_real_array
from usm_dyn.simulation.native import integrate_cvodes, integrate_fixed_rk23, native_stepping, segment_edges

#: Most output samples a run may record (``t_final / dt_out``), and most solver
#: steps it may take (``t_final / max_step`` or ``/ fixed_step`` up front, and
#: counted as it runs): a run past these would not finish or not fit in memory.
MAX_SAMPLES = 10_000_000


MAX_STEPS = 10_000_000


#: The ``scipy.integrate`` solvers by name (those of ``solve_ivp``).
_SOLVERS = {"RK45": RK45, "RK23": RK23, "DOP853": DOP853, "Radau": Radau, "BDF": BDF, "LSODA": LSODA}


#: scipy's solvers, and CVODES for the generated closed loops (:mod:`usm_dyn.simulation.native`).
_METHODS = tuple(_SOLVERS) + ("CVODES",)


#: The scipy methods that use a Jacobian of the right-hand side.
IMPLICIT_METHODS = ("Radau", "BDF", "LSODA")

#: Bisections that locate a state event: the bracket shrinks below 2^-60 of a step.
_EVENT_BISECTIONS = 60


def _crossed(event: StateEvent, g_before: float, g_after: float) -> bool:
    if g_before == 0.0 or np.sign(g_before) == np.sign(g_after):
        return False
    return event.direction == 0 or np.sign(g_after - g_before) == np.sign(event.direction)


def _locate(event: StateEvent, dense, t_before: float, g_before: float, t_after: float) -> float:
    """The event's time within ``[t_before, t_after]``, taken on the side after the crossing
    (its function already has its new sign there, so a restart does not find it again)."""
    a, b = t_before, t_after
    for _ in range(_EVENT_BISECTIONS):
        m = 0.5 * (a + b)
        if m in (a, b):
            break
        if np.sign(event.function(m, dense(m))) == np.sign(g_before):
            a = m
        else:
            b = m
    return b


def check_solver_options(
    method: str, t_final, rtol, atol, max_step, dt_out, quaternion_gain=QUATERNION_GAIN, fixed_step=None
) -> None:
    """Raise :class:`ParameterError` for options the solver would reject or misuse,
    or that would not finish (more than :data:`MAX_STEPS` steps) or not fit
    (more than :data:`MAX_SAMPLES` output samples)."""
    if method not in _METHODS:
        raise ParameterError(f"method: expected one of {list(_METHODS)}, got {method!r}")
    for name, value in (("t_final [s]", t_final), ("rtol", rtol), ("dt_out [s]", dt_out)):
        positive_number(name, value)
    if not (isinstance(max_step, (int, float)) and not isinstance(max_step, bool) and max_step > 0):
        raise ParameterError(f"max_step: expected a number > 0 [s], got {max_step!r}")
    atol_arr = as_real_array(atol, "atol", "a tolerance > 0 (or one per state)", ParameterError)
    if not np.all(np.isfinite(atol_arr)) or np.any(atol_arr <= 0):
        raise ParameterError(f"atol: expected finite tolerances > 0, got {atol!r}"[:200])
    if rtol < 1e-13:
        raise ParameterError(f"rtol: {rtol:g} is below what double precision resolves; give at least 1e-13")
    positive_number("quaternion_gain", quaternion_gain, allow_zero=True)
    if t_final / dt_out > MAX_SAMPLES:
        raise ParameterError(
            f"t_final / dt_out = {t_final / dt_out:.3g} output samples; at most {MAX_SAMPLES:g}: "
            "give a larger dt_out or a shorter t_final"
        )
    if fixed_step is not None:
        if method not in ("RK23", "RK45", "DOP853"):
            raise ParameterError(
                f"fixed_step needs an explicit Runge-Kutta method (RK23, RK45, DOP853), got {method!r}"
            )
        positive_number("fixed_step [s]", fixed_step)
        if t_final / fixed_step > MAX_STEPS:
            raise ParameterError(f"t_final / fixed_step = {t_final / fixed_step:.3g} steps; at most {MAX_STEPS:g}")
    elif t_final / max_step > MAX_STEPS:
        raise ParameterError(
            f"t_final / max_step = {t_final / max_step:.3g} steps at least; at most {MAX_STEPS:g}: "
            "give a larger max_step"
        )


def output_times(t_final: float, dt_out: float) -> np.ndarray:
    """``0, dt_out, 2 dt_out, ...`` up to and including ``t_final`` [s]; 0 always
    (a sample within 1e-9 dt_out of ``t_final`` gives way to it)."""
    t = np.arange(0.0, t_final, dt_out)
    t = t[(t == 0.0) | (t < t_final - 1e-9 * dt_out)]
    return np.append(t, t_final)


def forward_difference_jacobian(rhs):
    """``jac(t, z)``: ``d rhs / d z`` by forward differences, column ``j`` at the step
    ``sqrt(eps) max(|z_j|, 1)`` (the usual step for states of unit typical size), for the
    implicit methods without an exact Jacobian.

    Scipy's own (``num_jac``) adapts a step factor per column and raises it tenfold at each
    Jacobian of a column whose perturbation changes nothing, without a bound: a state that no
    rate reads (a latched estimate that only an event reads) overflows it to infinity after
    some 300 Jacobians of one segment, and the step fails on a Jacobian of NaNs (measured on
    100 s of thesis-valve with the realistic grasp, which also crawled before it).
    """

    def jac(t, z):
        z = np.asarray(z, dtype=float)
        f0 = np.asarray(rhs(t, z), dtype=float)
        h = np.sqrt(np.finfo(float).eps) * np.maximum(np.abs(z), 1.0)
        J = np.empty((f0.size, z.size))
        for j in range(z.size):  # one evaluation per column: the rhs is not vectorised
            zj = z.copy()
            zj[j] += h[j]
            J[:, j] = (np.asarray(rhs(t, zj), dtype=float) - f0) / (zj[j] - z[j])
        return J

    return jac


def integrate(
    rhs,
    z0,
    t_final,
    method,
    rtol,
    atol,
    max_step,
    dt_out,
    breakpoints=(),
    fixed_step=None,
    on_step=None,
    on_segment=None,
    jac=None,
    ode=None,
    events=None,
):
    """Integrate ``z_dot = rhs(t, z)`` from 0 to ``t_final`` with a
    ``scipy.integrate`` solver, restarted at every breakpoint (a known
    discontinuity of ``rhs``, such as a reference step), sampled at
    :func:`output_times` from the solver's dense output.

    The solver is stepped here rather than through ``solve_ivp`` (which does
    the same with the same classes) so that ``on_step`` sees every accepted
    step as it happens.

    ``fixed_step`` [s] runs an explicit method (RK23, RK45, DOP853) at that
    constant step with its error control switched off (``first_step =
    max_step = fixed_step``, every step accepted): the right way to simulate a
    switching law such as super-twisting, whose ``sgn`` would otherwise drive
    the adaptive step to zero; it is the plant under a sampled controller.

    ``on_step(t, z)``, if given, is called after every accepted step (see
    :func:`usm_dyn.simulation.observers.step_callback`). ``on_segment(t, z)``, if given, is
    called at 0 and at every breakpoint, before the solver restarts there (a
    contact that latches its state at a breakpoint uses it).

    ``events(t, z)``, if given, returns the :class:`StateEvent` s that are armed from ``t``
    (asked again at every restart: an action changes which are). After each
    accepted step every armed event's function is evaluated; at the first
    crossing the step is cut there, the outputs before it are taken from the
    dense output, the event's action gives the state to restart from and any
    breakpoints to add, and the integration restarts (``on_segment`` is called
    there too). Scipy's solvers only.

    ``jac(t, z)``, if given, is the exact Jacobian ``d rhs / d z`` that the
    implicit methods (:data:`IMPLICIT_METHODS`) use instead of finite
    differences (:func:`forward_difference_jacobian`); the explicit ones ignore it.

    ``method="CVODES"`` integrates ``ode = (function, parameter)`` instead of
    ``rhs``: a casadi Function ``(z, p) -> z_dot`` and ``t -> p``, constant
    between breakpoints, in SUNDIALS' CVODES with no Python in the loop
    (:func:`usm_dyn.simulation.native.integrate_cvodes`; ``max_step`` applies,
    ``atol`` is the smallest of its entries). It needs a generated right-hand
    side, such as a compiled closed loop's. With ``ode`` given, ``RK23`` at a
    ``fixed_step`` on which the output times and breakpoints fall runs the
    same scheme over ``ode`` in casadi
    (:func:`usm_dyn.simulation.native.integrate_fixed_rk23`).

    Returns:
        ``(t, z, nfev, wall_time_s)`` with ``z`` of shape (N, len(z0)).

    Raises:
        UsmError: the solver failed; NonFiniteError from ``rhs`` propagates.
    """
    t_out = output_times(t_final, dt_out)
    if events is not None and (
        method == "CVODES" or (ode is not None and native_stepping(method, fixed_step, t_out, breakpoints))
    ):
        raise ParameterError(
            f"state events are located by scipy's solvers: method {method} steps natively, without them"
        )
    if method == "CVODES":
        if ode is None:
            raise ParameterError(
                "method CVODES integrates a generated right-hand side only: run a compiled "
                "closed loop (backend 'compiled', a controller with a generated loop)"
            )
        return integrate_cvodes(
            ode[0], ode[1], z0, t_out, rtol, float(np.min(atol)), max_step, breakpoints, on_step, on_segment
        )
    if ode is not None and native_stepping(method, fixed_step, t_out, breakpoints):
        return integrate_fixed_rk23(ode[0], ode[1], z0, t_out, fixed_step, breakpoints, on_step, on_segment)
    edges = segment_edges(breakpoints, t_final)
    z = np.asarray(z0, dtype=float)
    ts, zs, nfev, steps = [], [], 0, 0
    wall = time.perf_counter()
    a, k = 0.0, 0
    while a < t_final:
        b = edges[k + 1]
        last = b == edges[-1]
        # A sample at a breakpoint (or an event) belongs to the segment it starts.
        t_seg = t_out[(t_out >= a) & ((t_out <= b) if last else (t_out < b))]
        if on_segment is not None:
            on_segment(a, z)
        armed = tuple(events(a, z)) if events is not None else ()
        g_prev = [e.function(a, z) for e in armed]
        if fixed_step is None:
            options = dict(rtol=rtol, atol=atol, max_step=max_step)
            if method in IMPLICIT_METHODS:
                options["jac"] = jac if jac is not None else forward_difference_jacobian(rhs)
        else:
            options = dict(rtol=1.0, atol=1e30, first_step=min(fixed_step, b - a), max_step=fixed_step)
        solver = _SOLVERS[method](rhs, a, z, b, **options)
        done, fired, dense = 0, None, None
        while solver.status == "running":
            t_before = solver.t
            message = solver.step()
            if solver.status == "failed":
                raise IntegrationError(f"integration failed at t = {solver.t:.6g} s ({method}): {message}", solver.t)
            steps += 1
            if steps > MAX_STEPS:
                raise IntegrationError(
                    f"integration stopped after {MAX_STEPS:g} steps at t = {solver.t:.6g} s ({method}, "
                    f"last step {solver.step_size:.3g} s): the run would not finish; loosen the "
                    "tolerances or look for a stiff or unstable part of the model"
                )
            t_end = solver.t
            if armed:
                g_now = [e.function(t_end, solver.y) for e in armed]
                crossed = [(e, g0) for e, g0, g1 in zip(armed, g_prev, g_now) if _crossed(e, g0, g1)]
                if crossed:  # the step's interpolant, made only where an event is to be located on it
                    dense = solver.dense_output()
                    fired = min(((_locate(e, dense, t_before, g0, t_end), e) for e, g0 in crossed), key=lambda c: c[0])
                    t_end = fired[0]
                g_prev = g_now
            upto = int(np.searchsorted(t_seg, t_end, side="left" if fired else "right"))
            if upto > done:
                ts.append(t_seg[done:upto])
                zs.append((dense if fired else solver.dense_output())(t_seg[done:upto]).T)
                done = upto
            if on_step is not None:
                on_step(t_end, solver.y if fired is None else dense(t_end))
            if fired is not None:
                break
        nfev += int(solver.nfev)
        if fired is None:
            z, a, k = solver.y.copy(), b, k + 1
            continue
        t_event, event = fired
        z, added = event.action(t_event, dense(t_event))
        z = np.asarray(z, dtype=float)
        for t_new in added:
            if t_event < t_new < t_final and t_new not in edges:
                bisect.insort(edges, float(t_new))
        a = t_event
        k = bisect.bisect_right(edges, a) - 1
    return np.concatenate(ts), np.concatenate(zs).copy(), nfev, time.perf_counter() - wall
