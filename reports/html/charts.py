"""The report's charts: matplotlib figures as inline SVG (no files, no network).

Each ``chart_*`` takes rows or a study document and returns the SVG markup of one chart.
"""
from __future__ import annotations

import io
import math
import re

import numpy as np

from furprt.method.compress import is_polynomial, subset_layers, take_layers

from ..columns import SLICE_KEYS
from ..pareto import pareto_front
from ..results import certified_rmse

__all__ = ["chart_poly", "chart_subset", "chart_speed", "chart_fig3", "chart_budget", "rows_slice", "default_slice",
           "chart_pareto", "PARETO_COSTS", "SLICE_KEYS", "chart_rotation", "chart_interreflection"]

_err = certified_rmse


def _svg(fig) -> str:
    buf = io.StringIO()
    fig.savefig(buf, format="svg", bbox_inches="tight")
    import matplotlib.pyplot as plt
    plt.close(fig)
    s = buf.getvalue()
    return re.sub(r"<metadata>.*?</metadata>", "", s[s.find("<svg"):], flags=re.S)


def _fig(w=5.4, h=3.4, ncols=1):
    """A figure of ``ncols`` axes side by side (one axes, or an array of them), each with its grid."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, ncols, figsize=(w, h), dpi=100)
    for a in np.atleast_1d(ax):
        a.grid(alpha=0.3)
    return fig, ax


def rows_slice(rows):
    """Rows at one setting of the parameters other than subset and order: the largest SH order
    and sample count, and the most common tau / alpha / window / transfer mode.

    Parameters
    ----------
    rows : list of dict
        Ok result rows.

    Returns
    -------
    (list of dict, str)
        The rows of the slice and its description (for a chart's title).
    """
    from collections import Counter
    if not rows:
        return rows, ""
    b = max(r["sh_bands"] for r in rows)
    s = max(r["samples"] for r in rows)
    common = {k: Counter(r[k] for r in rows).most_common(1)[0][0] for k in ("tau", "alpha", "window", "scene",
                                                                            "transfer_at")}
    out = [r for r in rows if r["sh_bands"] == b and r["samples"] == s and all(r[k] == v for k, v in common.items())]
    return out, f"{b} bands, {s} samples, tau {common['tau']}, alpha {common['alpha']:g}, {common['transfer_at']}"


def _at_floor(r, key="direct_rmse"):
    """At the total noise floor (pixels and transfer sampling) where the row has it, else the pixel one."""
    return bool(r.get(f"{key}_total_at_floor", r.get(f"{key}_at_floor")))


def _mse_se(r):
    """The corrected MSE's standard error: the total one (pixels and transfer sampling) where estimated."""
    t = r.get("direct_rmse_mse_total_se")
    return t if isinstance(t, float) and t == t else r.get("direct_rmse_mse_se", float("nan"))


#: The columns a chart's series holds fixed besides its own parameter (the rest of a configuration).
_SERIES_KEYS = ("scene_name", "tau", "alpha", "sh_bands", "samples", "window", "transfer_at", "compress", "pixel_samples")


def default_slice(rows) -> dict:
    """The slice the selectors start at: :func:`rows_slice`'s (the largest SH order and sample count, the most
    common scene, tau and alpha), as selector values.

    Parameters
    ----------
    rows : ok rows.

    Returns
    -------
    dict: a :data:`SLICE_KEYS` column -> its value as the selectors spell it (``str``).

    Examples
    --------
    >>> default_slice([{"sh_bands": 2, "samples": 16, "tau": "traced", "alpha": 25.0, "scene_name": "s"},
    ...                {"sh_bands": 4, "samples": 16, "tau": "traced", "alpha": 25.0, "scene_name": "s"}])["sh_bands"]
    '4'
    """
    from collections import Counter
    if not rows:
        return {}
    out = {"sh_bands": str(max(r["sh_bands"] for r in rows)), "samples": str(max(r["samples"] for r in rows))}
    for k in ("scene_name", "tau", "alpha"):
        out[k] = str(Counter(str(r.get(k)) for r in rows).most_common(1)[0][0])
    return out


def _tip(r, extra="") -> str:
    """A point's tooltip: the configuration it is (subset, order, bands, samples, tau, alpha, scene) and its error."""
    return (f"{r.get('scene_name', r.get('scene'))}: subset {r['subset']}, order {r['poly_order']}, {r['sh_bands']} bands, "
            f"{r['samples']} samples, tau {r['tau']}, alpha {r.get('alpha')}; RMSE {_err(r):.4g}{extra}")


def _tag(svg, gid, cls, r, keys, tip=None, extra=None) -> str:
    """Name the SVG group ``gid`` (matplotlib's ``gid``): its class, the configuration's ``keys`` as data
    attributes (what the slice selectors filter by), the ``extra`` data attributes and a tooltip."""
    from .common import E
    attrs = " ".join([f'data-{k}="{E(str(r.get(k)))}"' for k in keys]
                     + [f'data-{k}="{E(str(v))}"' for k, v in (extra or {}).items()])
    key = f' data-key="{E(r["key"])}"' if cls.startswith("pt") else ""
    title = f"<title>{E(tip)}</title>" if tip else ""
    return svg.replace(f'<g id="{gid}">', f'<g id="{gid}" class="{cls}"{key} {attrs}>{title}', 1)


def _series_chart(rows, param, x_of, name_of):
    """Error against ``param`` (x = ``x_of(row)``): one line per series (the rows that differ in ``param``
    only), one SVG group per point with its tooltip; the selectors of the report show the slice chosen."""
    fig, ax = _fig()
    fixed = [k for k in _SERIES_KEYS + ("subset", "poly_order") if k != param]
    groups = {}
    for r in rows:
        if _err(r) is not None and _err(r) == _err(r):
            groups.setdefault(tuple(str(r.get(k)) for k in fixed), []).append(r)
    colour, tags = {}, []
    for i, (sk, rs) in enumerate(sorted(groups.items())):
        who = name_of(rs[0])
        first = who not in colour
        c = colour.setdefault(who, f"C{len(colour) % 10}")
        rs.sort(key=lambda r: (x_of(r) is not None, x_of(r) or 0))
        line = [r for r in rs if x_of(r) is not None]
        ax.plot([x_of(r) for r in line], [_err(r) for r in line], "-", color=c, gid=f"ser-{i}",
                label=who if first else "_nolegend_")
        tags.append((f"ser-{i}", "series", rs[0], fixed, None, {"who": who}))
        for r in rs:
            gid = f"pt-{param}-{r['key']}"
            if x_of(r) is None:                      # no polynomial: a dotted line at its error
                ax.axhline(_err(r), ls=":", lw=1, color=c, gid=gid)
            else:
                ax.plot([x_of(r)], [_err(r)], "v" if _at_floor(r) else "o", mfc="none" if _at_floor(r) else c,
                        color=c, ms=6, gid=gid)
            tags.append((gid, "pt", r, SLICE_KEYS, _tip(r, " (at the noise floor: upper limit)" if _at_floor(r) else "")))
    if any(_at_floor(r) for r in rows):
        ax.plot([], [], "v", mfc="none", color="grey", label="at noise floor (upper limit)")
    se = [math.sqrt(2 * _mse_se(r)) for r in rows if _mse_se(r) == _mse_se(r) and _mse_se(r)]
    if se:
        ax.axhline(float(np.median(se)), color="grey", ls="--", lw=1,
                   label="noise floor of the corrected RMSE (pixels and transfer sampling), median")
    return fig, ax, tags


def _legend(ax, tags) -> None:
    """Draw the legend, each entry of a series name (its line and its text) an SVG group of class
    ``legend-entry`` with that name (``data-who``): ``viewer.js`` hides an entry whose series the slice
    selectors hide all of. Entries of no series (the noise floor's) are left as they are."""
    names = {t[5]["who"] for t in tags if t[1] == "series"}
    leg = ax.legend(fontsize=7)
    for j, (line, text) in enumerate(zip(leg.get_lines(), leg.get_texts())):
        if text.get_text() in names:
            for part, art in (("line", line), ("text", text)):
                art.set_gid(f"leg-{j}-{part}")
                tags.append((f"leg-{j}-{part}", "legend-entry", {}, (), None, {"who": text.get_text()}))


def _finish(fig, tags) -> str:
    svg = _svg(fig)
    for t in tags:
        svg = _tag(svg, *t)
    return svg


def chart_poly(rows):
    """Error against the polynomial order: a line per subset and slice (dotted: no polynomial), every point
    named by its tooltip (its configuration; hollow triangles: at the noise floor, upper limit).

    Parameters
    ----------
    rows : ok rows (every slice: the report's selectors show one).

    Returns
    -------
    str (SVG).

    Examples
    --------
    >>> r = dict(key="k", scene_name="s", subset="all", poly_order=1, sh_bands=2, samples=16, tau="traced", alpha=25.0,
    ...          direct_rmse=0.01, scene="s.toml", window="none", transfer_at="vertices")
    >>> "<title>s: subset all, order 1, 2 bands, 16 samples, tau traced, alpha 25.0; RMSE 0.01</title>" in chart_poly([r])
    True
    """
    fig, ax, tags = _series_chart(rows, "poly_order", lambda r: r["poly_order"] if r["poly_order"] >= 0 else None,
                                  lambda r: f"subset {r['subset']}")
    ax.set_xlabel("polynomial order")
    ax.set_ylabel("RMSE vs direct GT (object px, noise-corrected)")
    ax.set_title(f"error against polynomial order (dotted: no polynomial)\nthe slice chosen above (at first: "
                 f"{rows_slice(rows)[1]})", fontsize=9)
    _legend(ax, tags)
    return _finish(fig, tags)


def chart_subset(rows, K):
    """Error against the number of layers in the subset: a line per order and slice, every point named.

    Parameters
    ----------
    rows : ok rows (every slice).
    K : the shell count (the size of subset ``all``).

    Returns
    -------
    str (SVG).

    Examples
    --------
    >>> r = dict(key="k", scene_name="s", subset="1,16", poly_order=1, sh_bands=2, samples=16, tau="traced",
    ...          alpha=25.0, direct_rmse=0.01, scene="s.toml", window="none", transfer_at="vertices")
    >>> 'class="pt" data-key="k"' in chart_subset([r], 16)
    True
    """
    fig, ax, tags = _series_chart(rows, "subset", lambda r: len(subset_layers(r["subset"], K)),
                                  lambda r: "no polynomial" if not is_polynomial(r["poly_order"]) else
                                  f"order {r['poly_order']}")
    ax.set_xlabel("layers in the subset")
    ax.set_ylabel("RMSE vs direct GT (object px, corrected)")
    ax.set_title(f"error against subset size\nthe slice chosen above (at first: {rows_slice(rows)[1]})", fontsize=9)
    _legend(ax, tags)
    return _finish(fig, tags)


def chart_speed(speed):
    """The path tracer's error against its time (its measured curve, extrapolated by MSE = c / t) and
    the PRT rows' error and time per scene (the honest speed comparison of :mod:`furprt.reports.speed`).

    Parameters
    ----------
    speed : dict
        Scene name -> the speed document of :func:`furprt.reports.speed.speed_study`.

    Returns
    -------
    str
        The chart as SVG markup.
    """
    fig, ax = _fig(5.8, 3.8)
    for scene, doc in speed.items():
        curve = doc["curve"]
        ax.plot([c["time_s"] for c in curve], [c["error"] for c in curve], "k.-", label=f"path tracer ({scene})")
        for c in curve:
            ax.annotate(f"{c['spp']}", (c["time_s"], c["error"]), fontsize=6)
        rows = list(doc["rows"].values())
        c = doc.get("mse_time_constant")
        errs = [s["prt_error"] for s in rows if s["prt_error"]]
        if c and c == c and errs and curve:
            # the Monte Carlo law MSE = c / t beyond the measured curve, where speedups are extrapolated
            lo = min(min(errs), curve[-1]["error"])
            es = np.geomspace(curve[-1]["error"], lo, 20)
            ax.plot(c / es ** 2, es, "k--", lw=0.8, label="extrapolated: MSE = c / t")
        for cost, mk, col in (("fixed_view", "o", "C1"), ("new_view", "s", "C2"), ("first_image", "^", "C3")):
            pts = [(s[cost]["prt_time_s"], s["prt_error"], s[cost]["extrapolated"]) for s in rows
                   if s[cost]["prt_time_s"] and s["prt_error"]]
            if pts:
                ax.scatter([p[0] for p in pts], [p[1] for p in pts], marker=mk, c=col, s=18, zorder=3,
                           label=f"PRT {cost.replace('_', ' ')}" + (" (speedup extrapolated)" if any(p[2] for p in pts)
                                                                    else ""))
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("time per image (s)")
    ax.set_ylabel("RMSE vs reference (object px)")
    ax.set_title("speed against accuracy")
    ax.legend(fontsize=7)
    return _svg(fig)


def chart_fig3(fig3):
    """The paper's Fig. 3 re-made: one vertex's transfer over all layers, the fitted layers circled, and
    the polynomial fits of each order.

    Parameters
    ----------
    fig3 : dict
        The document of :func:`furprt.reports.run.write_fig3` (``layers``, 1-based ``subset``, ``fits``,
        ``vertex``, ``coeff``).

    Returns
    -------
    str
        The chart as SVG markup.
    """
    fig, ax = _fig()
    k = np.arange(1, len(fig3["layers"]) + 1)
    ax.plot(k, fig3["layers"], "ko", label="computed transfer (all layers)")
    sub = fig3["subset"]
    ax.plot(sub, take_layers(fig3["layers"], sub), "o", mfc="none", ms=10, color="C3", label=f"fitted layers {sub}")
    for order, vals in fig3["fits"].items():
        ax.plot(k, vals, "-", label=f"order {order}")
    ax.set_xlabel("layer (1 = skin)")
    ax.set_ylabel(f"transfer M_{fig3['coeff']} of vertex {fig3['vertex']}")
    ax.set_title("paper Fig. 3 re-made: transfer over the layers")
    ax.legend(fontsize=7)
    return _svg(fig)


def chart_budget(budget):
    """The error budget as bars: each approximation's Shapley share of the squared error with its
    standard error, its one-at-a-time difference, and the residual with every approximation off.

    Parameters
    ----------
    budget : dict
        The document of :func:`furprt.reports.budget.error_budget`.

    Returns
    -------
    str
        The chart as SVG markup.

    References
    ----------
    L. S. Shapley, "A value for n-person games", Contributions to the Theory of Games II (1953) 307-317.
    """
    rows = [a for a in budget["approximations"] if a["status"] != "not applicable"]
    fig, ax = _fig(5.8, 3.2)
    names = [a["approximation"] for a in rows] + ["residual (all off)"]
    vals = [a["shapley"] for a in rows] + [budget["residual_mse"]]
    errs = [a["shapley_se"] for a in rows] + [budget["residual_mse_se"]]
    y = np.arange(len(names))
    ax.barh(y, vals, xerr=errs, color=["C0" if v >= 0 else "C3" for v in vals], alpha=0.85, label="Shapley share")
    oat = [a["one_at_a_time"] for a in rows] + [float("nan")]
    ax.plot(oat, y, "kx", label="one at a time")
    ax.set_yticks(y, names)
    ax.axvline(0, color="k", lw=0.5)
    ax.set_xlabel("share of the squared error (MSE, noise-corrected)")
    ax.set_title(f"error budget: total MSE {budget['total_mse']:.3g} (RMSE {budget['total_rmse']:.3g})", fontsize=9)
    ax.legend(fontsize=7)
    return _svg(fig)


#: The costs a Pareto chart plots the error against: row column -> axis label.
PARETO_COSTS = {"bytes": "stored bytes", "precompute_s": "precompute (s)", "new_view_s": "new view (s)",
                "relight_ms": "frame (ms)"}


def chart_pareto(rows, cost: str) -> str:
    """Error against one cost, one SVG group per configuration (``g.pt``, its parameters in data
    attributes and its name as a tooltip), the Pareto front's points coloured and the dominated
    ones grey; ``viewer.js`` redraws the front for the slice the selectors choose.

    Parameters
    ----------
    rows : ok rows.
    cost : a column of :data:`PARETO_COSTS`.

    Returns
    -------
    str (SVG), or "" where no row has that cost.

    Examples
    --------
    >>> chart_pareto([], "bytes")
    ''
    """
    from .common import E
    pts = [(r, float(r[cost]), _err(r)) for r in rows if isinstance(r.get(cost), (int, float)) and r[cost] == r[cost]
           and r[cost] > 0 and _err(r) is not None and _err(r) == _err(r)]
    if not pts:
        return ""
    front = {p[2] for p in pareto_front([(c, e, i) for i, (_, c, e) in enumerate(pts)])}
    fig, ax = _fig(5.4, 3.4)
    for i, (r, c, e) in enumerate(pts):
        ax.plot([c], [e], "o", ms=5, color="C3" if i in front else "0.75", gid=f"pt-{cost}-{r['key']}")
    ax.set_xscale("log")
    ax.set_xlabel(PARETO_COSTS[cost])
    ax.set_ylabel("RMSE vs direct GT (object px, corrected)")
    ax.set_title(f"error against {PARETO_COSTS[cost]}: Pareto front in red, dominated grey", fontsize=9)
    svg = _svg(fig)
    for i, (r, c, e) in enumerate(pts):
        attrs = " ".join(f'data-{k}="{E(str(r.get(k)))}"' for k in SLICE_KEYS)
        tip = (f"{r.get('scene_name')}: subset {r['subset']}, order {r['poly_order']}, {r['sh_bands']} bands, "
               f"{r['samples']} samples, tau {r['tau']}, alpha {r.get('alpha')}; RMSE {e:.4g}, "
               f"{PARETO_COSTS[cost]} {c:.4g}")
        svg = svg.replace(f'<g id="pt-{cost}-{r["key"]}">',
                          f'<g id="pt-{cost}-{r["key"]}" class="pt{" front" if i in front else " dominated"}" '
                          f'data-key="{E(r["key"])}" data-cost="{c!r}" data-err="{e!r}" {attrs}>'
                          f"<title>{E(tip)}</title>", 1)
    return svg


def _unrotated(rows):
    """The row at 0 degrees (the study's first)."""
    return next((r for r in rows if r["degrees"] == 0), rows[0])


def chart_rotation(doc) -> str:
    """The rotation study's (``studies/rotation.py``) relMSE (± 1 SE) against the angle, the unrotated level as
    a dashed line; beside it, where the study has them, the paper's vertex-transfer rows the same way.

    Parameters
    ----------
    doc : dict
        ``rotation.json``: ``rows`` (and ``vertex_rows``) of ``degrees``, ``relmse``, ``relmse_se``.

    Returns
    -------
    str (SVG).

    Examples
    --------
    >>> r = lambda d, v: {"degrees": d, "relmse": v, "relmse_se": 1e-4}
    >>> "<svg" in chart_rotation({"rows": [r(0.0, 1e-4), r(30.0, 2e-4)], "axis": [1, 1, 0]})
    True
    """
    panels = [("rows", "per-point transfer (approximations off)", "C0")]
    if doc.get("vertex_rows"):
        panels.append(("vertex_rows", "paper's vertex transfer (reported)", "C1"))
    fig, axes = _fig(5.4 * len(panels), 3.4, ncols=len(panels))
    for ax, (key, what, c) in zip(np.atleast_1d(axes), panels):
        rs = sorted(doc[key], key=lambda r: r["degrees"])
        ax.errorbar([r["degrees"] for r in rs], [r["relmse"] for r in rs], yerr=[r["relmse_se"] for r in rs],
                    fmt="o-", color=c, capsize=3, label="relMSE vs rotated GT, ± 1 SE")
        ax.axhline(_unrotated(rs)["relmse"], color="k", ls="--", lw=1, label="unrotated level (0 deg)")
        ax.set_xticks([r["degrees"] for r in rs])
        ax.set_xlabel(f"rotation about ({', '.join(f'{a:g}' for a in doc['axis'])}) (degrees)")
        ax.set_ylabel("relMSE, noise-corrected")
        ax.set_title(what, fontsize=9)
        ax.legend(fontsize=7)
    return _svg(fig)


def chart_interreflection(doc) -> str:
    """The interreflection study's (``studies/interreflection.py``) RMSE against `full` (± 1 SE) against the
    number of bounce passes N, one line per scene (dashed: the approximation-off rows), and beside it the
    share of the missing interreflection removed (± 1 SE).

    Parameters
    ----------
    doc : dict
        ``interreflection.json``: ``scenes``, each with ``rows`` of ``bounces``, ``full`` (``rmse``,
        ``rmse_se``), ``share_removed`` and ``share_removed_se`` (and ``points_rows``).

    Returns
    -------
    str (SVG).

    Examples
    --------
    >>> r = lambda n, e, s: {"bounces": n, "full": {"rmse": e, "rmse_se": 1e-4}, "share_removed": s,
    ...                      "share_removed_se": 0.01}
    >>> "<svg" in chart_interreflection({"scenes": [{"scene": "s", "rows": [r(0, 0.01, 0.0), r(1, 0.004, 0.7)]}]})
    True
    """
    fig, (ax, bx) = _fig(10.8, 3.4, ncols=2)
    ns, errs = set(), []
    for i, sd in enumerate(doc["scenes"]):
        c = f"C{i % 10}"
        for key, ls, what in (("rows", "-", ""), ("points_rows", "--", ", approximation off")):
            rs = sorted(sd.get(key) or [], key=lambda r: r["bounces"])
            if not rs:
                continue
            n = [r["bounces"] for r in rs]
            ns.update(n)
            e = [r["full"]["rmse"] for r in rs]
            errs += e
            se = [r["full"]["rmse_se"] if r["full"]["rmse_se"] == r["full"]["rmse_se"] else 0.0 for r in rs]
            ax.errorbar(n, e, yerr=se, fmt="o" + ls, color=c, capsize=3, label=f"{sd['scene']}{what}")
            if key == "rows":
                bx.errorbar(n, [100 * r["share_removed"] for r in rs], yerr=[100 * r["share_removed_se"] for r in rs],
                            fmt="o-", color=c, capsize=3, label=sd["scene"])
    if errs and min(errs) > 0:
        ax.set_yscale("log")
    for a in (ax, bx):
        a.set_xticks(sorted(ns))
        a.set_xlabel("bounce passes N")
        a.legend(fontsize=7)
    ax.set_ylabel("RMSE vs full GT, noise-corrected")
    ax.set_title("error against the full ground truth (± 1 SE)", fontsize=9)
    bx.set_ylabel("share removed (%)")
    bx.set_title("share of the missing interreflection removed, 1 - |D_N| / |D_0| (± 1 SE)", fontsize=9)
    return _svg(fig)
