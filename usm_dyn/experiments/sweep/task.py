"""One sample, run where a worker runs it: its options in, its table row out.

A sample that raises (a :class:`~usm_dyn.UsmError`, an integration that
fails, or any other error of the run) gives a ``failed`` row with the
message, so that the sweep goes on; only the interpreter's own exits
(KeyboardInterrupt, SystemExit) pass through.

With a wall-time budget, a :class:`Watch` follows the run: a run that uses
up its budget stops with :class:`BudgetExceeded`, and a run that fails or
stops keeps what it got to (``t_reached_s``, and samples of its state,
pose and thrust, shipped back as ``runs/<name>.partial.npz``), because a
divergence is a result too. A watched run on CVODES advances in chunks of
:data:`~usm_dyn.simulation.native.OBSERVER_CHUNK` (its integrator restarts
there), so its results differ from an unwatched run's at the solver's tolerance.
"""

from __future__ import annotations

import dataclasses
import io
import json
import os
import socket
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from usm_dyn.errors import UsmError
from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.runs import metric_names, run_scenario, summary_metrics
from usm_dyn.experiments.sweep.definition import Sample
from usm_dyn.simulation.observers import RunObserver

#: Row columns besides the parameters and the metrics.
STATUS_OK, STATUS_FAILED = "ok", "failed"


@dataclass(frozen=True)
class SampleTask:
    """What a worker needs: the sample, whether to ship its run back, and its wall-time budget [s] (None: none)."""

    sample: Sample
    keep_run: bool = False
    budget_s: float | None = None


class BudgetExceeded(UsmError):
    """A run used up its wall-time budget."""


class Watch(RunObserver):
    """A run's wall-time budget, and what a run that fails got to: the time of
    its last accepted step [s] and samples of its state, end-effector pose and
    applied thrust every ``every`` seconds of simulated time."""

    def __init__(self, budget_s: float, every: float = 0.05):
        self.t, self.budget_s, self.start, self.every = 0.0, float(budget_s), time.perf_counter(), every
        self.samples: dict[str, list] = {"t": [], "x": [], "eta_ee": [], "eta_ee_d": [], "u_T": []}

    def update(self, t, x, signals) -> None:
        self.t = float(t)
        if not self.samples["t"] or t >= self.samples["t"][-1] + self.every:
            for key, value in (
                ("t", float(t)),
                ("x", x),
                ("eta_ee", signals.get("eta_ee")),
                ("eta_ee_d", signals.get("eta_ee_d")),
                ("u_T", signals["u_T"]),
            ):
                if value is not None:
                    self.samples[key].append(np.array(value))
        if time.perf_counter() - self.start > self.budget_s:
            raise BudgetExceeded(f"stopped after its wall-time budget of {self.budget_s:g} s at t = {t:.6g} s")

    def npz_bytes(self) -> bytes:
        arrays = {k: np.array(v) for k, v in self.samples.items() if v}
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        return buffer.getvalue()


def run_sample(task: SampleTask) -> dict:
    """Run one sample; return its row (``_run``: the npz bytes with ``keep_run``)."""
    sample = task.sample
    start = time.perf_counter()
    row = base_row(sample)
    watch = None if task.budget_s is None else Watch(task.budget_s)
    try:
        result = run_scenario(
            sample.scenario, RunOptions.from_mapping(sample.options), observers=() if watch is None else (watch,)
        )
        row["t_reached_s"] = float(result.t[-1])
        metrics = dataclasses.asdict(summary_metrics(sample.scenario, sample.sample_id, result))
        row.update({k: metrics[k] for k in metric_names(sample.scenario)})
        if task.keep_run:
            row["_run"] = _npz_bytes(result)
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as exc:  # a UsmError, a failed integration, or a bug of the run: recorded, and the sweep goes on
        row.update(status=STATUS_FAILED, error=f"{type(exc).__name__}: {exc}")
        if watch is not None:
            row["t_reached_s"] = watch.t
            if watch.samples["t"]:
                row["_partial"] = watch.npz_bytes()
    row["sample_wall_time_s"] = time.perf_counter() - start
    return row


def base_row(sample: Sample) -> dict:
    """A row with the sample's identity and parameters, status ok and no metrics yet."""
    return {
        "sample": sample.index,
        "sample_id": sample.sample_id,
        **sample.columns,
        "params": json.dumps(sample.options, sort_keys=True),
        **dict.fromkeys(metric_names(sample.scenario)),
        "t_reached_s": float("nan"),
        "sample_wall_time_s": float("nan"),
        "status": STATUS_OK,
        "error": "",
        "worker": f"{socket.gethostname()}:{os.getpid()}",
    }


def failed_row(sample: Sample, message: str) -> dict:
    """The row of a sample that did not come back (e.g. its workers died)."""
    row = base_row(sample)
    row.update(status=STATUS_FAILED, error=message, worker="")
    return row


def _npz_bytes(result) -> bytes:
    with tempfile.TemporaryDirectory(prefix="usm-sweep-run-") as tmp:
        path = Path(tmp) / "run.npz"
        result.save(path)
        return path.read_bytes()
