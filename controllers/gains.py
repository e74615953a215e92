"""Validation of gain matrices, shared by every gains dataclass."""

from __future__ import annotations

import numpy as np

from usm_dyn.errors import ParameterError, summarize


def as_matrix(name: str, value, size: int | None = None) -> np.ndarray:
    """A gain as a square float64 matrix. A scalar means ``value * I`` and a
    vector means ``diag(value)`` (both need ``size`` for a scalar). The matrix is
    a read-only copy: a frozen gains dataclass holds it, and named sets are shared."""
    arr = np.array(value, dtype=float)
    if arr.ndim == 0:
        if size is None:
            raise ParameterError(f"{name}: a scalar gain needs a size")
        arr = arr * np.eye(size)
    elif arr.ndim == 1:
        arr = np.diag(arr)
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1]:
        raise ParameterError(f"{name}: expected a square matrix, a diagonal or a scalar, got shape {arr.shape}")
    if size is not None and arr.shape[0] != size:
        raise ParameterError(f"{name}: expected a {size}x{size} matrix, got {arr.shape[0]}x{arr.shape[1]}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name}: expected finite entries")
    arr.setflags(write=False)
    return arr


def positive_definite(name: str, value, size: int | None = None, semidefinite: bool = False) -> np.ndarray:
    """A symmetric positive definite (or, with ``semidefinite``, semidefinite) gain matrix,
    or a ParameterError saying why not."""
    arr = as_matrix(name, value, size)
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=1e-12):
        raise ParameterError(f"{name}: expected a symmetric matrix")
    eig = np.linalg.eigvalsh(arr)
    # a semidefinite product such as J^T D J has eigenvalues of -1e-14 by rounding alone
    floor = -1e-12 * max(1.0, float(np.abs(eig).max())) if semidefinite else 0.0
    if eig.min() < floor or (eig.min() <= 0 and not semidefinite):
        kind = "semidefinite" if semidefinite else "definite"
        raise ParameterError(f"{name}: expected a positive {kind} matrix, got smallest eigenvalue {eig.min():.6g}")
    return arr


def positive_vector(name: str, value, size: int | None = None, allow_zero: bool = False) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if size is not None and arr.size != size:
        raise ParameterError(f"{name}: expected {size} values, got {arr.size}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0) or (not allow_zero and np.any(arr == 0)):
        raise ParameterError(
            f"{name}: expected {'non-negative' if allow_zero else 'positive'} finite values, got {summarize(arr)}"
        )
    return arr


def check_size(name: str, matrix: np.ndarray, size: int) -> None:
    """Raise unless ``matrix`` is ``size`` x ``size`` (checked against the plant)."""
    if matrix.shape != (size, size):
        raise ParameterError(
            f"{name}: expected a {size}x{size} matrix for this robot (nv = {size}), got {matrix.shape}"
        )
