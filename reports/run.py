"""The full run of a study: the sweep (:class:`furprt.reports.study.Study`), then in the same run
the path tracer's time-to-error curve and the speed comparison (:mod:`furprt.reports.speed`), the
error budget of the headline configuration (:mod:`furprt.reports.budget`) and the paper's Fig. 3.

The headline configuration of a scene (:func:`furprt.reports.picks.budget_row`) is the paper's
(:data:`furprt.model.params.PAPER_CONFIG`) where the study measured it, else its first vertex row.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from furprt.io import atomic_write_json
from furprt.method.compress import NO_POLYNOMIAL, fit_layers, is_polynomial, take_layers
from furprt.method.precompute import precompute
from furprt.model.geometry import build_geometry
from furprt.model.params import PAPER_LAYERS

from . import layout
from .budget import error_budget
from .config import Config
from .picks import budget_row
from .speed import speed_study
from .study import Study, invalid_reasons

__all__ = ["run_study", "write_fig3", "best_comparison", "uncompressed_twin", "is_compressed"]


def write_fig3(scene, folder) -> Path:
    """Paper Fig. 3: the transfer of the vertex whose M_0 varies most over the layers, with its fits.

    Parameters
    ----------
    scene : the study's scene (its ``prt.samples`` directions, the SH order 0 coefficient).
    folder : the study folder; writes :data:`furprt.reports.layout.FIG3_JSON` there.

    Returns
    -------
    pathlib.Path of the JSON written: the vertex, its transfer at every layer (``layers``), the
    fitted ``subset`` (1-based: the paper's at 16 layers) and the fits of order 1, 3, 5 (``fits``).
    """
    g = build_geometry(scene)
    td = precompute(scene, geometry=g, subset="all", poly_order=NO_POLYNOMIAL, bands=1, samples=scene.prt.samples)
    Mt = td.transfer[:, :, 0]
    v = int(np.argmax(Mt.max(0) - Mt.min(0)))
    sub = tuple(PAPER_LAYERS) if g.K == 16 else tuple(range(1, g.K + 1, max(1, g.K // 6)))
    fits = {}
    for order in (1, 3, 5):
        if len(sub) >= order + 1:
            at = take_layers(td.transfer, sub, g.K)[:, v:v + 1, :1]
            fits[str(order)] = fit_layers(at, sub, g.K, order).evaluate()[:, 0, 0].tolist()
    return atomic_write_json(Path(folder) / layout.FIG3_JSON, {"vertex": v, "coeff": 0, "layers": Mt[:, v].tolist(),
                                                               "subset": list(sub), "fits": fits})


def run_study(study: Study, *, speed: bool = True, budget: bool = True, fig3: bool = True, progress: bool = True,
              budget_resolution=None, pt_fraction: float = 0.25, client=None, budget_options: dict | None = None) -> dict:
    """A study plus, in the same run, the path tracer's time-to-error curve and the honest speed
    comparison, the error budget of the paper's configuration (or the first row), and Fig. 3.

    Parameters
    ----------
    study : the :class:`Study` (run first, resumable).
    speed : measure the path tracer's time-to-error curve (1 spp doubling up to ``pt_fraction``
        of the reference's spp) and the equal-error speedups (:mod:`furprt.reports.speed`).
    budget : the Shapley error budget (:mod:`furprt.reports.budget`) at ``budget_resolution``.
    budget_options : further keyword arguments of :func:`~furprt.reports.budget.error_budget` (e.g.
        ``replicates``, ``sh_ladder``); default none (its defaults).
    fig3 : the transfer of one vertex over the layers with its polynomial fits.
    client : a ``distributed.Client`` measuring the sweep (``study.client``; the rest stays here).

    Returns
    -------
    dict with the number of rows (``rows``: this study's configurations), of ok and invalid
    rows, the invalid rows' reasons by count (``reasons``, :func:`invalid_reasons`), the rows
    measured by this run (``measured_now``), the files written and the time taken (s). A study
    with no ok row returns normally (its rows are recorded, and nothing else is measured);
    the caller decides (``furprt study`` exits 1).

    Examples
    --------
    >>> import furprt
    >>> from furprt.reports.run import run_study
    >>> st = furprt.Study(["sphere"], out=__import__("tempfile").mkdtemp(), subsets="1,4,7,10,13,16", poly_orders=[1],
    ...                   sh_bands=[2], samples=[16], gt_spp=8, resolution=[8, 8], progress=False)
    >>> info = run_study(st, budget=False, fig3=False, progress=False)
    >>> info["ok"], sorted(info["files"])
    (1, ['results.csv', 'results.json', 'speed.json'])
    """
    t0 = time.perf_counter()
    study.client = client if client is not None else study.client
    rows = study.run()
    ok = [r for r in rows if r.get("status") == "ok"]
    out = {"rows": len(rows), "ok": len(ok), "invalid": len(rows) - len(ok), "reasons": invalid_reasons(rows),
           "measured_now": study.last_run["measured"], "files": ["results.csv", "results.json"]}
    if not ok:
        out["time_s"] = time.perf_counter() - t0
        return out
    first = study.scenes[0]
    if speed:
        doc = {}
        for name in study.scenes:
            r = budget_row(ok, name) or [x for x in ok if x["scene"] == name][0]
            doc[name] = speed_study(study, Config.from_row(r), ok, fraction=pt_fraction, progress=progress)
        atomic_write_json(study.out / layout.SPEED_JSON, doc)
        out["files"].append(layout.SPEED_JSON)
    if budget:
        out["files"] += _run_budget(study, ok, first, budget_resolution, progress, budget_options)
    if fig3:
        write_fig3(study.base_scene(first), study.out)
        out["files"].append(layout.FIG3_JSON)
    out["time_s"] = time.perf_counter() - t0
    return out


def _run_budget(study, ok, scene, resolution, progress, options=None) -> list[str]:
    """The error budget of the headline row of ``scene`` (with its uncompressed twin's comparison and the
    best compressed row's), written to the study folder; the files written."""
    r = budget_row(ok, scene)
    if r is None:
        return []
    cfg = Config.from_row(r)
    b = error_budget(study, cfg, resolution=resolution, progress=progress,
                     compare=uncompressed_twin(cfg) if is_compressed(cfg) else None, **(options or {}))
    b["best_comparison"] = best_comparison(study, ok, scene, {"resolution": resolution})
    atomic_write_json(study.out / layout.BUDGET_JSON, b)
    return [layout.BUDGET_JSON]


def is_compressed(cfg) -> bool:
    """Whether ``cfg`` uses a layer subset or a polynomial (its error has a compression part).

    Parameters
    ----------
    cfg : Config

    Returns
    -------
    bool
    """
    return cfg.subset != "all" or is_polynomial(cfg.poly_order)


def uncompressed_twin(cfg):
    """``cfg`` with all layers and no polynomial (its other settings kept): what the compression is compared with.

    Parameters
    ----------
    cfg : Config

    Returns
    -------
    Config
    """
    return cfg.with_(subset="all", poly_order=NO_POLYNOMIAL)


def best_comparison(study, ok, scene, budget_kw) -> dict | None:
    """The study's best compressed vertex row (lowest ``direct_rmse``) against its uncompressed twin.

    The difference of their errors is split by :func:`furprt.reports.budget.error_budget`
    (``compare``) into the layer subset's and the polynomial's effects and their interaction (the
    other approximations held on, 4 sets per replicate).

    Parameters
    ----------
    study : the :class:`~furprt.reports.study.Study`.
    ok : its ok rows.
    scene : the scene.
    budget_kw : further :func:`~furprt.reports.budget.error_budget` arguments (resolution, replicates).

    Returns
    -------
    dict or None: None when the scene has no compressed vertex row.
    """
    rs = [r for r in ok if r["scene"] == scene and r["transfer_at"] == "vertices"
          and is_compressed(Config.from_row(r)) and np.isfinite(float(r.get("direct_rmse", "nan")))]
    if not rs:
        return None
    best = min(rs, key=lambda r: float(r["direct_rmse"]))
    cfg = Config.from_row(best)
    b = error_budget(study, cfg, compare=uncompressed_twin(cfg), sh_ladder=False,
                     approximations=("layer subset", "polynomial order"), **budget_kw)
    return {"row": best["key"], "direct_rmse": float(best["direct_rmse"]),
            "direct_rmse_total_se": float(best.get("direct_rmse_total_se", "nan")),
            "why": "the study's best compressed row (lowest direct_rmse) against the same configuration with all "
                   "layers and no polynomial; the budget switches only the layer subset and the polynomial "
                   "(the other approximations held on)",
            "resolution": b["resolution"], "object_pixels": b["object_pixels"], "replicates": b["replicates"],
            "held_on": b["held_on"], "comparison": b["comparison"], "time_s": b["time_s"]}
