"""HTML accuracy report: one self-contained folder that opens from file:// with no network.

``write_report(study_folder, out_folder)`` reads a study (results, images, speed curve, error
budget, Fig. 3 data, stability summary) and writes ``index.html`` plus ``report.js`` and
``report.css`` (shipped in the folder; no CDN). Charts are inline SVG made with matplotlib;
comparison images are float data drawn on canvases, so the exposure slider is a true exposure
change of the linear images. Every user-provided string is HTML-escaped.
"""
from __future__ import annotations

import base64
import re
import html
import io
import json
from pathlib import Path

import numpy as np

from furprt.imaging import false_colour, png_bytes, to_srgb8
from furprt.io import atomic_write_text, load_npz_checked

from .results import ResultsTable

__all__ = ["write_report"]

def _asset(name: str) -> bytes:
    """A report asset (package data of ``furprt.reports``)."""
    from importlib.resources import files
    try:
        return (files("furprt.reports") / "assets" / name).read_bytes()
    except (FileNotFoundError, ModuleNotFoundError):
        from furprt.errors import EnvironmentProblem
        raise EnvironmentProblem(f"the report asset {name!r} is missing from this installation of furprt "
                                 f"(package data furprt.reports/assets); reinstall furprt") from None
E = html.escape
PAPER_SUBSET = "1,4,7,10,13,16"


def _svg(fig) -> str:
    buf = io.StringIO()
    fig.savefig(buf, format="svg", bbox_inches="tight")
    import matplotlib.pyplot as plt
    plt.close(fig)
    s = buf.getvalue()
    s = re.sub(r"<metadata>.*?</metadata>", "", s[s.find("<svg"):], flags=re.S)
    return s


def _fig(w=5.4, h=3.4):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(w, h), dpi=100)
    ax.grid(alpha=0.3)
    return fig, ax


def _err(r, mode="direct"):
    return r.get(f"{mode}_rmse_corrected", r.get(f"{mode}_rmse"))


def _fmt(v):
    if isinstance(v, float):
        if v != v:
            return "nan"
        return f"{v:.4g}"
    return E(str(v))


def _slice(rows):
    """Rows at one setting of the parameters other than subset and order: the largest SH order
    and sample count, and the most common tau / alpha / window (so the lines do not zigzag)."""
    from collections import Counter
    if not rows:
        return rows, ""
    b = max(r["sh_bands"] for r in rows); s = max(r["samples"] for r in rows)
    common = {k: Counter(r[k] for r in rows).most_common(1)[0][0] for k in ("tau", "alpha", "window", "scene", "transfer_at")}
    out = [r for r in rows if r["sh_bands"] == b and r["samples"] == s and all(r[k] == v for k, v in common.items())]
    return out, f"{b} bands, {s} samples, tau {common['tau']}, alpha {common['alpha']:g}"


def _chart_poly(rows):
    rows, label = _slice(rows)
    fig, ax = _fig()
    for sub in sorted({r["subset"] for r in rows}):
        rs = sorted((r for r in rows if r["subset"] == sub and r["poly_order"] >= 0), key=lambda r: r["poly_order"])
        if rs:
            ax.plot([r["poly_order"] for r in rs], [_err(r) for r in rs], "o-", label=f"subset {sub}")
        nc = [r for r in rows if r["subset"] == sub and r["poly_order"] < 0]
        if nc:
            ax.axhline(_err(nc[0]), ls=":", lw=1, color=ax.lines[-1].get_color() if ax.lines else "k")
    fl = [r["direct_rmse_floor"] for r in rows]
    ax.axhline(np.mean(fl), color="grey", ls="--", lw=1, label="GT noise floor")
    ax.set_xlabel("polynomial order"); ax.set_ylabel("RMSE vs direct GT (noise-corrected)")
    ax.set_title(f"error against polynomial order (dotted: uncompressed)\n{label}", fontsize=9); ax.legend(fontsize=7)
    return _svg(fig)


def _chart_subset(rows, K):
    rows, label = _slice(rows)
    fig, ax = _fig()
    for order in sorted({r["poly_order"] for r in rows}):
        rs = [r for r in rows if r["poly_order"] == order]
        xs = [K if r["subset"] == "all" else len(r["subset"].split(",")) for r in rs]
        o = np.argsort(xs)
        ax.plot(np.asarray(xs)[o], np.asarray([_err(r) for r in rs])[o], "o-", label="uncompressed" if order < 0 else f"order {order}")
    ax.set_xlabel("layers in the subset"); ax.set_ylabel("RMSE vs direct GT"); ax.set_title(f"error against subset size\n{label}", fontsize=9)
    ax.legend(fontsize=7)
    return _svg(fig)


def _chart_bytes(rows):
    fig, ax = _fig()
    sc = ax.scatter([r["bytes"] for r in rows], [_err(r) for r in rows], c=[r["sh_bands"] for r in rows], cmap="viridis")
    fig.colorbar(sc, ax=ax, label="SH bands")
    ax.set_xscale("log"); ax.set_xlabel("stored bytes"); ax.set_ylabel("RMSE vs direct GT"); ax.set_title("bytes against error")
    return _svg(fig)


def _chart_speed(rows, speed):
    fig, ax = _fig()
    for scene, curve in speed.items():
        ax.plot([c["time_s"] for c in curve], [c["error_corrected"] for c in curve], "k.-", label=f"path tracer ({scene})")
        for c in curve:
            ax.annotate(f"{c['spp']}", (c["time_s"], c["error_corrected"]), fontsize=6)
    ax.scatter([r["relight_ms"] / 1e3 for r in rows], [_err(r) for r in rows], c="C1", label="PRT frame", zorder=3)
    ax.set_xscale("log"); ax.set_yscale("log"); ax.set_xlabel("time per image (s)"); ax.set_ylabel("RMSE vs reference")
    ax.set_title("speed against accuracy"); ax.legend(fontsize=7)
    return _svg(fig)


def _chart_fig3(fig3):
    fig, ax = _fig()
    k = np.arange(1, len(fig3["layers"]) + 1)
    ax.plot(k, fig3["layers"], "ko", label="computed transfer (all layers)")
    sub = fig3["subset"]
    ax.plot(sub, [fig3["layers"][s - 1] for s in sub], "o", mfc="none", ms=10, color="C3", label=f"fitted layers {sub}")
    for order, vals in fig3["fits"].items():
        ax.plot(k, vals, "-", label=f"order {order}")
    ax.set_xlabel("layer (1 = skin)"); ax.set_ylabel(f"transfer M_{fig3['coeff']} of vertex {fig3['vertex']}")
    ax.set_title("paper Fig. 3 re-made: transfer over the layers"); ax.legend(fontsize=7)
    return _svg(fig)


def _chart_budget(budget):
    fig, ax = _fig(5.4, 3.0)
    b = [x for x in budget if x["approximation"] != "configuration"]
    ax.barh([x["approximation"] for x in b], [x["explained"] for x in b], color=["C0" if x["explained"] >= 0 else "C3" for x in b])
    ax.set_xlabel("error removed by turning it off (RMSE)"); ax.set_title("error budget")
    return _svg(fig)


def _img_payload(a, norm):
    a = np.ascontiguousarray(np.nan_to_num(a).astype(np.float32))
    return {"w": int(a.shape[1]), "h": int(a.shape[0]), "norm": float(norm),
            "data": base64.b64encode(a.tobytes()).decode()}


def _png_uri(rgb) -> str:
    return "data:image/png;base64," + base64.b64encode(png_bytes(rgb)).decode()


def _comparisons(folder, picks):
    from .metrics import flip_map
    data, blocks = {}, []
    for label, r in picks:
        d = load_npz_checked(folder / "images" / f"{r['key']}.npz")
        g = load_npz_checked(folder / "images" / f"gt-{r['scene']}-a{r['alpha']:g}-direct.npz")
        if d is None or g is None:
            continue
        prt, gt = d["prt"], g["mean"]
        norm = 1.0 / max(float(np.percentile(gt, 99)), 1e-6)
        diff = np.abs(prt - gt).mean(-1)
        fm = flip_map(prt, gt)
        data[r["key"]] = {"gt": _img_payload(gt, norm), "prt": _img_payload(prt, norm)}
        cap = (f"{E(label)}: {E(r.get('scene_name', r['scene']))}, subset {E(r['subset'])}, order {r['poly_order']}, {r['sh_bands']} bands, "
               f"{r['samples']} samples, tau {E(r['tau'])}, RMSE {_fmt(_err(r))}, FLIP {_fmt(r.get('direct_flip'))}")
        blocks.append(f"""<div class="compare" data-key="{E(r['key'])}" data-showing="gt"><p>{cap}</p><div class="imgs">
<div><div class="viewport"><div class="zoomable"><canvas data-img="ab"></canvas></div></div><div class="cap ab-label">A: ground truth</div>
<button class="ab-button">toggle A/B (key T)</button></div>
<div><div class="viewport"><div class="zoomable"><canvas data-img="gt"></canvas></div></div><div class="cap">ground truth (direct)</div></div>
<div><div class="viewport"><div class="zoomable"><canvas data-img="prt"></canvas></div></div><div class="cap">PRT</div></div>
<div><div class="viewport"><div class="zoomable"><img alt="difference" src="{_png_uri(false_colour(diff))}"></div></div><div class="cap">|difference| (magma)</div></div>
<div><div class="viewport"><div class="zoomable"><img alt="FLIP" src="{_png_uri(false_colour(fm, 1.0))}"></div></div><div class="cap">FLIP map (0..1)</div></div>
</div></div>""")
    return data, "\n".join(blocks)


def _stability_section(stab, out):
    if not stab:
        return "<p>No stability study in these results (run <code>furprt study --stability SCENE</code>).</p>"
    parts = [f"<p>Failure bounds: RMSE &gt; {stab['error_bound_relative']} of the object's mean radiance, condition number &gt; "
             f"{stab['condition_bound']:g}, any NaN/Inf, any negative radiance. Click a cell for its image.</p>"]
    imgdir = out / "stability-images"
    imgdir.mkdir(exist_ok=True)
    for case, c in stab["cases"].items():
        rows = c["rows"]
        param = c["param"]
        pcol = {"alpha": "alpha", "sh_bands": "sh_bands", "poly_order": "poly_order", "samples": "samples",
                "tau": "tau"}[param]
        vals = sorted({r[pcol] for r in rows}, key=lambda v: (isinstance(v, str), v))
        var = lambda r: f"{r['subset']} / {r['window']}" if case == "sh_ringing" else (f"subset {r['subset']}" if case == "poly_overfit" else r["tau"] if case != "tau_curved" else "tau")
        variants = sorted({var(r) for r in rows})
        head = "".join(f"<th>{E(str(v))}</th>" for v in vals)
        body = []
        for vr in variants:
            cells = []
            for v in vals:
                rs = [r for r in rows if r[pcol] == v and var(r) == vr]
                if not rs:
                    cells.append("<td></td>"); continue
                r = rs[0]
                fl = r.get("failures", [])
                cls = "invalid" if "invalid" in fl else ("fail" if fl else "pass")
                txt = ", ".join(fl) if fl else "ok"
                link = ""
                src = Path(r.get("_folder", "")) / "images" / f"{r['key']}.npz"
                d = load_npz_checked(src) if r.get("status") == "ok" else None
                if d is not None:
                    p = imgdir / f"{case}-{r['key']}.png"
                    a = d["prt"]; s = max(float(np.nanpercentile(np.abs(a), 99)), 1e-6)
                    p.write_bytes(png_bytes(to_srgb8(np.nan_to_num(a) / s)))
                    link = f' <a href="stability-images/{E(p.name)}">img</a>'
                e = r.get("direct_rmse_corrected")
                cells.append(f'<td class="{cls}" title="{E(str(r.get("status")))}">{E(txt)}<br>{_fmt(e) if e is not None else ""}{link}</td>')
            body.append(f"<tr><th>{E(str(vr))}</th>{''.join(cells)}</tr>")
        parts.append(f"<h3>{E(case)} (swept: {E(param)})</h3><table class='heat'><tr><th></th>{head}</tr>{''.join(body)}</table>")
    return "\n".join(parts)


def write_report(folder, out, *, stability=None) -> Path:
    folder, out = Path(folder), Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows_all = ResultsTable(folder).rows()
    rows = [r for r in rows_all if r.get("status") == "ok"]
    if not rows:
        from furprt.errors import InputError
        raise InputError(f"{folder}: no successful study rows to report")
    def load(name):
        p = folder / name
        return json.loads(p.read_text()) if p.is_file() else None
    meta = load("study.json") or {}
    speed = load("speed.json") or {}
    budget = load("budget.json")
    fig3 = load("fig3.json")
    stab_path = Path(stability) if stability else folder / "stability" / "stability.json"
    stab = json.loads(stab_path.read_text()) if stab_path.is_file() else None
    if stab:
        for c in stab["cases"].values():
            for r in c["rows"]:
                r["_folder"] = str(stab_path.parent / next(k for k, v in stab["cases"].items() if v is c))
    # picks
    best = min(rows, key=_err)
    paper = [r for r in rows if r["subset"] == PAPER_SUBSET and r["poly_order"] == 3]
    worst = max(rows, key=_err)
    picks = [("best", best)] + ([("paper's configuration", paper[0])] if paper else []) + [("worst", worst)]
    data, comparisons = _comparisons(folder, picks)
    K = rows[0].get("K", 16)
    charts = [_chart_poly(rows), _chart_subset(rows, K), _chart_bytes(rows)]
    if speed:
        charts.append(_chart_speed(rows, speed))
    if fig3:
        charts.append(_chart_fig3(fig3))
    # speedups
    from .analysis import equal_error_speedup
    for r in rows:
        curve = speed.get(r["scene"])
        if curve:
            s = equal_error_speedup(curve, _err(r), r["relight_ms"] / 1e3)
            r["equal_error_speedup"] = s["speedup"]; r["speedup_extrapolated"] = s["extrapolated"]
    cols = ["scene_name", "subset", "poly_order", "sh_bands", "samples", "alpha", "tau", "direct_rmse", "direct_rmse_floor",
            "direct_rmse_corrected", "direct_relmse", "direct_psnr", "direct_ssim", "direct_flip", "direct_delta_e_2000",
            "direct_z_pass", "full_rmse", "full_flip", "precompute_s", "relight_ms", "bytes", "condition",
            "equal_error_speedup"]
    cols = [c for c in cols if any(c in r for r in rows)]
    head = "".join(f"<th>{E(c)}</th>" for c in cols)
    trs = []
    for r in rows:
        tds = "".join(f'<td data-v="{E(str(r.get(c, "")))}">{_fmt(r.get(c, ""))}</td>' for c in cols)
        trs.append(f"<tr>{tds}</tr>")
    def summ(label, r):
        sp = r.get("equal_error_speedup")
        return (f"<tr><td>{E(label)}</td><td>{E(r.get('scene_name', r['scene']))}</td><td>{E(r['subset'])}</td><td>{r['poly_order']}</td>"
                f"<td>{r['sh_bands']}</td><td>{r['samples']}</td><td>{E(r['tau'])}</td><td>{_fmt(_err(r))}</td>"
                f"<td>{_fmt(r['direct_rmse_floor'])}</td><td>{_fmt(r.get('direct_flip'))}</td><td>{_fmt(r.get('full_rmse'))}</td>"
                f"<td>{_fmt(r['relight_ms'])}</td><td>{_fmt(r['bytes'])}</td><td>{_fmt(sp) if sp else ''}</td></tr>")
    summary = "".join(summ(l, r) for l, r in picks)
    budget_html = ""
    if budget:
        cfg = budget["config"]
        budget_html = (f"<p>Configuration: {E(json.dumps(cfg))}. Each row turns one approximation off; "
                       f"'explained' is the RMSE it accounts for.</p><table class='summary'><tr><th>approximation</th>"
                       f"<th>RMSE with it off</th><th>explained</th></tr>" +
                       "".join(f"<tr><td>{E(b['approximation'])}</td><td>{_fmt(b['error'])}</td><td>{_fmt(b['explained'])}</td></tr>"
                               for b in budget["rows"]) + "</table>" + f"<div class='chart'>{_chart_budget(budget['rows'])}</div>")
    prov = {k: meta.get(k) for k in ("versions", "machine", "commit", "gt_spp", "resolution", "pixel_samples", "overrides")}
    prov["scene_hashes"] = sorted({r["scene"] + ": " + r["scene_hash"] for r in rows})
    prov["seeds"] = sorted({f"gt {r['gt_seed']}, prt {r['prt_seed']}" for r in rows})
    prov["total_wall_s"] = round(sum(r.get("wall_s", 0) for r in rows_all), 2)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>furprt accuracy report: {E(', '.join(meta.get('scenes', [])))}</title>
<link rel="stylesheet" href="report.css"></head><body>
<h1>furprt accuracy report</h1>
<p>Scenes: {E(', '.join(meta.get('scenes', [])))}. {len(rows)} configurations ({len(rows_all) - len(rows)} invalid or failed).
Errors are RMSE of linear radiance against the <b>direct</b> (single-scattering) Mitsuba ground truth, noise-corrected
(the ground truth's own variance removed); the noise floor is what the ground truth's noise alone reads.</p>
<h2>Summary</h2>
<table class="summary"><tr><th>which</th><th>scene</th><th>subset</th><th>order</th><th>bands</th><th>samples</th><th>tau</th>
<th>RMSE</th><th>noise floor</th><th>FLIP</th><th>RMSE vs full GT</th><th>frame ms</th><th>bytes</th><th>equal-error speedup</th></tr>{summary}</table>
<h2>Charts</h2><div class="charts">{''.join(f'<div class="chart">{c}</div>' for c in charts)}</div>
<h2>Image comparison</h2>
<p>Exposure <input type="range" id="exposure" min="-6" max="6" step="0.5" value="0"> <span id="exposure-value">0.0</span> EV.
Key <b>T</b> toggles A/B; wheel or +/- zooms, drag pans (all images together); 0 resets.</p>
{comparisons}
<h2>Error budget</h2>{budget_html or '<p>No error budget in these results.</p>'}
<h2>Stability</h2>{_stability_section(stab, out)}
<h2>All configurations</h2><div class="scroll"><table class="sortable" id="configs"><thead><tr>{head}</tr></thead><tbody>{''.join(trs)}</tbody></table></div>
<h2>Provenance</h2><pre>{E(json.dumps(prov, indent=2, default=str))}</pre>
<script type="application/json" id="image-data">{json.dumps(data)}</script>
<script src="report.js"></script>
</body></html>
"""
    from furprt.io import atomic_write_bytes
    for a in ("report.js", "report.css"):
        atomic_write_bytes(out / a, _asset(a))
    return atomic_write_text(out / "index.html", page)
