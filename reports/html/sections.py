"""The report's sections: each returns its markup (and the files it needs, as bytes); none writes."""
from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from furprt.imaging import png_bytes, to_srgb8

from .. import layout
from .charts import chart_budget
from ..picks import failed_rows
from ..results import display
from .common import E, disp, fmt

__all__ = ["Section", "stability_section", "budget_section", "speed_section", "configs_table",
           "summary_table", "provenance", "viewer_section", "speed_warnings", "overhead_dominated", "slice_selectors",
           "CONFIG_COLUMNS", "failed_section"]


@dataclass
class Section:
    """A section's output: its markup and the files the page writes beside ``index.html``.

    Parameters
    ----------
    html : the markup.
    files : relative path -> bytes, or a function writing that path (called by the page).
    warnings : what the section found missing or not comparable.

    Examples
    --------
    >>> Section("<p>x</p>", {"a.png": b"..."}).files["a.png"]
    b'...'
    """
    html: str
    files: dict = field(default_factory=dict)
    warnings: list = field(default_factory=list)


def stability_section(stab) -> Section:
    """The stability study's heat maps, one per case, each cell linking its image.

    Parameters
    ----------
    stab : the ``stability.json`` document with ``folders`` (case -> its study folder), or None.

    Returns
    -------
    Section (its files: ``stability-images/<case>-<key>.png``).

    Examples
    --------
    >>> stability_section(None).html[:30]
    '<p>No stability study in these'
    """
    if not stab:
        return Section("<p>No stability study in these results (run <code>furprt study --stability SCENE</code>).</p>")
    parts = [f"<p>Failure bounds: corrected RMSE over the object &gt; {stab['error_bound_relative']} of the object's "
             f"mean radiance, condition number &gt; {stab['condition_bound']:g}, any NaN/Inf, any negative radiance. "
             f"Click a cell for its image.</p>"]
    files = {}
    for case, c in stab["cases"].items():
        parts.append(_stability_case(stab, case, c, files))
    return Section("\n".join(parts), files)


def _stability_case(stab, case, c, files) -> str:
    """One stability case's heat map (markup); the images its cells link go into ``files``."""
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
                name = f"stability-images/{case}-{r['key']}.png"
                a = im.mean
                s = max(float(np.nanpercentile(np.abs(a), 99)), 1e-6)
                files[name] = png_bytes(to_srgb8(np.nan_to_num(a) / s))
                link = f' <a href="{E(name)}">img</a>'
            cells.append(f'<td class="{cls}" title="{E(str(r.get("status")))}">{E(txt)}<br>'
                         f'{disp(r, "direct_rmse") if r.get("status") == "ok" else ""}{link}</td>')
        body.append(f"<tr><th>{E(str(vr))}</th>{''.join(cells)}</tr>")
    return (f"<h3>{E(case)} (swept: {E(pcol)})</h3><table class='heat'><tr><th></th>{head}</tr>"
            f"{''.join(body)}</table>")


def budget_section(budget):
    """The error budget's table and chart (markup), or a line saying there is none.

    Parameters
    ----------
    budget : the ``budget.json`` document or None.

    Returns
    -------
    str

    Examples
    --------
    >>> budget_section(None)
    '<p>No error budget in these results.</p>'
    """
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
                    f"<td>{fmt(a['shapley'])} ± {fmt(a['shapley_se'])}{' (at noise floor)' if a.get('at_floor') else ''}"
                    f"</td><td>{share:.0%}</td><td>{fmt(a['one_at_a_time'])}</td><td>{fmt(a['interaction'])}</td></tr>")
    rows.append(f"<tr><td>residual (every approximation off)</td><td>{E(budget['residual_note'])}</td>"
                f"<td>{fmt(budget['residual_mse'])} ± {fmt(budget['residual_mse_se'])}</td><td></td><td></td><td></td></tr>")
    rows.append(f"<tr><th>total</th><td>Shapley shares + residual = total (check: {budget['sum_check']:.2g})</td>"
                f"<th>{fmt(budget['total_mse'])} ± {fmt(budget['total_mse_se'])}</th><td>100%</td><td></td><td></td></tr>")
    extra = _budget_notes(budget)
    return (f"<p>{E(budget['quantity'])}, at {budget['resolution'][0]}x{budget['resolution'][1]} "
            f"({budget['object_pixels']} object pixels, ground truth {budget['gt_spp']} spp), configuration "
            f"<code>{E(json.dumps(budget['config']))}</code>. Every approximation is switched on and off in all "
            f"{2 ** sum(a['status'] not in ('not applicable', 'held on') for a in budget['approximations'])} combinations; the Shapley "
            f"shares add up to the total exactly. 'One at a time' = error removed by switching only that one off; "
            f"interaction = Shapley share minus it. Standard errors: the spread over {budget.get('replicates', '?')} replicates "
            f"(transfer and view seeds) / sqrt(R), the shared ground truth's noise added.</p>"
            f"<table class='summary'><tr><th>approximation</th><th>off means</th><th>Shapley share (MSE)</th>"
            f"<th>of total</th><th>one at a time</th><th>interaction</th></tr>{''.join(rows)}</table>"
            f"<div class='chart'>{chart_budget(budget)}</div>{extra}")


def _budget_notes(budget) -> str:
    """The budget's power, warnings, comparison and interreflection lines (markup)."""
    ir = budget.get("interreflection") or {}
    extra = ""
    pw = budget.get("power") or {}
    if pw:
        extra += (f"<p>Power: the total is {pw['total_sigmas']:.1f} standard errors from zero (target "
                  f"{pw['target_sigmas']:g}); noise floor (2 SE) {fmt(budget.get('noise_floor_mse'))}; the "
                  f"method's variance is {budget.get('method_to_gt_variance', float('nan')):.2g}x the ground "
                  f"truth's ({budget.get('groups')} groups x {budget.get('pixel_samples')} pixel samples).</p>")
    for w in budget.get("warnings") or []:
        extra += f"<p class='warn'><b>Warning:</b> {E(w)}</p>"
    cmp_ = budget.get("comparison")
    if cmp_:
        terms = "".join(f"<tr><td>{E(' x '.join(t['set']))}</td><td>{fmt(t['dividend'])} ± {fmt(t['se'])}</td></tr>"
                        for t in cmp_["dividends"][:6])
        extra += (f"<p>Comparison with <code>{E(json.dumps(cmp_['other']))}</code> (this configuration with "
                  f"{E(', '.join(cmp_['switched_off']))} off): {E(cmp_['explanation'])}. Largest dividends (the part "
                  f"of the error that appears only with all of a set on; negative = errors that cancel):</p>"
                  f"<table class='summary'><tr><th>set</th><th>dividend (MSE)</th></tr>{terms}</table>")
    best = budget.get("best_comparison")
    if best:
        bc = best["comparison"]
        extra += (f"<p>The best compressed row (<code>{E(best['row'])}</code>, direct RMSE {fmt(best['direct_rmse'])} "
                  f"± {fmt(best.get('direct_rmse_total_se'))} total SE) against "
                  f"<code>{E(json.dumps(bc['other']))}</code>, measured again at {best['resolution'][0]}x"
                  f"{best['resolution'][1]} over {best['replicates']} seed replicates ({E(best['why'])}): "
                  f"{E(bc['explanation'])}.</p>")
    if ir:
        extra += (f"<p>Missing interreflection (a separate line, not an approximation of the method): the full "
                 f"(multiple-scattering) ground truth against the direct one, MSE {fmt(ir['mse'])}, RMSE "
                 f"{E(ir['display'])}; full/direct mean ratio {ir['mean_full_over_direct']:.3f}.</p>")
    mi_ = budget.get("missing_interreflection")
    if mi_:
        extra += (f"<p>Left of it at {mi_['bounces']} bounce passes (mean luminance of (full − direct) − (method at "
                  f"N − method at N = 0) over the object pixels): {fmt(mi_['mean_lum'])} ± {fmt(mi_['mean_lum_se'])} "
                  f"of {fmt(mi_['direct_gap_mean_lum'])} at N = 0 ({100 * mi_['share_removed']:.0f} % removed).</p>")
    return extra


def overhead_dominated(doc: dict, pt_time_s: float) -> bool:
    """Whether the path tracer's time at equal error is mostly its fixed cost: ``pt_time_s`` at most
    twice the curve's fitted per-image overhead t0 (then a speedup measures the overhead, not the
    sampling).

    Parameters
    ----------
    doc : one scene's speed document (``time_model`` with ``t0``).
    pt_time_s : the path tracer's time at equal error.

    Returns
    -------
    bool

    Examples
    --------
    >>> overhead_dominated({"time_model": {"t0": 0.1}}, 0.15), overhead_dominated({"time_model": {"t0": 0.1}}, 1.0)
    (True, False)
    """
    t0 = (doc.get("time_model") or {}).get("t0")
    return bool(t0 and t0 == t0 and pt_time_s == pt_time_s and pt_time_s <= 2 * t0)


def speed_warnings(doc: dict) -> list:
    """The reasons a scene's speedups must be read with care (shown as warnings).

    Parameters
    ----------
    doc : one scene's speed document.

    Returns
    -------
    list of str (empty when none).

    Examples
    --------
    >>> speed_warnings({"curve": [{"spp": 1, "time_s": 0.2}, {"spp": 2, "time_s": 0.1}], "rows": {}})[0][:40]
    "the path tracer's time falls as its spp "
    """
    out, c = [], doc.get("curve") or []
    falls = [(a["spp"], b["spp"]) for a, b in zip(c, c[1:]) if b["time_s"] < a["time_s"]]
    if falls:
        out.append(f"the path tracer's time falls as its spp rises ({', '.join(f'{a} to {b} spp' for a, b in falls)}): "
                   "its curve is overhead-dominated (a small image), so no speedup here measures sampling")
    cells = [x for s in (doc.get("rows") or {}).values() for k, x in s.items()
             if k in ("fixed_view", "new_view", "first_image") and isinstance(x, dict) and x.get("speedup") == x.get("speedup")]
    same = doc.get("same_run") or {}
    cells += [same[k] for k in ("fixed_view", "new_view", "first_image") if isinstance(same.get(k), dict)]
    n_ex = sum(bool(x.get("extrapolated")) for x in cells)
    n_oh = sum(overhead_dominated(doc, x.get("pt_time_s", float("nan"))) for x in cells)
    if n_ex:
        out.append(f"{n_ex} of {len(cells)} speedups are extrapolated beyond the measured path-tracer curve "
                   "(MSE = c / t assumed), not measured")
    if n_oh:
        out.append(f"{n_oh} of {len(cells)} speedups compare with a path-tracer time at most twice its fixed "
                   "per-image overhead t0 (overhead-dominated)")
    return out


def speed_section(speed, rows):
    """The speed-against-accuracy tables of each scene (markup), or a line saying there are none.

    Parameters
    ----------
    speed : the ``speed.json`` document (scene -> curve and rows) or None.
    rows : the ok result rows.

    Returns
    -------
    str

    Examples
    --------
    >>> speed_section({}, [])
    '<p>No speed measurement in these results.</p>'
    """
    if not speed:
        return "<p>No speed measurement in these results.</p>"
    parts = []
    for scene, doc in speed.items():
        pts = "".join(f"<tr><td>{c['spp']}</td><td>{c['time_s']:.3g}</td><td>{c['error']:.4g}"
                      f"{' (at noise floor)' if c['at_floor'] else ''}</td><td>{fmt(c['predicted_error'])}</td></tr>"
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
        parts.extend(f"<p class='warn'><b>Warning:</b> {E(w)}.</p>" for w in speed_warnings(doc))
        same = doc.get("same_run")
        if same:
            cells = "".join(f"<li>{label}: <b>{'&ge; ' if same['prt_error_at_floor'] else ''}"
                            f"{same[k]['speedup']:.3g}x</b>{' (extrapolated)' if same[k]['extrapolated'] else ''}"
                            f"{' (overhead-dominated)' if overhead_dominated(doc, same[k]['pt_time_s']) else ''} "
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
        parts.append(_speed_rows_table(doc, rows))
    return "\n".join(parts)


def _speed_rows_table(doc, rows) -> str:
    """The table of every row's speedups in one scene's speed document."""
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
            mark = (" (extrapolated)" if x["extrapolated"] else "") + \
                (" (overhead-dominated)" if overhead_dominated(doc, x.get("pt_time_s", float("nan"))) else "")
            low = " &ge; " if s["prt_error_at_floor"] else ""
            cells.append(f"<td>{low}{x['speedup']:.3g}{mark}<br><small>[{x['low']:.2g}, {x['high']:.2g}]; PRT "
                         f"{x['prt_time_s'] * 1e3:.3g} ms</small></td>")
        body.append(f"<tr><td>{E(r['subset'])}</td><td>{r['poly_order']}</td><td>{r['sh_bands']}</td>"
                    f"<td>{r['samples']}</td><td>{E(r['tau'])}</td><td>{fmt(s.get('prt_error'))}<br><small>bias "
                    f"{disp(r, 'direct_rmse')}</small></td>"
                    f"<td>{s['pt_time']['time_s']:.3g}</td>{''.join(cells)}</tr>")
    return ("<table class='summary sortable'><thead><tr><th>subset</th><th>order</th><th>bands</th><th>samples"
                 "</th><th>tau</th><th>PRT error (one view, its noise included)</th><th>path tracer s to equal error</th><th>speedup, fixed view "
                 "(relight only)</th><th>speedup, new view (march + bake + frame)</th><th>speedup, first image "
                 "(+ precompute)</th></tr></thead><tbody>" + "".join(body) + "</tbody></table>")


#: The "All configurations" table: (row column, heading). A metric's heading says whether it is raw
#: (as measured) or corrected (both images' noise removed), and its unit; ``*_display`` columns are
#: the corrected value with its total standard error.
CONFIG_COLUMNS = (
    ("scene_name", "scene"), ("subset", "subset (1-based layers)"), ("poly_order", "order (-1 = none)"),
    ("compress", "compression (codec spec; empty = the polynomial)"), ("sh_bands", "SH bands"), ("samples", "samples"), ("alpha", "alpha (1/length)"), ("tau", "tau"),
    ("transfer_at", "transfer at"),
    ("direct_rmse_display", "RMSE vs direct, corrected ± total SE (radiance)"),
    ("direct_rmse_se", "RMSE pixel-noise SE (radiance)"), ("direct_rmse_seed_sd", "RMSE transfer-seed SD (radiance)"),
    ("direct_rmse_total_se", "RMSE total SE (radiance)"), ("direct_rmse_raw", "RMSE vs direct, raw (radiance)"),
    ("direct_rmse_raw_floor", "raw RMSE noise floor (radiance)"),
    ("direct_rmse_total_significance", "corrected MSE / its total SE (sigma)"),
    ("direct_rmse_frame", "RMSE vs direct, whole frame, corrected (radiance)"),
    ("direct_relmse_display", "relMSE vs direct, corrected ± SE (1)"), ("direct_psnr_display", "PSNR vs direct, corrected ± SE (dB)"),
    ("direct_ssim", "SSIM vs direct, raw (1)"), ("direct_flip", "FLIP vs direct, raw (1)"),
    ("direct_delta_e_2000", "Delta E 2000 vs direct, raw (Delta E)"), ("direct_z_pass", "fraction of pixels with |z| < 3, raw (1)"),
    ("direct_z_pass_mean_z", "mean z, raw (sigma)"), ("direct_prt_to_gt_variance", "PRT / GT luminance variance (1)"),
    ("full_rmse_display", "RMSE vs full, corrected ± total SE (radiance)"),
    ("precompute_s", "precompute (s)"), ("view_march_s", "view march (s)"), ("bake_s", "bake (s)"),
    ("relight_ms", "frame (ms)"), ("bytes", "stored (bytes)"), ("condition", "fit condition number (1)"),
    ("direct_object_pixels", "object pixels (pixels)"))


def configs_table(rows) -> str:
    """The sortable table of every ok configuration; each row carries its key (``data-key``).

    Parameters
    ----------
    rows : ok result rows.

    Returns
    -------
    str

    Examples
    --------
    >>> 'data-key="k1"' in configs_table([{"key": "k1", "subset": "all", "direct_rmse_raw": 0.1}])
    True
    """
    cols = [(c, h) for c, h in CONFIG_COLUMNS if any(c in r for r in rows)]
    head = "".join(f'<th data-col="{E(c)}">{E(h)}</th>' for c, h in cols)
    trs = []
    for r in rows:
        # a metric's text is the one with the total standard error where the row has it
        def val(c):
            return display(r, c[:-len("_display")]) if c.endswith("_display") else r.get(c, "")
        tds = "".join(f'<td data-v="{E(str(val(c)))}">{fmt(val(c))}</td>' for c, _ in cols)
        trs.append(f'<tr data-key="{E(r["key"])}">{tds}</tr>')
    return (f'<div class="scroll"><table class="sortable" id="configs"><thead><tr>{head}</tr></thead>'
            f'<tbody>{"".join(trs)}</tbody></table></div>')


def summary_table(picks) -> str:
    """The singled-out rows (:mod:`furprt.reports.picks`), an absent pick with its reason.

    Parameters
    ----------
    picks : list of :class:`furprt.reports.picks.Pick`.

    Returns
    -------
    str

    Examples
    --------
    >>> from furprt.reports.picks import Pick
    >>> "absent: no row" in summary_table([Pick("paper's configuration", None, "no row")])
    True
    """
    trs = []
    for p in picks:
        r = p.row
        if r is None:
            trs.append(f'<tr class="absent"><td>{E(p.label)}</td><td colspan="13">absent: {E(p.why)}</td></tr>')
            continue
        trs.append(f'<tr data-key="{E(r["key"])}"><td>{E(p.label)}<br><small>{E(p.why)}</small></td>'
                   f"<td>{E(r.get('scene_name', r['scene']))}</td><td>{E(r['subset'])}</td>"
                   f"<td>{r['poly_order']}</td><td>{r['sh_bands']}</td><td>{r['samples']}</td><td>{E(r['tau'])}</td>"
                   f"<td>{disp(r, 'direct_rmse')}</td><td>{fmt(r.get('direct_rmse_raw_floor'))}</td>"
                   f"<td>{fmt(r.get('direct_flip'))}</td><td>{disp(r, 'full_rmse')}</td><td>{fmt(r.get('relight_ms'))}</td>"
                   f"<td>{fmt(r.get('new_view_s'))}</td><td>{fmt(r.get('bytes'))}</td></tr>")
    return ('<table class="summary"><tr><th>which</th><th>scene</th><th>subset</th><th>order</th><th>SH bands</th>'
            '<th>samples</th><th>tau</th><th>RMSE vs direct, corrected ± total SE (radiance)</th>'
            '<th>raw RMSE noise floor (radiance)</th><th>FLIP, raw (1)</th><th>RMSE vs full, corrected (radiance)</th>'
            '<th>frame (ms)</th><th>new view (s)</th><th>stored (bytes)</th></tr>' + "".join(trs) + "</table>")


def provenance(meta, rows, rows_all) -> str:
    """The provenance block: versions, machine, commit, scenes, ground truths, seeds, wall time.

    Parameters
    ----------
    meta : ``study.json`` (or {}).
    rows : ok rows.
    rows_all : every row.

    Returns
    -------
    str

    Examples
    --------
    >>> r = dict(scene="s", scene_hash="h", gt_hash="g", gt_integrator="furprt", gt_spp=8, gt_seed=0, seed=0, wall_s=1.5)
    >>> 'total_wall_s&quot;: 1.5' in provenance({}, [r], [r])          # escaped JSON
    True
    """
    prov = {k: meta.get(k) for k in ("versions", "machine", "commit", "gt_spp", "resolution", "groups", "overrides",
                                     "axes")}
    prov["scene_hashes"] = sorted({r["scene"] + ": " + r["scene_hash"] for r in rows})
    prov["ground_truths"] = sorted({f"{r['gt_hash']}: {r['gt_integrator']}, {r['gt_spp']} spp, seed {r['gt_seed']}"
                                    for r in rows})
    prov["seeds"] = sorted({f"prt {r['seed']}" + (f" (+ {r['seed_replicates'] - 1} more transfer seeds)"
                                                   if r.get("seed_replicates", 1) > 1 else "") for r in rows})
    prov["total_wall_s"] = round(sum(r.get("wall_s", 0) for r in rows_all), 2)
    return f"<pre>{E(json.dumps(prov, indent=2, default=str))}</pre>"


def _caption(r) -> str:
    return (f"{r.get('scene_name', r['scene'])}: subset {r['subset']}, order {r['poly_order']}, {r['sh_bands']} SH bands, "
            f"{r['samples']} samples, tau {r['tau']}, alpha {r.get('alpha')}, {r['transfer_at']}; RMSE vs direct "
            f"(corrected) {display(r, 'direct_rmse') or r.get('direct_rmse')} over {r.get('direct_object_pixels', '?')} "
            f"object pixels; key {r['key']}")


def _map_panel(name, title, lut, lo, hi, unit) -> str:
    return (f'<figure class="panel" data-panel="{name}"><div class="viewport"><div class="zoomable">'
            f'<canvas class="img"></canvas></div></div><figcaption>{E(title)}</figcaption>'
            f'<canvas class="cbar" data-lut="{lut}" data-map="{name}"></canvas>'
            f'<div class="cbar-labels" data-map="{name}"><span>{lo}</span><span>{E(unit)}</span><span>{hi}</span></div>'
            f"</figure>")


#: The viewer's controls (exposure, tone map, view mode, A/B, split, downloads): static markup.
_VIEWER_CONTROLS = """<div class="controls">Exposure <input type="range" id="v-exposure" min="-8" max="8" step="0.5" value="0">
<span id="v-exposure-value">0.0</span> EV · tone map <select id="v-tonemap"><option value="clip">linear, clipped</option>
<option value="reinhard">Reinhard</option><option value="false">false colour of luminance</option></select>
· view <select id="v-mode"><option value="ab">A/B toggle</option><option value="split">split</option></select>
<button id="v-toggle">toggle A/B (T)</button> split <input type="range" id="v-split" min="0" max="1" step="0.01" value="0.5">
· download (EXR, half float; opens in tev): <a id="v-dl-test" download>B (PRT)</a>, <a id="v-dl-ref" download>A (ground truth)</a></div>"""


def _controls(labels) -> str:
    """The viewer's controls, the download links named by ``labels`` where a report gives them."""
    if not labels:
        return _VIEWER_CONTROLS
    return (_VIEWER_CONTROLS.replace(">B (PRT)</a>", f">{E(labels['b'])}</a>")
            .replace(">A (ground truth)</a>", f">{E(labels['a'])}</a>"))


#: What the viewer's panels show, unless a report says otherwise (``viewer_section(labels=...)``).
_LABELS = {"a": "A: ground truth (direct)", "b": "B: PRT", "base": "the baseline's B (PRT)",
           "split": "split: PRT (left) | ground truth (right)"}


def viewer_section(rows, index, scales, maps, first, missing, *, labels=None, captions=None) -> Section:
    """The image viewer: every configuration's images (loaded on demand), maps on shared scales.

    Parameters
    ----------
    rows : ok rows.
    index : row key -> {"test", "ref", "norm"} (:func:`furprt.reports.html.images.image_files`).
    scales : the shared colour ranges (:func:`furprt.reports.html.images.shared_scales`).
    maps : the colour tables (:func:`furprt.reports.html.images.colour_maps`).
    first : the key shown first, or None.
    missing : text of each image that could not be read.
    labels : what A, B and the third panel are (``{"a", "b", "base", "split"}``; default: the ground truth,
        the relit image, the baseline's relit image).
    captions : key -> caption (default: from ``rows``).

    Returns
    -------
    Section (no files: the images are the page's).

    Examples
    --------
    >>> sc = {"signed": 0.01, "relative": 0.5, "z": 4.0, "flip": 1.0}
    >>> html = viewer_section([], {}, sc, {}, None, ["configuration k: img/k.npz"]).html
    >>> "Missing image" in html and 'id="readout"' in html
    True
    """
    s = scales
    warn = "".join(f"<p class='warn'><b>Missing image:</b> {E(m)}; its configuration has no images here.</p>"
                   for m in missing)
    lab = dict(_LABELS, **(labels or {}))
    data = {"dir": "img", "index": index, "scales": scales, "maps": maps, "first": first, "labels": lab,
            "captions": captions if captions is not None else {r["key"]: _caption(r) for r in rows if r["key"] in index}}
    # no markup inside the JSON (no "</script>", no user string read as HTML)
    payload = json.dumps(data).replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")
    base = ('<figure class="panel" data-panel="base"><div class="viewport"><div class="zoomable"><canvas class="img">'
            f'</canvas></div></div><figcaption id="v-base-label">{E(lab["base"])}</figcaption></figure>'
            if any("base" in e for e in index.values()) else "")
    html = f"""{warn}<p>Click any row of a table to show its configuration. {E(lab["a"])}; {E(lab["b"])}. The maps are of luminance Y over the object pixels (grey: outside the object, in no metric), on colour
scales shared by every configuration of this report: signed error Y_B - Y_A within ±{s['signed']:.3g} (the 99th
percentile of |Y_B - Y_A| over every configuration's object pixels), relative error (Y_B - Y_A) / Y_A within
±{s['relative']:.3g} (the same percentile), z = (Y_B - Y_A) / sqrt(SE_A² + SE_B²) within ±{s['z']:g}, FLIP 0..1.
Wheel zooms about the cursor, drag pans (every panel together), 0 resets; T toggles A/B.</p>
<div id="viewer" data-ready="0">
<p id="v-caption">loading…</p>
{_controls(labels)}
<div class="panels">
<figure class="panel" data-panel="ab"><div class="viewport"><div class="zoomable"><canvas class="img"></canvas></div></div>
<figcaption id="v-ab-label">{E(lab["a"])}</figcaption></figure>
{base}{_map_panel("signed", "signed error Y_B - Y_A", "signed", f"-{s['signed']:.3g}", f"+{s['signed']:.3g}", "radiance")}
{_map_panel("relative", "relative error (Y_B - Y_A) / Y_A", "signed", f"-{s['relative']:.3g}", f"+{s['relative']:.3g}", "1")}
{_map_panel("z", "z on luminance", "signed", f"-{s['z']:g}", f"+{s['z']:g}", "sigma")}
{_map_panel("flip", "FLIP map", "sequential", "0", "1", "FLIP")}
<table id="readout" class="summary"><tr><th colspan="2" id="ro-where">move the cursor over an image</th></tr>
<tr><td>B (PRT) Y ± SE</td><td id="ro-test"></td></tr><tr><td>A (ground truth) Y ± SE</td><td id="ro-ref"></td></tr>
<tr><td>difference Y_B - Y_A ± SE</td><td id="ro-diff"></td></tr><tr><td>relative error ± SE</td><td id="ro-rel"></td></tr>
<tr><td>z ± SE</td><td id="ro-z"></td></tr></table>
</div></div>
<script type="application/json" id="viewer-data">{payload}</script>"""
    return Section(html)


def slice_selectors(rows, keys, defaults=None) -> str:
    """Selectors of the slice every chart shows (``viewer.js`` hides the other points and lines, and
    recomputes the Pareto fronts).

    Parameters
    ----------
    rows : ok rows.
    keys : the row columns to select by.
    defaults : column -> the value selected at first (default: any).

    Returns
    -------
    str

    Examples
    --------
    >>> 'data-slice="tau"' in slice_selectors([{"tau": "traced"}], ["tau"])
    True
    """
    parts = []
    for k in keys:
        vals = sorted({str(r.get(k)) for r in rows}, key=lambda v: (len(v), v))
        d = (defaults or {}).get(k)
        opts = "".join(f'<option value="{E(v)}"{" selected" if v == d else ""}>{E(v)}</option>' for v in vals)
        parts.append(f'<label>{E(k.replace("_name", "").replace("_", " "))} <select data-slice="{E(k)}">'
                     f'<option value="*">any</option>{opts}</select></label>')
    return (f'<p id="slices">Slice (every chart below): {" ".join(parts)} <span id="slice-count"></span>. Hover a '
            f"point for its configuration; click it to show its images.</p>")


def failed_section(rows_all) -> str:
    """The configurations whose task failed (:func:`furprt.reports.picks.failed_rows`), or ''.

    Parameters
    ----------
    rows_all : every row of the folder.

    Returns
    -------
    str

    Examples
    --------
    >>> failed_section([{"status": "ok"}])
    ''
    >>> "Failed configurations (1)" in failed_section([{"status": "failed: OSError: x", "key": "k"}])
    True
    """
    bad = failed_rows(rows_all)
    if not bad:
        return ""
    keys = list(bad[0])
    head = "".join(f"<th>{E(k)}</th>" for k in keys)
    body = "".join("<tr>" + "".join(f"<td>{E(str(r.get(k, '')))}</td>" for k in keys) + "</tr>" for r in bad)
    return (f'<h2 id="failed">Failed configurations ({len(bad)})</h2><p>Their task raised (the error is recorded); '
            f'the study went on without them.</p><div class="scroll"><table><tr>{head}</tr>{body}</table></div>')
