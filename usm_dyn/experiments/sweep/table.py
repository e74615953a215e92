"""The results of a sweep on disk: a journal of rows and ``results.parquet``.

Every row is appended to ``rows.jsonl`` (flushed and synced) the moment it
arrives; ``results.parquet`` is then rewritten atomically (temporary file,
then rename) from the rows, at most every ``rewrite_every`` seconds and
at the end. An interrupted sweep thus keeps every finished row, and its
table is whole at every instant. The journal is what ``--resume`` reads;
a last line cut short by a crash is dropped.
"""

from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

from usm_dyn.errors import ResultFileError, UsmError
from usm_dyn.storage import write_atomic

#: The files of a sweep folder.
DEFINITION, JOURNAL, TABLE, RUNS = "sweep.json", "rows.jsonl", "results.parquet", "runs"


class ResultsTable:
    """The rows of one sweep folder, by sample index.

    Args:
        out_dir: The sweep's folder.
        rewrite_every: Least time between two rewrites of the parquet table [s].
    """

    def __init__(self, out_dir: str | os.PathLike, rewrite_every: float = 1.0):
        self.out_dir = Path(out_dir)
        self.rows: dict[int, dict] = {}
        self._rewrite_every = float(rewrite_every)
        self._last_write = -math.inf
        self._journal = None

    @property
    def path(self) -> Path:
        return self.out_dir / TABLE

    def load(self) -> dict[int, dict]:
        """Read the journal's rows (the last of a repeated sample wins)."""
        journal = self.out_dir / JOURNAL
        if not journal.exists():
            return self.rows
        try:
            data = journal.read_bytes()
        except OSError as exc:
            raise UsmError(f"cannot read the journal {journal}: {exc.strerror or exc}") from exc
        complete, _, partial = data.rpartition(b"\n")
        if partial:  # a last line cut short by a crash: drop it, and that sample runs again
            try:
                with open(journal, "r+b") as fh:
                    fh.truncate(len(complete) + 1 if complete else 0)
            except OSError as exc:
                raise UsmError(f"cannot mend the journal {journal}: {exc.strerror or exc}") from exc
        for number, line in enumerate(complete.split(b"\n") if complete else [], 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
                self.rows[int(row["sample"])] = row
            except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                raise ResultFileError(f"{journal}: line {number} is not a row; the journal is damaged") from None
        return self.rows

    def add(self, row: dict) -> None:
        """Append ``row`` to the journal, then rewrite the table if it is due."""
        # In memory first: an interrupt before the journal has it still leaves it in the table
        # (and --resume, which reads the journal, runs it again).
        self.rows[int(row["sample"])] = row
        if self._journal is None:
            self.open()
        try:
            self._journal.write(json.dumps(row, allow_nan=True).encode() + b"\n")
            self._journal.flush()
            os.fsync(self._journal.fileno())
        except OSError as exc:
            raise UsmError(f"cannot write {self.out_dir / JOURNAL}: {exc.strerror or exc}") from exc
        if time.monotonic() - self._last_write >= self._rewrite_every:
            self.write()

    def open(self) -> None:
        """Open the journal for appending, or a UsmError (a folder in its place, no permission)."""
        if self._journal is None:
            path = self.out_dir / JOURNAL
            try:
                self.out_dir.mkdir(parents=True, exist_ok=True)
                self._journal = open(path, "ab")
            except OSError as exc:
                raise UsmError(f"cannot append to the journal {path}: {exc.strerror or exc}") from exc

    def write(self) -> Path:
        """Rewrite ``results.parquet`` from the rows, in sample order (atomically)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        rows = [self.rows[k] for k in sorted(self.rows)]
        columns = _column_order(rows)
        table = pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in rows], schema=_schema(rows, columns))
        write_atomic(self.path, lambda fh: pq.write_table(table, fh))
        self._last_write = time.monotonic()
        return self.path

    def close(self) -> None:
        """Close the journal; an empty one is removed (nothing ran, the folder stays as it was)."""
        if self._journal is not None:
            empty = self._journal.tell() == 0
            self._journal.close()
            self._journal = None
            if empty:
                (self.out_dir / JOURNAL).unlink(missing_ok=True)


def _column_order(rows: list[dict]) -> list[str]:
    order: dict[str, None] = {}
    for row in rows:
        order.update(dict.fromkeys(k for k in row if not k.startswith("_")))
    return list(order)


def _schema(rows: list[dict], columns: list[str]):
    """Column types from the values: int64, float64 (NaN kept), bool or string."""
    import pyarrow as pa

    fields = []
    for c in columns:
        values = [r.get(c) for r in rows if r.get(c) is not None]
        if values and all(isinstance(v, bool) for v in values):
            kind = pa.bool_()
        elif values and all(isinstance(v, int) and not isinstance(v, bool) for v in values):
            kind = pa.int64()
        elif all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
            kind = pa.float64()
        else:
            kind = pa.string()
        fields.append(pa.field(c, kind))
    return pa.schema(fields)


def read_table(out_dir: str | os.PathLike) -> list[dict]:
    """The rows of a sweep's ``results.parquet``, in sample order."""
    import pyarrow.parquet as pq

    path = Path(out_dir) / TABLE
    if not path.is_file():
        raise ResultFileError(f"{path}: no such table; run the sweep first")
    return pq.read_table(path).to_pylist()
