"""The tidy results table: JSON lines appended atomically, a CSV and a JSON export beside it.

The columns are documented in :mod:`furprt.reports.columns` (``furprt keys --columns``); rows
of an older naming are read under the current names.

Each row is appended with one ``write`` on an ``O_APPEND`` descriptor under an exclusive lock
and fsynced, so concurrent writers never interleave and a killed run loses at most the row it
was writing. On open, a torn last line (a run killed mid-write) is cut off, so an interrupted
study resumes without losing or duplicating rows.
"""
from __future__ import annotations

import csv
import fcntl
import io
import json
import os
from pathlib import Path

from furprt.io import atomic_write_json, atomic_write_text

__all__ = ["ResultsTable", "certified_rmse"]


def certified_rmse(row: dict, mode: str = "direct"):
    """The RMSE a row can be held to: its noise-corrected value ``{mode}_rmse``, or at the noise
    floor its upper limit ``{mode}_rmse_upper``."""
    if row.get(f"{mode}_rmse_at_floor"):
        return row.get(f"{mode}_rmse_upper")
    return row.get(f"{mode}_rmse")


class ResultsTable:
    def __init__(self, folder):
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.path = self.folder / "results.jsonl"
        self._repair()

    def _repair(self):
        if not self.path.exists():
            return
        with open(self.path, "rb+") as fh:
            fcntl.flock(fh, fcntl.LOCK_EX)
            data = fh.read()
            good = data.rfind(b"\n") + 1
            # drop a torn tail, and any line that does not parse
            lines, keep = data[:good].split(b"\n")[:-1], []
            for ln in lines:
                try:
                    json.loads(ln)
                    keep.append(ln)
                except ValueError:
                    pass
            clean = b"".join(l + b"\n" for l in keep)
            if clean != data:
                fh.seek(0); fh.write(clean); fh.truncate(); fh.flush(); os.fsync(fh.fileno())
            fcntl.flock(fh, fcntl.LOCK_UN)

    def rows(self) -> list[dict]:
        """The rows, each under the current column names (:func:`furprt.reports.columns.upgrade_row`)."""
        from .columns import upgrade_row
        if not self.path.exists():
            return []
        out = []
        for ln in self.path.read_text().splitlines():
            try:
                out.append(upgrade_row(json.loads(ln)))
            except ValueError:
                continue
        return out

    def done_keys(self) -> set[str]:
        return {r["key"] for r in self.rows()}

    def append(self, row: dict) -> None:
        line = (json.dumps(row, sort_keys=True, default=str) + "\n").encode()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)  # mode & ~umask
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            os.write(fd, line)
            os.fsync(fd)
            fcntl.flock(fd, fcntl.LOCK_UN)
        finally:
            os.close(fd)

    def export(self) -> tuple[Path, Path]:
        rows = self.rows()
        keys = []
        for r in rows:
            for k in r:
                if k not in keys and not isinstance(r[k], (dict, list)):
                    keys.append(k)
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in keys})
        c = atomic_write_text(self.folder / "results.csv", buf.getvalue())
        j = atomic_write_json(self.folder / "results.json", rows)
        return c, j
