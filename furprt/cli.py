"""``furprt`` command line: ground truth, precompute, render (the library raises; only this exits).

Every command takes a SCENE (a name in ``scenes/`` or a TOML path), ``--set SECTION.KEY=VALUE``
overrides (repeatable), and ``--json`` for a machine-readable summary on stdout.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

__all__ = ["main"]


def _rgb(text: str):
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected R,G,B numbers, got {text!r}") from None
    if len(v) != 3 or not all(0 <= x <= 1 for x in v):
        raise argparse.ArgumentTypeError(f"expected three reflectances in [0, 1] as R,G,B, got {text!r}")
    return v


def _scene_args(p: argparse.ArgumentParser):
    p.add_argument("scene", help="scene name (see `furprt scenes`) or path to a TOML file")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="SECTION.KEY=VALUE",
                   help="override a scene value (repeatable), e.g. --set fur.alpha=20")
    p.add_argument("--envmap", metavar="PATH", help="shortcut for --set lighting.kind=envmap --set lighting.path=PATH")
    p.add_argument("--mesh", metavar="PATH", help="shortcut for --set mesh.kind=file --set mesh.path=PATH")
    p.add_argument("--json", action="store_true", help="print a JSON summary on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bars")


def _load(args):
    from .spec import load_scene, parse_override
    ov = dict(parse_override(o) for o in args.overrides)
    if args.envmap:
        ov["lighting.kind"] = "envmap"; ov["lighting.path"] = args.envmap
    if args.mesh:
        ov["mesh.kind"] = "file"; ov["mesh.path"] = args.mesh
    return load_scene(args.scene, ov)


def _emit(args, summary: dict, human: str):
    if args.json:
        print(json.dumps(summary, indent=2, sort_keys=True, default=str))
    else:
        print(human)


def cmd_scenes(args):
    from .spec import load_scene, scene_names
    rows = []
    for n in scene_names():
        s = load_scene(n)
        rows.append({"name": n, "description": s.scene.description})
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        for r in rows:
            print(f"{r['name']:14s} {r['description']}")


def cmd_gt(args):
    from groundtruth import render_groundtruth
    scene = _load(args)
    if args.mode:
        scene = scene.with_overrides({"groundtruth.mode": args.mode})
    gt = render_groundtruth(scene, args.mode, args.spp, args.seed, out_dir=args.out or "out",
                            progress=not args.quiet, refresh=args.refresh)
    s = gt.summary()
    _emit(args, s, f"ground truth {scene.name} [{s['mode']}], {s['spp']} spp, {s['time']:.2f} s "
                   f"({'cached' if gt.cache_hit else 'rendered'}), mean relative noise {s['mean_relative_noise']:.4f}\n"
                   f"  mean:     {s['mean']}\n  variance: {s['variance']}")


def cmd_precompute(args):
    from .precompute import precompute
    scene = _load(args)
    td = precompute(scene, subset=args.subset, poly_order=args.poly_order, bands=args.sh_bands,
                    samples=args.samples, tau=args.tau, seed=args.seed, progress=not args.quiet)
    out = Path(args.output or f"out/{scene.name}.transfer.npz")
    td.save(out)
    m = td.meta
    s = {"transfer": str(out), "bytes": m["bytes"], "uncompressed_bytes": m["uncompressed_bytes"],
         "precompute_time_s": m["precompute_time_s"], "transfer_time_s": m["transfer_time_s"],
         "rays": m["rays"], "subset": m["subset"], "poly_order": m["poly_order"], "sh_bands": m["sh_bands"],
         "samples": m["samples"], "tau": m["tau"], "alpha": m["alpha"], "condition": m.get("condition")}
    _emit(args, s, f"transfer of {scene.name}: {m['n_vertices']} vertices x {len(m['subset'])} layers x "
                   f"{m['sh_bands'] ** 2} coefficients, {m['samples']} samples, tau {m['tau']}, "
                   f"{m['precompute_time_s']:.2f} s\n  {m['bytes']} bytes (uncompressed all layers: "
                   f"{m['uncompressed_bytes']}), fit condition number {m.get('condition', float('nan')):.3g}\n  -> {out}")


def cmd_render(args):
    from .geometry import build_geometry
    from .io import write_exr
    from .lighting import Lighting
    from .precompute import load_transfer
    from .render import View
    from .sh import rotate_coeffs
    scene = _load(args)
    td = load_transfer(args.transfer)
    g = build_geometry(scene)
    if td.meta["n_vertices"] != g.base.n_vertices or td.K != g.K:
        from .errors import InputError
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
    from .provenance import versions
    write_exr(out, img, {"scene": scene.name, "scene_hash": scene.hash(), "transfer": str(args.transfer),
                         "transfer_meta": {k: td.meta.get(k) for k in ("scene_hash", "subset", "poly_order", "sh_bands",
                                                                       "samples", "alpha", "tau", "seed")},
                         "rotate_deg": args.rotate, "fur_color": args.fur_color, "skin_color": args.skin_color,
                         "pixel_samples": view.S, "frame_time_s": t_frame, "versions": versions()})
    s = {"image": str(out), "frame_time_s": t_frame, "view_setup_s": t_view, "resolution": [view.W, view.H],
         "pixel_samples": view.S, "crossings": view.n_fur_records}
    _emit(args, s, f"relit {scene.name} {view.W}x{view.H}: view setup {t_view:.3f} s, "
                   f"{t_frame * 1e3:.2f} ms per frame\n  -> {out}")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="furprt", description="Validation harness for real-time fur rendering: "
                                "shells + PRT (Dr.Jit) against Mitsuba 3 path-traced ground truth.")
    sub = p.add_subparsers(dest="command", required=True)
    a = sub.add_parser("scenes", help="list the built-in scenes"); a.add_argument("--json", action="store_true")
    a.set_defaults(fn=cmd_scenes)
    a = sub.add_parser("gt", help="render the ground truth (mean and variance EXR), cached")
    _scene_args(a)
    a.add_argument("--mode", choices=("direct", "full"), help="single scattering or all bounces")
    a.add_argument("--spp", type=int, help="samples per pixel (default: the scene's)")
    a.add_argument("--seed", type=int, help="sampler seed (default: the scene's)")
    a.add_argument("--out", metavar="DIR", help="folder for the EXR files (default: out/)")
    a.add_argument("--refresh", action="store_true", help="render again even if cached")
    a.set_defaults(fn=cmd_gt)
    a = sub.add_parser("precompute", help="compute, compress and store the per-layer transfer")
    _scene_args(a)
    a.add_argument("--subset", help="layers to compute and fit, 1-based (e.g. 1,4,7,10,13,16) or 'all'")
    a.add_argument("--poly-order", type=int, help="polynomial order of the layer fit; -1 = store uncompressed")
    a.add_argument("--sh-bands", type=int, help="SH bands (coefficients = bands^2)")
    a.add_argument("--samples", type=int, help="directions per vertex and layer")
    a.add_argument("--tau", choices=("traced", "planar"), help="fur attenuation mode")
    a.add_argument("--seed", type=int, help="seed of the direction samples")
    a.add_argument("-o", "--output", metavar="FILE", help="transfer file (default: out/SCENE.transfer.npz)")
    a.set_defaults(fn=cmd_precompute)
    a = sub.add_parser("render", help="relight a stored transfer from the scene camera")
    _scene_args(a)
    a.add_argument("--transfer", required=True, metavar="FILE", help="file written by `furprt precompute`")
    a.add_argument("--rotate", type=float, default=0.0, metavar="DEG", help="rotate the lighting about +y (degrees)")
    a.add_argument("--fur-color", type=_rgb, metavar="R,G,B", help="fur albedo (linear RGB)")
    a.add_argument("--skin-color", type=_rgb, metavar="R,G,B", help="skin albedo (linear RGB)")
    a.add_argument("-o", "--output", metavar="FILE", help="EXR image (default: out/SCENE.prt.exr)")
    a.set_defaults(fn=cmd_render)
    try:
        from reports.cli import add_commands
        add_commands(sub, _scene_args, _load, _emit)
    except ImportError:
        pass
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from .errors import FurprtError
    try:
        from ._llvm import LLVMNotFoundError
        args.fn(args)
        return 0
    except FurprtError as e:
        print(f"furprt: error: {e}", file=sys.stderr)
        return 2
    except LLVMNotFoundError as e:
        print(f"furprt: error: {e}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        print("furprt: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
