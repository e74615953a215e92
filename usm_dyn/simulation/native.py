"""Integration of a generated right-hand side with no Python in the loop.

A right-hand side that is a casadi Function ``ode(z, p) -> z_dot`` (a
generated closed loop of :mod:`usm_dyn.codegen.generators.closed_loop`, called in C
through ``casadi.external``) is integrated by one of two steppers:

- :func:`integrate_cvodes`: SUNDIALS' CVODES, variable-order BDF with Newton
  iterations on a dense direct linear solver. casadi gives CVODES the
  Jacobian by forward differences of the generated function, in C. The samples
  at the output times are CVODES' own interpolation (its dense output).
- :func:`integrate_fixed_rk23`: the fixed-step Bogacki-Shampine scheme of
  scipy's ``RK23`` with its error control off (what
  :func:`usm_dyn.simulation.integrators.integrate` runs for ``fixed_step``), as a casadi
  ``fold`` of steps: the same scheme, stepped in casadi's virtual machine
  over the C function. The output times must fall on steps.

Between two breakpoints the parameter ``p`` (the reference pose, and what a
contact latched) is constant, and is read inside the segment, at its
midpoint, so that a value that changes at a breakpoint is the one after it;
the integration restarts at every breakpoint, as
:func:`usm_dyn.simulation.integrators.integrate` does.

Observers (progress bar, live view) need the state while the run goes on; with
``on_step`` the integration advances in chunks of ``chunk`` seconds of
simulated time and calls it at every output time of a chunk when the chunk
is done. For CVODES each chunk restarts the BDF history.
"""

from __future__ import annotations

import signal
import threading
import time
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

from usm_dyn.errors import IntegrationError, UsmError

if TYPE_CHECKING:  # casadi is imported by the steppers only, so that importing usm_dyn stays light
    import casadi as ca

#: The simulated time between observer calls when there are observers [s].
OBSERVER_CHUNK = 1.0


def segment_edges(breakpoints, t_final: float) -> list[float]:
    """``[0, b_1, ..., t_final]``: the times where an integration (re)starts, and its end [s]."""
    return [0.0] + sorted(b for b in breakpoints if 0.0 < b < t_final) + [float(t_final)]


def native_stepping(method: str, fixed_step, t_out, breakpoints=()) -> bool:
    """Whether a generated right-hand side is stepped here rather than by scipy:
    CVODES always; RK23 at a ``fixed_step`` on which the output times and
    breakpoints fall (:func:`fixed_step_aligned`)."""
    return method == "CVODES" or (
        method == "RK23" and fixed_step is not None and fixed_step_aligned(t_out, fixed_step, breakpoints)
    )


def _integrator(ode: ca.Function, nz: int, npar: int, grid: np.ndarray, rtol, atol, max_step) -> ca.Function:
    import casadi as ca

    z, p = ca.MX.sym("z", nz), ca.MX.sym("p", npar)
    options = {"reltol": float(rtol), "abstol": float(atol), "max_num_steps": 10**7}
    if np.isfinite(max_step):
        options["max_step_size"] = float(max_step)
    return ca.integrator("cvodes_loop", "cvodes", {"x": z, "p": p, "ode": ode(z, p)}, 0.0, grid, options)


def integrate_cvodes(
    ode: ca.Function,
    parameter,
    z0,
    t_out,
    rtol: float,
    atol: float,
    max_step: float = np.inf,
    breakpoints=(),
    on_step=None,
    on_segment=None,
    chunk: float | None = None,
):
    """Integrate ``z_dot = ode(z, parameter(t))`` and sample it at ``t_out``.

    Args:
        ode: ``(z, p) -> z_dot``, a casadi Function.
        parameter: ``t -> p``, constant between breakpoints (evaluated at each segment's midpoint).
        z0: Initial state at ``t = 0``.
        t_out: Output times, increasing, from 0 [s]; the last is the final time.
        rtol: Relative tolerance.
        atol: Absolute tolerance, one for every state (CVODES through casadi takes a scalar).
        max_step: Largest step [s].
        breakpoints: Times [s] at which ``parameter`` jumps; the integration restarts there.
        on_step: Called as ``on_step(t, z)`` at every output time (see the module docstring).
        on_segment: Called as ``on_segment(t, z)`` at 0 and every breakpoint, before the restart.
        chunk: Simulated time between observer calls [s]; default :data:`OBSERVER_CHUNK` with ``on_step``.

    Returns:
        ``(t, z, nfev, wall_time_s)`` as :func:`usm_dyn.simulation.integrators.integrate`;
        ``nfev`` counts the right-hand-side calls of CVODES and of its
        difference Jacobians.

    Raises:
        UsmError: CVODES failed (e.g. a non-finite right-hand side, or too many steps).
    """
    t_out = np.asarray(t_out, dtype=float)
    t_final = float(t_out[-1])
    z = np.asarray(z0, dtype=float).copy()
    npar = np.size(parameter(0.0))
    if chunk is None and on_step is not None:
        chunk = OBSERVER_CHUNK
    edges = segment_edges(breakpoints, t_final)
    zs, nfev, wall = [], 0, time.perf_counter()
    integrators: dict[tuple, ca.Function] = {}
    with _interrupts_kept() as received:
        for k, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
            if on_segment is not None:
                on_segment(a, z)
            p = np.asarray(parameter(0.5 * (a + b)), dtype=float)
            last = k == len(edges) - 2
            t_seg = t_out[(t_out >= a) & ((t_out <= b) if last else (t_out < b))]
            if t_seg.size and t_seg[0] == a:
                zs.append(z[None, :].copy())
                if on_step is not None:
                    on_step(a, z)
                t_seg = t_seg[1:]
            starts = [a] if chunk is None else list(np.arange(a, b, chunk))
            for c, start in enumerate(starts):
                stop = b if c == len(starts) - 1 else starts[c + 1]
                inside = t_seg[(t_seg > start) & (t_seg <= stop)]
                # The state at the chunk's end, where the next chunk starts, is the last grid point.
                grid = np.append(inside, stop) if not inside.size or inside[-1] < stop else inside
                key = tuple(np.round(grid - start, 12))
                if key not in integrators:
                    integrators[key] = _integrator(ode, z.size, npar, grid - start, rtol, atol, max_step)
                integ = integrators[key]
                where = f"between t = {start:.6g} s and {stop:.6g} s (CVODES)"
                Z = np.array(_solve(lambda: integ(x0=z, p=p)["xf"], where, received)).T
                stats = integ.stats()
                nfev += int(stats.get("nfevals", 0)) + int(stats.get("n_call_jacF", 0)) * z.size
                if not np.all(np.isfinite(Z)):
                    raise IntegrationError(
                        f"integration between t = {start:.6g} s and {stop:.6g} s (CVODES) gave non-finite states", start
                    )
                Z_out = Z[: inside.size]
                zs.append(Z_out)
                if on_step is not None:
                    for tk, zk in zip(inside, Z_out):
                        on_step(float(tk), zk)
                z = Z[-1].copy()
    return t_out, np.concatenate(zs).copy(), nfev, time.perf_counter() - wall


@contextmanager
def _interrupts_kept():
    """Record the SIGINT and SIGTERM that arrive in the block (yields their list).

    casadi polls for signals inside its solvers, and turns the KeyboardInterrupt
    that a Ctrl-C raises (or SIGTERM, which the command line handles as Ctrl-C)
    into a failed right-hand side (``CV_RHSFUNC_FAIL``). With the signal
    recorded, :func:`_solve` raises the KeyboardInterrupt it was, not an
    integration error: an interrupted run is not a failed one (a sweep would
    record it as a failed sample). The handlers run as before.
    """
    received: list[int] = []
    previous = {}
    if threading.current_thread() is threading.main_thread():  # only the main thread gets signals
        for signum in (signal.SIGINT, signal.SIGTERM):
            handler = signal.getsignal(signum)
            if callable(handler):  # a Python handler: the default SIGINT's raises KeyboardInterrupt
                previous[signum] = handler
                signal.signal(signum, lambda num, frame, h=handler: (received.append(num), h(num, frame)))
    try:
        yield received
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _solve(call, where: str, received: list[int]):
    """``call()``, a call of a casadi integrator; its failure as a UsmError that
    says ``where``, or as a KeyboardInterrupt when a signal was ``received``
    (:func:`_interrupts_kept`)."""
    try:
        return call()
    except RuntimeError as exc:
        if received:
            raise KeyboardInterrupt from None
        raise IntegrationError(f"integration failed {where}: {str(exc).splitlines()[-1][:300]}") from None


def _steps(span: float, h: float) -> int | None:
    """``span / h`` if it is a whole number of steps (to 1e-9 of a step), else None."""
    n = span / h
    return int(round(n)) if abs(n - round(n)) < 1e-9 and round(n) >= 1 else None


def fixed_step_aligned(t_out, fixed_step: float, breakpoints=()) -> bool:
    """Whether :func:`integrate_fixed_rk23` applies: every output spacing and
    every segment between breakpoints is a whole number of steps."""
    t_out = np.asarray(t_out, dtype=float)
    edges = segment_edges(breakpoints, float(t_out[-1]))
    return all(_steps(float(b), fixed_step) is not None for b in np.diff(np.union1d(t_out, edges)))


def integrate_fixed_rk23(
    ode: ca.Function, parameter, z0, t_out, fixed_step: float, breakpoints=(), on_step=None, on_segment=None
):
    """Integrate ``z_dot = ode(z, parameter(t))`` at the constant step ``fixed_step`` [s]
    with the Bogacki-Shampine scheme (three evaluations a step) and sample it at ``t_out``.

    Arguments and returns as :func:`integrate_cvodes`; the output times and the
    breakpoints must fall on steps (:func:`fixed_step_aligned`). ``on_step`` is
    called at every output time, as each output interval ends.
    """
    import casadi as ca

    t_out = np.asarray(t_out, dtype=float)
    if not fixed_step_aligned(t_out, fixed_step, breakpoints):
        raise UsmError("integrate_fixed_rk23: the output times and breakpoints must fall on steps")
    t_final = float(t_out[-1])
    z = np.asarray(z0, dtype=float).copy()
    npar = np.size(parameter(0.0))
    zs, p_sym = ca.MX.sym("z", z.size), ca.MX.sym("p", npar)
    h = float(fixed_step)
    k1 = ode(zs, p_sym)
    k2 = ode(zs + (h / 2) * k1, p_sym)
    k3 = ode(zs + (3 * h / 4) * k2, p_sym)
    step = ca.Function("rk23_step", [zs, p_sym], [zs + h * ((2 / 9) * k1 + (1 / 3) * k2 + (4 / 9) * k3)])
    folds: dict[int, ca.Function] = {}
    points = np.union1d(t_out, segment_edges(breakpoints, t_final))
    wanted = set(np.round(t_out, 12))
    edges = set(np.round([0.0] + list(breakpoints), 12))
    out, nfev, wall = [z[None, :].copy()], 0, time.perf_counter()
    if on_segment is not None:
        on_segment(0.0, z)
    if on_step is not None:
        on_step(0.0, z)
    with _interrupts_kept() as received:
        for a, b in zip(points[:-1], points[1:]):
            if a > 0 and round(a, 12) in edges and on_segment is not None:
                on_segment(float(a), z)
            n = _steps(float(b - a), h)
            if n not in folds:
                folds[n] = step.fold(n)
            p = np.asarray(parameter(0.5 * float(a + b)), dtype=float)
            where = f"between t = {a:.6g} s and {b:.6g} s (RK23 in casadi)"
            z = np.array(_solve(lambda: folds[n](z, p), where, received)).ravel()
            nfev += 3 * n
            if not np.all(np.isfinite(z)):
                raise IntegrationError(
                    f"integration between t = {a:.6g} s and {b:.6g} s (RK23 in casadi) gave non-finite states", a
                )
            if round(float(b), 12) in wanted:
                out.append(z[None, :].copy())
                if on_step is not None:
                    on_step(float(b), z)
    return t_out, np.concatenate(out), nfev, time.perf_counter() - wall
