"""A simulated run: :class:`SimulationResult`, its ``.npz`` file and its provenance.

The file holds ``t``, ``x``, every signal and ``meta`` (JSON), written
atomically (:mod:`usm_dyn.storage`); :func:`load_result` reads it back and
says which part of a bad file is wrong.
"""

from __future__ import annotations

import datetime as _dt
import functools
import json
import platform
import zipfile
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Mapping

import numpy as np

from usm_dyn.errors import ParameterError, ResultFileError, StateError, UsmError
from usm_dyn.plant.model import UsmModel
from usm_dyn.plant.state import StateLayout
from usm_dyn.storage import write_atomic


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
    if (
        isinstance(n_joints, bool)
        or not isinstance(n_joints, (int, float))
        or not float(n_joints).is_integer()
        or not 0 <= n_joints <= _MAX_JOINTS
    ):
        raise ResultFileError(
            f"{path}: meta model.n_joints must be a whole number in 0..{_MAX_JOINTS}, got {n_joints!r}"
        )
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
        return SimulationResult(
            t=t.astype(float), x=x.astype(float), layout=StateLayout(int(n_joints)), meta=meta, signals=arrays
        )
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
