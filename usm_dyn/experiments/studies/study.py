"""Named batches of thesis-motion runs behind the docs' studies (``docs/actuators.md``, ``docs/full-aidc.md``).

Each run is saved as ``<name>.npz`` in the study's folder, atomically; a run
that fails (it diverges, or uses up its wall-time budget) is kept as
``<name>.json`` with its error and the simulated time it reached, and
``<name>.partial.npz`` with samples of what it got to, because a divergence
is a result too. :func:`run_study` makes only the runs missing
from the folder, several at once in separate processes, so an interrupted
study resumes where it stopped.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from usm_dyn.errors import UsmError
from usm_dyn.simulation.observers import RunObserver
from usm_dyn.storage import write_atomic, write_text_atomic

#: Default wall-time budget of one run [s].
BUDGET_S = 600.0


@dataclass(frozen=True)
class StudyRun:
    """One run of a study.

    Attributes:
        name: File name of its result (no suffix).
        controller: ``usm simulate thesis-motion --controller`` name.
        t_final: Duration [s].
        options: Further keyword arguments of
            :func:`~usm_dyn.experiments.thesis_motion.thesis_motion` (picklable).
        label: How the study's tables name the controller.
        case: How the study's tables name the rest (actuation, model error).
    """

    name: str
    controller: str
    t_final: float
    options: dict = field(default_factory=dict)
    label: str = ""
    case: str = ""


class StudyBudgetExceeded(UsmError):
    """A study run used up its wall-time budget."""


class _Watch(RunObserver):
    """The run's wall-time budget, and what a run that fails got to: the time
    of its last accepted step [s] and samples of its state, end-effector pose
    and applied thrust every ``every`` seconds of simulated time."""

    def __init__(self, budget_s: float, every: float = 0.05):
        self.t, self.budget_s, self.start, self.every = 0.0, budget_s, time.perf_counter(), every
        self.samples: dict[str, list] = {"t": [], "x": [], "eta_ee": [], "eta_ee_d": [], "u_T": []}

    def update(self, t, x, signals) -> None:
        self.t = float(t)
        if not self.samples["t"] or t >= self.samples["t"][-1] + self.every:
            for key, value in (
                ("t", float(t)),
                ("x", np.array(x)),
                ("eta_ee", signals["eta_ee"]),
                ("eta_ee_d", signals["eta_ee_d"]),
                ("u_T", signals["u_T"]),
            ):
                self.samples[key].append(np.array(value))
        if time.perf_counter() - self.start > self.budget_s:
            raise StudyBudgetExceeded(f"stopped after its wall-time budget of {self.budget_s:g} s")

    def save(self, path: Path) -> None:
        """The samples as an ``.npz`` (atomically)."""
        arrays = {k: np.array(v) for k, v in self.samples.items() if v}
        write_atomic(path, lambda fh: np.savez_compressed(fh, **arrays))


def run_one(run: StudyRun, out_dir: str, backend: str, budget_s: float) -> str:
    """Make one run and write its file; returns a one-line report."""
    from usm_dyn.experiments.thesis_motion import thesis_motion

    last = _Watch(budget_s)
    start = time.perf_counter()
    try:
        result = thesis_motion(run.controller, t_final=run.t_final, backend=backend, observers=(last,), **run.options)
    except UsmError as exc:
        record = {
            "name": run.name,
            "status": "stopped" if isinstance(exc, StudyBudgetExceeded) else "failed",
            "t_reached_s": last.t,
            "error": str(exc),
            "wall_time_s": time.perf_counter() - start,
        }
        # What the run reached is kept beside the record (the partial samples first: the record marks it done).
        last.save(Path(out_dir) / f"{run.name}.partial.npz")
        write_text_atomic(Path(out_dir) / f"{run.name}.json", json.dumps(record, indent=1))
        return f"{run.name}: {record['status']} at t = {last.t:.2f} s ({exc})"
    result.save(Path(out_dir) / f"{run.name}.npz")
    return f"{run.name}: done in {time.perf_counter() - start:.0f} s"


def is_done(out_dir: str | Path, name: str) -> bool:
    """Whether the run ``name`` has a file (a result or a failure record) in ``out_dir``."""
    out = Path(out_dir)
    return (out / f"{name}.npz").exists() or (out / f"{name}.json").exists()


def run_study(
    runs,
    out_dir: str | Path,
    jobs: int = 1,
    backend: str = "compiled",
    only: tuple[str, ...] = (),
    budget_s: float = BUDGET_S,
) -> None:
    """Make the runs missing from ``out_dir``, ``jobs`` at a time (one process each), in order.

    Args:
        runs: The study's :class:`StudyRun` list.
        out_dir: Folder of the result files.
        jobs: Runs at once.
        backend: Model evaluation (``compiled``: the generated model functions and loops).
        only: Run names to make (default all).
        budget_s: Wall-time budget of each run [s].
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    todo = [r for r in runs if not is_done(out, r.name) and (not only or r.name in only)]
    with ProcessPoolExecutor(max_workers=max(int(jobs), 1)) as pool:
        futures = [pool.submit(run_one, r, str(out), backend, budget_s) for r in todo]
        for f in futures:
            print(f.result(), flush=True)


def load_run(out_dir: str | Path, name: str):
    """The saved run ``name``: a :class:`~usm_dyn.simulation.result.SimulationResult`,
    its failure record (a dict; ``"partial"`` holds the samples it got to, by
    name, when they were saved), or None when it has not been made."""
    from usm_dyn.simulation.result import load_result

    out = Path(out_dir)
    if (out / f"{name}.json").exists():
        record = json.loads((out / f"{name}.json").read_text())
        partial = out / f"{name}.partial.npz"
        if partial.exists():
            with np.load(partial) as data:
                record["partial"] = {k: data[k] for k in data.files}
        return record
    if (out / f"{name}.npz").exists():
        return load_result(out / f"{name}.npz")
    return None
