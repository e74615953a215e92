"""Run a sweep, or a batch of named runs, into a folder: draw, run what is missing, keep every row.

The one batch runner: ``usm sweep`` runs a :class:`~usm_dyn.experiments.sweep.definition.SweepDefinition`,
the reports and the studies a :class:`~usm_dyn.experiments.sweep.definition.Batch`.
The folder holds ``sweep.json`` (the definition), ``rows.jsonl`` (the rows
as they came), ``results.parquet`` (the table), ``summary.md``, the figures,
and with ``keep_runs`` ``runs/<name>.npz`` (a drawn sample's name is
``<sample>-<id>``); a failed run watched by a budget leaves
``runs/<name>.partial.npz``.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from usm_dyn.errors import UsmError
from usm_dyn.experiments.sweep.definition import Batch, SweepDefinition
from usm_dyn.experiments.sweep.engines import Engine, LocalEngine, SerialEngine
from usm_dyn.experiments.sweep.report import write_report
from usm_dyn.experiments.sweep.table import DEFINITION, JOURNAL, RUNS, TABLE, ResultsTable
from usm_dyn.experiments.sweep.task import STATUS_OK, SampleTask
from usm_dyn.storage import check_output_dir, write_atomic, write_text_atomic


@dataclass(frozen=True)
class SweepResult:
    """What a sweep left in its folder.

    Attributes:
        out_dir: The folder.
        table: ``results.parquet``.
        files: Every file written at the end (summary, figures).
        n_samples: Samples of the definition.
        n_ok, n_failed: Rows of each status in the table.
        n_ran: Samples run by this call (the others were there already).
        wall_time_s: Wall time of this call [s].
        run_time_s: Of which running the samples: from the first submission to
            the last row written [s] (the engine's start-up, the draw and the
            summary and figures excluded).
        engine: The engine's description.
    """

    out_dir: Path
    table: Path
    files: tuple[Path, ...]
    n_samples: int
    n_ok: int
    n_failed: int
    n_ran: int
    wall_time_s: float
    run_time_s: float
    engine: str

    @property
    def complete(self) -> bool:
        return self.n_ok + self.n_failed == self.n_samples


def run_sweep(
    definition: SweepDefinition | Batch,
    out_dir,
    *,
    engine: Engine | None = None,
    resume: bool = False,
    keep_runs: bool = False,
    budget_s: float | None = None,
    only: tuple[str, ...] = (),
    progress: bool = True,
    stream=None,
) -> SweepResult:
    """Run ``definition``'s samples on ``engine`` and write the folder.

    Args:
        definition: What to run.
        out_dir: The sweep's folder; it must be new or empty, or hold this
            same sweep: with ``resume``, or without when it has no row yet.
        engine: Where the samples run (default :class:`~usm_dyn.experiments.sweep.engines.LocalEngine`,
            one worker process per core). One that is not started is started
            and closed here; one the caller started (``with engine:``) stays up.
        resume: Run only the samples missing from the folder's table.
        keep_runs: Also write each run's ``.npz`` under ``runs/``.
        budget_s: Wall-time budget of each sample [s] (None: none); a sample
            past it fails, and a failed sample keeps what it got to (see
            :mod:`usm_dyn.experiments.sweep.task`).
        only: Run only the samples of these names (a batch's), the others stay missing.
        progress: Show a progress bar (on a terminal only).
        stream: Where the bar is drawn (default standard error).

    Raises:
        UsmError: a bad folder, a ``resume`` whose definition differs, or
            samples whose options do not apply (before anything runs).
    """
    start = time.perf_counter()
    out = check_output_dir(out_dir, "--out")
    samples = definition.draw()
    spec = {**definition.to_dict(), "size": len(samples)}
    table = ResultsTable(out)
    _claim(out, spec, resume)
    done = table.load() if resume else {}
    stale = [i for i, row in done.items() if i >= len(samples) or row.get("sample_id") != samples[i].sample_id]
    if stale:
        raise UsmError(
            f"--resume {out}: rows {stale[:5]} do not match this sweep's samples; the folder holds another sweep"
        )
    if budget_s is not None and not (isinstance(budget_s, (int, float)) and budget_s > 0):
        raise UsmError(f"budget: expected a wall time > 0 [s], got {budget_s!r}")
    unknown = sorted(set(only) - {s.name for s in samples})
    if unknown:
        raise UsmError(f"only: no runs named {unknown} in this batch")
    todo = [SampleTask(s, keep_runs, budget_s) for s in samples if s.index not in done and (not only or s.name in only)]
    names = {s.index: s.name for s in samples}
    engine = engine or LocalEngine()
    n_ran, run_time = 0, 0.0
    varied = [] if isinstance(definition, Batch) else list(dict.fromkeys(c for s in samples for c in s.columns))
    try:
        if todo:
            with engine, _Progress(len(todo), len(samples) - len(todo), progress, stream) as bar:
                begin = time.perf_counter()
                for row in engine.rows(todo):
                    for key, suffix in (("_run", ".npz"), ("_partial", ".partial.npz")):
                        data = row.pop(key, None)
                        if data is not None:
                            write_atomic(
                                out / RUNS / f"{names[row['sample']]}{suffix}", lambda fh, data=data: fh.write(data)
                            )
                    table.add(row)
                    n_ran += 1
                    bar.update(row, min(engine.running(), len(todo) - n_ran))
                    run_time = time.perf_counter() - begin
    finally:
        table.close()
        if table.rows:
            table.write()
    rows = [table.rows[k] for k in sorted(table.rows)]
    wall = time.perf_counter() - start
    files = tuple(write_report(out, spec, rows, varied, engine.label, wall))
    n_ok = sum(r.get("status") == STATUS_OK for r in rows)
    return SweepResult(
        out,
        table.path,
        files,
        len(samples),
        n_ok,
        len(rows) - n_ok,
        n_ran,
        time.perf_counter() - start,
        run_time,
        engine.label,
    )


def _claim(out: Path, spec: dict, resume: bool) -> None:
    """Write ``sweep.json``, or check it against ``spec`` on resume."""
    path = out / DEFINITION
    if path.is_file():
        try:
            stored = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise UsmError(f"{path}: not a sweep definition ({exc})") from exc
        differ = sorted(k for k in set(stored) | set(spec) if stored.get(k) != spec.get(k))
        # The same sweep without a row (its engine never started, say) may simply run again.
        if not resume and (differ or (out / JOURNAL).exists()):
            raise UsmError(f"--out {out}: holds a sweep already; --resume finishes it, or choose another folder")
        if differ:
            raise UsmError(f"--resume {out}: the folder's sweep differs in {differ}; give the same options")
        return
    if (out / JOURNAL).exists():
        raise UsmError(f"--out {out}: has rows but no {DEFINITION}; choose another folder")
    if resume and any(out.iterdir()):
        raise UsmError(f"--resume {out}: no sweep to resume here ({DEFINITION} is missing)")
    write_text_atomic(path, json.dumps(spec, indent=2, allow_nan=True) + "\n")


class _Progress:
    """done / failed / running counts with an ETA (tqdm, on a terminal only)."""

    def __init__(self, total: int, already: int, enabled: bool, stream):
        from tqdm import tqdm

        stream = sys.stderr if stream is None else stream
        tty = bool(getattr(stream, "isatty", lambda: False)())
        self.failed = 0
        self._bar = tqdm(
            total=total,
            desc="samples",
            file=stream,
            disable=not (enabled and tty),
            unit="sample",
            mininterval=0.5,
            bar_format="{desc}: {n}/{total} done |{bar}|{postfix} [{elapsed}, ETA {remaining}]",
        )
        self._bar.set_postfix_str(f"0 failed, {already} done before")

    def update(self, row: dict, running: int) -> None:
        self.failed += row.get("status") != STATUS_OK
        self._bar.set_postfix_str(f"{self.failed} failed, {running} running", refresh=False)
        self._bar.update(1)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._bar.close()


def run_batch(
    batch: Batch,
    out_dir,
    *,
    jobs: int = 1,
    budget_s: float | None = None,
    only: tuple[str, ...] = (),
    progress: bool = True,
) -> SweepResult:
    """Run a :class:`~usm_dyn.experiments.sweep.definition.Batch` (a report's
    or a study's runs) into ``out_dir``, keeping every run: the runs missing
    from the folder only, when it holds this batch already.

    Args:
        batch: The named runs.
        out_dir: The batch's folder.
        jobs: Runs at once: 1 in this process, more on a local Dask cluster of that many workers.
        budget_s: Wall-time budget of each run [s] (None: none).
        only: Run only these names.
        progress: Show a progress bar (on a terminal only).
    """
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise UsmError(f"jobs: expected an integer >= 1, got {jobs!r}")
    out = Path(out_dir)
    engine = SerialEngine() if jobs == 1 else LocalEngine(jobs)
    return run_sweep(
        batch,
        out,
        engine=engine,
        resume=(out / DEFINITION).is_file(),
        keep_runs=True,
        budget_s=budget_s,
        only=only,
        progress=progress,
    )


def load_run(out_dir, name: str):
    """The run ``name`` of the batch in ``out_dir``: its
    :class:`~usm_dyn.simulation.result.SimulationResult`; or, where it failed,
    its row (``status``, ``error``, ``t_reached_s``, ``wall_time_s`` and, when
    it was watched by a budget, ``partial``: the samples it got to, by name);
    or None when it has not run."""
    from usm_dyn.experiments.sweep.table import read_table
    from usm_dyn.simulation.result import load_result

    out = Path(out_dir)
    if (out / RUNS / f"{name}.npz").is_file():
        return load_result(out / RUNS / f"{name}.npz")
    try:
        names = [r["name"] for r in json.loads((out / DEFINITION).read_text())["runs"]]
    except (OSError, ValueError, KeyError):
        return None
    if name not in names or not (out / TABLE).is_file():
        return None
    rows = {r["sample"]: r for r in read_table(out)}
    row = rows.get(names.index(name))
    if row is None:
        return None
    record = {**row, "wall_time_s": row.get("sample_wall_time_s")}
    partial = out / RUNS / f"{name}.partial.npz"
    if partial.is_file():
        import numpy as np

        with np.load(partial) as data:
            record["partial"] = {k: data[k] for k in data.files}
    return record
