"""``furprt scenes | gt | precompute | render``: scenes, the ground truth and the method."""
from __future__ import annotations

import argparse
import time
from pathlib import Path

from . import common_args, emit, load_scene_args, scene_args

__all__ = ["add_commands"]


def _rgb(text: str):
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected R,G,B numbers, got {text!r}") from None
    if len(v) != 3 or not all(0 <= x <= 1 for x in v):
        raise argparse.ArgumentTypeError(f"expected three reflectances in [0, 1] as R,G,B, got {text!r}")
    return v


def cmd_scenes(args):
    from ..data import data_dir, locate
    from ..errors import InputError
    from ..model.spec import load_scene, scene_names
    data_dir()                          # a FURPRT_DATA that is not a folder is an error, not a 'missing'
    rows = []
    for n in scene_names():
        s = load_scene(n)
        data = {}
        for field, key in s.data_keys().items():
            try:
                path, where = locate(key)
            except InputError as e:     # a FURPRT_DATA file with a wrong hash: shown, not fatal for a listing
                path, where = None, f"invalid ({e})"
            data[field] = {"key": key, "where": where, "path": str(path) if path else None}
        missing = [v["key"] for v in data.values() if v["path"] is None]
        rows.append({"name": n, "description": s.scene.description, "data": data, "data_missing": missing,
                     "ready": not missing})
    lines = []
    for r in rows:
        mark = "" if r["ready"] else f"   [data missing: {', '.join(r['data_missing'])}; `furprt data fetch`]"
        lines.append(f"{r['name']:14s} {r['description']}{mark}")
    emit(args, rows, "\n".join(lines))


def cmd_gt(args):
    from ..groundtruth import render_groundtruth
    from ..groundtruth.render import COVERAGE_INTEGRATORS
    from ..errors import ParameterError
    scene = load_scene_args(args)
    if args.mode:
        scene = scene.with_overrides({"groundtruth.mode": args.mode})
    integrator = args.integrator or scene.groundtruth.integrator
    if args.coverage and integrator not in COVERAGE_INTEGRATORS:
        raise ParameterError(f"--coverage: integrator {integrator!r} has no coverage AOV; integrators with "
                             f"coverage: {', '.join(map(repr, COVERAGE_INTEGRATORS))}")
    gt = render_groundtruth(scene, args.mode, args.spp, args.seed, integrator=integrator, out_dir=args.out or "out",
                            progress=not args.quiet, refresh=args.refresh)
    s = gt.summary()
    lines = [f"ground truth {scene.name} [{s['mode']}, {s['integrator']}], {s['spp']} spp, {s['time']:.2f} s "
             f"({'cached' if gt.cache_hit else 'rendered'}), mean relative noise {s['mean_relative_noise']:.4f}",
             f"  mean:               {s['mean']}", f"  variance:           {s['variance']}",
             f"  variance-luminance: {s['variance_luminance']}"]
    if s["coverage"]:
        lines.append(f"  coverage:           {s['coverage']}")
    emit(args, s, "\n".join(lines))


def cmd_precompute(args):
    from ..method.precompute import precompute
    scene = load_scene_args(args)
    td = precompute(scene, subset=args.subset, poly_order=args.poly_order, bands=args.sh_bands,
                    samples=args.samples, tau=args.tau, seed=args.seed, progress=not args.quiet)
    out = Path(args.output or f"out/{scene.name}.transfer.npz")
    td.save(out)
    m = td.meta
    s = {"transfer": str(out), "bytes": m["bytes"], "uncompressed_bytes": m["uncompressed_bytes"],
         "precompute_time_s": m["precompute_time_s"], "transfer_time_s": m["transfer_time_s"],
         "rays": m["rays"], "subset": m["subset"], "poly_order": m["poly_order"], "sh_bands": m["sh_bands"],
         "samples": m["samples"], "tau": m["tau"], "alpha": m["alpha"], "condition": m.get("condition")}
    emit(args, s, f"transfer of {scene.name}: {m['n_vertices']} vertices x {len(m['subset'])} layers x "
                  f"{m['sh_bands'] ** 2} coefficients, {m['samples']} samples, tau {m['tau']}, "
                  f"{m['precompute_time_s']:.2f} s\n  {m['bytes']} bytes (uncompressed all layers: "
                  f"{m['uncompressed_bytes']}), fit condition number {m.get('condition', float('nan')):.3g}\n  -> {out}")


def cmd_render(args):
    from ..errors import InputError
    from ..io import write_exr
    from ..method.precompute import load_transfer
    from ..method.relight import View
    from ..model.geometry import build_geometry
    from ..model.lighting import Lighting
    from ..model.sh import rotate_coeffs
    from ..provenance import versions
    scene = load_scene_args(args)
    td = load_transfer(args.transfer)
    g = build_geometry(scene)
    if td.meta["n_vertices"] != g.base.n_vertices or td.K != g.K:
        raise InputError(f"{args.transfer}: transfer has {td.meta['n_vertices']} vertices and {td.K} layers, "
                         f"scene {scene.name} has {g.base.n_vertices} and {g.K}")
    t0 = time.perf_counter()
    view = View(scene, g)
    baked = view.bake(td.layers())
    t_view = time.perf_counter() - t0
    light = Lighting.from_scene(scene).sh(td.bands, scene.prt.window)
    if args.rotate:
        light = rotate_coeffs(light, args.rotate)
    cols = {}
    if args.fur_color:
        cols = {k: args.fur_color for k in baked.colours if k != "skin"}
    if args.skin_color:
        cols["skin"] = args.skin_color
    img = baked.relight(light, cols)          # cold
    t1 = time.perf_counter()
    reps = 20
    for _ in range(reps):
        img = baked.relight(light, cols)
    t_frame = (time.perf_counter() - t1) / reps
    out = Path(args.output or f"out/{scene.name}.prt.exr")
    write_exr(out, img, {"scene": scene.name, "scene_hash": scene.hash(), "transfer": str(args.transfer),
                         "transfer_meta": {k: td.meta.get(k) for k in ("scene_hash", "subset", "poly_order", "sh_bands",
                                                                       "samples", "alpha", "tau", "seed")},
                         "rotate_deg": args.rotate, "fur_color": args.fur_color, "skin_color": args.skin_color,
                         "pixel_samples": view.S, "frame_time_s": t_frame, "versions": versions()})
    s = {"image": str(out), "frame_time_s": t_frame, "view_setup_s": t_view, "resolution": [view.W, view.H],
         "pixel_samples": view.S, "crossings": view.n_fur_records}
    emit(args, s, f"relit {scene.name} {view.W}x{view.H}: view setup {t_view:.3f} s, "
                  f"{t_frame * 1e3:.2f} ms per frame\n  -> {out}")


def add_commands(sub):
    a = sub.add_parser("scenes", help="list the built-in scenes and whether their data is present")
    common_args(a, quiet=False)
    a.set_defaults(fn=cmd_scenes)

    a = sub.add_parser("gt", help="render the ground truth (mean, variance, coverage EXR), cached")
    scene_args(a)
    a.add_argument("--mode", choices=("direct", "full"), help="single scattering or all bounces")
    a.add_argument("--integrator", choices=("furprt", "volpath"),
                   help="furprt (default: continues rays along the ray, writes coverage) or volpath (Mitsuba's, "
                        "the independent cross-check); default: the scene's groundtruth.integrator")
    a.add_argument("--coverage", action="store_true",
                   help="require the coverage EXR (an error for an integrator without a coverage AOV)")
    a.add_argument("--spp", type=int, help="samples per pixel (default: the scene's)")
    a.add_argument("--seed", type=int, help="sampler seed (default: the scene's)")
    a.add_argument("--out", metavar="DIR", help="folder for the EXR files (default: out/)")
    a.add_argument("--refresh", action="store_true", help="render again even if cached")
    a.set_defaults(fn=cmd_gt)

    a = sub.add_parser("precompute", help="compute, compress and store the per-layer transfer")
    scene_args(a)
    a.add_argument("--subset", help="layers to compute and fit, 1-based (e.g. 1,4,7,10,13,16) or 'all'")
    a.add_argument("--poly-order", type=int, help="polynomial order of the layer fit; -1 = store uncompressed")
    a.add_argument("--sh-bands", type=int, help="SH bands (coefficients = bands^2)")
    a.add_argument("--samples", type=int, help="directions per vertex and layer")
    a.add_argument("--tau", choices=("traced", "planar"), help="fur attenuation mode")
    a.add_argument("--seed", type=int, help="seed of the direction samples")
    a.add_argument("-o", "--output", metavar="FILE", help="transfer file (default: out/SCENE.transfer.npz)")
    a.set_defaults(fn=cmd_precompute)

    a = sub.add_parser("render", help="relight a stored transfer from the scene camera")
    scene_args(a)
    a.add_argument("--transfer", required=True, metavar="FILE", help="file written by `furprt precompute`")
    a.add_argument("--rotate", type=float, default=0.0, metavar="DEG", help="rotate the lighting about +y (degrees)")
    a.add_argument("--fur-color", type=_rgb, metavar="R,G,B", help="fur albedo (linear RGB)")
    a.add_argument("--skin-color", type=_rgb, metavar="R,G,B", help="skin albedo (linear RGB)")
    a.add_argument("-o", "--output", metavar="FILE", help="EXR image (default: out/SCENE.prt.exr)")
    a.set_defaults(fn=cmd_render)
