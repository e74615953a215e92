"""The bare-metal example's check: the commands sent by two builds of one step agree.

``python -m usm_dyn.experiments.embedded_check STEP_DIR A.bin B.bin`` reads what
``codegen/example/baremetal/main.c`` sent (per sample: the status, the timer
counts the step took, ``u_T``, ``u_J`` and the controller's states, raw little-endian reals of the step's
precision) from two runs (the Cortex-M7 under QEMU, the host) and exits
non-zero unless both hold every sample, every status is 0 and every value agrees
to 1e-9 relative to its signal's largest magnitude (1e-5 in float).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from usm_dyn.errors import UsmError


def read_samples(step_dir, path) -> dict:
    """``{"status", "elapsed", "u_T", "u_J", "state"}`` (rows: samples) from a run's bytes
    (``elapsed``: the platform's timer counts that the step took, 0 on the host)."""
    m = json.loads((Path(step_dir) / "manifest.json").read_text())
    s = m["sizes"]
    real = np.dtype("<f4" if m["precision"] == "float" else "<f8")
    sizes = {"u_T": s["n_u_T"], "u_J": s["n_u_J"], "state": s["n_state"]}
    row = np.dtype([("status", "<i4"), ("elapsed", "<u4"), *((k, real, (n,)) for k, n in sizes.items())])
    data = Path(path).read_bytes()
    if len(data) % row.itemsize:
        raise UsmError(f"{path}: {len(data)} bytes is not a whole number of {row.itemsize}-byte samples")
    rows = np.frombuffer(data, dtype=row)
    return {k: np.asarray(rows[k]) for k in row.names}


def compare(step_dir, a, b) -> float:
    """The largest relative difference between two runs' samples (UsmError where they cannot agree)."""
    ra, rb = read_samples(step_dir, a), read_samples(step_dir, b)
    if ra["status"].size != rb["status"].size or ra["status"].size == 0:
        raise UsmError(f"{a} holds {ra['status'].size} samples, {b} {rb['status'].size}")
    if np.any(ra["status"] != 0) or np.any(rb["status"] != 0):
        raise UsmError(f"a step failed: statuses {set(ra['status'].tolist()) | set(rb['status'].tolist())}")
    worst = 0.0
    for key in ("u_T", "u_J", "state"):
        scale = max(np.abs(rb[key]).max(), 1.0)
        worst = max(worst, float(np.abs(ra[key] - rb[key]).max() / scale))
    return worst


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 3:
        print(__doc__.strip().splitlines()[2], file=sys.stderr)
        return 2
    precision = json.loads((Path(args[0]) / "manifest.json").read_text())["precision"]
    tol = 1e-5 if precision == "float" else 1e-9
    try:
        worst = compare(*args)
    except UsmError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    n = read_samples(args[0], args[1])["status"].size
    print(f"{n} samples: largest relative difference {worst:.3g} (tolerance {tol:g})")
    return 0 if worst <= tol else 1


if __name__ == "__main__":
    raise SystemExit(main())
