"""The thin binding of a generated library: :class:`CompiledFunction` over the C extension ``_usm_fastcall``.

A casadi-generated function has the C signature
``int f(const double** arg, double** res, long long* iw, double* w, int mem)``.
Each :class:`CompiledFunction` owns a ``Kernel`` of the extension
(``codegen/fastcall.c``, compiled on first use into the codegen cache with the
Python and numpy headers): its argument pointers and work arrays are
allocated once, a call hands the function the memory of the caller's float64
arrays without copying them, and the input checks (type, size, finiteness,
and for states the bounds and the unit quaternion) run in C. Outputs are new
numpy arrays made in C. Batches (a leading dimension) and fixed-step rollouts
loop in C over the same function.

An instance is **not thread safe** (it owns its work arrays); use one per thread.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import importlib.util
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from pathlib import Path

import numpy as np

from usm_dyn.codegen.compiler.toolchain import cache_root, compiler
from usm_dyn.errors import CodegenError, InputCheckError

_SOURCE = Path(__file__).resolve().parent / "fastcall.c"
#: Flags of the extension: as the generated code's, C99 aside (Python.h needs more).
EXTENSION_CFLAGS = ("-O2", "-Wall", "-Wextra", "-Werror", "-fPIC", "-shared")


def _extension_key(cc: list[str]) -> str:
    ident = {
        "source": hashlib.sha256(_SOURCE.read_bytes()).hexdigest(),
        "python": sys.version,
        "numpy": np.__version__,
        "suffix": sysconfig.get_config_var("EXT_SUFFIX"),
        "cc": cc,
        "flags": list(EXTENSION_CFLAGS),
    }
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:20]


@functools.lru_cache(maxsize=None)
def fastcall(cache_dir: str | None = None):
    """The ``_usm_fastcall`` extension module, compiled into the cache on first use.

    Raises:
        CodegenError: no C compiler or no Python headers (how to get them is in the message).
    """
    cc = compiler()
    include = sysconfig.get_paths()["include"]
    if not (Path(include) / "Python.h").is_file():
        raise CodegenError(
            f"the compiled backend needs the Python headers ({include}/Python.h is missing): install "
            "them (Debian/Ubuntu: `apt-get install python3-dev`), or use backend='numpy'"
        )
    root = Path(cache_dir) if cache_dir else cache_root()
    key = _extension_key(cc)
    entry = root / f"fastcall-{key}"
    name = "_usm_fastcall" + sysconfig.get_config_var("EXT_SUFFIX")
    if not (entry / name).is_file():
        try:
            root.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".fastcall-{key}.", dir=root))
        except OSError as exc:
            raise CodegenError(f"cannot write the codegen cache {root}: {exc}") from exc
        try:
            cmd = (
                cc
                + list(EXTENSION_CFLAGS)
                + [f"-I{include}", f"-I{np.get_include()}", str(_SOURCE), "-o", str(tmp / name), "-lm"]
            )
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
            if proc.returncode != 0:
                raise CodegenError(f"compiling the binding failed ({' '.join(cmd)}):\n{proc.stderr[-2000:]}")
            try:
                os.rename(tmp, entry)
            except OSError:  # another process finished first
                if not (entry / name).is_file():
                    raise
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    spec = importlib.util.spec_from_file_location("_usm_fastcall", entry / name)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


#: Refusals that a conversion to a float64 array cures.
_CONVERTIBLE = ("not a contiguous float64 array", "not float64")


def _as_input(a, matrix: bool = False):
    """A float (a scalar), a float64 vector, or for a ``matrix`` input a flat column-major array, from real numbers
    only: complex numbers, booleans, strings and objects are left as they are,
    so that the kernel refuses them (the numpy backend's validation,
    :func:`usm_dyn.plant.state.as_real_array`, refuses them too)."""
    if isinstance(a, float):
        return a
    try:
        arr = np.asarray(a)
    except (TypeError, ValueError):
        return a  # refused again, with the reason
    if arr.dtype.kind not in "iuf":
        return a
    arr = arr.astype(np.float64)
    if arr.ndim == 0:
        return float(arr)
    return np.ascontiguousarray(arr.ravel(order="F") if matrix else arr)


class CompiledFunction:
    """One generated function, called with numpy arrays.

    Args:
        lib: The loaded shared library.
        sig: The function's signature from the manifest.
        cache_dir: Codegen cache folder (for the extension).
    """

    def __init__(self, lib: ctypes.CDLL, sig: dict, cache_dir: str | None = None):
        self.name = sig["name"]
        try:
            address = ctypes.cast(getattr(lib, self.name), ctypes.c_void_p).value
        except AttributeError as exc:
            raise CodegenError(f"compiled library lacks {self.name}; regenerate the cache") from exc
        work = sig["work"]
        self.inputs = [(d["name"], d["rows"], d["cols"]) for d in sig["inputs"]]
        self.outputs = [(d["name"], d["rows"], d["cols"]) for d in sig["outputs"]]
        self._kernel = fastcall(cache_dir).Kernel(
            address,
            [r * c for _, r, c in self.inputs],
            [r for _, r, _ in self.outputs],
            [c for _, _, c in self.outputs],
            work["sz_arg"],
            work["sz_res"],
            work["sz_iw"],
            work["sz_w"],
        )
        self._n_free = len(self.inputs)
        self._matrix_inputs = [i for i, (_, r, c) in enumerate(self.inputs) if r > 1 and c > 1]
        self._matrix_outputs = [i for i, (_, r, c) in enumerate(self.outputs) if r > 1 and c > 1]

    # ------------------------------------------------------------ set-up
    def check(self, name: str, finite: bool = True, bounds=(), unit=None) -> "CompiledFunction":
        """What every call checks of input ``name``: finite entries,
        ``|v[start:stop]| <= bound`` for each ``(start, stop, bound)``, and
        ``| |v[start:stop]| - 1 | <= tol`` for ``unit = (start, stop, tol)``. Returns self."""
        index = [n for n, _, _ in self.inputs].index(name)
        start, stop, tol = unit if unit is not None else (0, 0, 0.0)
        self._kernel.set_check(index, finite, [tuple(b) for b in bounds], start, stop, tol)
        return self

    def check_outputs(self, flag: bool = True) -> "CompiledFunction":
        """Refuse non-finite outputs (raise :class:`InputCheckError` naming the output). Returns self."""
        self._kernel.check_outputs(flag)
        return self

    def bind(self, *constants) -> "CompiledFunction":
        """Write the *last* ``len(constants)`` inputs once; later calls then
        pass only the leading inputs. Returns self."""
        n_free = len(self.inputs) - len(constants)
        if n_free < 0:
            raise CodegenError(f"{self.name}: {len(constants)} constants for {len(self.inputs)} inputs")
        flat = [np.ascontiguousarray(np.asarray(a, dtype=float).ravel(order="F")) for a in constants]
        for (name, r, c), a in zip(self.inputs[n_free:], flat):
            if a.size != r * c:
                raise CodegenError(f"{self.name}: constant {name} has {a.size} values, expected {r * c}")
        self._kernel.bind(flat)
        self._n_free = n_free
        return self

    # ------------------------------------------------------------ calls
    def _error(self, exc: ValueError) -> Exception:
        # The extension raises ValueError(index, reason); anything else is its own message.
        index, reason = exc.args if len(exc.args) == 2 and isinstance(exc.args[0], int) else (None, str(exc))
        if index is None:
            return CodegenError(f"{self.name}: {reason}")
        name = self.inputs[index][0] if index >= 0 else "output " + self.outputs[-1 - index][0]
        return InputCheckError(self.name, name, reason)

    def _inputs(self, args):
        if len(args) != self._n_free:
            raise CodegenError(
                f"{self.name}: expected {self._n_free} inputs "
                f"{[n for n, _, _ in self.inputs[: self._n_free]]}, got {len(args)}"
            )
        if self._matrix_inputs:
            args = list(args)
            for i in self._matrix_inputs:
                if i < len(args) and isinstance(args[i], np.ndarray) and args[i].ndim == 2:
                    args[i] = np.ascontiguousarray(args[i].ravel(order="F"))
        return args

    def __call__(self, *args):
        """Evaluate; inputs in manifest order as float64 arrays (a float for a
        scalar; matrices of any order), outputs as a tuple of new arrays:
        vectors for one-column outputs, else (rows, cols) matrices.

        Raises:
            InputCheckError: an input (or, with :meth:`check_outputs`, an output) failed its check.
        """
        if self._matrix_inputs or len(args) != self._n_free:
            args = self._inputs(args)
        try:
            return self._kernel(args)
        except ValueError as exc:
            if not (len(exc.args) == 2 and exc.args[1] in _CONVERTIBLE and exc.args[0] >= 0):
                raise self._error(exc) from None
        # Not a float64 array (a list, a tuple, an int array): convert and call again.
        try:
            return self._kernel([_as_input(a, i in self._matrix_inputs) for i, a in enumerate(args)])
        except ValueError as exc:
            raise self._error(exc) from None

    def batch(self, *args):
        """Evaluate ``N`` times in one call in C: an input with a leading
        dimension ``N`` (a vector input as (N, size), a matrix as (N, rows,
        cols), a scalar as (N,)) is taken item by item, one without it is shared
        by all. Outputs get the leading dimension ``N``.

        Raises:
            InputCheckError: a shape does not fit, or an item fails its check.
        """
        if len(args) != self._n_free:
            raise CodegenError(f"{self.name}: expected {self._n_free} inputs, got {len(args)}")
        n, arrays = None, []
        for (name, r, c), a in zip(self.inputs, args):
            natural = 0 if r * c == 1 else 1 if min(r, c) == 1 else 2
            arr = np.asarray(a, dtype=float) if not (isinstance(a, np.ndarray) and a.dtype == np.float64) else a
            if arr.ndim == natural + 1:
                if n is not None and arr.shape[0] != n:
                    raise InputCheckError(self.name, name, f"a batch of {arr.shape[0]}, the other inputs of {n}")
                n = arr.shape[0]
                if natural == 2:  # each item column-major, flattened
                    arr = np.swapaxes(arr, 1, 2).reshape(n, -1)
            elif arr.ndim != natural:
                raise InputCheckError(
                    self.name, name, f"expected {r * c} values or a batch of them, got shape {arr.shape}"
                )
            elif natural == 2:
                arr = arr.ravel(order="F")
            arrays.append(float(arr) if arr.ndim == 0 else np.ascontiguousarray(arr))
        if n is None:
            raise InputCheckError(self.name, self.inputs[0][0], "no input has a leading batch dimension")
        try:
            outs = self._kernel.batch(n, arrays)
        except ValueError as exc:
            raise self._error(exc) from None
        if not self._matrix_outputs:
            return outs
        return tuple(np.swapaxes(o, 1, 2) if i in self._matrix_outputs else o for i, o in enumerate(outs))

    def rollout(self, x0: np.ndarray, U: np.ndarray) -> np.ndarray:
        """``X[r, t + 1] = f(X[r, t], U[r, t], constants)`` for a step function
        ``f(x, u, ...)``: ``x0`` (N, nx), ``U`` (N, T, nu) -> ``X`` (N, T + 1, nx).

        Raises:
            FloatingPointError: a state went non-finite (``args`` = (reason, robot, step)).
        """
        x0 = np.ascontiguousarray(x0, dtype=float)
        U = np.ascontiguousarray(U, dtype=float)
        N, T = U.shape[0], U.shape[1]
        X = np.empty((N, T + 1, x0.shape[1]))
        self._kernel.rollout(x0, U, X, N, T)
        return X


class Library:
    """A loaded generated library; functions by their short name (``"eom"``)."""

    def __init__(self, path: str, cache_dir: str | None = None):
        try:
            self._lib = ctypes.CDLL(path)
        except OSError as exc:
            raise CodegenError(f"cannot load compiled library {path}: {exc}") from exc
        self.path = path
        self._cache_dir = cache_dir
        self.manifest: dict | None = None
        self._signatures: dict[str, dict] = {}

    def attach_manifest(self, manifest: dict) -> None:
        self.manifest = manifest
        prefix = manifest["prefix"]
        self._signatures = {s["name"][len(prefix) :]: s for s in manifest["functions"]}

    def function(self, short_name: str) -> CompiledFunction:
        """A new :class:`CompiledFunction` (own buffers) for ``short_name``."""
        if short_name not in self._signatures:
            raise CodegenError(f"no generated function {short_name!r}; have {sorted(self._signatures)}")
        return CompiledFunction(self._lib, self._signatures[short_name], self._cache_dir)
