"""The regression view: a results folder against a baseline, per configuration, noise-aware.

``furprt report NEW --baseline OLD`` matches each configuration of NEW with the same
configuration of OLD (:data:`IDENTITY`) and, for each metric of :data:`METRICS`, gives the
change NEW - OLD, its standard error sqrt(SE_new^2 + SE_old^2) of the total standard errors
(:func:`furprt.reports.results.compare_rows`: it treats the two runs' noise as independent, so it
calls a change significant conservatively where they share a ground truth), and z = change / SE.
A regression is a significant change for the worse (|z| > :data:`SIGMAS`); the table is sorted by
the largest z for the worse first. What cannot be compared (other scenes, other image sizes,
other furprt versions, configurations in one folder only) is said above the table.
"""
from __future__ import annotations

import math

from ..results import compare_rows
from .common import E, fmt

__all__ = ["IDENTITY", "METRICS", "SIGMAS", "regressions", "comparability", "baseline_section"]

#: The columns that name a configuration (a row's ``key`` also hashes code-independent inputs).
IDENTITY = ("scene_name", "subset", "poly_order", "compress", "sh_bands", "samples", "alpha", "tau", "transfer_at", "window",
            "pixel_samples", "seed")
#: Metric column -> (label, +1 where higher is worse, -1 where higher is better).
METRICS = {"direct_rmse": ("RMSE vs direct, corrected (radiance)", 1),
           "full_rmse": ("RMSE vs full, corrected (radiance)", 1),
           "direct_psnr": ("PSNR vs direct, corrected (dB)", -1),
           "direct_flip": ("FLIP vs direct, raw (1)", 1)}
#: Standard errors a change must exceed to be significant.
SIGMAS = 2.0


def _ident(r):
    """The configuration a row names (a row from before ``compress`` existed reads it as "")."""
    return tuple(str(r.get(k, "" if k == "compress" else None) or ("" if k == "compress" else r.get(k)))
                 for k in IDENTITY)


def regressions(new_rows, old_rows) -> dict:
    """Each configuration's change from the baseline, sorted by the largest regression first.

    Parameters
    ----------
    new_rows, old_rows : ok result rows of the two folders.

    Returns
    -------
    dict with ``pairs`` (list of {"new", "old", "metrics": column -> compare_rows() plus ``z``,
    ``worse`` (signed z for the worse), ``regression``}, sorted by the largest ``worse``),
    ``only_new`` and ``only_old`` (rows without a match).

    Examples
    --------
    >>> r = lambda v: {"scene_name": "s", "key": str(v), "direct_rmse": v, "direct_rmse_total_se": 0.01}
    >>> out = regressions([r(0.5)], [r(0.1)])
    >>> m = out["pairs"][0]["metrics"]["direct_rmse"]
    >>> round(m["z"], 2), m["regression"]
    (28.28, True)
    """
    old = {}
    for r in old_rows:
        old.setdefault(_ident(r), r)
    pairs, only_new, seen = [], [], set()
    for r in new_rows:
        o = old.get(_ident(r))
        if o is None:
            only_new.append(r)
            continue
        seen.add(_ident(r))
        ms = {}
        for col, (_, sign) in METRICS.items():
            if not isinstance(r.get(col), (int, float)) or not isinstance(o.get(col), (int, float)):
                continue
            c = compare_rows(r, o, col, sigmas=SIGMAS)
            z = c["difference"] / c["se"] if c["se"] > 0 else (0.0 if c["difference"] == 0 else math.copysign(math.inf, c["difference"]))
            ms[col] = dict(c, z=z, worse=sign * z, regression=bool(c["differ"] and sign * z > 0))
        ws = [m["worse"] for m in ms.values() if m["worse"] == m["worse"]]
        pairs.append({"new": r, "old": o, "metrics": ms, "worst": max(ws, default=-math.inf),
                      "best": min(ws, default=math.inf)})
    # the largest change for the worse first; among equals, the largest change for the better last
    pairs.sort(key=lambda p: (-p["worst"], -p["best"]))
    return {"pairs": pairs, "only_new": only_new, "only_old": [r for r in old_rows if _ident(r) not in seen]}


def comparability(new_rows, old_rows, new_meta, old_meta) -> list:
    """What makes the two folders not (fully) comparable, as sentences.

    Parameters
    ----------
    new_rows, old_rows : ok rows.
    new_meta, old_meta : the folders' ``study.json`` ({} where absent).

    Returns
    -------
    list of str.

    Examples
    --------
    >>> comparability([{"scene_name": "a"}], [{"scene_name": "b"}], {}, {})[0]
    'the baseline has none of these scenes (this: a; baseline: b): no configuration is compared'
    """
    out = []
    sn, so = {r.get("scene_name") for r in new_rows}, {r.get("scene_name") for r in old_rows}
    if not sn & so:
        out.append(f"the baseline has none of these scenes (this: {', '.join(sorted(map(str, sn)))}; baseline: "
                   f"{', '.join(sorted(map(str, so)))}): no configuration is compared")
    vn = ((new_meta.get("versions") or {}).get("furprt"), (old_meta.get("versions") or {}).get("furprt"))
    if vn[0] != vn[1]:
        out.append(f"the folders come from different furprt versions (this: {vn[0]}, baseline: {vn[1]})")
    size = lambda rows: {str(r.get("frame_pixels")) for r in rows}
    if size(new_rows) != size(old_rows):
        out.append(f"the image sizes differ (frame pixels: this {', '.join(sorted(size(new_rows)))}, baseline "
                   f"{', '.join(sorted(size(old_rows)))}): their errors are over different pixels")
    return out


def baseline_section(reg, notes, has_base_images) -> str:
    """The regression table (markup): one row per configuration, its key in ``data-key``.

    Parameters
    ----------
    reg : :func:`regressions`' result.
    notes : :func:`comparability`' sentences.
    has_base_images : whether the viewer shows the baseline's images beside this folder's.

    Returns
    -------
    str

    Examples
    --------
    >>> 'id="regressions"' in baseline_section({"pairs": [], "only_new": [], "only_old": []}, [], False)
    True
    """
    warn = "".join(f"<p class='warn'><b>Not comparable:</b> {E(n)}.</p>" for n in notes)
    heads = "".join(f"<th>{E(lbl)}: baseline → this, change ± SE (z)</th>" for lbl, _ in METRICS.values())
    trs = []
    for p in reg["pairs"]:
        r = p["new"]
        cells = []
        for col in METRICS:
            m = p["metrics"].get(col)
            if m is None:
                cells.append("<td>n/a</td>")
                continue
            cls = "fail" if m["regression"] else ("pass" if m["differ"] else "")
            cells.append(f'<td class="{cls}" data-v="{m["worse"]:.6g}">{fmt(p["old"].get(col))} → {fmt(r.get(col))}'
                         f'<br><small>{m["difference"]:+.3g} ± {m["se"]:.2g} ({m["z"]:+.2f} σ)</small></td>')
        n_reg = sum(m["regression"] for m in p["metrics"].values())
        trs.append(f'<tr data-key="{E(r["key"])}" data-worst="{p["worst"]:.6g}"><td>{E(str(r.get("scene_name")))}, '
                   f'subset {E(str(r["subset"]))}, order {r["poly_order"]}, {r["sh_bands"]} bands, {r["samples"]} '
                   f'samples, tau {E(str(r["tau"]))}</td><td>{n_reg}</td>{"".join(cells)}</tr>')
    extra = "".join(f"<p>{len(reg[k])} configuration(s) only in {w}: "
                    f"{E('; '.join(str(r.get('key')) for r in reg[k][:20]))}</p>"
                    for k, w in (("only_new", "this folder"), ("only_old", "the baseline")) if reg[k])
    side = " (the baseline's beside this one's)" if has_base_images else ""
    return (f"{warn}<p>Each configuration against the same one in the baseline: change = this - baseline, SE = "
            f"sqrt(SE_this² + SE_baseline²) of the total standard errors (independent noise assumed: conservative "
            f"where both share a ground truth); a change beyond {SIGMAS:g} SE is significant (red: for the worse, "
            f"green: for the better). Sorted by the largest change for the worse (z). Click a row for its images"
            f"{side}.</p>"
            f'<div class="scroll"><table class="sortable" id="regressions"><thead><tr><th>configuration</th>'
            f"<th>regressions</th>{heads}</tr></thead><tbody>{''.join(trs)}</tbody></table></div>{extra}")
