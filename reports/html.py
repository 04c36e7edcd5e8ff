"""HTML accuracy report: one self-contained folder that opens from file:// with no network.

``write_report(study_folder, out_folder)`` reads a study (results, images, speed curve, error
budget, Fig. 3 data, stability summary; file names from :mod:`furprt.reports.layout`) and
writes ``index.html`` plus ``report.js`` and ``report.css`` (package data, no CDN). Charts are
inline SVG made with matplotlib; comparison images are float data drawn on canvases, so the
exposure slider is a true exposure change of the linear images. Every error figure says what
it is (object pixels, against which ground truth, both images' noise) and a value that noise
cannot resolve is shown as "at the noise floor (< X)". Every "± x" is the total standard error
(both images' pixel noise and the transfer's own sampling over the study's transfer seeds,
:mod:`furprt.reports.study`), and the noise floor marked is the total one, where the rows have
them (rows of one seed say "transfer seed not sampled"). Every user-provided string is escaped.
"""
from __future__ import annotations

import base64
import html
import io
import json
import math
import re
from pathlib import Path

import numpy as np

from furprt.imaging import false_colour, luminance, png_bytes, to_srgb8
from furprt.io import atomic_write_bytes, atomic_write_text

from . import layout
from .results import ResultsTable, certified_rmse, display

__all__ = ["write_report"]

E = html.escape
PAPER_SUBSET = "1,4,7,10,13,16"


def _asset(name: str) -> bytes:
    """A report asset (package data of ``furprt.reports``)."""
    from importlib.resources import files
    try:
        return (files("furprt.reports") / "assets" / name).read_bytes()
    except (FileNotFoundError, ModuleNotFoundError):
        from furprt.errors import EnvironmentProblem
        raise EnvironmentProblem(f"the report asset {name!r} is missing from this installation of furprt "
                                 f"(package data furprt.reports/assets); reinstall furprt") from None


def _svg(fig) -> str:
    buf = io.StringIO()
    fig.savefig(buf, format="svg", bbox_inches="tight")
    import matplotlib.pyplot as plt
    plt.close(fig)
    s = buf.getvalue()
    return re.sub(r"<metadata>.*?</metadata>", "", s[s.find("<svg"):], flags=re.S)


def _fig(w=5.4, h=3.4):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(w, h), dpi=100)
    ax.grid(alpha=0.3)
    return fig, ax


_err = certified_rmse


def _disp(r, key):
    d = display(r, key)
    if d is not None:
        return E(str(d))
    return _fmt(r.get(key))


def _fmt(v):
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        if v != v:
            return "nan"
        return f"{v:.4g}"
    if v is None:
        return ""
    return E(str(v))


def _slice(rows):
    """Rows at one setting of the parameters other than subset and order: the largest SH order
    and sample count, and the most common tau / alpha / window / transfer mode."""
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


def _floor_marks(ax, xs, rows):
    """Hollow markers for values at the noise floor (their upper limit is plotted); one legend entry."""
    fx = [x for x, r in zip(xs, rows) if _at_floor(r)]
    fy = [_err(r) for r in rows if _at_floor(r)]
    if fx:
        first = not any(ln.get_label().startswith("at noise floor") for ln in ax.lines)
        ax.plot(fx, fy, "v", mfc="none", color="grey", ms=8,
                label="at noise floor (upper limit)" if first else "_nolegend_")


def _mse_se(r):
    """The corrected MSE's standard error: the total one (pixels and transfer sampling) where estimated."""
    t = r.get("direct_rmse_mse_total_se")
    return t if isinstance(t, float) and t == t else r.get("direct_rmse_mse_se", float("nan"))


def _chart_poly(rows):
    rows, label = _slice(rows)
    fig, ax = _fig()
    for sub in sorted({r["subset"] for r in rows}):
        rs = sorted((r for r in rows if r["subset"] == sub and r["poly_order"] >= 0), key=lambda r: r["poly_order"])
        if rs:
            ax.plot([r["poly_order"] for r in rs], [_err(r) for r in rs], "o-", label=f"subset {sub}")
            _floor_marks(ax, [r["poly_order"] for r in rs], rs)
        nc = [r for r in rows if r["subset"] == sub and r["poly_order"] < 0]
        if nc:
            ax.axhline(_err(nc[0]), ls=":", lw=1, color=ax.lines[-1].get_color() if ax.lines else "k")
    if rows:
        se = [math.sqrt(2 * _mse_se(r)) for r in rows if _mse_se(r) == _mse_se(r) and _mse_se(r)]
        if se:
            ax.axhline(float(np.median(se)), color="grey", ls="--", lw=1,
                       label="noise floor of the corrected RMSE (pixels and transfer sampling)")
    ax.set_xlabel("polynomial order")
    ax.set_ylabel("RMSE vs direct GT (object px, noise-corrected)")
    ax.set_title(f"error against polynomial order (dotted: no polynomial)\n{label}", fontsize=9)
    ax.legend(fontsize=7)
    return _svg(fig)


def _chart_subset(rows, K):
    rows, label = _slice(rows)
    fig, ax = _fig()
    for order in sorted({r["poly_order"] for r in rows}):
        rs = [r for r in rows if r["poly_order"] == order]
        xs = [K if r["subset"] == "all" else len(r["subset"].split(",")) for r in rs]
        o = np.argsort(xs)
        ax.plot(np.asarray(xs)[o], np.asarray([_err(r) for r in rs], float)[o], "o-",
                label="no polynomial" if order < 0 else f"order {order}")
    ax.set_xlabel("layers in the subset")
    ax.set_ylabel("RMSE vs direct GT (object px, corrected)")
    ax.set_title(f"error against subset size\n{label}", fontsize=9)
    ax.legend(fontsize=7)
    return _svg(fig)


def _chart_bytes(rows):
    rs = [r for r in rows if r.get("bytes") == r.get("bytes") and r.get("bytes")]
    fig, ax = _fig()
    if rs:
        sc = ax.scatter([r["bytes"] for r in rs], [_err(r) for r in rs], c=[r["sh_bands"] for r in rs], cmap="viridis")
        fig.colorbar(sc, ax=ax, label="SH bands")
        ax.set_xscale("log")
    ax.set_xlabel("stored bytes")
    ax.set_ylabel("RMSE vs direct GT (corrected)")
    ax.set_title("bytes against error")
    return _svg(fig)


def _chart_speed(speed):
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


def _chart_fig3(fig3):
    fig, ax = _fig()
    k = np.arange(1, len(fig3["layers"]) + 1)
    ax.plot(k, fig3["layers"], "ko", label="computed transfer (all layers)")
    sub = fig3["subset"]
    ax.plot(sub, [fig3["layers"][s - 1] for s in sub], "o", mfc="none", ms=10, color="C3", label=f"fitted layers {sub}")
    for order, vals in fig3["fits"].items():
        ax.plot(k, vals, "-", label=f"order {order}")
    ax.set_xlabel("layer (1 = skin)")
    ax.set_ylabel(f"transfer M_{fig3['coeff']} of vertex {fig3['vertex']}")
    ax.set_title("paper Fig. 3 re-made: transfer over the layers")
    ax.legend(fontsize=7)
    return _svg(fig)


def _chart_budget(budget):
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


def _img_payload(a, norm):
    a = np.ascontiguousarray(np.nan_to_num(a).astype(np.float32))
    return {"w": int(a.shape[1]), "h": int(a.shape[0]), "norm": float(norm),
            "data": base64.b64encode(a.tobytes()).decode()}


def _png_uri(rgb) -> str:
    return "data:image/png;base64," + base64.b64encode(png_bytes(rgb)).decode()


def _comparisons(folder, picks, out):
    from .metrics import flip_exposure, flip_map, object_mask, z_map
    data, blocks = {}, []
    for label, r in picks:
        t = layout.load_image(layout.config_image(folder, r["key"]))
        g = layout.load_image(layout.gt_image(folder, r["gt_hash"], "direct"))
        if t is None or g is None:
            continue
        prt, gt = t.mean, g.mean
        mask = object_mask(t, g)
        norm = 1.0 / max(float(np.percentile(gt[mask], 99)) if mask.any() else 0.0, 1e-6)
        diff = np.abs(luminance(prt) - luminance(gt))
        exp = flip_exposure(gt[mask])
        fm = flip_map(prt, gt, exp)
        z = np.abs(z_map(t, g)) * mask
        data[r["key"]] = {"gt": _img_payload(gt, norm), "prt": _img_payload(prt, norm)}
        cap = (f"{E(label)}: {E(r.get('scene_name', r['scene']))}, subset {E(r['subset'])}, order {r['poly_order']}, "
               f"{r['sh_bands']} bands, {r['samples']} samples, tau {E(r['tau'])}, {E(r['transfer_at'])}: "
               f"RMSE {_disp(r, 'direct_rmse')} over {r.get('direct_object_pixels', '?')} object pixels, "
               f"FLIP {_fmt(r.get('direct_flip'))} (exposures {exp['startExposure']:.2f}..{exp['stopExposure']:.2f})")
        blocks.append(f"""<div class="compare" data-key="{E(r['key'])}" data-showing="gt"><p>{cap}</p><div class="imgs">
<div><div class="viewport"><div class="zoomable"><canvas data-img="ab"></canvas></div></div><div class="cap ab-label">A: ground truth</div>
<button class="ab-button">toggle A/B (key T)</button></div>
<div><div class="viewport"><div class="zoomable"><canvas data-img="gt"></canvas></div></div><div class="cap">ground truth (direct)</div></div>
<div><div class="viewport"><div class="zoomable"><canvas data-img="prt"></canvas></div></div><div class="cap">PRT</div></div>
<div><div class="viewport"><div class="zoomable"><img alt="difference" src="{_png_uri(false_colour(diff))}"></div></div><div class="cap">|luminance difference| (magma, 99th pct)</div></div>
<div><div class="viewport"><div class="zoomable"><img class="flip" alt="FLIP" data-h="{fm.shape[0]}" data-w="{fm.shape[1]}" src="{_png_uri(false_colour(fm, 1.0))}"></div></div><div class="cap">FLIP map (0..1)</div></div>
<div><div class="viewport"><div class="zoomable"><img alt="z" src="{_png_uri(false_colour(z, 6.0))}"></div></div><div class="cap">|z| on luminance (0..6; 3 = 3 sigma)</div></div>
</div></div>""")
    return data, "\n".join(blocks)


def _stability_section(stab, out):
    if not stab:
        return "<p>No stability study in these results (run <code>furprt study --stability SCENE</code>).</p>"
    parts = [f"<p>Failure bounds: corrected RMSE over the object &gt; {stab['error_bound_relative']} of the object's "
             f"mean radiance, condition number &gt; {stab['condition_bound']:g}, any NaN/Inf, any negative radiance. "
             f"Click a cell for its image.</p>"]
    imgdir = out / "stability-images"
    imgdir.mkdir(exist_ok=True)
    for case, c in stab["cases"].items():
        rows = c["rows"]
        pcol = c["param"]
        vals = sorted({r[pcol] for r in rows}, key=lambda v: (isinstance(v, str), v))

        def var(r):
            if case == "sh_ringing":
                return f"{r['subset']} / {r['window']}"
            if case == "poly_overfit":
                return f"subset {r['subset']}"
            return "tau" if case == "tau_curved" else r["tau"]
        variants = sorted({var(r) for r in rows})
        head = "".join(f"<th>{E(str(v))}</th>" for v in vals)
        body = []
        for vr in variants:
            cells = []
            for v in vals:
                rs = [r for r in rows if r[pcol] == v and var(r) == vr]
                if not rs:
                    cells.append("<td></td>")
                    continue
                r = rs[0]
                fl = r.get("failures", [])
                cls = "invalid" if "invalid" in fl else ("fail" if fl else "pass")
                txt = ", ".join(fl) if fl else "ok"
                link = ""
                im = layout.load_image(layout.config_image(Path(stab["folders"][case]), r["key"])) \
                    if r.get("status") == "ok" else None
                if im is not None:
                    p = imgdir / f"{case}-{r['key']}.png"
                    a = im.mean
                    s = max(float(np.nanpercentile(np.abs(a), 99)), 1e-6)
                    atomic_write_bytes(p, png_bytes(to_srgb8(np.nan_to_num(a) / s)))
                    link = f' <a href="stability-images/{E(p.name)}">img</a>'
                cells.append(f'<td class="{cls}" title="{E(str(r.get("status")))}">{E(txt)}<br>'
                             f'{_disp(r, "direct_rmse") if r.get("status") == "ok" else ""}{link}</td>')
            body.append(f"<tr><th>{E(str(vr))}</th>{''.join(cells)}</tr>")
        parts.append(f"<h3>{E(case)} (swept: {E(pcol)})</h3><table class='heat'><tr><th></th>{head}</tr>"
                     f"{''.join(body)}</table>")
    return "\n".join(parts)


def _budget_section(budget):
    if not budget:
        return "<p>No error budget in these results.</p>"
    rows = []
    for a in budget["approximations"]:
        if a["status"] in ("not applicable", "held on"):
            rows.append(f"<tr><td>{E(a['approximation'])}</td><td>{E(a['status'])}</td><td colspan=5>{E(a.get('why', ''))}"
                        f"</td></tr>")
            continue
        share = a["shapley"] / budget["total_mse"] if budget["total_mse"] > 0 else float("nan")
        rows.append(f"<tr><td>{E(a['approximation'])}</td><td>{E(a['status'])}: {E(a['off'])}</td>"
                    f"<td>{_fmt(a['shapley'])} ± {_fmt(a['shapley_se'])}{' (at noise floor)' if a.get('at_floor') else ''}"
                    f"</td><td>{share:.0%}</td><td>{_fmt(a['one_at_a_time'])}</td><td>{_fmt(a['interaction'])}</td></tr>")
    rows.append(f"<tr><td>residual (every approximation off)</td><td>{E(budget['residual_note'])}</td>"
                f"<td>{_fmt(budget['residual_mse'])} ± {_fmt(budget['residual_mse_se'])}</td><td></td><td></td><td></td></tr>")
    rows.append(f"<tr><th>total</th><td>Shapley shares + residual = total (check: {budget['sum_check']:.2g})</td>"
                f"<th>{_fmt(budget['total_mse'])} ± {_fmt(budget['total_mse_se'])}</th><td>100%</td><td></td><td></td></tr>")
    ir = budget.get("interreflection") or {}
    extra = ""
    pw = budget.get("power") or {}
    if pw:
        extra += (f"<p>Power: the total is {pw['total_sigmas']:.1f} standard errors from zero (target "
                  f"{pw['target_sigmas']:g}); noise floor (2 SE) {_fmt(budget.get('noise_floor_mse'))}; the "
                  f"method's variance is {budget.get('method_to_gt_variance', float('nan')):.2g}x the ground "
                  f"truth's ({budget.get('groups')} groups x {budget.get('pixel_samples')} pixel samples).</p>")
    for w in budget.get("warnings") or []:
        extra += f"<p class='warn'><b>Warning:</b> {E(w)}</p>"
    cmp_ = budget.get("comparison")
    if cmp_:
        terms = "".join(f"<tr><td>{E(' x '.join(t['set']))}</td><td>{_fmt(t['dividend'])} ± {_fmt(t['se'])}</td></tr>"
                        for t in cmp_["dividends"][:6])
        extra += (f"<p>Comparison with <code>{E(json.dumps(cmp_['other']))}</code> (this configuration with "
                  f"{E(', '.join(cmp_['switched_off']))} off): {E(cmp_['explanation'])}. Largest dividends (the part "
                  f"of the error that appears only with all of a set on; negative = errors that cancel):</p>"
                  f"<table class='summary'><tr><th>set</th><th>dividend (MSE)</th></tr>{terms}</table>")
    best = budget.get("best_comparison")
    if best:
        bc = best["comparison"]
        extra += (f"<p>The best compressed row (<code>{E(best['row'])}</code>, direct RMSE {_fmt(best['direct_rmse'])} "
                  f"± {_fmt(best.get('direct_rmse_total_se'))} total SE) against "
                  f"<code>{E(json.dumps(bc['other']))}</code>, measured again at {best['resolution'][0]}x"
                  f"{best['resolution'][1]} over {best['replicates']} seed replicates ({E(best['why'])}): "
                  f"{E(bc['explanation'])}.</p>")
    if ir:
        extra += (f"<p>Missing interreflection (a separate line, not an approximation of the method): the full "
                 f"(multiple-scattering) ground truth against the direct one, MSE {_fmt(ir['mse'])}, RMSE "
                 f"{E(ir['display'])}; full/direct mean ratio {ir['mean_full_over_direct']:.3f}.</p>")
    return (f"<p>{E(budget['quantity'])}, at {budget['resolution'][0]}x{budget['resolution'][1]} "
            f"({budget['object_pixels']} object pixels, ground truth {budget['gt_spp']} spp), configuration "
            f"<code>{E(json.dumps(budget['config']))}</code>. Every approximation is switched on and off in all "
            f"{2 ** sum(a['status'] not in ('not applicable', 'held on') for a in budget['approximations'])} combinations; the Shapley "
            f"shares add up to the total exactly. 'One at a time' = error removed by switching only that one off; "
            f"interaction = Shapley share minus it. Standard errors: the spread over {budget.get('replicates', '?')} replicates "
            f"(transfer and view seeds) / sqrt(R), the shared ground truth's noise added.</p>"
            f"<table class='summary'><tr><th>approximation</th><th>off means</th><th>Shapley share (MSE)</th>"
            f"<th>of total</th><th>one at a time</th><th>interaction</th></tr>{''.join(rows)}</table>"
            f"<div class='chart'>{_chart_budget(budget)}</div>{extra}")


def _speed_section(speed, rows):
    if not speed:
        return "<p>No speed measurement in these results.</p>"
    parts = []
    for scene, doc in speed.items():
        pts = "".join(f"<tr><td>{c['spp']}</td><td>{c['time_s']:.3g}</td><td>{c['error']:.4g}"
                      f"{' (at noise floor)' if c['at_floor'] else ''}</td><td>{_fmt(c['predicted_error'])}</td></tr>"
                      for c in doc["curve"])
        tm = doc.get("time_model") or {}
        tm_txt = (f" Path tracer time per image: t = t0 + k spp with t0 = {tm['t0']:.3g} s, k = {tm['k']:.3g} s per spp "
                  f"(scene built once per curve, {tm.get('scene_build_s') or float('nan'):.3g} s, counted for a first "
                  f"image only)." if tm else "")
        parts.append(f"<h3>{E(scene)}</h3><p>Path tracer: the reference's own renderer at 1..{doc['curve_top_spp']} "
                     f"spp (a quarter of the reference's {doc['reference_spp']} spp), every point kept; error = RMSE "
                     f"over object pixels with the reference's noise removed.{tm_txt} {E(doc['note'])}</p>"
                     f"<table class='summary'><tr><th>spp</th><th>time (s)</th><th>error</th><th>its own noise "
                     f"predicts</th></tr>{pts}</table>")
        same = doc.get("same_run")
        if same:
            cells = "".join(f"<li>{label}: <b>{'&ge; ' if same['prt_error_at_floor'] else ''}"
                            f"{same[k]['speedup']:.3g}x</b>{' (extrapolated)' if same[k]['extrapolated'] else ''} "
                            f"[{same[k]['low']:.2g}, {same[k]['high']:.2g}]; {same[k].get('speedup_marginal', float('nan')):.3g}x "
                            f"without the path tracer's t0; PRT {same[k]['prt_time_s']:.3g} s "
                            f"(the study's row: {same['prt_time_drift'][k]:.2f}x that)</li>"
                            for k, label in (("fixed_view", "fixed view"), ("new_view", "new view"),
                                             ("first_image", "first image")) if same[k]["speedup"] == same[k]["speedup"])
            parts.append(f"<p>Headline configuration, both sides timed in this run (path tracer "
                         f"{E(' to '.join(doc.get('curve_timed') or []))}, PRT at {E(same['prt_timed_at'])}):</p>"
                         f"<ul>{cells}</ul>")
        elif doc.get("same_run_note"):
            parts.append(f"<p>No same-run timing: {E(doc['same_run_note'])}.</p>")
        if "same_run" in doc:
            parts.append("<p>The table below divides this run's path-tracer times by each row's PRT times from the "
                         "study run that measured it.</p>")
        body = []
        by_key = {r["key"]: r for r in rows}
        for key, s in sorted(doc["rows"].items(), key=lambda kv: -(kv[1]["prt_error"] or 0)):
            r = by_key.get(key)
            if r is None:
                continue
            cells = []
            for cost in ("fixed_view", "new_view", "first_image"):
                x = s[cost]
                if x["speedup"] != x["speedup"]:
                    cells.append("<td>n/a</td>")
                    continue
                mark = " (extrapolated)" if x["extrapolated"] else ""
                low = " &ge; " if s["prt_error_at_floor"] else ""
                cells.append(f"<td>{low}{x['speedup']:.3g}{mark}<br><small>[{x['low']:.2g}, {x['high']:.2g}]; PRT "
                             f"{x['prt_time_s'] * 1e3:.3g} ms</small></td>")
            body.append(f"<tr><td>{E(r['subset'])}</td><td>{r['poly_order']}</td><td>{r['sh_bands']}</td>"
                        f"<td>{r['samples']}</td><td>{E(r['tau'])}</td><td>{_fmt(s.get('prt_error'))}<br><small>bias "
                        f"{_disp(r, 'direct_rmse')}</small></td>"
                        f"<td>{s['pt_time']['time_s']:.3g}</td>{''.join(cells)}</tr>")
        parts.append("<table class='summary sortable'><thead><tr><th>subset</th><th>order</th><th>bands</th><th>samples"
                     "</th><th>tau</th><th>PRT error (one view, its noise included)</th><th>path tracer s to equal error</th><th>speedup, fixed view "
                     "(relight only)</th><th>speedup, new view (march + bake + frame)</th><th>speedup, first image "
                     "(+ precompute)</th></tr></thead><tbody>" + "".join(body) + "</tbody></table>")
    return "\n".join(parts)


def write_report(folder, out, *, stability=None) -> Path:
    """Write the HTML report of a study folder.

    Parameters
    ----------
    folder : the study folder (``results.jsonl`` and the files of :mod:`furprt.reports.layout`).
    out : the report folder (created; ``index.html``, ``report.js``, ``report.css``, images).
    stability : a ``stability.json`` (default: the study's ``stability/stability.json``).

    Returns
    -------
    Path of ``index.html``.

    Examples
    --------
    >>> import furprt
    >>> import pathlib, tempfile
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> st = furprt.Study(["sphere"], out=d, subsets="1,4,7,10,13,16", poly_orders=[1], sh_bands=[2], samples=[16],
    ...                   gt_spp=4, resolution=[8, 8], modes=["direct"], progress=False)
    >>> _ = st.run()
    >>> furprt.write_report(d, d / "report").name
    'index.html'
    """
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
    meta = load(layout.STUDY_JSON) or {}
    speed = load(layout.SPEED_JSON) or {}
    budget = load(layout.BUDGET_JSON)
    fig3 = load(layout.FIG3_JSON)
    stab_path = Path(stability) if stability else folder / layout.STABILITY / "stability.json"
    stab = json.loads(stab_path.read_text()) if stab_path.is_file() else None
    if stab:
        stab["folders"] = {k: str(stab_path.parent / k) for k in stab["cases"]}
    best = min(rows, key=lambda r: _err(r) if _err(r) is not None else float("inf"))
    paper = [r for r in rows if r["subset"] == PAPER_SUBSET and r["poly_order"] == 3 and r["transfer_at"] == "vertices"]
    worst = max(rows, key=lambda r: _err(r) if _err(r) is not None else -1)
    picks = [("best", best)] + ([("paper's configuration", paper[0])] if paper else []) + [("worst", worst)]
    data, comparisons = _comparisons(folder, picks, out)
    K = rows[0].get("K", 16)
    charts = [_chart_poly(rows), _chart_subset(rows, K), _chart_bytes(rows)]
    if speed:
        charts.append(_chart_speed(speed))
    if fig3:
        charts.append(_chart_fig3(fig3))
    cols = ["scene_name", "subset", "poly_order", "sh_bands", "samples", "alpha", "tau", "transfer_at",
            "direct_rmse_display", "direct_rmse_se", "direct_rmse_seed_sd", "direct_rmse_total_se", "direct_rmse_raw",
            "direct_rmse_raw_floor", "direct_rmse_total_significance",
            "direct_rmse_frame",
            "direct_relmse_display", "direct_psnr_display", "direct_ssim", "direct_flip", "direct_delta_e_2000",
            "direct_z_pass", "direct_z_pass_mean_z", "direct_prt_to_gt_variance", "full_rmse_display",
            "precompute_s", "view_march_s", "bake_s", "relight_ms", "bytes", "condition", "direct_object_pixels"]
    cols = [c for c in cols if any(c in r for r in rows)]
    head = "".join(f"<th>{E(c.replace('_display', ''))}</th>" for c in cols)
    trs = []
    for r in rows:
        # a metric's text is the one with the total standard error where the row has it
        val = lambda c: display(r, c[:-len("_display")]) if c.endswith("_display") else r.get(c, "")
        tds = "".join(f'<td data-v="{E(str(val(c)))}">{_fmt(val(c))}</td>' for c in cols)
        trs.append(f"<tr>{tds}</tr>")

    def summ(label, r):
        return (f"<tr><td>{E(label)}</td><td>{E(r.get('scene_name', r['scene']))}</td><td>{E(r['subset'])}</td>"
                f"<td>{r['poly_order']}</td><td>{r['sh_bands']}</td><td>{r['samples']}</td><td>{E(r['tau'])}</td>"
                f"<td>{_disp(r, 'direct_rmse')}</td><td>{_fmt(r['direct_rmse_raw_floor'])}</td>"
                f"<td>{_fmt(r.get('direct_flip'))}</td><td>{_disp(r, 'full_rmse')}</td><td>{_fmt(r['relight_ms'])}</td>"
                f"<td>{_fmt(r.get('new_view_s'))}</td><td>{_fmt(r['bytes'])}</td></tr>")
    summary = "".join(summ(lbl, r) for lbl, r in picks)
    prov = {k: meta.get(k) for k in ("versions", "machine", "commit", "gt_spp", "resolution", "groups", "overrides",
                                     "axes")}
    prov["scene_hashes"] = sorted({r["scene"] + ": " + r["scene_hash"] for r in rows})
    prov["ground_truths"] = sorted({f"{r['gt_hash']}: {r['gt_integrator']}, {r['gt_spp']} spp, seed {r['gt_seed']}"
                                    for r in rows})
    prov["seeds"] = sorted({f"prt {r['seed']}" + (f" (+ {r['seed_replicates'] - 1} more transfer seeds)"
                                                   if r.get("seed_replicates", 1) > 1 else "") for r in rows})
    prov["total_wall_s"] = round(sum(r.get("wall_s", 0) for r in rows_all), 2)
    npx = sorted({r.get("direct_object_pixels") for r in rows} - {None})
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>furprt accuracy report: {E(', '.join(meta.get('scenes', [])))}</title>
<link rel="stylesheet" href="report.css"></head><body>
<h1>furprt accuracy report</h1>
<p>Scenes: {E(', '.join(meta.get('scenes', [])))}. {len(rows)} configurations ({len(rows_all) - len(rows)} invalid or failed).
Unless said otherwise, an error is the <b>RMSE of linear radiance over the object's pixels</b> ({', '.join(map(str, npx))}
of {rows[0].get('frame_pixels', '?')} pixels: where either image's coverage is non-zero) against the <b>direct</b>
(single-scattering) Mitsuba ground truth, <b>noise-corrected</b>: the expected contribution of both images' Monte Carlo
noise (the ground truth's, and the relit image's own, estimated from {meta.get('groups', '?')} independent view groups) is
removed, and "± x" is its <b>total</b> standard error: that pixel noise and the transfer's own sampling (the spread of
the value over {meta.get('seed_replicates', 1)} transfer seeds with the same view, the seed SD column; the value is the
first seed's; "transfer seed not sampled" where a row was measured at one seed). A value that cannot be told apart from
this noise (below twice its total standard error) is shown as <i>at the noise floor (&lt; upper limit)</i>. The noise floor column is what the raw RMSE reads from the two
images' noise alone. The <b>full</b> ground truth is multiple scattering of the same shell model (whose material is lit
from the upper hemisphere of the base normal), not a different physical model.</p>
<h2>Summary</h2>
<table class="summary"><tr><th>which</th><th>scene</th><th>subset</th><th>order</th><th>bands</th><th>samples</th><th>tau</th>
<th>RMSE (corrected)</th><th>noise floor (raw)</th><th>FLIP</th><th>RMSE vs full GT</th><th>frame ms</th><th>new view s</th>
<th>bytes</th></tr>{summary}</table>
<h2>Charts</h2><div class="charts">{''.join(f'<div class="chart">{c}</div>' for c in charts)}</div>
<h2>Image comparison</h2>
<p>Exposure <input type="range" id="exposure" min="-6" max="6" step="0.5" value="0"> <span id="exposure-value">0.0</span> EV.
Key <b>T</b> toggles A/B; wheel or +/- zooms, drag pans (all images together); 0 resets.</p>
{comparisons}
<h2>Speed against accuracy</h2>{_speed_section(speed, rows)}
<h2>Error budget</h2>{_budget_section(budget)}
<h2>Stability</h2>{_stability_section(stab, out)}
<h2>All configurations</h2><div class="scroll"><table class="sortable" id="configs"><thead><tr>{head}</tr></thead><tbody>{''.join(trs)}</tbody></table></div>
<h2>Provenance</h2><pre>{E(json.dumps(prov, indent=2, default=str))}</pre>
<script type="application/json" id="image-data">{json.dumps(data)}</script>
<script src="report.js"></script>
</body></html>
"""
    for a in ("report.js", "report.css"):
        atomic_write_bytes(out / a, _asset(a))
    return atomic_write_text(out / "index.html", page)
