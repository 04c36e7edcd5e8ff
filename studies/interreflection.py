"""Interreflected transfer (issue 21 item 1): the method with N bounce passes against the `full`
ground truth (multiple scattering of the same shell model), at N = 0, 1, 2.

For each scene and N: the paper's method (the scene's own [prt] settings: layer subset,
polynomial, tau, bands; ``samples`` directions per point) precomputed with ``bounces=N``
(``furprt.method.bounce``), relit from ``groups`` independent views, and compared over the
object pixels (``reports/metrics.py``'s object mask of both images) with the `full` ground
truth. Figures:

* **RMSE** against `full`, noise-corrected (both images' variance removed), with its standard
  error; the same against `direct` for reference.
* **bounce / D_GT**: (D_0 - D_N) / D_GT, D_GT = mean lum(full - direct): the light the passes
  add as a share of the ground truth's own interreflection (free of the method's direct error).
* **missing term** D_N: the mean over the object pixels of lum(full) - lum(method_N), with its
  standard error (the two images' pixel variances); D_0 is the interreflection the direct
  transfer leaves out (plus the method's own mean bias, measured against `direct` as
  lum(direct) - lum(method_0), reported). **share removed** = 1 - |D_N| / |D_0|.
* **cost**: the precompute's wall-clock seconds (median of :data:`REPEATS`), and its ratio to
  N = 0 in the same process (kernels compiled beforehand by a warm-up precompute).

With ``--points SCENES`` also the approximation-off check (the transfer at every shading point, all
layers, no polynomial, the inner passes read from the vertex table of all layers): its RMSE
against `full` at each N.

    python studies/interreflection.py [--quick] [--scenes plane-121,sphere] [--out benchmarks/results] [--readme README.md]

writes ``interreflection.json`` and ``interreflection.md`` there (machine, command, commit) and,
with ``--readme``, replaces the README's block between ``<!-- figures:interreflection -->`` and
``<!-- /figures:interreflection -->`` with the table.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import readme_block, run_info  # noqa: E402  (the studies' shared helpers)
from furprt.reports.html.studies import bounce_share  # noqa: E402  (defined once, beside the report's section)
SETTINGS = {"resolution": 32, "groups": 8, "pixel_samples": 4, "samples": 128, "spp": 512, "bounces": [0, 1, 2]}
#: Precomputes timed per row (their median is the row's cost).
REPEATS = 3
QUICK = {"resolution": 16, "groups": 4, "pixel_samples": 4, "samples": 64, "spp": 256, "bounces": [0, 1, 2]}


def make_scene(name: str, resolution: int, overrides: dict | None = None):
    """The scene at ``resolution`` x ``resolution`` pixels (and ``overrides``)."""
    from furprt.model.spec import load_scene
    return load_scene(name, {"camera.resolution": [resolution, resolution], **(overrides or {})})


def gt_image(scene, mode: str, spp: int, seed: int = 0):
    """metrics.Image of the ground truth in ``mode``."""
    from furprt.groundtruth import render_groundtruth
    from furprt.reports.metrics import Image
    gt = render_groundtruth(scene, mode, spp, seed)
    return Image(gt.mean, gt.variance, gt.variance_lum, gt.coverage, spp - 1)


def method_image(vs, bk):
    """metrics.Image of a baked view set under the scene's SH lighting."""
    from furprt.reports.metrics import Image
    mean, var, var_lum = bk.relight_stats(vs._light)
    return Image(mean, var, var_lum, vs.coverage, vs.groups - 1)


def error(x, ref) -> dict:
    """Noise-corrected RMSE over the object pixels of both, and the mean luminance difference
    lum(ref) - lum(x) there, each with its standard error."""
    from furprt.imaging import luminance
    from furprt.reports.metrics import compute, object_mask
    mask = object_mask(x, ref)
    m = compute(x, ref, ["rmse"], mask=mask)
    d = luminance(ref.mean)[mask] - luminance(x.mean)[mask]
    v = ref.var_lum[mask] + (x.var_lum[mask] if x.var_lum is not None else 0.0)
    return {"rmse": m["rmse"].corrected, "rmse_se": m["rmse"].se, "pixels": int(mask.sum()),
            "mean_diff": float(d.mean()), "mean_diff_se": float(np.sqrt(v.sum()) / mask.sum()),
            "ref_mean": float(luminance(ref.mean)[mask].mean())}


def _views(scene, g, cfg):
    from furprt.method.estimate import ViewSet
    from furprt.model.lighting import Lighting
    vs = ViewSet(scene, g, groups=cfg["groups"], pixel_samples=cfg["pixel_samples"])
    vs._light = Lighting.from_scene(scene).sh(scene.prt.sh_bands)
    return vs


def vertex_rows(scene, g, cfg, refs, progress=False) -> list[dict]:
    """The paper's method with N bounces, each N against `full` (and `direct`)."""
    from furprt.method.precompute import precompute
    vs = _views(scene, g, cfg)
    precompute(scene, geometry=g, samples=cfg["samples"], bounces=1)        # warm-up: compile the kernels
    rows, base = [], None
    for nb in cfg["bounces"]:
        ts = []
        for _ in range(REPEATS):           # the median of REPEATS precomputes (wall clock, shared machine)
            t = time.perf_counter()
            td = precompute(scene, geometry=g, samples=cfg["samples"], bounces=nb)
            ts.append(time.perf_counter() - t)
        cost = float(np.median(ts))
        base = cost if base is None else base
        x = method_image(vs, vs.bake(td.layers(), alpha=scene.fur.alpha))
        ef, ed = error(x, refs["full"]), error(x, refs["direct"])
        rows.append({"bounces": nb, "full": ef, "direct": ed, "precompute_s": round(cost, 3),
                     "cost_ratio": round(cost / base, 3)})
        if progress:
            print(f"[interreflection] {scene.name} N={nb}: RMSE vs full {ef['rmse']:.4g} +- {ef['rmse_se']:.2g}, "
                  f"D {ef['mean_diff']:.4g} +- {ef['mean_diff_se']:.2g}; {cost:.1f} s", file=sys.stderr)
    d0 = rows[0]["full"]["mean_diff"]
    for r in rows:
        r["share_removed"] = 1.0 - abs(r["full"]["mean_diff"]) / abs(d0) if d0 else float("nan")
        r["share_removed_se"] = r["full"]["mean_diff_se"] / abs(d0) if d0 else float("nan")
    return rows


def points_rows(scene, g, cfg, refs, progress=False) -> list[dict]:
    """Approximation off: the transfer at every shading point (all layers, no polynomial), with
    N bounces (the last pass at the point itself, the inner N - 1 passes from the vertex table of
    all layers; each view's direct transfer and bounce operator computed once)."""
    from furprt.method.bounce import apply_operator, record_parts
    from furprt.method.precompute import precompute
    from furprt.model.optics import albedo_table
    p = scene.prt
    vs = _views(scene, g, cfg)
    kw = dict(bands=p.sh_bands, samples=cfg["samples"], tau=p.tau, alpha=scene.fur.alpha, albedo=albedo_table(scene),
              skin_albedo=scene.materials.skin_albedo, seed=p.seed)
    parts = {id(v): record_parts(v, **kw) for v in vs.views}
    rows = []
    for nb in cfg["bounces"]:
        if nb == 0:
            B = {i: 0.0 for i in parts}
        else:
            table = precompute(scene, geometry=g, samples=cfg["samples"], subset="all", poly_order=-1,
                               bounces=nb - 1).layers()
            table = table if table.ndim == 4 else np.repeat(table[:, :, None], 3, axis=2)
            B = {i: apply_operator(W, table) for i, (_, W) in parts.items()}

        def fn(view, B=B):
            M0 = parts[id(view)][0][:, None, :]
            return (M0 + B[id(view)] + np.zeros((1, 3, 1), np.float32)).astype(np.float32)
        x = method_image(vs, vs.bake(alpha=scene.fur.alpha, record_transfer_fn=fn))
        ef = error(x, refs["full"])
        rows.append({"bounces": nb, "full": ef, "direct": error(x, refs["direct"])})
        if progress:
            print(f"[interreflection] {scene.name} points N={nb}: RMSE vs full {ef['rmse']:.4g} +- "
                  f"{ef['rmse_se']:.2g}, D {ef['mean_diff']:.4g} +- {ef['mean_diff_se']:.2g}", file=sys.stderr)
    return rows


def measure(names, cfg=None, progress: bool = False, points=()) -> dict:
    """Every scene's rows (module text)."""
    from furprt.model.geometry import build_geometry
    cfg = dict(SETTINGS if cfg is None else cfg)
    t0 = time.perf_counter()
    out = []
    for name in names:
        s = make_scene(name, cfg["resolution"])
        g = build_geometry(s)
        refs = {m: gt_image(s, m, cfg["spp"]) for m in ("full", "direct")}
        doc = {"scene": name, "tau": s.prt.tau, "subset": list(s.prt.subset or []), "poly_order": s.prt.poly_order,
               "sh_bands": s.prt.sh_bands, "rows": vertex_rows(s, g, cfg, refs, progress),
               "gt_full_over_direct": error(refs["direct"], refs["full"])}
        if name in points:
            doc["points_rows"] = points_rows(s, g, cfg, refs, progress)
        out.append(doc)
    return {"settings": cfg, "scenes": out, "time_s": round(time.perf_counter() - t0, 1),
            "region": "object pixels of both images (reports/metrics.py object_mask)",
            "reference": "full ground truth (furprt integrator, multiple scattering of the shell model)",
            "share": "1 - |D_N| / |D_0|, D = mean over the region of lum(full) - lum(method)"}


def markdown(doc) -> str:
    """The README block: per scene and N, the error against `full`, the share removed, the cost."""
    lines = ["| scene | N | RMSE vs full | D = mean lum(full - method) | share removed | bounce / D_GT | "
             "RMSE vs direct | precompute | vs N = 0 |", "|---|---|---|---|---|---|---|---|---|"]
    for sd in doc["scenes"]:
        for r in sd["rows"]:
            f, d = r["full"], r["direct"]
            a, b = bounce_share(sd, r)
            lines.append(f"| {sd['scene']} ({sd['tau']}) | {r['bounces']} | {f['rmse']:.3g} ± {f['rmse_se']:.2g} | "
                         f"{f['mean_diff']:+.3g} ± {f['mean_diff_se']:.2g} | {100 * r['share_removed']:.0f} ± "
                         f"{100 * r['share_removed_se']:.0f} % | {100 * a:.0f} ± {100 * b:.0f} % | "
                         f"{d['rmse']:.3g} ± {d['rmse_se']:.2g} | {r['precompute_s']:.3f} s | {r['cost_ratio']:.2f}x |")
    lines += ["", "The interreflection itself, D_GT = mean lum(full - direct) over the same pixels: "
              + "; ".join(f"{sd['scene']} {sd['gt_full_over_direct']['mean_diff']:+.3g} ± "
                          f"{sd['gt_full_over_direct']['mean_diff_se']:.2g} (of a mean {sd['gt_full_over_direct']['ref_mean']:.3g})"
                          for sd in doc["scenes"]) + ". 'bounce / D_GT' = (D_0 - D_N) / D_GT: the light the passes "
              "add as a share of the ground truth's interreflection (apart from the method's own error against "
              "`direct`, which 'share removed' includes)."]
    pts = [sd for sd in doc["scenes"] if sd.get("points_rows")]
    if pts:
        lines += ["", "Approximation off (transfer at every shading point, all layers, no polynomial):", "",
                  "| scene | N | RMSE vs full | D = mean lum(full - method) |", "|---|---|---|---|"]
        for sd in pts:
            for r in sd["points_rows"]:
                f = r["full"]
                lines.append(f"| {sd['scene']} | {r['bounces']} | {f['rmse']:.3g} ± {f['rmse_se']:.2g} | "
                             f"{f['mean_diff']:+.3g} ± {f['mean_diff_se']:.2g} |")
    st = doc["settings"]
    lines += ["", f"_{st['resolution']}x{st['resolution']} pixels, {st['groups']} view groups x "
              f"{st['pixel_samples']} sub-pixel samples, {st['samples']} directions per point, ground truth "
              f"{st['spp']} spp; {doc['region']}; reference: {doc['reference']}; share = {doc['share']}; "
              f"`{doc['command']}` — commit {doc['commit']}, {doc['date']}, {doc['machine']}; {doc['time_s']} s_"]
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="smaller images and fewer samples")
    ap.add_argument("--scenes", default="plane-121", help="comma-separated scene names")
    ap.add_argument("--points", default="", metavar="SCENES",
                    help="comma-separated scenes that also get the approximation-off (per-point) rows")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"), help="folder for interreflection.{json,md}")
    ap.add_argument("--readme", help="replace this README's figures:interreflection block with the table")
    a = ap.parse_args(argv)
    from furprt.io import atomic_write_text
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    doc = measure(a.scenes.split(","), QUICK if a.quick else SETTINGS, progress=True,
                  points=[x for x in a.points.split(",") if x])
    info = run_info("python studies/interreflection.py" + (" --quick" if a.quick else "") +
                    f" --scenes {a.scenes}" + (f" --points {a.points}" if a.points else ""))
    doc.update(info, machine=f"{info['machine']}, load {os.getloadavg()[0]:.1f}")
    atomic_write_text(out / "interreflection.json", json.dumps(doc, indent=1, default=float))
    atomic_write_text(out / "interreflection.md", markdown(doc) + "\n")
    print(markdown(doc))
    if a.readme:
        readme_block(Path(a.readme), markdown(doc), "interreflection")
    return 0


if __name__ == "__main__":
    sys.exit(main())
