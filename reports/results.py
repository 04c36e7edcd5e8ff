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
import math
import os
from pathlib import Path

from furprt.io import atomic_write_json, atomic_write_text

from .columns import upgrade_row


__all__ = ["ResultsTable", "certified", "certified_rmse", "display", "total_se", "compare_rows"]


def _has_total(row: dict, column: str) -> bool:
    return f"{column}_total_at_floor" in row


def certified(row: dict, column: str):
    """The value of metric column ``column`` (e.g. ``direct_rmse``) a bound can be held to: the
    row's value, or at the noise floor its limit (upper for a lower-is-better metric, lower for
    PSNR). The noise floor is the total one (the pixels' noise and the transfer's sampling,
    ``{column}_total_at_floor``) where the row has it, else the pixel one (rows measured before
    seed replicates); a metric without a noise-corrected value is its value.

    Parameters
    ----------
    row : a result row.
    column : a metric's value column, ``REF_METRIC`` (or ``REF_METRIC_frame``).

    Returns
    -------
    float (None where the row lacks the column).

    Examples
    --------
    >>> certified({"direct_rmse": 0.01, "direct_rmse_at_floor": False, "direct_rmse_total_at_floor": True,
    ...            "direct_rmse_total_upper": 0.03}, "direct_rmse")
    0.03
    >>> certified({"direct_rmse": 0.01, "direct_rmse_at_floor": False}, "direct_rmse")
    0.01
    """
    if _has_total(row, column):
        return row.get(f"{column}_total_upper") if _truth(row.get(f"{column}_total_at_floor")) else row.get(column)
    if _truth(row.get(f"{column}_at_floor")):
        return row.get(f"{column}_upper")
    return row.get(column)


def certified_rmse(row: dict, mode: str = "direct"):
    """The RMSE a row can be held to: :func:`certified` of ``{mode}_rmse`` (its noise-corrected
    value, or at the total noise floor its upper limit).

    Parameters
    ----------
    row : a result row.
    mode : the ground truth (``direct`` or ``full``).

    Returns
    -------
    float or None (the row has no such RMSE).

    Examples
    --------
    >>> certified_rmse({"direct_rmse": 0.01, "direct_rmse_total_at_floor": False})
    0.01
    """
    return certified(row, f"{mode}_rmse")


def display(row: dict, column: str):
    """``column``'s value as text with the uncertainty every table shows: ``{column}_total_display``
    (value ± total SE) where the row has it, else ``{column}_display``, else None.

    Parameters
    ----------
    row : a result row.
    column : a metric column, e.g. ``direct_rmse``.

    Returns
    -------
    str or None.

    Examples
    --------
    >>> display({"direct_rmse_display": "0.01 ± 0.001", "direct_rmse_total_display": "0.01 ± 0.002"}, "direct_rmse")
    '0.01 ± 0.002'
    """
    return row.get(f"{column}_total_display", row.get(f"{column}_display"))


def total_se(row: dict, column: str) -> float:
    """The standard error a claim about ``column`` is judged with: ``{column}_total_se`` (pixels and
    transfer sampling) where it is estimated, else ``{column}_se`` (NaN where there is none).

    Parameters
    ----------
    row : a result row.
    column : a metric column, e.g. ``direct_rmse``.

    Returns
    -------
    float.

    Examples
    --------
    >>> total_se({"direct_rmse_se": 0.001, "direct_rmse_total_se": float("nan")}, "direct_rmse")
    0.001
    """
    t = _num(row.get(f"{column}_total_se"))
    return t if math.isfinite(t) else _num(row.get(f"{column}_se"))


def compare_rows(a: dict, b: dict, column: str = "direct_rmse", *, sigmas: float = 2.0) -> dict:
    """Whether two rows' values of ``column`` differ, and by how much at most ("within X %").

    The difference's standard error is sqrt(SE_a^2 + SE_b^2) of the total standard errors
    (:func:`total_se`): it treats the two rows' noise as independent, which overstates it when
    they share the ground truth and the view (their noise then partly cancels), so a
    difference is called one conservatively, and so is a "within" bound.

    Parameters
    ----------
    a, b : result rows; ``b`` is the reference of the relative difference.
    column : the metric's value column.
    sigmas : how many standard errors a difference must exceed to be one.

    Returns
    -------
    dict: ``difference`` (a - b), ``se`` (its standard error), ``relative`` ((a - b) / b),
    ``within`` (the bound of |a - b| / b: (|a - b| + sigmas SE) / |b|), ``differ`` (bool:
    |a - b| > sigmas SE), ``total`` (whether both SEs hold the transfer's sampling).

    Examples
    --------
    >>> r = lambda v, se, sd: {"direct_rmse": v, "direct_rmse_se": se, "direct_rmse_total_se": (se**2 + sd**2) ** 0.5}
    >>> compare_rows(r(0.0103, 1e-4, 0.0), r(0.0100, 1e-4, 0.0))["differ"]
    True
    >>> compare_rows(r(0.0103, 1e-4, 2e-4), r(0.0100, 1e-4, 2e-4))["differ"]
    False
    """
    va, vb = _num(a.get(column)), _num(b.get(column))
    se = math.hypot(total_se(a, column), total_se(b, column))
    d = va - vb
    return {"difference": d, "se": se, "relative": d / vb if vb else float("nan"),
            "within": (abs(d) + sigmas * se) / abs(vb) if vb else float("nan"),
            "differ": bool(abs(d) > sigmas * se), "total": all(math.isfinite(_num(r.get(f"{column}_total_se")))
                                                               for r in (a, b))}


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def _truth(v) -> bool:
    """A bool column's value, also as results.csv holds it ("True", "False")."""
    return v in (True, "True", "true", 1, "1")


class ResultsTable:
    """The rows of a study folder: ``results.jsonl`` (one JSON row per line, appended under a lock
    and fsynced, so an interrupted run loses at most the row being written, whose torn tail is
    dropped when the table is opened), exported as ``results.csv`` and ``results.json``.

    Parameters
    ----------
    folder : the study folder (created).

    Examples
    --------
    >>> import tempfile
    >>> t = ResultsTable(tempfile.mkdtemp())
    >>> t.append({"key": "a", "status": "ok"}); t.append({"key": "b", "status": "ok"})
    >>> sorted(t.done_keys()), [p.name for p in t.export()]
    (['a', 'b'], ['results.csv', 'results.json'])
    """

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
        """The rows, each under the current column names (:func:`furprt.reports.columns.upgrade_row`).

        Returns
        -------
        list of dict
            In the order they were appended; a line that is not JSON (a torn tail) is skipped.
        """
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
        """The keys of the rows already measured (a resumed study skips them).

        Returns
        -------
        set of str
        """
        return {r["key"] for r in self.rows()}

    def append(self, row: dict) -> None:
        """Append ``row`` as one line (locked, fsynced: never a half-written row left behind a whole one).

        Parameters
        ----------
        row : dict
            JSON-able (values JSON cannot hold are written as their ``str``).
        """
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
        """Write ``results.csv`` (the scalar columns, in first-seen order) and ``results.json`` atomically;
        returns their paths.

        Returns
        -------
        (pathlib.Path, pathlib.Path)
            ``results.csv`` and ``results.json``.
        """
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
