"""Compression methods at equal bytes: each method's Pareto front of error against stored bytes.

A study swept with ``--compress`` (:mod:`furprt.method.codecs`) has rows that differ in their
codec; :func:`pareto_front` keeps, of a set of (bytes, error) points, those no other point beats
in both; :func:`chart_compression` draws every codec row's error against its bytes, one colour
per method family (poly, pca-layers, cpca, none; ``+f16``/``+u8`` as marker shapes) with its
front as a step line, in two panels: against the direct ground truth (the certified RMSE over
the object's pixels: noise-corrected, or at the noise floor its upper limit) and against the
image of the same transfer uncompressed (``compress_vs_uncompressed_relrmse``, paired).
"""
from __future__ import annotations

import io
import math
import re

from .columns import SLICE_KEYS
from .results import certified_rmse

__all__ = ["pareto_front", "method_of", "chart_compression", "compression_rows"]

_MARKERS = {None: "o", "f16": "s", "u8": "^"}


def pareto_front(points) -> list:
    """The points (bytes, error, ...) that no other point beats in both bytes and error, by bytes.

    Parameters
    ----------
    points : iterable of tuples whose first two items are (bytes, error); NaN errors are left out.

    Returns
    -------
    list of the front's points, increasing in bytes and strictly decreasing in error.

    Examples
    --------
    >>> pareto_front([(10, 0.5), (20, 0.2), (15, 0.6), (30, 0.2), (40, 0.1)])
    [(10, 0.5), (20, 0.2), (40, 0.1)]
    """
    pts = sorted((p for p in points if p[1] == p[1]), key=lambda p: (p[0], p[1]))
    out, best = [], math.inf
    for p in pts:
        if p[1] < best:
            out.append(p)
            best = p[1]
    return out


def method_of(spec: str) -> tuple[str, str | None]:
    """(method family, quantization) of a compress spec: ``"cpca:32x4+u8"`` -> ``("cpca", "u8")``.

    Parameters
    ----------
    spec : str
        A compress spec (:func:`furprt.method.codecs.parse_compress`).

    Returns
    -------
    (str, str or None)

    Examples
    --------
    >>> method_of("poly:3+f16"), method_of("f16")
    (('poly', 'f16'), ('none', 'f16'))
    """
    from furprt.method.codecs import parse_compress
    name, _, quant = parse_compress(spec)
    return name, quant


def compression_rows(rows) -> list[dict]:
    """The measured rows with a codec (``compress`` set, vertices transfer: they store bytes).

    Parameters
    ----------
    rows : study rows.

    Returns
    -------
    list of the rows with status ok, a compress spec and a finite byte count.

    Examples
    --------
    >>> len(compression_rows([{"status": "ok", "compress": "poly:3", "bytes": 10}, {"status": "ok", "compress": ""}]))
    1
    """
    return [r for r in rows if r.get("status") == "ok" and r.get("compress") and r.get("bytes") == r.get("bytes")]


def chart_compression(rows) -> str | None:
    """SVG: error against bytes per compression method, each with its Pareto front; None without codec rows.

    Parameters
    ----------
    rows : study rows (those without ``compress`` are ignored).

    Returns
    -------
    str (an inline ``<svg>``) or None.

    Examples
    --------
    >>> chart_compression([{"status": "ok", "subset": "all"}]) is None
    True
    """
    rs = compression_rows(rows)
    if not rs:
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(9.6, 3.6), dpi=100)
    panels = ((axes[0], certified_rmse, "RMSE vs direct GT (object px, corrected;\nat the noise floor its upper limit)"),
              (axes[1], lambda r: r.get("compress_vs_uncompressed_relrmse"),
               "relative RMSE vs the uncompressed-transfer image\n(object px, paired)"))
    families = sorted({method_of(r["compress"])[0] for r in rs})
    colours = {f: plt.cm.tab10(i) for i, f in enumerate(families)}
    for panel, (ax, err, ylabel) in enumerate(panels):
        _compression_panel(ax, rs, err, ylabel, colours, panel=panel, legend=ax is axes[0])
    axes[0].legend(fontsize=7)
    fig.suptitle("compression methods at equal bytes (lines: each method's Pareto front)", fontsize=9)
    buf = io.StringIO()
    fig.savefig(buf, format="svg", bbox_inches="tight")
    plt.close(fig)
    s = buf.getvalue()
    s = re.sub(r"<metadata>.*?</metadata>", "", s[s.find("<svg"):], flags=re.S)
    for panel, (_, err, _) in enumerate(panels):
        for r in rs:
            s = _tag_point(s, f"cpt-{panel}-{r['key']}", r, _num(err(r)))
    return s


def _compression_panel(ax, rs, err, ylabel, colours, *, panel: int, legend: bool) -> None:
    """One panel of :func:`chart_compression`: each codec row's error (``err(row)``) against its bytes,
    one SVG group per point (``cpt-PANEL-KEY``), each family's Pareto front as a step line."""
    families = sorted(colours)
    unc = rs[0].get("uncompressed_bytes")
    ax.grid(alpha=0.3)
    for f in families:
        fr = [r for r in rs if method_of(r["compress"])[0] == f]
        pts = [(r["bytes"], _num(err(r)), r) for r in fr]
        for q, mk in _MARKERS.items():
            sel = [p for p in pts if method_of(p[2]["compress"])[1] == q]
            for n, (x, y, r) in enumerate(sel):       # one SVG group per point: its tooltip and click
                ax.plot([x], [y], ls="none", marker=mk, color=colours[f], ms=4.7, gid=f"cpt-{panel}-{r['key']}",
                        label=f"{f}{'+' + q if q else ''}" if legend and n == 0 else None)
        front = pareto_front(pts)
        if len(front) > 1:
            ax.step([p[0] for p in front], [p[1] for p in front], where="post", color=colours[f], lw=1.2)
    if unc:
        for frac, ls in ((1 / 4, "--"), (1 / 8, ":")):
            ax.axvline(unc * frac, color="grey", ls=ls, lw=0.8)
    ax.set_xscale("log")
    ax.set_xlabel("stored bytes (dashed: 1/4, dotted: 1/8 of uncompressed)")
    ax.set_ylabel(ylabel, fontsize=8)
    if all(_num(err(r)) > 0 for r in rs if _num(err(r)) == _num(err(r))):
        ax.set_yscale("log")


def _tag_point(svg: str, gid: str, r: dict, e: float) -> str:
    """The point's SVG group named as the report's chart points are (class ``pt``, its key and
    :data:`~furprt.reports.columns.SLICE_KEYS` as data attributes, a tooltip with its codec)."""
    from html import escape
    attrs = " ".join(f'data-{k}="{escape(str(r.get(k)))}"' for k in SLICE_KEYS)
    tip = (f"{r.get('scene_name')}: compress {r.get('compress')}, subset {r.get('subset')}, {r.get('sh_bands')} "
           f"bands, {r.get('samples')} samples, tau {r.get('tau')}, alpha {r.get('alpha')}; {r.get('bytes')} bytes, "
           f"error {e:.4g}")
    return svg.replace(f'<g id="{gid}">', f'<g id="{gid}" class="pt" data-key="{escape(str(r["key"]))}" {attrs}>'
                                          f"<title>{escape(tip)}</title>", 1)


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")
