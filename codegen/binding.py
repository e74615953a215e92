"""ctypes binding of a generated library, with preallocated buffers.

A casadi-generated function has the C signature
``int f(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem)``.
Each :class:`CompiledFunction` owns its argument and result buffers and its
work arrays, allocated once, so a call is one copy per input, one foreign
call and one copy per output (about 2-4 us). The buffers make an instance
**not thread safe**; use one model object per thread.
"""

from __future__ import annotations

import ctypes

import numpy as np

from usm_dyn.errors import CodegenError

_REAL_P = ctypes.POINTER(ctypes.c_double)


class CompiledFunction:
    """One generated function, called with numpy arrays.

    Args:
        lib: The loaded shared library.
        sig: The function's signature from the manifest.
    """

    def __init__(self, lib: ctypes.CDLL, sig: dict):
        self.name = sig["name"]
        try:
            self._f = getattr(lib, self.name)
        except AttributeError as exc:
            raise CodegenError(f"compiled library lacks {self.name}; regenerate the cache") from exc
        self._f.restype = ctypes.c_int
        self._f.argtypes = [ctypes.c_void_p] * 4 + [ctypes.c_int]
        work = sig["work"]
        self.inputs = [(d["name"], d["rows"], d["cols"]) for d in sig["inputs"]]
        self.outputs = [(d["name"], d["rows"], d["cols"]) for d in sig["outputs"]]
        self._in = [np.zeros(r * c) for _, r, c in self.inputs]
        self._out = [np.zeros(r * c) for _, r, c in self.outputs]
        self._arg = (_REAL_P * max(work["sz_arg"], 1))(*[b.ctypes.data_as(_REAL_P) for b in self._in])
        self._res = (_REAL_P * max(work["sz_res"], 1))(*[b.ctypes.data_as(_REAL_P) for b in self._out])
        self._iw = (ctypes.c_longlong * max(work["sz_iw"], 1))()
        self._w = (ctypes.c_double * max(work["sz_w"], 1))()
        self._args = (self._arg, self._res, self._iw, self._w, 0)
        self._shapes = [(r, c) for _, r, c in self.outputs]
        self._n_free = len(self._in)

    def bind(self, *constants) -> "CompiledFunction":
        """Write the *last* ``len(constants)`` inputs once; later calls then
        pass only the leading inputs (fewer copies on a hot path). Returns self."""
        n_free = len(self._in) - len(constants)
        if n_free < 0:
            raise CodegenError(f"{self.name}: {len(constants)} constants for {len(self._in)} inputs")
        for buf, a in zip(self._in[n_free:], constants):
            buf[:] = np.asarray(a, dtype=float).ravel(order="F")
        self._n_free = n_free
        return self

    def __call__(self, *args):
        """Evaluate; inputs in manifest order (vectors, or matrices in any
        order, taken column-major), outputs as a tuple of arrays: vectors
        for one-column outputs, else (rows, cols) matrices."""
        if len(args) != self._n_free:
            raise CodegenError(
                f"{self.name}: expected {self._n_free} inputs {[n for n, _, _ in self.inputs[: self._n_free]]}"
            )
        for buf, a in zip(self._in, args):
            if isinstance(a, np.ndarray) and a.ndim == 2:
                a = a.ravel(order="F")
            buf[:] = a
        if self._f(*self._args) != 0:
            raise CodegenError(f"{self.name} returned an error")
        return tuple(
            buf.copy() if c == 1 else buf.reshape((r, c), order="F").copy()
            for buf, (r, c) in zip(self._out, self._shapes)
        )


class Library:
    """A loaded generated library; functions by their short name (``"eom"``)."""

    def __init__(self, path: str):
        try:
            self._lib = ctypes.CDLL(path)
        except OSError as exc:
            raise CodegenError(f"cannot load compiled library {path}: {exc}") from exc
        self.path = path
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
        return CompiledFunction(self._lib, self._signatures[short_name])
