"""Resumable result tables and the progress bar shared by ``toptray bench`` and ``toptray sweep``.

A :class:`ResultTable` is a CSV file with one row per finished case, appended, flushed and
fsynced as soon as the case is done. A run killed while writing leaves at most one partial last
line; :meth:`ResultTable.done` and :meth:`ResultTable.append` drop it, so a re-run redoes that
case only and never reads it as finished. A table whose header is not the table's columns (a
file of another version of toptray) is refused, never appended to.
"""

from __future__ import annotations

import csv
import os
import sys
from dataclasses import dataclass


def progress(done: int, total: int, label: str, width: int = 30, stream=None) -> None:
    """One-line progress bar on stderr (rewritten in place)."""
    stream = stream or sys.stderr
    frac = done / total if total else 1.0
    bar = "#" * int(round(width * frac)) + "-" * (width - int(round(width * frac)))
    stream.write(f"\r{label:16s} [{bar}] {done}/{total}")
    if done >= total:
        stream.write("\n")
    stream.flush()


def fmt(x) -> str:
    """A cell as written: floats with 10 significant digits, None as an empty cell."""
    if isinstance(x, float):
        return f"{x:.10g}"
    return "" if x is None else str(x)


def reduction_pct(d, base):
    """100 (1 - d / base) [%]: how much shorter a duration d [s] is than base; None if either is."""
    return None if (d is None or base is None) else 100.0 * (1.0 - d / base)


def change_pct(d, base):
    """100 (d / base - 1) [%]: how much longer a duration d [s] is than base; None if either is."""
    return None if (d is None or base is None) else 100.0 * (d / base - 1.0)


def csv_header(path: str) -> list | None:
    """The header (first row) of the CSV file at ``path``; None if there is no file or it is empty."""
    if not os.path.isfile(path) or os.path.getsize(path) == 0:
        return None
    with open(path, newline="") as f:
        return next(csv.reader(f), [])


def key_of(case: dict, key) -> tuple:
    return tuple(fmt(case[k]) for k in key)


@dataclass
class ResultTable:
    """A CSV table of cases keyed by ``key`` columns, appended row by row (resumable)."""

    path: str
    columns: list
    key: list

    def _drop_partial_line(self) -> None:
        """Truncate an unterminated last line (a write interrupted by a kill or a full disk)."""
        if not os.path.isfile(self.path) or os.path.getsize(self.path) == 0:
            return
        with open(self.path, "rb+") as f:
            data = f.read()
            if not data.endswith(b"\n"):
                f.truncate(data.rfind(b"\n") + 1)

    def _check_header(self) -> None:
        """An existing table must have this table's columns (one written by another version of
        toptray, with other columns, would get rows that do not match its header): else
        :class:`~toptray.errors.InvalidInput` naming both."""
        header = csv_header(self.path)
        if header is not None and header != list(self.columns):
            from ..errors import InvalidInput

            raise InvalidInput(f"{self.path} has the columns {','.join(header)}, not this table's {','.join(self.columns)} "
                               "(written by another version of toptray, or for other options): move it away or choose another output")

    def rows(self) -> list[dict]:
        self._drop_partial_line()
        if not os.path.isfile(self.path):
            return []
        self._check_header()
        with open(self.path, newline="") as f:
            return [r for r in csv.DictReader(f) if None not in r.values()]

    def done(self) -> set:
        return {tuple(row[k] for k in self.key) for row in self.rows()}

    def append(self, row: dict) -> None:
        self._drop_partial_line()
        self._check_header()
        new = not os.path.isfile(self.path) or os.path.getsize(self.path) == 0
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=self.columns)
            if new:
                w.writeheader()
            w.writerow({k: fmt(row.get(k)) for k in self.columns})
            f.flush()
            os.fsync(f.fileno())


def run_cases(table: ResultTable, cases: list, label: str, one_case) -> None:
    """Append ``one_case(case)`` (a row) for every case of ``cases`` not yet in ``table``, with
    the progress bar ``label``: an interrupted run resumes where it stopped."""
    done = table.done()
    todo = [c for c in cases if key_of(c, table.key) not in done]
    progress(len(cases) - len(todo), len(cases), label)
    for i, case in enumerate(todo):
        table.append(one_case(case))
        progress(len(cases) - len(todo) + i + 1, len(cases), label)
