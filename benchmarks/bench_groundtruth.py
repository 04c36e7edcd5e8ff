"""Benchmark of the ground truth: both integrators, every estimator, plane-121, sphere, bunny-1000.

For each scene (256 x 256 by default) and mode (direct, full) every configuration (``volpath``
and each estimator of the ``furprt`` integrator) renders ``--spp`` samples per pixel in
``--passes`` passes, **round-robin** (pass i of every configuration, then pass i + 1), all in
one process, so that a change of the machine's load touches every configuration alike.

Definitions (the same for both integrators):

* time: the wall time of the passes after the first (kernel compilation happens in the
  first), scaled to all passes: time = mean(pass 2..P) * P; ``compile_s`` = first pass - that
  mean. samples/s = W * H * spp / time.
* object pixels: pixels that the ``furprt`` renders' coverage marks (some camera ray hits
  the skin or the fur) or where any render's mean is > 0, restricted to pixels whose
  reference luminance Y_ref > 0; Y_ref = mean luminance over the ``furprt`` renders of the
  scene and mode (all unbiased estimates of the same image; one common denominator so that
  a noisy mean does not bias a configuration's relative variance).
* relvar: mean over the object pixels of var(Y) / (Y_ref^2 + e^2), var(Y) = the variance of
  the pixel mean's luminance (``variance-luminance``: per-sample second moment, channels'
  covariance included), e = ``REL_EPS`` * (mean of Y_ref over the object pixels): the
  relative MSE of the rendering literature, whose small floor keeps a handful of pixels in
  deep shadow (Y_ref ~ 1e-4 of the mean, reached by rare sun paths: heavy-tailed in both
  integrators) from deciding the figure. ``relvar_1spp`` = relvar * spp (per sample).
  ``relvar_interior`` / ``relvar_silhouette``: the same over pixels of coverage 1 / between
  0 and 1 (where the partial coverage of a pixel adds variance no estimator can remove).
* cost: ``us_per_sample`` (time / samples) and, for ``furprt``, ``rays_per_sample`` (the
  intersection queries of a sample, over all its walks: the work that bounds the speed).
* efficiency = 1 / (time * relvar); ``eff_vs_volpath`` = efficiency / volpath's efficiency
  for the same scene and mode.
* the second aggregation, the plain MSE: ``mse`` = mean over the object pixels of var(Y)
  (no per-pixel normalisation: bright, sunlit pixels weigh most), ``efficiency_mse`` =
  1 / (time * mse), ``eff_vs_volpath_mse`` likewise. The two can differ by several times (the
  per-pixel relative MSE counts the dim pixels, where the estimators differ most, alike).
* repeats: the whole comparison runs ``--repeats`` times (default 3) with independent seeds
  (repeat r uses seed 1 + r); each row of the table is the mean over the repeats, with the
  spread of both efficiency ratios (``*_min``, ``*_max``, ``*_sd``: their minimum, maximum and
  standard deviation over the repeats) and their value in each repeat (``*_repeats``).

Writes ``benchmarks/results/groundtruth.{json,md}``. Usage:
    python benchmarks/bench_groundtruth.py [--res 256] [--spp 64] [--passes 8] [--repeats 3] [--scenes ...]
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from _common import record, table

SCENES = ("plane-121", "sphere", "bunny-1000")
#: Floor of the relative variance's denominator, as a fraction of the mean object luminance.
REL_EPS = 0.01
MODES = ("direct", "full")
#: The efficiency ratios whose spread over the repeats is reported.
SPREAD = ("eff_vs_volpath", "eff_vs_volpath_mse")


def configurations():
    from furprt.groundtruth.furpath import ESTIMATORS
    return [("volpath", None)] + [("furprt", e) for e in ESTIMATORS]


def run_scene(name, mode, res, spp, passes, seed=1):
    from furprt.groundtruth.render import MomentAccumulator
    from furprt.groundtruth.scene import build_mitsuba_scene
    from furprt.imaging import luminance
    from furprt.model.geometry import build_geometry
    from furprt.model.lighting import Lighting
    from furprt.model.spec import load_scene
    sc = load_scene(name, {"camera.resolution": [res, res]})
    g, light = build_geometry(sc), Lighting.from_scene(sc)
    per = spp // passes
    accs = {}
    for integ, est in configurations():
        ms, _ = build_mitsuba_scene(sc, mode, per, geometry=g, lighting=light, integrator=integ, estimator=est)
        accs[(integ, est)] = MomentAccumulator(ms)
    for i in range(passes):
        for k, acc in accs.items():
            acc.add_pass(per, seed * 7919 + i)
        print(f"  {name} {mode}: pass {i + 1}/{passes}", flush=True)
    res_ = {k: a.result() for k, a in accs.items()}
    fur = [r for (integ, _), r in res_.items() if integ == "furprt"]
    cov = np.mean([r.coverage for r in fur], axis=0)
    Y_ref = np.mean([luminance(r.mean) for r in fur], axis=0)
    any_mean = np.any([luminance(r.mean) > 0 for r in res_.values()], axis=0)
    obj = ((cov > 0) | any_mean) & (Y_ref > 0)
    interior, sil = obj & (cov >= 1), obj & (cov > 0) & (cov < 1)
    rows = []
    for (integ, est), r in res_.items():
        pt = r.stats["pass_times_s"]
        warm = float(np.mean(pt[1:])) if len(pt) > 1 else pt[0]
        t = warm * len(pt)
        rv = r.variance_lum / (Y_ref ** 2 + (REL_EPS * Y_ref[obj].mean()) ** 2)
        row = {"scene": name, "mode": mode, "integrator": integ, "estimator": est or "-", "res": f"{res}x{res}",
               "spp": per * passes, "time_s": t, "compile_s": max(pt[0] - warm, 0.0),
               "Msamples_per_s": res * res * per * passes / t / 1e6,
               "us_per_sample": t / (res * res * per * passes) * 1e6,
               "rays_per_sample": r.stats.get("rays_per_sample", float("nan")),
               "capped_walks": r.stats.get("capped_walks", 0),
               "relvar": float(rv[obj].mean()), "relvar_1spp": float(rv[obj].mean()) * per * passes,
               "relvar_interior": float(rv[interior].mean()) if interior.any() else float("nan"),
               "relvar_silhouette": float(rv[sil].mean()) if sil.any() else float("nan"),
               "object_px": int(obj.sum()), "mean_Y": float(luminance(r.mean)[obj].mean()),
               "mse": float(r.variance_lum[obj].mean())}
        row["efficiency"] = 1.0 / (t * row["relvar"])
        row["efficiency_mse"] = 1.0 / (t * row["mse"])
        rows.append(row)
    vol = next(r for r in rows if r["integrator"] == "volpath")
    for r in rows:
        r["eff_vs_volpath"] = r["efficiency"] / vol["efficiency"]
        r["eff_vs_volpath_mse"] = r["efficiency_mse"] / vol["efficiency_mse"]
        r["speed_vs_volpath"] = r["Msamples_per_s"] / vol["Msamples_per_s"]
    return rows


def mean_of_repeats(reps):
    """One row per configuration from the rows of every repeat (lists in the same order): the
    mean of each float, the largest of each integer (capped walks; the others are equal), the
    spread (min, max, standard deviation, every repeat's value) of the ``SPREAD`` ratios."""
    out = []
    for same in zip(*reps):
        row = {}
        for k, v in same[0].items():
            vals = [r[k] for r in same]
            row[k] = float(np.mean(vals)) if isinstance(v, float) else max(vals) if isinstance(v, int) else v
        for k in SPREAD:
            vals = np.array([r[k] for r in same])
            row[f"{k}_min"], row[f"{k}_max"] = float(vals.min()), float(vals.max())
            row[f"{k}_sd"] = float(vals.std(ddof=1)) if len(vals) > 1 else float("nan")
            row[f"{k}_repeats"] = [float(f"{x:.4g}") for x in vals]
        row["repeats"] = len(same)
        out.append(row)
    return out


def efficiency_lines(rows, default):
    """Both aggregations of the default estimators' efficiency against volpath, with their spread."""
    out = []
    for r in rows:
        if r["integrator"] == "furprt" and r["estimator"] == default.get(r["mode"]):
            out.append(f"{r['scene']} {r['mode']} {r['estimator']}: {r['eff_vs_volpath']:.1f}x volpath's efficiency by "
                       f"the per-pixel relative MSE ({r['eff_vs_volpath_min']:.1f}-{r['eff_vs_volpath_max']:.1f} over "
                       f"{r['repeats']} repeats), {r['eff_vs_volpath_mse']:.1f}x by the plain MSE over object pixels "
                       f"({r['eff_vs_volpath_mse_min']:.1f}-{r['eff_vs_volpath_mse_max']:.1f})")
    return out


def footprint_share(name, mode, estimator, res=128, spp=64, seed=3):
    """Share of the per-sample relative variance that the pixel footprint causes (partial
    coverage, hair pattern inside the pixel): 1 - relvar(every sample of a pixel at one fixed
    random sub-pixel position) / relvar(i.i.d. positions, as rendered). The rest is the light
    and vertex estimate, the part an estimator can change. relvar as in ``run_scene``, each
    pixel against its own mean."""
    from furprt.jit import dr, mi
    from furprt.groundtruth.scene import build_mitsuba_scene
    from furprt.imaging import LUMINANCE
    from furprt.model.spec import load_scene
    sc = load_scene(name, {"camera.resolution": [res, res]})
    ms, _ = build_mitsuba_scene(sc, mode, spp, estimator=estimator)
    integ, sensor = ms.integrator().nested, ms.sensors()[0]
    n = res * res * spp
    pix = dr.arange(mi.UInt32, n) // spp
    out = {}
    for fixed in (False, True):
        sampler = mi.load_dict({"type": "independent"})
        sampler.seed(seed, n)
        jx, jy = sampler.next_1d(), sampler.next_1d()
        if fixed:
            per_pixel = mi.load_dict({"type": "independent"})
            per_pixel.seed(seed + 1, res * res)
            jx, jy = dr.gather(mi.Float, per_pixel.next_1d(), pix), dr.gather(mi.Float, per_pixel.next_1d(), pix)
        ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f((mi.Float(pix % res) + jx) / res,
                                                        (mi.Float(pix // res) + jy) / res), mi.Point2f(0.5, 0.5))
        L, _, _ = integ.sample(ms, sampler, ray, None, mi.Bool(True))
        Y = np.asarray(L.x * LUMINANCE[0] + L.y * LUMINANCE[1] + L.z * LUMINANCE[2], np.float64).reshape(-1, spp)
        m, v = Y.mean(1), Y.var(1)
        o = m > 0
        out[fixed] = float(np.mean(v[o] / (m[o] ** 2 + (REL_EPS * m[o].mean()) ** 2)))
    return {"scene": name, "mode": mode, "estimator": estimator, "res": f"{res}x{res}", "spp": spp,
            "relvar_1spp_jittered": out[False], "relvar_1spp_fixed_position": out[True],
            "footprint_share": 1.0 - out[True] / out[False]}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--spp", type=int, default=64)
    ap.add_argument("--res", type=int, default=256)
    ap.add_argument("--passes", type=int, default=8)
    ap.add_argument("--scenes", nargs="+", default=list(SCENES))
    ap.add_argument("--modes", nargs="+", default=list(MODES))
    ap.add_argument("--repeats", type=int, default=3, help="independent repeats of every comparison (at least 3)")
    ap.add_argument("--quick", action="store_true", help="64 x 64, 16 spp, 4 passes")
    args = ap.parse_args()
    if args.quick:
        args.res, args.spp, args.passes = 64, 16, 4
    if args.spp % args.passes:
        ap.error(f"--spp {args.spp} must be a multiple of --passes {args.passes}")
    if args.repeats < 3:
        ap.error(f"--repeats {args.repeats}: at least 3 (the spread of the efficiency needs them)")
    load = os.getloadavg()
    rows = []
    t0 = time.perf_counter()
    for name in args.scenes:
        for mode in args.modes:
            rep = [run_scene(name, mode, args.res, args.spp, args.passes, seed=1 + i) for i in range(args.repeats)]
            rows += mean_of_repeats(rep)
            print(table([r for r in rows if r["scene"] == name and r["mode"] == mode]), flush=True)
    print(table(rows))
    from furprt.groundtruth.scene import DEFAULT_ESTIMATOR
    eff = efficiency_lines(rows, DEFAULT_ESTIMATOR)
    print("\n".join(eff))
    foot = []
    if "bunny-1000" in args.scenes and not args.quick:
        foot = [footprint_share("bunny-1000", "direct", e) for e in ("select-nee", "select-mix")]
        print(table(foot))
    bunny = [r for r in rows if r["scene"] == "bunny-1000" and r["mode"] == "direct" and r["integrator"] == "furprt"]
    ratio = next((r["eff_vs_volpath"] for r in bunny if r["estimator"] == DEFAULT_ESTIMATOR["direct"]), None)
    bounds = []
    for mode in args.modes:
        best = max((r for r in rows if r["scene"] == "bunny-1000" and r["mode"] == mode and r["integrator"] == "furprt"),
                   key=lambda r: r["efficiency"], default=None)
        vol = next((r for r in rows if r["scene"] == "bunny-1000" and r["mode"] == mode
                    and r["integrator"] == "volpath"), None)
        if best and vol:
            bounds.append(f"bunny {mode}: best estimator {best['estimator']} at {best['eff_vs_volpath']:.1f}x volpath's "
                          f"efficiency = {best['speed_vs_volpath']:.1f}x the speed ({best['us_per_sample']:.2f} vs "
                          f"{vol['us_per_sample']:.2f} us per sample; {best['rays_per_sample']:.1f} intersection queries "
                          f"per sample) x {vol['relvar'] / best['relvar']:.2f}x lower relative variance")
    for f in foot:
        bounds.append(f"bunny direct {f['estimator']}: {f['footprint_share']:.0%} of the per-sample variance is the pixel "
                      f"footprint (partial coverage, hair pattern inside the pixel), which no light or vertex estimator "
                      f"removes; the rest is the estimate of the light")
    record("groundtruth", rows, {
        "bounds": bounds,
        "note": "efficiency = 1 / (time x mean relative variance of the pixel mean's luminance over object pixels); "
                "efficiency_mse = 1 / (time x mean variance over object pixels, not normalised); each row the mean of "
                f"{args.repeats} repeats with the spread of both ratios; see the script's docstring for every definition",
        "default_estimator": DEFAULT_ESTIMATOR,
        "efficiency_both_aggregations": eff,
        "repeats": args.repeats,
        "footprint": foot,
        "bunny_direct_efficiency_ratio": ratio,
        "load_average_at_start": [round(x, 2) for x in load],
        "load_average_at_end": [round(x, 2) for x in os.getloadavg()],
        "wall_s": round(time.perf_counter() - t0, 1)})


if __name__ == "__main__":
    main()
