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
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from usm_dyn.errors import UsmError
from usm_dyn.experiments.sweep.definition import Batch, SweepDefinition, canonical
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
        """Whether every sample has a row (ok or failed)."""
        return self.n_ok + self.n_failed == self.n_samples


def run_sweep(
    definition: SweepDefinition | Batch,
    out_dir,
    *,
    engine: Engine | None = None,
    resume: bool = False,
    retry_failed: bool = False,
    keep_runs: bool = False,
    budget_s: float | None = None,
    only: tuple[str, ...] = (),
    progress: bool = True,
    stream=None,
) -> SweepResult:
    """Run ``definition``'s samples on ``engine`` and write the folder.

    Args:
        definition: What to run.
        out_dir: The sweep's folder: new or empty, or holding this same sweep
            (with ``resume``, or without when it has no row yet). A folder
            with other files, or another sweep, is refused; so is a folder
            another sweep is running into (a lock taken before anything is written).
        engine: Where the samples run (default :class:`~usm_dyn.experiments.sweep.engines.LocalEngine`,
            one worker process per core). One that is not started is started
            and closed here; one the caller started (``with engine:``) stays up.
        resume: Run only the samples missing from the folder's table (the
            folder must hold this sweep).
        retry_failed: With ``resume``, run the ``failed`` samples again too.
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
        EngineInterrupted: the engine lost samples (a scheduler that went
            away): the finished rows are kept, ``resume`` runs the rest.
    """
    start = time.perf_counter()
    if budget_s is not None and not (
        isinstance(budget_s, (int, float)) and not isinstance(budget_s, bool) and budget_s > 0
    ):
        raise UsmError(f"budget: expected a wall time > 0 [s], got {budget_s!r}")
    if retry_failed and not resume:
        raise UsmError("--retry-failed: reruns the failed samples of a sweep; give --resume too")
    samples = definition.draw()  # every sample's options checked before the folder is touched
    unknown = sorted(set(only) - {s.name for s in samples})
    if unknown:
        raise UsmError(f"only: no runs named {unknown} in this batch")
    out = Path(out_dir) if out_dir is not None and str(out_dir).strip() else None
    if resume and (out is None or not (out / DEFINITION).is_file()):
        raise UsmError(f"--resume {out_dir}: no sweep there to resume ({DEFINITION} is missing)")
    created = out is not None and not out.exists()
    out = check_output_dir(out_dir, "--out")
    spec = {**definition.to_dict(), "size": len(samples)}
    with _FolderLock(out, created):
        _claim(out, spec, resume)
        table = ResultsTable(out)
        done = table.load() if resume else {}
        stale = [i for i, row in done.items() if i >= len(samples) or not _same_sample(row, samples[i])]
        if stale:
            raise UsmError(
                f"--resume {out}: rows {stale[:5]} do not match this sweep's samples; the folder holds another sweep"
            )
        if retry_failed:
            done = {i: row for i, row in done.items() if row.get("status") == STATUS_OK}
        table.open()  # a journal that cannot be appended to is refused here, with the table as it was
        todo = [
            SampleTask(s, keep_runs, budget_s) for s in samples if s.index not in done and (not only or s.name in only)
        ]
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
                                    out / RUNS / f"{names[row['sample']]}{suffix}",
                                    lambda fh, data=data: fh.write(data),
                                )
                        table.add(row)
                        n_ran += 1
                        bar.update(row, min(engine.running(), len(todo) - n_ran))
                        run_time = time.perf_counter() - begin
        finally:
            table.close()
            if table.rows:  # the journal's rows, old and new (one may land just before an interrupt)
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
        wall,  # the summary's wall time: the two say the same
        run_time,
        engine.label,
    )


class _FolderLock:
    """An exclusive ``flock`` on the sweep's folder itself for the sweep's whole
    run: a second sweep into the same folder is refused at once, the lock goes
    with the process however it ends, and no lock file is left in the folder.

    A folder that the sweep created and that is still empty when the block
    fails (a refused claim, an unreachable scheduler) is removed again.
    """

    def __init__(self, folder: Path, created: bool):
        self.folder, self.created = folder, created

    def __enter__(self):
        import fcntl

        try:
            self._fd = os.open(self.folder, os.O_RDONLY | os.O_DIRECTORY)
        except OSError as exc:
            raise UsmError(f"--out {self.folder}: cannot open the folder: {exc.strerror or exc}") from exc
        try:
            fcntl.flock(self._fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(self._fd)
            raise UsmError(f"--out {self.folder}: another sweep is running into this folder") from None
        return self

    def __exit__(self, kind, *exc):
        import fcntl

        if kind is not None and self.created:
            try:
                self.folder.rmdir()  # only if empty: a folder with rows stays
            except OSError:
                pass
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)


def _claim(out: Path, spec: dict, resume: bool) -> None:
    """Write ``sweep.json``, or check it against ``spec`` on resume (under the folder's lock)."""
    path = out / DEFINITION
    if path.is_file():
        try:
            stored = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise UsmError(f"{path}: not a sweep definition ({exc})") from exc
        differ = _differences(stored, spec)
        # The same sweep without a row (its engine never started, say) may simply run again.
        if not resume and (differ or (out / JOURNAL).exists()):
            raise UsmError(f"--out {out}: holds a sweep already; --resume finishes it, or choose another folder")
        if differ:
            raise UsmError(f"--resume {out}: the folder's sweep differs in {differ}; give the same options")
        return
    if (out / JOURNAL).exists():
        raise UsmError(f"--out {out}: has rows but no {DEFINITION}; choose another folder")
    others = sorted(p.name for p in out.iterdir())
    if others:
        raise UsmError(
            f"--out {out}: holds files that are not a sweep's ({', '.join(others[:3])}"
            f"{', ...' if len(others) > 3 else ''}); choose an empty or new folder"
        )
    write_text_atomic(path, json.dumps(spec, indent=2, allow_nan=False, default=_json_number) + "\n")


def _differences(stored: dict, spec: dict) -> list[str]:
    """The keys in which a folder's ``sweep.json`` and this sweep's differ, the
    options compared as runs (:func:`~usm_dyn.experiments.sweep.definition.canonical`):
    a folder written before an option existed still matches."""

    def comparable(d: dict) -> dict:
        d = dict(d)
        if isinstance(d.get("fixed"), dict):
            d["fixed"] = canonical(d["fixed"])
        if isinstance(d.get("runs"), list):
            d["runs"] = [{**r, "options": canonical(r.get("options", {}))} for r in d["runs"]]
        return d

    try:
        a, b = comparable(stored), comparable(spec)
    except UsmError:  # options this version refuses: another sweep
        return ["fixed"]
    return sorted(k for k in set(a) | set(b) if a.get(k) != b.get(k))


def _same_sample(row: dict, sample) -> bool:
    """Whether a journal's row is ``sample``'s: the same id, or (a row of an older
    version, whose ids hashed every option) the same options."""
    if row.get("sample_id") == sample.sample_id:
        return True
    try:
        return canonical(json.loads(row.get("params", "{}"))) == canonical(sample.options)
    except (UsmError, ValueError, TypeError):
        return False


def _json_number(value):
    raise TypeError(f"not JSON: {value!r}")


class _Progress:
    """done / failed / running counts with an ETA (tqdm, on a terminal only)."""

    def __init__(self, total: int, already: int, enabled: bool, stream):
        from tqdm import tqdm

        stream = sys.stderr if stream is None else stream
        tty = bool(getattr(stream, "isatty", lambda: False)())
        self.failed = 0
        self._bar = tqdm(
            total=total,
            desc=f"0 failed, {already} done before",
            file=stream,
            disable=not (enabled and tty),
            unit="sample",
            mininterval=0.5,
            # the counts ride in {desc}: tqdm's {postfix} comes with a leading comma
            bar_format="samples: {n}/{total} done |{bar}| {desc} [{elapsed}, ETA {remaining}]",
        )

    def update(self, row: dict, running: int) -> None:
        self.failed += row.get("status") != STATUS_OK
        self._bar.set_description_str(f"{self.failed} failed, {running} running", refresh=False)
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
