"""Write the README's figures from the recorded results, never by hand.

Reads ``benchmarks/results/groundtruth.json`` and ``prt.json`` (the benchmark scripts),
``compression.json`` / ``.md`` (``studies/compression.py``),
``out/paper/<scene>/`` (``studies/paper.py``) and ``out/demo/run.json`` (``furprt demo --json``),
and replaces every block of the README between ``<!-- figures:NAME -->`` and
``<!-- /figures:NAME -->`` with a table made from them; a block whose source is missing is
left as it is and reported.

    python studies/readme_figures.py [--readme README.md] [--paper out/paper] [--check]

``--check`` writes nothing and exits 1 when a block differs from what the results give.
"""
from __future__ import annotations

import argparse
import csv
import functools
import json
import math
import re
import sys
from pathlib import Path

from furprt.method.compress import is_polynomial

ROOT = Path(__file__).resolve().parent.parent


def _f(x, nd=3):
    try:
        x = float(x)
    except (TypeError, ValueError):
        return "-"
    if not math.isfinite(x):
        return "-"
    return f"{x:.{nd}g}"


def _prov(doc):
    m = doc.get("machine", "?")
    if isinstance(m, dict):
        m = f"{m.get('cpu', '?')}, {m.get('cores', '?')} cores"
    load = doc.get("load_average_at_start") or doc.get("load_before") or []
    load = ", ".join(f"{x:.2f}" for x in load)
    return (f"_`{doc.get('command', '?')}` — commit {doc.get('commit', '?')}, {doc.get('date', '?')}, "
            f"{m}, {', '.join(f'{k} {v}' for k, v in (doc.get('versions') or {}).items())}; "
            f"load average at start {load}_")


def gt_block(res: Path):
    p = res / "groundtruth.json"
    if not p.is_file():
        return None
    d = json.loads(p.read_text())
    rows = d["rows"]
    out = ["| scene | mode | volpath M samples/s | furprt estimator | furprt M samples/s | "
           "relative variance per sample (volpath / furprt) | efficiency vs volpath |", "|---|---|---|---|---|---|---|"]
    default = d.get("default_estimator", {})
    for scene in dict.fromkeys(r["scene"] for r in rows):
        for mode in ("direct", "full"):
            vp = [r for r in rows if r["scene"] == scene and r["mode"] == mode and r["integrator"] == "volpath"]
            fp = [r for r in rows if r["scene"] == scene and r["mode"] == mode and r["integrator"] == "furprt"
                  and r["estimator"] == default.get(mode)]
            if not vp or not fp:
                continue
            v, f = vp[0], fp[0]
            out.append(f"| {scene} | {mode} | {_f(v['Msamples_per_s'])} | {f['estimator']} | {_f(f['Msamples_per_s'])} | "
                       f"{_f(v['relvar_1spp'])} / {_f(f['relvar_1spp'])} | **{_f(f['eff_vs_volpath'])}x** |")
    out.append("")
    out.append("What bounds the ratio (every estimator tried — select-nee, select-mix, all, analog — with its cost per sample and variance is in the full table):")
    out.append("")
    out += [f"* {b}" for b in d.get("bounds", [])]
    out.append("")
    out.append(_prov(d) + f" — {d.get('rows', [{}])[0].get('res', '?')}, {rows[0].get('spp')} spp. "
               "Full table: `benchmarks/results/groundtruth.md`.")
    return "\n".join(out)


def cluster_block(res: Path):
    """The cluster benchmark's plan (``plan_md``, written by ``benchmarks/bench_cluster.py``) with its provenance."""
    p = res / "cluster.json"
    if not p.is_file():
        return None
    d = json.loads(p.read_text())
    return d["plan_md"] + "\n\n" + _prov(d) + ". Full table: `benchmarks/results/cluster.md`."


def prt_block(res: Path):
    p = res / "prt.json"
    if not p.is_file():
        return None
    d = json.loads(p.read_text())
    out = ["| case | tau | layers | samples | warm s | cold s | paper | queries (M) | warm / ray bound | "
           "ray_test M/s (before, after) | bytes |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in d["rows"]:
        paper = "-" if not math.isfinite(float(r.get("paper_s") or float("nan"))) else f"{_f(r['paper_s'])} s"
        out.append(f"| {r['scene']} ({r['vertices']} v) | {r['tau']} | {r['layers']}"
                   f"{'' if not is_polynomial(r['poly_order']) else ' + order ' + str(r['poly_order'])} | {r['samples']} | "
                   f"**{_f(r['warm_s'])}** | {_f(r['cold_s'])} | {paper} | {_f(r['queries'] / 1e6)} | "
                   f"{_f(r['warm/bound'])} | {r.get('ray_test_M_per_s (before, after)', '-')} | {r['bytes']} |")
    out.append("")
    out.append("| view (512x512, 16 layers + fins) | new view: march + bake, warm s | cold s (cell complex "
               "built first) | cell complex, built s | fixed-view frame, median ms | max ms | truncated rays |")
    out.append("|---|---|---|---|---|---|---|")
    for v in d.get("relight", []):
        out.append(f"| {v['scene']} | **{_f(v['view_plus_bake_s'])}** ({_f(v['view_setup_s'])} + {_f(v['bake_s'])}) | "
                   f"{_f(v['view_setup_cold_s'])} | {_f(v.get('cells_s'))} | **{_f(v['frame_warm_ms_median'])}** | "
                   f"{_f(v['frame_warm_ms_max'])} | {v['truncated']} |")
    fresh = d.get("fresh_process_view", [])
    if fresh:
        out.append("")
        out.append("A new bunny view (512x512, 16 layers + fins, march only) in a fresh process:")
        out.append("")
        out.append("| what is cached | first view s | second view s | cold / warm | scene load s |")
        out.append("|---|---|---|---|---|")
        for f in fresh:
            if "error" in f:
                out.append(f"| {f['case']} | failed: {f['error'][:120]} | | | |")
                continue
            out.append(f"| {f['case']} | **{_f(f['view_cold_s'])}** | {_f(f['view_warm_s'])} | {_f(f['cold/warm'])} | "
                       f"{_f(f['import_and_load_s'])} |")
    alts = d.get("alternatives", [])
    if alts:
        out.append("")
        out.append("Alternatives timed in the same run (bunny-1000, traced, 800 directions):")
        out.append("")
        for a in alts:
            cur = (f" (the current marcher alternately in the same loop: {_f(a['current_s_warm'])} s; "
                   f"previous / current = {_f(a['previous/current'])}x)") if "current_s_warm" in a else ""
            out.append(f"* {a['method']}, layers {a['layers']}: {_f(a['tau_s_warm'])} s warm{cur}")
    out.append("")
    out.append(f"Ray bound = the case's queries at the `ray_test` throughput measured right before and after "
               f"its warm calls (their mean; {_f(d['ray_test_throughput_rays_per_s'] / 1e6)} M rays/s at the start "
               f"of the run).")
    out.append("")
    out.append(_prov(d) + ". Full table: `benchmarks/results/prt.md`.")
    return "\n".join(out)


@functools.lru_cache(maxsize=None)
def _rows(folder: Path):
    """The ok rows of a study folder's results.csv, under the current column names (a results.csv
    written before the naming rule of :mod:`furprt.reports.columns` is translated)."""
    from furprt.reports.columns import upgrade_row
    p = folder / "results.csv"
    if not p.is_file():
        return []
    with p.open() as fh:
        return [upgrade_row(r) for r in csv.DictReader(fh) if r.get("status") == "ok"]


def paper_block(paper: Path):
    scenes = [s for s in ("plane-121", "bunny-1000") if _rows(paper / s)]
    if not scenes:
        return None
    nseeds = sorted({int(float(r.get("seed_replicates") or 1)) for s_ in scenes for r in _rows(paper / s_)})
    seeds = (f"over {', '.join(map(str, nseeds))} transfer seeds with the same view" if nseeds != [1] else
             "not estimated: one transfer seed")
    out = ["Noise-corrected RMSE of linear radiance over the object's pixels against the `direct` ground "
           "truth (single scattering, the method's own model) ± its total standard error (both images' "
           f"pixel noise and the transfer's own sampling, {seeds}; the value is the first seed's), and the "
           "noise floor (the RMSE that both images' noise alone would read); \"at floor\" = within 2 total "
           "standard errors of zero (then the upper bound is shown). Last column: the same configuration "
           "against the `full` ground truth (all bounces).", "",
           "| scene, tau | subset | order 0 | order 1 | order 2 | order 3 | order 6 | no polynomial | "
           "order 3 vs `full` | noise floor | pixels | GT spp |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for s in scenes:
        rows = _rows(paper / s)
        for tau in ("planar", "traced"):
            for sub in ("1,4,7,10,13,16", "all"):
                sel = {int(r["poly_order"]): r for r in rows if r["tau"] == tau and r["subset"] == sub}
                if not sel:
                    continue

                def cell(o, mode="direct"):
                    r = sel.get(o)
                    if r is None:
                        return "refused" if o == 6 and sub != "all" else "-"
                    return r.get(f"{mode}_rmse_total_display") or r[f"{mode}_rmse_display"]
                any_r = next(iter(sel.values()))
                out.append(f"| {s}, {tau} | {sub} | {cell(0)} | {cell(1)} | {cell(2)} | {cell(3)} | {cell(6)} | "
                           f"{cell(-1)} | {cell(3, 'full')} | {_f(any_r['direct_rmse_raw_floor'])} | "
                           f"{any_r['direct_rmse_pixels']} of {any_r['frame_pixels']} | {any_r['gt_spp']} |")
    out.append("")
    for s in scenes:
        rows = _rows(paper / s)
        r0 = next((r for r in rows if r["tau"] == "planar" and r["subset"] == "1,4,7,10,13,16"
                   and r["poly_order"] == "3"), None)
        ra = next((r for r in rows if r["tau"] == "planar" and r["subset"] == "all" and r["poly_order"] == "-1"), None)
        if r0 and ra:
            out.append(f"* {s} ({r0['resolution']}): paper configuration {int(float(r0['bytes'])) // 1024} KB, "
                       f"precompute {_f(r0['precompute_s'])} s; all layers without compression "
                       f"{int(float(ra['bytes'])) // 1024} KB, {_f(ra['precompute_s'])} s (planar tau).")
            out.append("  " + claim_line(r0, ra))
    for s in scenes:
        b = paper / s / "budget.json"
        if b.is_file():
            out.append("")
            out.append(budget_block(s, json.loads(b.read_text())))
    for s in scenes:
        sp = paper / s / "speed.json"
        if sp.is_file():
            out.append("")
            out.append(speed_block(s, json.loads(sp.read_text()), rows=_rows(paper / s)))
    st = paper / scenes[0] / "study.json"
    if st.is_file():
        j = json.loads(st.read_text())
        out.append("")
        m = j.get("machine") or {}
        row_commits = sorted({r.get("commit", "?") for sc_ in scenes for r in _rows(paper / sc_)})
        sp_commits = sorted({json.loads((paper / sc_ / "speed.json").read_text()).get(sc_, {}).get("commit", "?")
                             for sc_ in scenes if (paper / sc_ / "speed.json").is_file()})
        out.append(f"_`python studies/paper.py` — rows measured at commit {', '.join(row_commits)}, speed study "
                   f"(curve and same-run PRT) at commit {', '.join(sp_commits) or '-'}; {m.get('cpu', '?')}, "
                   f"{m.get('cores', '?')} cores; "
                   f"results in `out/paper/<scene>/results.csv`, reports in `out/paper/<scene>/report/`._")
    return "\n".join(out)


def claim_line(r0, ra, column="direct_rmse"):
    """The paper's claim (subset + cubic as accurate as all layers) as the numbers support it:
    the relative difference of ``column`` with its 2-SE bound, judged against the total standard
    errors (:func:`furprt.reports.results.compare_rows`)."""
    from furprt.reports.results import compare_rows
    c = compare_rows(r0, ra, column)
    if not math.isfinite(c["relative"]):
        return f"Paper configuration against all layers ({column}): not comparable."
    se = "total standard errors" if c["total"] else "pixel standard errors (transfer sampling not estimated)"
    verdict = ("they differ" if c["differ"] else "not told apart") + f" at 2 {se}"
    return (f"Paper configuration against all layers ({column}): {100 * c['relative']:+.2f} % "
            f"± {100 * c['se'] / abs(float(ra[column])):.2f} %, so within {100 * c['within']:.2f} %; {verdict}.")


def budget_block(scene, b):
    c = b.get("config", {})
    label = f"subset {c.get('subset')}, order {c.get('poly_order')}, {c.get('sh_bands')} bands, {c.get('tau')} tau"
    res = "x".join(str(x) for x in b.get("resolution", []))
    lines = [f"Error budget of {scene} ({res}, {b.get('object_pixels')} object pixels, ground truth {b.get('gt_spp')} spp; "
             f"{label}): {b.get('quantity')}, split into Shapley shares over all {len(b.get('combinations') or []) or b.get('evaluations')} on/off "
             f"combinations (shares + residual = total, by construction; ± standard error over {b.get('replicates', '?')} "
             f"seed replicates, the ground truth's noise added).", "",
             "| approximation | turned off as | share of MSE | ± SE | one at a time | |", "|---|---|---|---|---|---|"]
    for a in b.get("approximations", []):
        lines.append(f"| {a['approximation']} | {a.get('off', a.get('why', ''))} | {_f(a['shapley'])} | {_f(a.get('shapley_se'))} | "
                     f"{_f(a.get('one_at_a_time'))} | {'within noise' if a.get('at_floor') else a.get('status', '')} |")
    lines.append(f"| residual (everything off) | {b.get('residual_note', '')} | {_f(b.get('residual_mse'))} | "
                 f"{_f(b.get('residual_mse_se'))} | | |")
    lines.append(f"| **total** | | **{_f(b.get('total_mse'))}** | {_f(b.get('total_mse_se'))} | | "
                 f"sum check {_f(b.get('sum_check'))} |")
    pw = b.get("power") or {}
    if pw:
        lines.append("")
        lines.append(f"Power: the total is {_f(pw.get('total_sigmas'))} SE from zero (target {_f(pw.get('target_sigmas'))}); "
                     f"noise floor (2 SE) {_f(b.get('noise_floor_mse'))}; method variance "
                     f"{_f(b.get('method_to_gt_variance'))}x the ground truth's.")
    for w in b.get("warnings") or []:
        lines.append("")
        lines.append(f"**Warning:** {w}.")
    cmp_ = b.get("comparison")
    if cmp_:
        lines.append("")
        lines.append(f"Against {cmp_['other'].get('subset')} / order {cmp_['other'].get('poly_order')} "
                     f"({', '.join(cmp_['switched_off'])} off): {cmp_['explanation']}.")
    best = b.get("best_comparison")
    if best:
        bc = best["comparison"]
        lines.append("")
        lines.append(f"Best compressed row ({best['row']}, direct RMSE {_f(best['direct_rmse'])} ± "
                     f"{_f(best.get('direct_rmse_total_se'))}) against {bc['other'].get('subset')} / order "
                     f"{bc['other'].get('poly_order')} at {'x'.join(str(x) for x in best['resolution'])}, "
                     f"{best['replicates']} seed replicates (layer subset and polynomial switched, the rest held on): "
                     f"{bc['explanation']}.")
    ir = b.get("interreflection") or {}
    if ir:
        lines.append("")
        lines.append(f"Missing interreflection ({ir.get('note')}): RMSE {ir.get('display')}, the `full` image is "
                     f"{_f(ir.get('mean_full_over_direct'))}x the `direct` one on average.")
    mi = b.get("missing_interreflection") or {}
    if mi:
        lines.append(f"Left of it at {mi['bounces']} bounce passes (D = mean lum((full - direct) - (method at N - "
                     f"method at N = 0)), object pixels): {_f(mi['mean_lum'])} ± {_f(mi['mean_lum_se'])} of "
                     f"{_f(mi['direct_gap_mean_lum'])} at N = 0 ({100 * mi['share_removed']:.0f} % removed).")
    return "\n".join(lines)


def speed_block(scene, sp, rows):
    d = sp.get(scene, sp)
    cfg = d.get("config", {})
    key = next((r["key"] for r in rows if all(str(r.get(k)) == str(v) for k, v in cfg.items()
                                               if k in ("subset", "poly_order", "tau", "sh_bands"))), None)
    row = (d.get("rows") or {}).get(key) if key else None
    if row is None and d.get("rows"):
        row = next(iter(d["rows"].values()))
    if not row:
        return f"Speed ({scene}): no row."
    same = d.get("same_run")
    when = ""
    if same:
        row = same
        t = d.get("curve_timed") or ["?", "?"]
        when = (f"; path tracer and PRT both timed in the speed study's run, {t[0]} to {same.get('prt_timed_at')}"
                f" (the study's own row of this configuration took "
                f"{_f(same['prt_time_drift']['new_view'])}x this run's new-view time)")
    parts = []
    for k, label in (("fixed_view", "fixed view (relight only)"), ("new_view", "new view (march + bake + relight)"),
                     ("first_image", "first image (precompute + view + relight)")):
        x = row.get(k)
        if x:
            parts.append(f"{label}: **{_f(x['speedup'])}x** ({_f(x.get('speedup_marginal'))}x without the path "
                         f"tracer's fixed cost; PRT {_f(x['prt_time_s'])} s; range {_f(x['low'])}-"
                         f"{_f(x['high'])}{', extrapolated below the measured curve' if x.get('extrapolated') else ''})")
    tm = d.get("time_model") or {}
    if tm:
        when += (f"; path tracer time t = t0 + k spp, t0 = {_f(tm.get('t0'))} s, k = {_f(tm.get('k'))} s/spp, scene "
                 f"built once ({_f(tm.get('scene_build_s'))} s, counted for a first image)")
    return (f"Equal-error speedup, {scene}, paper configuration (PRT error of one view, its noise included, "
            f"{_f(row.get('prt_error'))}; path tracer "
            f"measured 1 to {d.get('curve_top_spp')} spp against a {d.get('reference_spp')} spp reference{when}): "
            + "; ".join(parts) + ".")


def demo_block(out: Path):
    p = out / "demo" / "run.json"
    if not p.is_file():
        return None
    d = json.loads(p.read_text())
    m = d.get("machine", "?")
    if isinstance(m, dict):
        m = f"{m.get('cpu', '?')}, {m.get('cores', '?')} cores"
    cached = d.get("cache_entries_at_start")
    cache = ("the cache state at its start was not recorded" if cached is None else
             "an empty ground-truth cache" if not cached.get("groundtruth") else
             f"{cached['groundtruth']} ground truths already cached")
    l0, l1 = d.get("load_average_at_start"), d.get("load_average_at_end")
    load = (f"; 1-minute load average {l0[0]:.2f} at its start" if l0 else "") + (f", {l1[0]:.2f} at its end" if l1 else "")
    return (f"Measured: `furprt demo` took **{d['time_s'] / 60:.1f} min** ({m}; {cache}{load}; commit "
            f"{d.get('commit', '?')}, {d.get('date', '?')}), after the one-time setup; "
            "it grows with the machine's load.")


def compression_block(res: Path):
    """The block ``studies/compression.py`` wrote beside its results JSON (None before it ran)."""
    p = res / "compression.md"
    return p.read_text().strip() if p.is_file() and (res / "compression.json").is_file() else None


def gradients_block(res: Path):
    """The gradient study (``studies/gradients.py``): which configurations' gradients agree, and the table."""
    p = res / "gradients.json"
    if not p.is_file():
        return None
    from furprt.reports.gradstudy import table
    d = json.loads(p.read_text())
    rows = [r for r in d["rows"] if "skipped" not in r]
    lines = []
    for cfg in dict.fromkeys(r["config"] for r in rows):
        rs = [r for r in rows if r["config"] == cfg]
        bad = [f"`{r['param']}` at alpha {r['alpha']:g}" for r in rs if not r["agree"]]
        lines.append(f"* {cfg}: {len(rs) - len(bad)} of {len(rs)} checks agree"
                     + (f"; fails for {', '.join(bad)}" if bad else ""))
    return ("\n".join(lines) + "\n\n" + table(d) + "\n\n" + _prov(d)
            + f" ({d['time_s']:.0f} s; scene {d['scene']} {d['overrides']} at {d['resolution'][0]} x "
              f"{d['resolution'][1]}, GT {d['gt_spp']} spp, method {d['groups']} view groups)")


def keys_block():
    import subprocess
    r = subprocess.run([sys.executable, "-m", "furprt", "keys", "--markdown"], capture_output=True, text=True)
    return r.stdout.strip() if r.returncode == 0 else None


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--readme", default=str(ROOT / "README.md"))
    ap.add_argument("--paper", default=str(ROOT / "out" / "paper"))
    ap.add_argument("--out", default=str(ROOT / "out"))
    ap.add_argument("--check", action="store_true")
    a = ap.parse_args(argv)
    res = ROOT / "benchmarks" / "results"
    blocks = {"groundtruth": gt_block(res), "prt": prt_block(res), "paper": paper_block(Path(a.paper)),
              "demo": demo_block(Path(a.out)), "keys": keys_block(), "compression": compression_block(res),
              "gradients": gradients_block(res), "cluster": cluster_block(res)}
    readme = Path(a.readme)
    text = readme.read_text()
    new = text
    for name, body in blocks.items():
        pat = re.compile(rf"(<!-- figures:{name} -->\n)(.*?)(<!-- /figures:{name} -->)", re.S)
        if not pat.search(new):
            print(f"no block {name!r} in {readme}", file=sys.stderr)
            continue
        if body is None:
            print(f"{name}: no results, block left as it is", file=sys.stderr)
            continue
        new = pat.sub(lambda m: m.group(1) + body.rstrip() + "\n" + m.group(3), new)
    if a.check:
        return 0 if new == text else 1
    if new != text:
        tmp = readme.with_suffix(".md.tmp")
        tmp.write_text(new)
        tmp.replace(readme)
        print(f"updated {readme}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
