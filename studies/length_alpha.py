"""Fur length and alpha without recompute (issue 21 item 3): the transfer fitted over a box of
(alpha, fur length) against a full recompute, both against the ground truth.

For each configuration (plane-121 and the sphere with planar tau; the sphere with traced tau,
for what the fit costs there) the transfer is computed once at 3 x 3 Chebyshev-Lobatto nodes of
the box alpha in [10, 60] x length in [0.05, 0.20] and fitted by a tensor Legendre polynomial
of order 2 (``furprt.method.paramfit``; the box is wider than the points checked, so that no
checked point is a node). At 0.5x, 1x and 1.5x the scene's fur length (alpha fixed) and at
alpha / 2 and 2 alpha (length fixed), the scene is relit from the view of the shells at that
length (a new ``ViewSet``: the geometry moves, the transfer is not recomputed) with

* ``fit``: the box fit evaluated at the point (``BoxTransfer.at``), and
* ``recompute``: the transfer precomputed at the point (the same settings and direction seeds),

each against the direct ground truth at that point. The error is the noise-corrected RMSE
(``reports/metrics.py``: both images' variance removed, with its standard error) over the
object pixels of both images; the criterion is fit RMSE <= 1.5 x recompute RMSE at every point.
A control relights the fit evaluated at a length 10 % off in the same view (it must read a
larger error than the fit at the right length). The script also measures whether the planar
transfer depends on alpha x length alone (see ``furprt.method.paramfit``): the transfer at
(alpha, L) against (alpha L / L', L') for the scene's 'hairs' pattern and for 'uniform'.

    python studies/length_alpha.py [--quick] [--out benchmarks/results] [--readme README.md] [--from-json FILE]

writes ``length_alpha.json`` and ``length_alpha.md`` (machine, command, commit) and, with
``--readme``, replaces the README's block between ``<!-- figures:length_alpha -->`` and
``<!-- /figures:length_alpha -->``.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import readme_block, run_info  # noqa: E402  (the studies' shared helpers)
BOX = "alpha=10:60,length=0.05:0.20"
ORDER, NODES = 2, 3
#: (scene, tau) configurations.
CONFIGS = (("plane-121", "planar"), ("sphere", "planar"), ("sphere", "traced"))
#: The points: (alpha factor, length factor) of the scene's own alpha and length.
POINTS = ((1.0, 0.5), (1.0, 1.0), (1.0, 1.5), (0.5, 1.0), (2.0, 1.0))
RATIO = 1.5
SETTINGS = {"resolution": 32, "groups": 8, "pixel_samples": 4, "samples": 128, "bands": 3, "spp": 1024}
QUICK = {"resolution": 16, "groups": 4, "pixel_samples": 4, "samples": 32, "bands": 3, "spp": 128}


def _image(mean, var, var_lum, coverage, dof):
    from furprt.reports.metrics import Image
    return Image(mean, var, var_lum, coverage, dof)


def error(x, ref) -> dict:
    """Noise-corrected RMSE of ``x`` against ``ref`` over the object pixels of both, with its SE."""
    from furprt.reports.metrics import compute
    m = compute(x, ref, ["rmse"])["rmse"]
    return {"rmse": m.corrected, "rmse_se": m.se, "rmse_raw": m.value, "pixels": m.pixels}


def same_view_difference(x, y, coverage) -> float:
    """Relative RMS of ``x - y`` over the covered pixels, for two images relit from the same views (their
    view noise is shared, so the difference is the transfers' alone; no noise correction)."""
    m = np.asarray(coverage) > 0
    return float(np.sqrt(np.mean((x.mean[m] - y.mean[m]) ** 2)) / np.sqrt(np.mean(y.mean[m] ** 2)))


def relit(vs, layers, alpha, light, dof):
    """metrics.Image of the view set ``vs`` baked with ``layers`` (K, V, n) at ``alpha``."""
    mean, var, var_lum = vs.bake(layers, alpha=alpha).relight_stats(light)
    return _image(mean, var, var_lum, vs.coverage, dof)


def point_row(scene, bt, kw, cfg, fa, fl) -> dict:
    """One point's fit, recompute and control errors against the ground truth at that point."""
    from furprt.groundtruth import render_groundtruth
    from furprt.method.estimate import ViewSet
    from furprt.method.precompute import precompute
    from furprt.model.geometry import build_geometry
    from furprt.model.lighting import Lighting
    a, ln = float(scene.fur.alpha) * fa, float(scene.fur.length) * fl
    s = scene.with_overrides({"fur.alpha": a, "fur.length": ln})
    t0 = time.perf_counter()
    g = build_geometry(s)
    vs = ViewSet(s, g, groups=cfg["groups"], pixel_samples=cfg["pixel_samples"])
    t_view = time.perf_counter() - t0
    light = Lighting.from_scene(s).sh(cfg["bands"], s.prt.window)
    t0 = time.perf_counter()
    L_fit = bt.at(a, ln).layers()
    t_at = time.perf_counter() - t0
    t0 = time.perf_counter()
    L_re = precompute(s, geometry=g, **kw).layers()
    t_re = time.perf_counter() - t0
    gt = render_groundtruth(s, "direct", cfg["spp"], 0)
    ref = _image(gt.mean, gt.variance, gt.variance_lum, gt.coverage, cfg["spp"] - 1)
    dof = cfg["groups"] - 1
    x_fit, x_re = relit(vs, L_fit, a, light, dof), relit(vs, L_re, a, light, dof)
    x_ctl = relit(vs, bt.at(a, min(ln * 1.1, bt.ranges()["fur.length"][1])).layers(), a, light, dof)
    e_fit, e_re = error(x_fit, ref), error(x_re, ref)
    diff = float(np.sqrt(np.mean((L_fit - L_re) ** 2)) / np.sqrt(np.mean(L_re ** 2)))
    return {"alpha": a, "length": ln, "alpha_factor": fa, "length_factor": fl, "fit": e_fit, "recompute": e_re,
            "ratio": e_fit["rmse"] / e_re["rmse"], "within": bool(e_fit["rmse"] <= RATIO * e_re["rmse"]),
            "control_length_x1.1": error(x_ctl, ref), "transfer_relative_rms": diff,
            "image_fit_vs_recompute": same_view_difference(x_fit, x_re, vs.coverage),
            "image_control_vs_recompute": same_view_difference(x_ctl, x_re, vs.coverage),
            "at_s": round(t_at, 4), "recompute_s": round(t_re, 3), "view_s": round(t_view, 3)}


def config_rows(name, tau, cfg, progress=False) -> dict:
    """The box fit of one configuration and its rows at every point."""
    from furprt.method.paramfit import precompute_box
    from furprt.model.spec import load_scene
    scene = load_scene(name, {"camera.resolution": [cfg["resolution"]] * 2})
    kw = {"bands": cfg["bands"], "samples": cfg["samples"], "tau": tau}
    t0 = time.perf_counter()
    bt = precompute_box(scene, BOX, order=ORDER, nodes=NODES, **kw)
    t_box = time.perf_counter() - t0
    rows = []
    for fa, fl in POINTS:
        rows.append(point_row(scene, bt, kw, cfg, fa, fl))
        if progress:
            r = rows[-1]
            print(f"[length_alpha] {name} {tau} alpha {r['alpha']:g} length {r['length']:g}: fit "
                  f"{r['fit']['rmse']:.3g} +- {r['fit']['rmse_se']:.2g}, recompute {r['recompute']['rmse']:.3g} +- "
                  f"{r['recompute']['rmse_se']:.2g} (ratio {r['ratio']:.2f})", file=sys.stderr)
    fb = bt.meta["fit_box"]
    return {"scene": name, "tau": tau, "subset": bt.meta["subset"], "poly_order": bt.meta["poly_order"],
            "box": fb["ranges"], "order": fb["order"], "nodes": fb["nodes"], "condition": fb["condition"],
            "relative_residual": fb["relative_residual"], "box_precompute_s": round(t_box, 2), "bytes": bt.nbytes,
            "rows": rows, "all_within": all(r["within"] for r in rows)}


def product_check(cfg) -> list[dict]:
    """Planar transfer of plane-121 at (alpha, L) against (alpha L / L', L') with L' = 1.5 L: relative RMS
    per vertex and of the vertex means, for the 'hairs' and the 'uniform' pattern."""
    from furprt.method.precompute import precompute
    from furprt.model.spec import load_scene
    out = []
    for pattern in ("hairs", "uniform"):
        s = load_scene("plane-121", {"fur.pattern": pattern})
        a, ln = float(s.fur.alpha), float(s.fur.length)
        kw = {"bands": cfg["bands"], "samples": cfg["samples"], "tau": "planar", "poly_order": -1, "subset": "all"}
        T0 = precompute(s, **kw).layers()
        T1 = precompute(s.with_overrides({"fur.length": 1.5 * ln}), alpha=a / 1.5, **kw).layers()
        T2 = precompute(s.with_overrides({"fur.length": 1.5 * ln}), alpha=a, **kw).layers()
        rel = lambda x, y: float(np.sqrt(np.mean((x - y) ** 2)) / np.sqrt(np.mean(y ** 2)))
        out.append({"pattern": pattern, "same_product_vertex": rel(T1, T0), "same_product_mean": rel(T1.mean(1), T0.mean(1)),
                    "length_only_vertex": rel(T2, T0), "length_only_mean": rel(T2.mean(1), T0.mean(1))})
    return out


def measure(cfg=None, progress=False) -> dict:
    cfg = dict(SETTINGS if cfg is None else cfg)
    t0 = time.perf_counter()
    configs = [config_rows(n, tau, cfg, progress) for n, tau in CONFIGS]
    return {"box": BOX, "order": ORDER, "nodes": NODES, "ratio": RATIO, "settings": cfg, "configs": configs,
            "product": product_check(cfg), "time_s": round(time.perf_counter() - t0, 1),
            "region": "object pixels of both images (reports/metrics.py object_mask)",
            "reference": "direct ground truth (furprt integrator) rendered at each point's alpha and length",
            "metric": "RMSE, noise-corrected (both images' variance removed), with its standard error"}


def markdown(doc) -> str:
    """The README block: per configuration and point, fit and recompute RMSE and their ratio."""
    lines = [f"| scene, tau | alpha | length | fit RMSE | recompute RMSE | ratio (<= {doc['ratio']:g}) | "
             "fit at length x1.1 (control) | image fit vs recompute | control vs recompute | "
             "transfer fit vs recompute |", "|---|---|---|---|---|---|---|---|---|---|"]
    for c in doc["configs"]:
        for r in c["rows"]:
            f, re_, ct = r["fit"], r["recompute"], r["control_length_x1.1"]
            lines.append(f"| {c['scene']}, {c['tau']} | {r['alpha']:g} | {r['length']:g} | {f['rmse']:.3g} ± "
                         f"{f['rmse_se']:.1g} | {re_['rmse']:.3g} ± {re_['rmse_se']:.1g} | {r['ratio']:.2f} "
                         f"{'yes' if r['within'] else 'NO'} | {ct['rmse']:.3g} | {100 * r['image_fit_vs_recompute']:.2g} % | "
                         f"{100 * r['image_control_vs_recompute']:.2g} % | {100 * r['transfer_relative_rms']:.2g} % |")
    rows = [r for c in doc["configs"] for r in c["rows"]]
    lines += ["", f"Fit within {doc['ratio']:g}x of the recompute at {sum(r['within'] for r in rows)} of {len(rows)} points; "
              f"the control (length x1.1) differs from the recompute more than the fit does (same view) at "
              f"{sum(r['image_control_vs_recompute'] > r['image_fit_vs_recompute'] for r in rows)} of {len(rows)}; its "
              f"error against the ground truth is larger than the fit's at "
              f"{sum(r['control_length_x1.1']['rmse'] > r['fit']['rmse'] for r in rows)} of {len(rows)}."]
    lines += ["", "| scene, tau | box | condition | box precompute | one recompute | evaluate the fit | new view |",
              "|---|---|---|---|---|---|---|"]
    for c in doc["configs"]:
        rs = c["rows"]
        lines.append(f"| {c['scene']}, {c['tau']} | {doc['box']}, {c['nodes']}x{c['nodes']} nodes, order {c['order']} | "
                     f"{c['condition']:.3g} | {c['box_precompute_s']:.1f} s | {np.median([r['recompute_s'] for r in rs]):.2f} s | "
                     f"{1e3 * np.median([r['at_s'] for r in rs]):.1f} ms | {np.median([r['view_s'] for r in rs]):.2f} s |")
    lines += ["", "Planar tau, plane-121, transfer at (alpha, L) against (alpha / 1.5, 1.5 L) (the same alpha x length) "
              "and against (alpha, 1.5 L), relative RMS:", "",
              "| pattern | same alpha x L, per vertex | same alpha x L, vertex mean | length only, per vertex | "
              "length only, vertex mean |", "|---|---|---|---|---|"]
    for p in doc["product"]:
        lines.append(f"| {p['pattern']} | {p['same_product_vertex']:.2g} | {p['same_product_mean']:.2g} | "
                     f"{p['length_only_vertex']:.2g} | {p['length_only_mean']:.2g} |")
    st = doc["settings"]
    lines += ["", f"_{st['resolution']}x{st['resolution']} pixels, {st['groups']} view groups x {st['pixel_samples']} "
              f"sub-pixel samples, {st['samples']} directions, {st['bands']} bands, the scene's layer subset and order; "
              f"ground truth {st['spp']} spp; {doc['region']}; reference: {doc['reference']}; `{doc['command']}` — "
              f"commit {doc['commit']}, {doc['date']}, {doc['machine']}, load average at start "
              f"{', '.join(map(str, doc.get('load_average_at_start', [])))}; {doc['time_s']} s_"]
    return "\n".join(lines)


def chart(doc, path: Path) -> Path:
    """An SVG chart (matplotlib) of fit and recompute RMSE against the parameter, per configuration."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for c in doc["configs"]:
        for ax, key, fixed in ((axes[0], "length", "alpha_factor"), (axes[1], "alpha", "length_factor")):
            rs = sorted((r for r in c["rows"] if r[fixed] == 1.0), key=lambda r: r[key])
            x = [r[key] for r in rs]
            lab = f"{c['scene']} {c['tau']}"
            ax.errorbar(x, [r["fit"]["rmse"] for r in rs], [r["fit"]["rmse_se"] for r in rs], marker="o", label=f"{lab} fit")
            ax.errorbar(x, [r["recompute"]["rmse"] for r in rs], [r["recompute"]["rmse_se"] for r in rs], marker="x",
                        ls="--", label=f"{lab} recompute")
            ax.set_xlabel(f"fur {key}"); ax.set_ylabel("RMSE vs direct ground truth (object pixels)")
            ax.set_yscale("log")
    axes[1].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)
    return path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller images and fewer samples")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"), help="folder for length_alpha.{json,md,svg}")
    ap.add_argument("--readme", help="replace this README's figures:length_alpha block with the tables")
    ap.add_argument("--from-json", metavar="FILE", help="write the tables (and chart) of an earlier run's JSON "
                                                      "instead of measuring")
    a = ap.parse_args(argv)
    from furprt.io import atomic_write_text
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    if a.from_json:
        doc = json.loads(Path(a.from_json).read_text())
    else:
        info = run_info("python studies/length_alpha.py" + (" --quick" if a.quick else ""))
        doc = measure(QUICK if a.quick else SETTINGS, progress=True)
        doc.update(info)
        atomic_write_text(out / "length_alpha.json", json.dumps(doc, indent=1))
    atomic_write_text(out / "length_alpha.md", markdown(doc) + "\n")
    try:
        chart(doc, out / "length_alpha.svg")
    except ImportError as e:                     # matplotlib is optional: the tables carry the figures
        print(f"no chart ({e})", file=sys.stderr)
    print(markdown(doc))
    if a.readme:
        readme_block(Path(a.readme), markdown(doc), "length_alpha")
    return 0


if __name__ == "__main__":
    sys.exit(main())
