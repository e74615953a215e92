"""One sample, run where a worker runs it: its options in, its table row out.

A sample that raises (a :class:`~usm_dyn.UsmError`, an integration that
fails, or any other error of the run) gives a ``failed`` row with the
message, so that the sweep goes on; only the interpreter's own exits
(KeyboardInterrupt, SystemExit) pass through.
"""

from __future__ import annotations

import dataclasses
import json
import os
import socket
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from usm_dyn.experiments.options import RunOptions
from usm_dyn.experiments.runs import metric_names, run_scenario, summary_metrics
from usm_dyn.experiments.sweep.definition import Sample

#: Row columns besides the parameters and the metrics.
STATUS_OK, STATUS_FAILED = "ok", "failed"


@dataclass(frozen=True)
class SampleTask:
    """What a worker needs: the sample, and whether to ship its run back."""

    sample: Sample
    keep_run: bool = False


def run_sample(task: SampleTask) -> dict:
    """Run one sample; return its row (``_run``: the npz bytes with ``keep_run``)."""
    sample = task.sample
    start = time.perf_counter()
    row = base_row(sample)
    try:
        result = run_scenario(sample.scenario, RunOptions.from_mapping(sample.options))
        metrics = dataclasses.asdict(summary_metrics(sample.scenario, sample.sample_id, result))
        row.update({k: metrics[k] for k in metric_names(sample.scenario)})
        if task.keep_run:
            row["_run"] = _npz_bytes(result)
    except (KeyboardInterrupt, SystemExit):
        raise
    except Exception as exc:  # a UsmError, a failed integration, or a bug of the run: recorded, and the sweep goes on
        row.update(status=STATUS_FAILED, error=f"{type(exc).__name__}: {exc}")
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
