"""Which rows a report or a run singles out: the paper's configuration, the best, the worst.

One module for every such choice, so the report's "paper's configuration", the error budget's
configuration and the speed study's headline are chosen by the same rule.

The paper (Section 3.2, Table 1) fits a cubic (order 3) over the layers 1, 4, 7, 10, 13, 16 and
takes 200 transfer directions on its plane and 800 on its bunny; it gives no SH order. So the
paper's configuration of a scene is that subset and order, the paper's samples where the scene is
one of the paper's (else the scene's own ``prt.samples``), and the scene's own ``prt.sh_bands``,
at the vertices (the method as published). A study that did not run it has no paper's
configuration, and :func:`paper_pick` says which of these values is missing.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from furprt.model.params import PAPER_POLY_ORDER as PAPER_ORDER, PAPER_SUBSET

from .config import Config
from .results import certified_rmse

__all__ = ["PAPER_SAMPLES", "Pick", "paper_target", "paper_pick", "report_picks",
           "budget_row", "failed_rows"]

#: (The paper's subset and order are :data:`furprt.model.params.PAPER_SUBSET` / ``PAPER_POLY_ORDER``.)
#: The paper's transfer directions per vertex by scene name (Table 1).
PAPER_SAMPLES = {"plane": 200, "bunny": 800}


@dataclass(frozen=True)
class Pick:
    """One singled-out row of a report.

    Parameters
    ----------
    label : what the row is ("best", "paper's configuration", ...).
    row : the result row, or None where there is none.
    why : how it was chosen, or why it is absent.
    """
    label: str
    row: dict | None
    why: str


def paper_target(scene_name: str, scene_defaults: dict | None) -> dict:
    """The paper's configuration of one scene, as the values a row must have.

    Parameters
    ----------
    scene_name : the scene's ``scene.name`` (``plane`` and ``bunny`` are the paper's scenes).
    scene_defaults : the scene's ``[prt]`` section (``sh_bands``, ``samples``); None when unknown.

    Returns
    -------
    dict of row column -> required value (``sh_bands`` and ``samples`` only where known).

    Examples
    --------
    >>> paper_target("plane", {"sh_bands": 4, "samples": 256})["samples"]
    200
    >>> paper_target("sphere", {"sh_bands": 6, "samples": 256})["samples"]
    256
    """
    t = {"subset": PAPER_SUBSET, "poly_order": PAPER_ORDER, "transfer_at": "vertices"}
    d = scene_defaults or {}
    if "sh_bands" in d:
        t["sh_bands"] = int(d["sh_bands"])
    samples = PAPER_SAMPLES.get(scene_name, d.get("samples"))
    if samples is not None:
        t["samples"] = int(samples)
    return t


def _err(r):
    e = certified_rmse(r)
    return e if e is not None and e == e else None


def paper_pick(rows: list[dict], targets: dict[str, dict]) -> Pick:
    """The paper's configuration among ``rows``, or an absent pick that names what is missing.

    Parameters
    ----------
    rows : ok result rows.
    targets : scene (as rows name it) -> :func:`paper_target`.

    Returns
    -------
    Pick with ``row`` None where no row matches every value of its scene's target.

    Examples
    --------
    >>> t = {"s": paper_target("sphere", {"sh_bands": 6, "samples": 256})}
    >>> row = dict(scene="s", subset=PAPER_SUBSET, poly_order=3, transfer_at="vertices", sh_bands=2, samples=256)
    >>> p = paper_pick([row], t)
    >>> p.row is None, "sh_bands 6" in p.why
    (True, True)
    """
    missing = []
    for scene, target in targets.items():
        match = [r for r in rows if r["scene"] == scene and all(r.get(k) == v for k, v in target.items())]
        want = ", ".join(f"{k} {v}" for k, v in target.items())
        if match:
            return Pick("paper's configuration", match[0], f"the paper's subset and order at {want}")
        have = {k: sorted({r.get(k) for r in rows if r["scene"] == scene}, key=str) for k in target}
        lack = [f"{k} {v} (the study has {', '.join(map(str, have[k]))})" for k, v in target.items()
                if v not in have[k]]
        missing.append(f"{scene}: no row with {want}" + (f"; missing {'; '.join(lack)}" if lack else
                                                          "; no row combines them"))
    return Pick("paper's configuration", None, "; ".join(missing) or "no scene")


def report_picks(rows: list[dict], targets: dict[str, dict]) -> list[Pick]:
    """The report's singled-out rows: best, the paper's configuration (or why absent), worst.

    Parameters
    ----------
    rows : ok result rows.
    targets : scene -> :func:`paper_target`.

    Returns
    -------
    list of :class:`Pick` (best and worst by the corrected direct RMSE; rows without one skipped).

    Examples
    --------
    >>> rows = [dict(scene="s", key="a", direct_rmse_corrected=0.1, direct_rmse=0.1),
    ...         dict(scene="s", key="b", direct_rmse_corrected=0.3, direct_rmse=0.3)]
    >>> [p.label for p in report_picks(rows, {})]
    ['best', "paper's configuration", 'worst']
    """
    scored = [r for r in rows if _err(r) is not None]
    picks = []
    if scored:
        picks.append(Pick("best", min(scored, key=_err), "the lowest corrected RMSE against the direct ground truth"))
    picks.append(paper_pick(rows, targets))
    if scored:
        picks.append(Pick("worst", max(scored, key=_err), "the highest corrected RMSE against the direct ground truth"))
    return picks


def budget_row(rows: list[dict], scene: str) -> dict | None:
    """The row whose configuration a run's error budget and speed headline measure.

    The first vertex row of ``scene`` with the paper's subset and order, else the scene's first
    vertex row, else None.

    Parameters
    ----------
    rows : ok result rows.
    scene : the scene as rows name it.

    Returns
    -------
    dict or None.

    Examples
    --------
    >>> budget_row([dict(scene="s", transfer_at="vertices", subset="all", poly_order=-1)], "s")["subset"]
    'all'
    """
    rs = [r for r in rows if r["scene"] == scene and r["transfer_at"] == "vertices"]
    return ([r for r in rs if r["subset"] == PAPER_SUBSET and r["poly_order"] == PAPER_ORDER] or rs or [None])[0]


def failed_rows(rows) -> list[dict]:
    """The rows whose task failed (status ``failed: ERROR``: an exception on a cluster's worker,
    or a worker lost too often, :mod:`furprt.reports.cluster`), in the order given.

    Parameters
    ----------
    rows : result rows.

    Returns
    -------
    list of dict, each the row's configuration fields, ``key`` and ``error``.

    Examples
    --------
    >>> failed_rows([{"status": "ok"}, {"status": "failed: RuntimeError: boom", "key": "k", "subset": "all"}])
    [{'key': 'k', 'subset': 'all', 'error': 'RuntimeError: boom'}]
    """
    names = [f.name for f in dataclasses.fields(Config)]
    return [dict({"key": r.get("key")}, **{k: r[k] for k in names if k in r},
                 error=str(r["status"]).split(": ", 1)[-1])
            for r in rows if str(r.get("status", "")).startswith("failed")]
