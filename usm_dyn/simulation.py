"""Time integration of the USM with the ``scipy.integrate`` solvers, and its result.

The quaternion is integrated with the norm feedback of thesis (2.19) and
normalised in what is returned. A non-finite value anywhere stops the run with
a :class:`~usm_dyn.errors.NonFiniteError` naming the time and the term.
"""

from __future__ import annotations

import datetime as _dt
import functools
import json
import platform
import time
import zipfile
from contextlib import nullcontext
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Callable, Mapping

import numpy as np
from scipy.integrate import BDF, DOP853, LSODA, RK23, RK45, Radau

from usm_dyn.errors import ParameterError, ResultFileError, StateError, UsmError, at_time, require_finite
from usm_dyn.model import QUATERNION_GAIN, UsmModel
from usm_dyn.native_integration import integrate_cvodes, integrate_fixed_rk23, native_stepping, segment_edges
from usm_dyn.observer import RunObserver, step_callback
from usm_dyn.parameters import positive_number
from usm_dyn.progress import RunProgress
from usm_dyn.state import StateLayout, as_real_array
from usm_dyn.storage import write_atomic

#: ``inputs(t, x)`` returns ``(u_T, u_J)`` or ``(u_T, u_J, h_ee)`` [N, N m].
InputFunction = Callable[[float, np.ndarray], tuple]

#: Most output samples a run may record (``t_final / dt_out``), and most solver
#: steps it may take (``t_final / max_step`` or ``/ fixed_step`` up front, and
#: counted as it runs): a run past these would not finish or not fit in memory.
MAX_SAMPLES = 10_000_000
MAX_STEPS = 10_000_000

#: The ``scipy.integrate`` solvers by name (those of ``solve_ivp``).
_SOLVERS = {"RK45": RK45, "RK23": RK23, "DOP853": DOP853, "Radau": Radau, "BDF": BDF, "LSODA": LSODA}
#: scipy's solvers, and CVODES for the generated closed loops (:mod:`usm_dyn.native_integration`).
_METHODS = tuple(_SOLVERS) + ("CVODES",)
#: The scipy methods that use a Jacobian of the right-hand side.
IMPLICIT_METHODS = ("Radau", "BDF", "LSODA")


@dataclass(frozen=True)
class SimulationResult:
    """A simulated run, sampled at the output times.

    Attributes:
        t: Output times (N,) [s].
        x: States (N, 13 + 2n), rows as spec §1, unit quaternions.
        layout: State layout.
        meta: Provenance: model, solver, versions, wall time.
        signals: Further time series keyed by name, each with time as its
            first axis (inputs, controller signals).
    """

    t: np.ndarray
    x: np.ndarray
    layout: StateLayout
    meta: Mapping = field(default_factory=dict)
    signals: Mapping[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.x.ndim != 2 or self.x.shape != (self.t.size, self.layout.size):
            raise StateError(f"result: x must have shape ({self.t.size}, {self.layout.size}), got {self.x.shape}")
        for name, value in self.signals.items():
            if np.shape(value)[:1] != (self.t.size,):
                raise StateError(
                    f"result signal {name!r}: first axis must be time ({self.t.size}), got {np.shape(value)}"
                )

    @property
    def positions(self) -> np.ndarray:
        """Base positions eta1 (N, 3) [m]."""
        return self.x[:, self.layout.eta1]

    @property
    def quaternions(self) -> np.ndarray:
        """Base quaternions p, scalar first (N, 4)."""
        return self.x[:, self.layout.p]

    @property
    def joints(self) -> np.ndarray:
        """Joint angles q (N, n) [rad]."""
        return self.x[:, self.layout.q]

    @property
    def velocities(self) -> np.ndarray:
        """Generalized velocities zeta (N, 6 + n) [m/s, rad/s]."""
        return self.x[:, self.layout.zeta]

    def save(self, path: str | Path) -> Path:
        """Write an ``.npz`` with ``t``, ``x``, every signal, and ``meta`` as a
        JSON string, atomically (temporary file, then rename).

        Raises:
            ParameterError: a reserved signal name, metadata that is not JSON,
                or a signal that is not numeric.
            UsmError: the file cannot be written (the message names ``path``).
        """
        reserved = {"t", "x", "meta"} & set(self.signals)
        if reserved:
            raise ParameterError(f"result signals may not be named {sorted(reserved)}")
        try:
            meta = json.dumps(dict(self.meta), allow_nan=True)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"result meta: expected JSON-serialisable metadata: {exc}") from exc
        arrays = {"t": self.t, "x": self.x, "meta": np.array(meta)}
        for name, value in self.signals.items():
            arr = np.asarray(value)
            if arr.dtype.kind not in "iufb":
                raise ParameterError(f"result signal {name!r}: expected numbers, got dtype {arr.dtype}")
            arrays[name] = arr
        return write_atomic(path, lambda fh: np.savez_compressed(fh, **arrays))


#: The largest number of joints a result file may declare (a chain of 100 links
#: is far beyond any USM; the bound keeps a corrupt file from allocating).
_MAX_JOINTS = 100


def load_result(path: str | Path) -> SimulationResult:
    """Read a result written by :meth:`SimulationResult.save`.

    Raises:
        ResultFileError: missing, unreadable, or not a usm-dyn result: the
            message says which part is wrong (not an .npz archive, no ``t``,
            ``t`` not increasing finite times, ``x`` of the wrong shape, bad
            metadata, a signal that is not numeric).
    """
    if not isinstance(path, (str, Path)) or str(path) == "":
        raise ResultFileError(f"result file: expected a file path, got {path!r}")
    path = Path(path)
    if not path.is_file():
        raise ResultFileError(f"no result file at {path}")
    if not zipfile.is_zipfile(path):
        raise ResultFileError(f"{path} is not a .npz archive (not a zip file): not a usm-dyn result")
    try:
        with np.load(path, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except Exception as exc:  # zipfile, pickle and format errors differ by numpy version
        raise ResultFileError(f"{path} is not a readable .npz file: {exc}") from exc
    missing = [k for k in ("t", "x", "meta") if k not in arrays]
    if missing:
        raise ResultFileError(f"{path} is not a usm-dyn result: it lacks {missing}")
    try:
        meta = json.loads(str(arrays.pop("meta")))
        n_joints = meta["model"]["n_joints"]
    except (ValueError, KeyError, TypeError) as exc:
        raise ResultFileError(f"{path}: its meta entry is not usm-dyn metadata ({exc})") from exc
    if not isinstance(meta, dict):
        raise ResultFileError(f"{path}: its meta entry is not a JSON object")
    if isinstance(n_joints, bool) or not isinstance(n_joints, (int, float)) or not float(n_joints).is_integer() \
            or not 0 <= n_joints <= _MAX_JOINTS:
        raise ResultFileError(f"{path}: meta model.n_joints must be a whole number in 0..{_MAX_JOINTS}, "
                              f"got {n_joints!r}")
    t, x = arrays.pop("t"), arrays.pop("x")
    if t.dtype.kind not in "iuf" or t.ndim != 1:
        raise ResultFileError(f"{path}: t must be a 1-D array of times [s], got dtype {t.dtype}, shape {t.shape}")
    if t.size == 0:
        raise ResultFileError(f"{path}: the run has no samples")
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ResultFileError(f"{path}: t must hold finite, increasing times")
    if x.dtype.kind not in "iuf" or not np.all(np.isfinite(x)):
        raise ResultFileError(f"{path}: x must hold finite numbers, got dtype {x.dtype}")
    for name, value in arrays.items():
        if value.dtype.kind not in "iufb":
            raise ResultFileError(f"{path}: signal {name!r} must hold numbers, got dtype {value.dtype}")
    try:
        return SimulationResult(t=t.astype(float), x=x.astype(float), layout=StateLayout(int(n_joints)), meta=meta,
                                signals=arrays)
    except UsmError as exc:
        raise ResultFileError(f"{path}: {exc}") from exc


def versions() -> dict[str, str]:
    """Versions of Python and the libraries a result depends on."""
    return dict(_versions())


@functools.cache
def _versions() -> dict[str, str]:
    # Read once per process: the package metadata lookups cost about 12 ms, 2 % of a 20 s compiled run.
    out = {"python": platform.python_version()}
    for dist in ("usm-dyn", "pin", "numpy", "scipy", "casadi"):
        try:
            out[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out[dist] = "not installed"
    return out


def _zero_inputs(usm: UsmModel) -> InputFunction:
    zero = (np.zeros(usm.n_thrusters), np.zeros(usm.n_joints))
    return lambda t, x: zero


def simulate(
    usm: UsmModel,
    x0,
    t_final: float,
    inputs: InputFunction | None = None,
    method: str = "RK45",
    rtol: float = 1e-6,
    atol: float = 1e-8,
    max_step: float = np.inf,
    *,
    dt_out: float = 0.01,
    quaternion_gain: float = QUATERNION_GAIN,
    progress: bool = False,
    observers: tuple[RunObserver, ...] = (),
) -> SimulationResult:
    """Integrate the USM from ``x0`` over ``[0, t_final]``.

    Args:
        usm: The plant.
        x0: Initial state (spec §1).
        t_final: Duration [s], > 0.
        inputs: ``inputs(t, x) -> (u_T, u_J)`` or ``(u_T, u_J, h_ee)``
            [N, N m, (N, N m)]; default zero inputs (a passive robot).
        method: A ``scipy.integrate`` solver: RK45, RK23, DOP853, Radau, BDF, LSODA.
        rtol: Relative tolerance.
        atol: Absolute tolerance.
        max_step: Largest solver step [s].
        dt_out: Spacing of the output times [s]; ``t_final`` is always included.
        quaternion_gain: gamma of the norm feedback, thesis (2.19) [1/s].
        progress: Show a progress bar on a terminal (:mod:`usm_dyn.progress`).
        observers: Called after every accepted step with the state and the
            signals ``u_T``, ``u_J`` (:mod:`usm_dyn.observer`; e.g. a live
            :class:`usm_dyn.viewer.LiveView`).

    Returns:
        The sampled run with its provenance in ``meta``.

    Raises:
        StateError: bad ``x0`` or bad inputs at t = 0.
        ParameterError: bad solver options.
        NonFiniteError: a non-finite value appeared during the run.
        UsmError: the solver failed (e.g. step size underflow).
    """
    if not isinstance(usm, UsmModel):
        raise ParameterError(f"usm: expected a UsmModel (usm_dyn.load), got {type(usm).__name__}")
    L = usm.layout
    x0 = L.check(x0, "x0")
    check_solver_options(method, t_final, rtol, atol, max_step, dt_out, quaternion_gain)
    observers = check_observers(observers)
    if inputs is not None and not callable(inputs):
        raise ParameterError(f"inputs: expected a function inputs(t, x) -> (u_T, u_J[, h_ee]), got {inputs!r}")

    inputs = inputs or _zero_inputs(usm)
    _split_inputs(usm, inputs(0.0, x0.copy()), strict=True)

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        for part in ("eta1", "p", "q", "zeta"):
            require_finite(x[getattr(L, part)], f"state {part}", t)
        u_T, u_J, h_ee = _split_inputs(usm, inputs(t, x), strict=False, t=t)
        for name, value in (("u_T", u_T), ("u_J", u_J), ("h_ee", h_ee)):
            if value is not None:
                require_finite(value, f"input {name}", t)
        return usm.state_derivative_unchecked(x, u_T, u_J, h_ee, quaternion_gain, t)

    def state_of(z: np.ndarray) -> np.ndarray:
        x = z.copy()
        x[L.p] /= np.linalg.norm(x[L.p])
        return x

    def signals_of(t: float, z: np.ndarray) -> dict:
        u_T, u_J, _ = _split_inputs(usm, inputs(t, z.copy()), strict=False, t=t)
        return {"u_T": u_T, "u_J": u_J}

    with RunProgress(t_final) if progress else nullcontext() as bar:
        on_step = step_callback((bar, *observers), state_of, signals_of)
        t, x, nfev, wall = integrate(rhs, x0, t_final, method, rtol, atol, max_step, dt_out, on_step=on_step)
    x[:, L.p] /= np.linalg.norm(x[:, L.p], axis=1, keepdims=True)
    meta = run_metadata(usm, t_final, wall, method=method, rtol=rtol, atol=atol, max_step=max_step,
                        dt_out=dt_out, quaternion_gain=quaternion_gain, nfev=nfev)
    return SimulationResult(t=t, x=x, layout=L, meta=meta)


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
        raise ParameterError(f"t_final / dt_out = {t_final / dt_out:.3g} output samples; at most {MAX_SAMPLES:g}: "
                             "give a larger dt_out or a shorter t_final")
    if fixed_step is not None:
        if method not in ("RK23", "RK45", "DOP853"):
            raise ParameterError(
                f"fixed_step needs an explicit Runge-Kutta method (RK23, RK45, DOP853), got {method!r}"
            )
        positive_number("fixed_step [s]", fixed_step)
        if t_final / fixed_step > MAX_STEPS:
            raise ParameterError(f"t_final / fixed_step = {t_final / fixed_step:.3g} steps; at most {MAX_STEPS:g}")
    elif t_final / max_step > MAX_STEPS:
        raise ParameterError(f"t_final / max_step = {t_final / max_step:.3g} steps at least; at most {MAX_STEPS:g}: "
                             "give a larger max_step")


def check_observers(observers) -> tuple:
    """``observers`` as a tuple of :class:`~usm_dyn.observer.RunObserver`, or a ParameterError."""
    try:
        observers = tuple(observers)
    except TypeError:
        raise ParameterError(f"observers: expected a sequence of RunObserver, got {observers!r}") from None
    for obs in observers:
        if not isinstance(obs, RunObserver):
            raise ParameterError(f"observers: expected RunObserver instances (usm_dyn.observer), got {obs!r}")
    return observers


def output_times(t_final: float, dt_out: float) -> np.ndarray:
    """``0, dt_out, 2 dt_out, ...`` up to and including ``t_final`` [s]; 0 always
    (a sample within 1e-9 dt_out of ``t_final`` gives way to it)."""
    t = np.arange(0.0, t_final, dt_out)
    t = t[(t == 0.0) | (t < t_final - 1e-9 * dt_out)]
    return np.append(t, t_final)


def integrate(rhs, z0, t_final, method, rtol, atol, max_step, dt_out, breakpoints=(), fixed_step=None, on_step=None,
              on_segment=None, jac=None, ode=None):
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
    :func:`usm_dyn.observer.step_callback`). ``on_segment(t, z)``, if given, is
    called at 0 and at every breakpoint, before the solver restarts there (a
    contact that latches its state at a breakpoint uses it).

    ``jac(t, z)``, if given, is the exact Jacobian ``d rhs / d z`` that the
    implicit methods (:data:`IMPLICIT_METHODS`) use instead of finite
    differences; the explicit ones ignore it.

    ``method="CVODES"`` integrates ``ode = (function, parameter)`` instead of
    ``rhs``: a casadi Function ``(z, p) -> z_dot`` and ``t -> p``, constant
    between breakpoints, in SUNDIALS' CVODES with no Python in the loop
    (:func:`usm_dyn.native_integration.integrate_cvodes`; ``max_step`` applies,
    ``atol`` is the smallest of its entries). It needs a generated right-hand
    side, such as a compiled closed loop's. With ``ode`` given, ``RK23`` at a
    ``fixed_step`` on which the output times and breakpoints fall runs the
    same scheme over ``ode`` in casadi
    (:func:`usm_dyn.native_integration.integrate_fixed_rk23`).

    Returns:
        ``(t, z, nfev, wall_time_s)`` with ``z`` of shape (N, len(z0)).

    Raises:
        UsmError: the solver failed; NonFiniteError from ``rhs`` propagates.
    """
    t_out = output_times(t_final, dt_out)
    if method == "CVODES":
        if ode is None:
            raise ParameterError("method CVODES integrates a generated right-hand side only: run a compiled "
                                 "closed loop (backend 'compiled', a controller with a generated loop)")
        return integrate_cvodes(ode[0], ode[1], z0, t_out, rtol, float(np.min(atol)), max_step, breakpoints,
                                on_step, on_segment)
    if ode is not None and native_stepping(method, fixed_step, t_out, breakpoints):
        return integrate_fixed_rk23(ode[0], ode[1], z0, t_out, fixed_step, breakpoints, on_step, on_segment)
    edges = segment_edges(breakpoints, t_final)
    z = np.asarray(z0, dtype=float)
    ts, zs, nfev, steps = [], [], 0, 0
    wall = time.perf_counter()
    for k, (a, b) in enumerate(zip(edges[:-1], edges[1:])):
        last = k == len(edges) - 2
        # A sample at a breakpoint belongs to the segment it starts.
        t_seg = t_out[(t_out >= a) & ((t_out <= b) if last else (t_out < b))]
        if on_segment is not None:
            on_segment(a, z)
        if fixed_step is None:
            options = dict(rtol=rtol, atol=atol, max_step=max_step)
            if jac is not None and method in IMPLICIT_METHODS:
                options["jac"] = jac
        else:
            options = dict(rtol=1.0, atol=1e30, first_step=min(fixed_step, b - a), max_step=fixed_step)
        solver = _SOLVERS[method](rhs, a, z, b, **options)
        done = 0
        while solver.status == "running":
            message = solver.step()
            if solver.status == "failed":
                raise UsmError(f"integration failed at t = {solver.t:.6g} s ({method}): {message}")
            steps += 1
            if steps > MAX_STEPS:
                raise UsmError(f"integration stopped after {MAX_STEPS:g} steps at t = {solver.t:.6g} s ({method}, "
                               f"last step {solver.step_size:.3g} s): the run would not finish; loosen the "
                               "tolerances or look for a stiff or unstable part of the model")
            upto = int(np.searchsorted(t_seg, solver.t, side="right"))
            if upto > done:
                ts.append(t_seg[done:upto])
                zs.append(solver.dense_output()(t_seg[done:upto]).T)
                done = upto
            if on_step is not None:
                on_step(solver.t, solver.y)
        nfev += int(solver.nfev)
        z = solver.y.copy()
    return np.concatenate(ts), np.concatenate(zs).copy(), nfev, time.perf_counter() - wall


def run_metadata(usm: UsmModel, t_final, wall, **solver) -> dict:
    """Provenance of a run: model, solver options, versions, wall time."""
    if "max_step" in solver and not np.isfinite(solver["max_step"]):
        solver["max_step"] = None
    return {
        "model": {**usm.describe(), "n_joints": usm.n_joints, "n_thrusters": usm.n_thrusters},
        "solver": solver,
        "t_final": float(t_final),
        "wall_time_s": wall,
        "versions": versions(),
        "created_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
    }


def _split_inputs(usm: UsmModel, value, strict: bool, t: float = 0.0):
    """``(u_T, u_J, h_ee)`` from what an input function returned. ``strict``
    validates everything (at t = 0); otherwise only the types and shapes, which
    is cheap and keeps a wrong-length input from being broadcast later."""
    if not isinstance(value, (tuple, list)) or len(value) not in (2, 3):
        raise StateError(f"inputs(t, x) must return (u_T, u_J) or (u_T, u_J, h_ee), got {type(value).__name__}")
    u_T, u_J = value[0], value[1]
    h_ee = value[2] if len(value) == 3 else None
    if strict:
        return usm.check_inputs(u_T, u_J, h_ee)[:3]
    out = []
    for name, v, size in (("u_T", u_T, usm.n_thrusters), ("u_J", u_J, usm.n_joints), ("h_ee", h_ee, 6)):
        if v is None:
            out.append(None)
            continue
        if isinstance(v, np.ndarray) and v.dtype == np.float64:
            arr = v
        else:
            arr = as_real_array(v, f"{at_time(t)}inputs(t, x): {name}", f"{size} numbers")
        if arr.shape != (size,):
            raise StateError(f"{at_time(t)}inputs(t, x): {name} must have shape ({size},), got {arr.shape}")
        out.append(arr)
    return tuple(out)
