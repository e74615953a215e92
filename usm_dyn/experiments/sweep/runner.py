"""Run a sweep into a folder: draw, run what is missing, keep every row.

The folder holds ``sweep.json`` (the definition), ``rows.jsonl`` (the rows
as they came), ``results.parquet`` (the table), ``summary.md``, the figures,
and with ``keep_runs`` ``runs/<sample>-<id>.npz``.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from usm_dyn.errors import UsmError
from usm_dyn.experiments.sweep.definition import SweepDefinition
from usm_dyn.experiments.sweep.engines import Engine, LocalEngine
from usm_dyn.experiments.sweep.report import write_report
from usm_dyn.experiments.sweep.table import DEFINITION, JOURNAL, RUNS, ResultsTable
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
    definition: SweepDefinition,
    out_dir,
    *,
    engine: Engine | None = None,
    resume: bool = False,
    keep_runs: bool = False,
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
    todo = [SampleTask(s, keep_runs) for s in samples if s.index not in done]
    engine = engine or LocalEngine()
    n_ran, run_time = 0, 0.0
    varied = list(dict.fromkeys(c for s in samples for c in s.columns))
    try:
        if todo:
            with engine, _Progress(len(todo), len(samples) - len(todo), progress, stream) as bar:
                begin = time.perf_counter()
                for row in engine.rows(todo):
                    run = row.pop("_run", None)
                    if run is not None:
                        write_atomic(
                            out / RUNS / f"{row['sample']:06d}-{row['sample_id']}.npz",
                            lambda fh, data=run: fh.write(data),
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
