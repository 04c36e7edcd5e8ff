"""``furprt scenes | gt | precompute | render``: scenes, the ground truth and the method."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from ..model.params import MODES, TAUS
from .common import common_args, emit, load_scene_args, out_arg, resolution_arg, scene_args, warn_data_dir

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
    """``furprt scenes``: the built-in scenes and whether their data files are present.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``furprt scenes --help``).

    Returns
    -------
    int or None
        The exit status (None: 0); bad input raises a FurprtError (exit 2).
    """
    from ..data import data_dir_problem, locate
    from ..errors import InputError
    from ..model.spec import load_scene, scene_names
    warn_data_dir(data_dir_problem())
    rows = []
    for n in scene_names():
        s = load_scene(n)
        data = {}
        for field, key in s.data_keys().items():
            try:
                path, where = locate(key)
            except InputError as e:     # a bad FURPRT_DATA or a file with a wrong hash: shown, not fatal
                path, where = None, f"invalid ({e})"
            data[field] = {"key": key, "where": where, "path": str(path) if path else None}
        missing = [v["key"] for v in data.values() if v["path"] is None]
        rows.append({"name": n, "description": s.scene.description, "data": data, "data_missing": missing,
                     "ready": not missing})
    lines = []
    for r in rows:
        bad = [v["key"] for v in r["data"].values() if v["where"].startswith("invalid")]
        mark = ("" if r["ready"] else f"   [data unavailable: {', '.join(bad)} (see the warning)]" if bad
                else f"   [data missing: {', '.join(r['data_missing'])}; `furprt data fetch`]")
        lines.append(f"{r['name']:14s} {r['description']}{mark}")
    emit(args, rows, "\n".join(lines))


def cmd_keys(args):
    """``furprt keys``: every scene key with its default, meaning and the commands that read it
    (``--columns``: the result rows' columns instead).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``furprt keys --help``).

    Returns
    -------
    int or None
        The exit status (None: 0); bad input raises a FurprtError (exit 2).
    """
    if args.columns:
        from ..reports.columns import COLUMNS, as_table
        emit(args, [c.as_dict() for c in COLUMNS], as_table("markdown" if args.markdown else "text"))
        return
    from ..model.spec import SCHEMA
    from .scene_keys import readers
    rows = []
    for sec, fields in SCHEMA.items():
        for k, f in fields.items():
            key = f"{sec}.{k}"
            r = readers(key)
            rows.append({"key": key, "default": f.default, "doc": f.doc, "choices": list(f.choices or []) or None,
                         "read_by": [x.replace("render:points", "render (points)")
                                     .replace("precompute:bounces", "precompute (bounces)") for x in r]})
    if args.markdown:
        lines = ["| key | default | read by | meaning |", "|---|---|---|---|"]
        for r in rows:
            d = "" if r["default"] is None else f"`{r['default']}`"
            lines.append(f"| `{r['key']}` | {d} | {', '.join(r['read_by']) or '(none)'} | {r['doc'].replace('|', chr(92) + '|')} |")
        text = "\n".join(lines)
    else:
        text = "\n".join(f"{r['key']:26s} {str(r['default']):22.22s} {', '.join(r['read_by']) or '(none)':48s} {r['doc']}"
                         for r in rows)
    emit(args, rows, text)


def cmd_gt(args):
    """``furprt gt``: render (or fetch from the cache) the ground truth and write its EXR files.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``furprt gt --help``).

    Returns
    -------
    int or None
        The exit status (None: 0); bad input raises a FurprtError (exit 2).
    """
    from ..groundtruth.render import check_coverage
    scene = load_scene_args(args)
    if args.mode:
        scene = scene.with_overrides({"groundtruth.mode": args.mode})
    integrator = args.integrator or scene.groundtruth.integrator
    if args.coverage:
        check_coverage(integrator, "--coverage")
    rot = _object_rotation(args)
    gt = _gt_of(args, scene, integrator, rot)
    s = gt.summary()
    s["object_rotation"] = gt.meta.get("object_rotation")
    est = f" {s['estimator']}" if s["estimator"] else ""
    lines = [f"ground truth {scene.name} [{s['mode']}, {s['integrator']}{est}], {s['spp']} spp, {s['time']:.2f} s "
             f"({'cached' if gt.cache_hit else 'rendered'}), mean relative noise {s['mean_relative_noise']:.4f}",
             f"  mean:               {s['mean']}", f"  variance:           {s['variance']}",
             f"  variance-luminance: {s['variance_luminance']}"]
    if s["coverage"]:
        lines.append(f"  coverage:           {s['coverage']}")
    emit(args, s, "\n".join(lines))


def _gt_of(args, scene, integrator, rot):
    """``furprt gt``'s ground truth: rendered here, or its passes on ``--cluster`` (not with a rotation)."""
    from ..groundtruth import render_groundtruth      # lazy: Mitsuba (seconds; `--help` must not wait)
    from .cluster import cluster_client
    with cluster_client(args) as client:
        if client is None:
            return render_groundtruth(scene, args.mode, args.spp, args.seed, integrator=integrator,
                                      estimator=args.estimator, out_dir=args.out or "out", progress=not args.quiet,
                                      refresh=args.refresh, object_rotation=rot)
        if rot is not None:
            from ..errors import ParameterError
            raise ParameterError(f"--object-rotate {args.object_rotate} with --cluster {args.cluster}: a rotated "
                                 "ground truth renders in this process only (leave out --cluster)")
        from ..reports.cluster import groundtruths_on
        [gt] = groundtruths_on(client, [dict(scene=scene, mode=args.mode, spp=args.spp, seed=args.seed,
                                             integrator=integrator, estimator=args.estimator)],
                               refresh=args.refresh, progress=not args.quiet, out_dir=args.out or "out")
        return gt


def _object_rotation(args):
    """``--object-rotate AX,AY,AZ,DEG`` as (axis, degrees), or None; bad text is a ParameterError (exit 2)."""
    if getattr(args, "object_rotate", None) is None:
        return None
    from ..model.rotation import parse_axis_angle
    return parse_axis_angle(args.object_rotate)


def cmd_precompute(args):
    """``furprt precompute``: compute, compress and store the transfer of a scene.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``furprt precompute --help``).

    Returns
    -------
    int or None
        The exit status (None: 0); bad input raises a FurprtError (exit 2).
    """
    from ..method.precompute import precompute
    scene = load_scene_args(args)
    if args.fit_box is not None:
        if args.bounces:
            from ..errors import ParameterError
            raise ParameterError(f"--fit-box with --bounces {args.bounces}: a transfer fitted over alpha and length "
                                 "is a direct transfer (bounces 0)")
        return _precompute_box(args, scene)
    if args.fit_order is not None or args.fit_nodes is not None:
        from ..errors import ParameterError
        raise ParameterError("--fit-order and --fit-nodes need --fit-box alpha=LO:HI,length=LO:HI")
    td = precompute(scene, subset=args.subset, poly_order=args.poly_order, bands=args.sh_bands,
                    samples=args.samples, tau=args.tau, seed=args.seed, progress=not args.quiet,
                    compress=args.compress, bounces=args.bounces)
    out = Path(args.output or f"out/{scene.name}.transfer.npz")
    td.save(out)
    m = td.meta
    s = {"transfer": str(out), "bytes": m["bytes"], "uncompressed_bytes": m["uncompressed_bytes"],
         "precompute_time_s": m["precompute_time_s"], "transfer_time_s": m["transfer_time_s"],
         "rays": m["rays"], "subset": m["subset"], "poly_order": m["poly_order"], "sh_bands": m["sh_bands"],
         "samples": m["samples"], "tau": m["tau"], "alpha": m["alpha"], "condition": m.get("condition"),
         "mesh_note": m.get("mesh_note"), "compress": m.get("compress"), "codec": m.get("codec"),
         "bounces": m.get("bounces", 0), "direct_time_s": m.get("direct_time_s")}
    emit(args, s, f"transfer of {scene.name}: {m['n_vertices']} vertices x {len(m['subset'])} layers x "
                  f"{m['sh_bands'] ** 2} coefficients, {m['samples']} samples, tau {m['tau']}, "
                  f"{m['precompute_time_s']:.2f} s\n  {m['bytes']} bytes (uncompressed all layers: "
                  f"{m['uncompressed_bytes']}), fit condition number {m.get('condition', float('nan')):.3g}\n  -> {out}"
                  + (f"\n  compress {m['compress']}: round trip RMS {m['codec']['error_rms']:.3g} at the computed "
                     f"layers (signal RMS {m['codec']['signal_rms']:.3g}), encode {m['codec']['encode_s']:.3f} s"
                     if m.get("compress") else "")
                  + (f"\n  mesh: {m['mesh_note']}" if m.get("mesh_note") else "")
                  + (f"\n  interreflected: {m['bounces']} bounce passes (RGB transfer; direct part "
                     + (f"{m['direct_time_s']:.2f} s)" if m.get("direct_time_s") is not None else
                        "from the bounce pass's own march)") if m.get("bounces") else ""))


def _precompute_box(args, scene):
    """``precompute --fit-box``: the transfer at the box's nodes, fitted over (alpha, length)."""
    from ..method.paramfit import precompute_box
    bt = precompute_box(scene, args.fit_box, order=2 if args.fit_order is None else args.fit_order,
                        nodes=3 if args.fit_nodes is None else args.fit_nodes, progress=not args.quiet,
                        subset=args.subset, poly_order=args.poly_order, bands=args.sh_bands, samples=args.samples,
                        tau=args.tau, seed=args.seed, compress=args.compress)
    out = Path(args.output or f"out/{scene.name}.transfer.npz")
    bt.save(out)
    m, fb = bt.meta, bt.meta["fit_box"]
    s = {"transfer": str(out), "bytes": bt.nbytes, "precompute_time_s": m["precompute_time_s"], "rays": m["rays"],
         "subset": m["subset"], "poly_order": m["poly_order"], "sh_bands": m["sh_bands"], "samples": m["samples"],
         "tau": m["tau"], "fit_box": fb, "condition": m.get("condition")}
    rng = ", ".join(f"{k} {lo:g}..{hi:g}" for k, (lo, hi) in fb["ranges"].items())
    emit(args, s, f"transfer of {scene.name} fitted over {rng}: {fb['nodes']}x{fb['nodes']} nodes, order "
                  f"{fb['order']}, condition number {fb['condition']:.3g}, residual at the nodes "
                  f"{fb['relative_residual']:.3g} (relative RMS), {m['precompute_time_s']:.2f} s\n"
                  f"  {bt.nbytes} bytes, tau {m['tau']}, layer fit order {m['poly_order']}\n  -> {out}")


def _point_overrides(args, scene):
    """``render --alpha A --length L``: the scene with that ``fur.alpha`` / ``fur.length``."""
    ov = {k: v for k, v in (("fur.alpha", getattr(args, "alpha", None)), ("fur.length", getattr(args, "length", None)))
          if v is not None}
    return scene.with_overrides(ov) if ov else scene


def cmd_render(args):
    """``furprt render``: relight a stored transfer (or a per-point transfer) from the scene camera.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``furprt render --help``).

    Returns
    -------
    int or None
        The exit status (None: 0); bad input raises a FurprtError (exit 2).
    """
    from ..method.estimate import ViewSet
    from ..model.geometry import build_geometry
    scene = _point_overrides(args, load_scene_args(args))     # the view is built at this length
    rot = _object_rotation(args)      # the view from the camera moved by R^-1, the lighting turned by R^-1
    p = scene.prt
    mode = args.transfer_at or p.transfer_at
    _check_render_request(args, p, mode)
    g = build_geometry(scene)
    td, check, stale = _render_transfer(args, scene, g, mode)
    src, bands, samples, tau, seed = _render_parameters(args, p, mode, td)
    views = ViewSet(scene, g, groups=args.groups, pixel_samples=p.pixel_samples, object_rotation=rot)
    view = views.views[0]
    t_march = views.march_s
    if mode == "points":
        baked = views.bake(transfer_at="points", bands=bands, samples=samples, tau=tau, seed=seed,
                           alpha=scene.fur.alpha)
    else:
        baked = views.bake(td.layers(), alpha=scene.fur.alpha)
    t_view = t_march + baked.bake_s
    img, var, var_lum, t_frame = _relight(args, scene, baked, bands)
    out = Path(args.output or f"out/{scene.name}.prt.exr")
    used = {"transfer_at": mode, "sh_bands": bands, "samples": samples, "tau": tau, "seed": seed,
            "window": p.window, "pixel_samples": view.S, "groups": views.groups, "parameters_from": src,
            "alpha": scene.fur.alpha}
    meta = _render_meta(args, scene, td, used=used, check=check, stale=stale, t_frame=t_frame, views=views, rot=rot)
    files = _write_render(out, meta, views, img, var, var_lum)
    from ..method.precompute import SETTINGS_KEYS
    settings = {k: td.meta.get(k) for k in SETTINGS_KEYS} if td is not None else None
    s = {**files, "frame_time_s": t_frame, "view_march_s": t_march, "view_setup_s": t_view,
         "resolution": [view.W, view.H], "crossings": view.n_fur_records, **used,
         "transfer_settings": settings, "transfer_check": check, "stale": stale,
         "object_rotation": _rotation_meta(rot), "fit_box_at": td.meta.get("fit_box_at") if td is not None else None}
    lines = [f"relit {scene.name} {view.W}x{view.H} ({mode} transfer, {bands} bands, {samples} samples, "
             f"tau {tau}): view setup {t_view:.3f} s, {t_frame * 1e3:.2f} ms per frame"]
    if settings is not None:
        lines.append(f"  transfer {args.transfer} ({check}"
                     + (f": {', '.join(stale)} differ" if stale else "") + "): "
                     + ", ".join(f"{k} {settings[k]}" for k in SETTINGS_KEYS)
                     + (f"; fitted over a box, evaluated at fur.alpha {scene.fur.alpha:g}, fur.length "
                        f"{scene.fur.length:g} (no recompute)" if td.meta.get("fit_box_at") else ""))
    emit(args, s, "\n".join(lines + [f"  -> {out}"]))


def _check_render_request(args, p, mode):
    """Refuse what ``render`` cannot do before any work: bounces with the per-point transfer, ``--groups`` < 1."""
    from ..errors import ParameterError
    if mode == "points" and p.bounces:
        raise ParameterError(f"prt.bounces = {p.bounces} with --transfer-at points: the per-point transfer of `render` "
                             "is the direct one; precompute the interreflected transfer (`furprt precompute --bounces "
                             "N`) and render it with --transfer, or study it (`furprt study --transfer-at points "
                             "--bounces N`)")
    if args.groups < 1:
        raise ParameterError(f"--groups {args.groups}: expected >= 1")


def _render_transfer(args, scene, g, mode):
    """``(transfer or None, check, stale keys)`` of ``render``: the ``--transfer FILE``, checked
    against the scene (``check``: 'current', 'stale', 'unchecked' or None without a file)."""
    from ..errors import InputError, ParameterError
    from ..method.precompute import check_current
    td = None
    stale, check = {}, None
    if args.allow_stale and not args.transfer:
        raise ParameterError("--allow-stale applies to a --transfer FILE; none was given")
    if args.transfer and mode == "points":
        raise ParameterError("--transfer FILE is not used with --transfer-at points (the transfer is computed at "
                             "every shading point from the scene's prt.sh_bands, prt.samples, prt.tau, prt.seed)")
    if args.transfer:
        from ..method.paramfit import is_box, load_any
        td = load_any(args.transfer)
        if is_box(td):                    # fitted over (alpha, length): evaluated at the scene's, no recompute
            td = td.at(scene.fur.alpha, scene.fur.length, source=args.transfer)
        # the scene keys the transfer was made from (mesh, fur, alpha) against this scene's
        diff = check_current(td.meta, scene, source=args.transfer, allow_stale=args.allow_stale)
        check = "unchecked" if diff is None else "stale" if diff else "current"
        stale = diff or {}
        if check == "stale":
            print(f"furprt: warning: {args.transfer}: stale transfer used (--allow-stale): "
                  + "; ".join(f"{k} = {a!r} in the transfer, {b!r} in the scene" for k, (a, b) in stale.items()),
                  file=sys.stderr)
        elif check == "unchecked":
            print(f"furprt: warning: {args.transfer}: the transfer records no scene keys; used unchecked "
                  "(--allow-stale)", file=sys.stderr)
        if td.meta["n_vertices"] != g.base.n_vertices or td.K != g.K:
            raise InputError(f"{args.transfer}: transfer has {td.meta['n_vertices']} vertices and {td.K} layers, "
                             f"scene {scene.name} has {g.base.n_vertices} and {g.K}")
    elif mode == "vertices":
        raise ParameterError("render with vertex transfer needs --transfer FILE (from `furprt precompute`); "
                             "--transfer-at points computes the transfer per shading point instead")
    return td, check, stale


def _render_parameters(args, p, mode, td):
    """``(source, bands, samples, tau, seed)`` of the transfer ``render`` relights."""
    if mode == "points":
        # the approximation-off reference: transfer at every shading point (all layers, no polynomial),
        # with the scene's (or the flags') bands, samples, tau and seed; a transfer file is not needed
        return "scene", args.sh_bands or p.sh_bands, args.samples or p.samples, args.tau or p.tau, p.seed
    if args.sh_bands or args.samples or args.tau:
        from ..errors import ParameterError
        raise ParameterError("--sh-bands, --samples and --tau choose the per-point transfer of "
                             "--transfer-at points; with vertex transfer the transfer file decides them")
    return "transfer file", td.bands, int(td.meta["samples"]), td.meta["tau"], int(td.meta["seed"])


def _relight(args, scene, baked, bands):
    """``(image, variance, luminance variance, frame time)`` of the baked views under the scene's
    lighting (rotated by ``--rotate``) with the ``--fur-color`` / ``--skin-color`` albedos."""
    from ..model.lighting import Lighting
    from ..model.sh import rotate_coeffs
    light = Lighting.from_scene(scene).sh(bands, scene.prt.window)
    if args.rotate:
        light = rotate_coeffs(light, args.rotate)
    cols = {}
    if args.fur_color:
        cols = {k: args.fur_color for k in baked.bakes[0].colours if k != "skin"}
    if args.skin_color:
        cols["skin"] = args.skin_color
    img, var, var_lum = baked.relight_stats(light, cols)
    return img, var, var_lum, baked.frame_time(light, cols, reps=20)


def _render_meta(args, scene, td, *, used, check, stale, t_frame, views, rot=None) -> dict:
    """The EXR metadata of ``render``'s image: the scene, the transfer, the settings used."""
    from ..provenance import versions
    view = views.views[0]
    return {"scene": scene.name, "scene_hash": scene.hash(), "transfer": str(args.transfer or ""),
            "transfer_meta": ({k: td.meta.get(k) for k in ("scene_hash", "subset", "poly_order", "sh_bands",
                                                           "samples", "alpha", "tau", "seed", "fit_box_at")}
                              if td is not None else None),
            "used": used, "transfer_check": check, "stale": stale,
            "rotate_deg": args.rotate, "object_rotation": _rotation_meta(rot), "fur_color": args.fur_color, "skin_color": args.skin_color,
            "frame_time_s": t_frame, "versions": versions(),
            "quantity": f"relit image: mean of {views.groups} view groups of {view.S} sub-pixel samples"}


def _write_render(out: Path, meta: dict, views, img, var, var_lum) -> dict:
    """Write the image, its coverage and (with view groups) its variance EXRs beside it; their paths."""
    from ..io import write_exr
    write_exr(out, img, meta)
    files = {"image": str(out)}
    stem = out.with_suffix("")
    files["coverage"] = str(write_exr(stem.with_name(stem.name + ".coverage.exr"), views.coverage.astype(np.float32),
                                      dict(meta, quantity="fraction of the sub-pixel rays that hit skin or fur")))
    if var is not None:
        files["variance"] = str(write_exr(stem.with_name(stem.name + ".variance.exr"), var,
                                          dict(meta, quantity="variance of the pixel mean (from the view groups)")))
        files["variance_luminance"] = str(write_exr(stem.with_name(stem.name + ".variance-luminance.exr"),
                                                    var_lum.astype(np.float32),
                                                    dict(meta, quantity="variance of the pixel mean's luminance")))
    return files


def _rotation_meta(rot):
    """The metadata record of ``--object-rotate`` (None without one)."""
    from ..model.rotation import rotation_record
    return rotation_record(*rot) if rot is not None else None


_OBJECT_ROTATE_HELP = ("rotate the object rigidly by DEG degrees (right-handed) about the axis AX,AY,AZ "
                       "(any non-zero length), e.g. 1,1,0,30")


def add_commands(sub):
    """Add ``scenes``, ``keys``, ``gt``, ``precompute`` and ``render`` to the subparsers ``sub``.

    Parameters
    ----------
    sub : the subparsers of ``furprt``'s parser.
    """
    _add_listings(sub)
    _add_gt(sub)
    _add_precompute(sub)
    _add_render(sub)


def _add_listings(sub):
    a = sub.add_parser("scenes", help="list the built-in scenes and whether their data is present")
    common_args(a, quiet=False)
    a.set_defaults(fn=cmd_scenes)

    a = sub.add_parser("keys", help="every scene key: default, meaning, and which commands read it")
    a.add_argument("--markdown", action="store_true", help="a Markdown table")
    a.add_argument("--columns", action="store_true",
                   help="every column of a study's result rows instead: meaning, unit, pixels and reference")
    common_args(a, quiet=False)
    a.set_defaults(fn=cmd_keys)


def _add_gt(sub):
    a = sub.add_parser("gt", help="render the ground truth (mean, variance, coverage EXR), cached")
    scene_args(a)
    a.add_argument("--mode", choices=MODES, help="single scattering or all bounces")
    a.add_argument("--integrator", choices=("furprt", "volpath"),
                   help="furprt (default: continues rays along the ray, writes coverage) or volpath (Mitsuba's, "
                        "the independent cross-check); default: the scene's groundtruth.integrator")
    a.add_argument("--estimator", choices=("auto", "select-mix", "select-nee", "all", "analog"),
                   help="the furprt integrator's estimator ('auto': select-nee in direct, select-mix in full mode); "
                        "default: the scene's groundtruth.estimator")
    a.add_argument("--coverage", action="store_true",
                   help="require the coverage EXR (an error for an integrator without a coverage AOV)")
    a.add_argument("--spp", type=int, help="samples per pixel (default: the scene's)")
    a.add_argument("--seed", type=int, help="sampler seed (default: the scene's)")
    resolution_arg(a, dest="scene_resolution")
    out_arg(a, metavar="DIR", help="folder for the EXR files (default: out/)", folder=True, dest="out")
    a.add_argument("--refresh", action="store_true", help="render again even if cached")
    a.add_argument("--object-rotate", metavar="AX,AY,AZ,DEG", help=_OBJECT_ROTATE_HELP + " (the mesh itself)")
    from .cluster import cluster_args
    cluster_args(a, "the passes (one task each, merged exactly on this machine)")
    a.set_defaults(fn=cmd_gt)


def _add_precompute(sub):
    a = sub.add_parser("precompute", help="compute, compress and store the per-layer transfer")
    scene_args(a)
    a.add_argument("--subset", help="layers to compute and fit, 1-based (e.g. 1,4,7,10,13,16) or 'all'")
    a.add_argument("--poly-order", type=int, help="polynomial order of the layer fit; -1 = store uncompressed")
    a.add_argument("--compress", metavar="SPEC",
                   help="store a compression of the computed layers instead of the polynomial: poly:P, "
                        "pca-layers:R, cpca:CxR (clusters x rank), optionally +f16 or +u8 (e.g. poly:3+f16); "
                        "f16 or u8 alone quantize the uncompressed layers (see furprt.method.codecs)")
    a.add_argument("--sh-bands", type=int, help="SH bands (coefficients = bands^2)")
    a.add_argument("--samples", type=int, help="directions per vertex and layer")
    a.add_argument("--tau", choices=TAUS, help="fur attenuation mode")
    a.add_argument("--seed", type=int, help="seed of the direction samples")
    a.add_argument("--fit-box", metavar="alpha=LO:HI,length=LO:HI",
                   help="store the transfer as a fit over this box of fur.alpha and fur.length, from "
                        "NODES x NODES precomputed points, so that `render --alpha A --length L` relights any point "
                        "inside without recompute")
    a.add_argument("--fit-order", type=int, help="with --fit-box: Legendre order per parameter (default 2)")
    a.add_argument("--fit-nodes", type=int, help="with --fit-box: Chebyshev-Lobatto nodes per parameter "
                                                 "(>= order + 1; default 3)")
    a.add_argument("--bounces", type=int, metavar="N",
                   help="bounce passes of the interreflected transfer (light scattered by other fur crossings "
                        "and the skin; RGB transfer); default the scene's prt.bounces (0)")
    out_arg(a, metavar="FILE", help="transfer file (default: out/SCENE.transfer.npz)", folder=False)
    a.set_defaults(fn=cmd_precompute)


def _add_render(sub):
    a = sub.add_parser("render", help="relight a stored transfer (or per-point transfer) from the scene camera")
    scene_args(a)
    a.add_argument("--transfer", metavar="FILE", help="file written by `furprt precompute` (vertex transfer; "
                                                     "not used with --transfer-at points)")
    a.add_argument("--allow-stale", action="store_true",
                   help="use a --transfer FILE made for other scene values (mesh, fur, alpha) than this scene's, "
                        "or one that records none; a warning names the keys (default: refuse, exit 2)")
    a.add_argument("--transfer-at", choices=("vertices", "points"),
                   help="'vertices' (the method, needs --transfer) or 'points' (transfer per shading point, the "
                        "approximation-off reference) (default: the scene's prt.transfer_at)")
    a.add_argument("--sh-bands", type=int, help="points mode: SH bands (default: the scene's prt.sh_bands)")
    a.add_argument("--samples", type=int, help="points mode: directions per point (default: the scene's prt.samples)")
    a.add_argument("--tau", choices=TAUS, help="points mode: tau (default: the scene's prt.tau)")
    a.add_argument("--alpha", type=float, help="fur.alpha of the render (a --fit-box transfer: any value in its "
                                               "range, without recompute)")
    a.add_argument("--length", type=float, help="fur.length of the render (a --fit-box transfer: any value in its "
                                                "range; the view is built from the shells at this length)")
    a.add_argument("--groups", type=int, default=1,
                   help="independent view groups (>= 2 also writes the image's variance EXRs) (default: 1)")
    a.add_argument("--rotate", type=float, default=0.0, metavar="DEG", help="rotate the lighting about +y (degrees)")
    a.add_argument("--fur-color", type=_rgb, metavar="R,G,B", help="fur albedo (linear RGB)")
    a.add_argument("--skin-color", type=_rgb, metavar="R,G,B", help="skin albedo (linear RGB)")
    a.add_argument("--object-rotate", metavar="AX,AY,AZ,DEG", help=_OBJECT_ROTATE_HELP + "; no recompute: the "
                   "stored object-space transfer is relit under the lighting rotated by the inverse in SH, from "
                   "the camera moved by the inverse")
    resolution_arg(a, dest="scene_resolution")
    out_arg(a, metavar="FILE", help="EXR image, with its coverage (and variance) EXRs beside it "
            "(default: out/SCENE.prt.exr)", folder=False)
    a.set_defaults(fn=cmd_render)
