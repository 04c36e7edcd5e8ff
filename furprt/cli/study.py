"""``furprt study | tune | report | demo``: error studies, tuning, reports and the main job."""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from . import common_args, emit, load_scene_args, overrides_of, scene_args

__all__ = ["add_commands"]


def cmd_study(args):
    from furprt.reports.stability import run_stability
    from furprt.reports.study import Study, run_study
    if args.jobs:
        from furprt.jit import dr
        dr.set_thread_count(args.jobs)
    ov = overrides_of(args)
    out = Path(args.output or f"out/study-{'-'.join(Path(s).stem for s in args.scene)}")
    res = [int(x) for x in args.resolution.split("x")] if args.resolution else None
    if args.stability:
        summary = run_stability(args.scene[0], out / "stability", gt_spp=args.gt_spp, resolution=res,
                                overrides=ov, progress=not args.quiet)
        n_fail = sum(1 for c in summary["cases"].values() for r in c["rows"] if r["failures"])
        s = {"stability": str(out / "stability" / "stability.json"), "cases": len(summary["cases"]),
             "failing_configurations": n_fail}
        emit(args, s, f"stability study of {args.scene[0]}: {len(summary['cases'])} cases, {n_fail} failing "
                       f"configurations\n  -> {s['stability']}")
        return
    st = Study(args.scene, out=out, subsets=args.subsets, poly_orders=args.poly_orders, sh_bands=args.sh_bands,
               samples=args.samples, alphas=args.alpha, taus=args.tau, gt_spp=args.gt_spp, resolution=res,
               overrides=ov, progress=not args.quiet)
    info = run_study(st, speed=not args.no_speed, budget=not args.no_budget, progress=not args.quiet,
                          pt_max_spp=args.pt_max_spp)
    s = {"results": str(out / "results.csv"), "results_json": str(out / "results.json"), "folder": str(out), **info}
    emit(args, s, f"study: {info['ok']} of {info['rows']} configurations measured\n  -> {s['results']}")


def cmd_tune(args):
    from furprt.errors import ParameterError
    from furprt.reports.metrics import METRICS
    from furprt.reports.study import Study
    bounds = []
    for b in args.max or []:
        bounds.append(("max",) + _bound(b))
    for b in args.min or []:
        bounds.append(("min",) + _bound(b))
    if not bounds:
        raise ParameterError("give at least one bound: --max METRIC=VALUE or --min METRIC=VALUE")
    for kind, m, v in bounds:
        name = m.split("_", 1)[1] if m.startswith(("direct_", "full_")) else m
        if name not in METRICS:
            raise ParameterError(f"unknown metric {m!r}; valid metrics: {', '.join(METRICS)} (optionally prefixed direct_ or full_)")
    scene = load_scene_args(args)
    out = Path(args.output or f"out/tune-{scene.name}")
    res = [int(x) for x in args.resolution.split("x")] if args.resolution else None
    st = Study([args.scene], out=out, subsets=args.subsets, poly_orders=args.poly_orders, sh_bands=args.sh_bands,
               samples=args.samples, taus=args.tau, gt_spp=args.gt_spp, resolution=res,
               overrides=overrides_of(args),
               progress=not args.quiet, modes=("direct", "full"))
    rows = [r for r in st.run() if r.get("status") == "ok"]
    cost_key = {"bytes": "bytes", "precompute": "precompute_s", "relight": "relight_ms"}[args.cost]

    def col(m):
        return m if m.startswith(("direct_", "full_")) else f"direct_{m}"

    def meets(r):
        for kind, m, v in bounds:
            x = r[col(m)]
            if (kind == "max" and not x <= v) or (kind == "min" and not x >= v):
                return False
        return True
    good = sorted([r for r in rows if meets(r)], key=lambda r: (r[cost_key], r["bytes"]))
    bdesc = ", ".join(f"{col(m)} {'<=' if k == 'max' else '>='} {v}" for k, m, v in bounds)
    if not good:
        best = {col(m): min(r[col(m)] for r in rows) if k == "max" else max(r[col(m)] for r in rows) for k, m, v in bounds}
        s = {"found": False, "bounds": bdesc, "searched": len(rows), "best_values": best}
        emit(args, s, f"no configuration of the {len(rows)} searched meets {bdesc}; best values reached: {best}")
        return 1
    r = good[0]
    keys = ["subset", "poly_order", "sh_bands", "samples", "tau", "alpha", "bytes", "precompute_s", "relight_ms"]
    ev = {col(m): r[col(m)] for _, m, _ in bounds}
    ev.update({col(m) + "_floor": r.get(col(m) + "_floor") for _, m, _ in bounds})
    s = {"found": True, "bounds": bdesc, "cost": args.cost, "searched": len(rows), "meeting": len(good),
         "configuration": {k: r[k] for k in keys}, "evidence": ev, "results": str(out / "results.csv")}
    emit(args, s, f"cheapest by {args.cost} of {len(good)}/{len(rows)} configurations meeting {bdesc}:\n  " +
          ", ".join(f"{k}={r[k]}" for k in keys) + "\n  measured: " + ", ".join(f"{k}={v:.4g}" for k, v in ev.items() if v is not None))


def _bound(text):
    from furprt.errors import ParameterError
    if "=" not in text:
        raise ParameterError(f"bound {text!r}: expected METRIC=VALUE")
    m, v = text.split("=", 1)
    try:
        return m.strip(), float(v)
    except ValueError:
        raise ParameterError(f"bound {text!r}: {v!r} is not a number") from None


def cmd_report(args):
    from furprt.reports.html import write_report
    out = Path(args.output or Path(args.results) / "report")
    p = write_report(args.results, out, stability=args.stability)
    emit(args, {"report": str(p)}, f"report written: {p}\n  open file://{p.resolve()}")


def cmd_demo(args):
    """The main job: a default study of the built-in scene, its stability study, and the report."""
    from furprt.reports.html import write_report
    from furprt.reports.stability import run_stability
    from furprt.reports.study import Study, run_study
    t0 = time.perf_counter()
    out = Path(args.output or "out/demo")
    scene = args.scene
    st = Study([scene], out=out, subsets="1,4,7,10,13,16;1,6,11,16;1,16;all", poly_orders="0-5", sh_bands="2,4,6",
               samples="64,256", gt_spp=args.gt_spp, resolution=[args.res, args.res], progress=not args.quiet)
    run_study(st, progress=not args.quiet)
    run_stability(scene, out / "stability", gt_spp=min(args.gt_spp, 128), resolution=[max(24, args.res // 2)] * 2,
                  progress=not args.quiet)
    p = write_report(out, out / "report")
    dt = time.perf_counter() - t0
    emit(args, {"report": str(p), "time_s": dt, "results": str(out / "results.csv")},
          f"demo finished in {dt:.0f} s\n  report: {p}\n  open file://{p.resolve()}")


def add_commands(sub):
    a = sub.add_parser("study", help="sweep configurations, measure every metric against both ground truths")
    scene_args(a, many=True)
    a.add_argument("--subsets", default="1,4,7,10,13,16;all", help="';'-separated layer subsets (1-based) or 'all'")
    a.add_argument("--poly-orders", default="0-6", help="e.g. 0-6 or 1,3,5 (-1 = uncompressed)")
    a.add_argument("--sh-bands", help="e.g. 2-6 (default: the scene's)")
    a.add_argument("--samples", help="e.g. 50,200,800 (default: the scene's)")
    a.add_argument("--alpha", help="e.g. 0,10,40 (default: the scene's)")
    a.add_argument("--tau", help="traced,planar (default: the scene's)")
    a.add_argument("--gt-spp", type=int, help="ground-truth spp (default: the scene's)")
    a.add_argument("--resolution", help="WxH image size (default: the scene's)")
    a.add_argument("--jobs", type=int, help="worker threads of the Dr.Jit kernels (default: all cores)")
    a.add_argument("--stability", action="store_true", help="run the stability study of the first scene instead")
    a.add_argument("--no-speed", action="store_true", help="skip the path tracer's time-to-error curve")
    a.add_argument("--pt-max-spp", type=int, default=1024, help="largest spp of the time-to-error curve (from 1, doubling)")
    a.add_argument("--no-budget", action="store_true", help="skip the error budget")
    a.add_argument("-o", "--output", metavar="DIR", help="results folder (default: out/study-SCENES)")
    a.set_defaults(fn=cmd_study)

    a = sub.add_parser("tune", help="find the cheapest configuration that meets an error bound")
    scene_args(a)
    a.add_argument("--max", action="append", metavar="METRIC=VALUE", help="upper bound, e.g. rmse=0.01 (repeatable)")
    a.add_argument("--min", action="append", metavar="METRIC=VALUE", help="lower bound, e.g. psnr=30 (repeatable)")
    a.add_argument("--cost", choices=("bytes", "precompute", "relight"), default="bytes")
    a.add_argument("--subsets", default="1,16;1,6,11,16;1,4,7,10,13,16;all")
    a.add_argument("--poly-orders", default="0-5"); a.add_argument("--sh-bands", default="1-6")
    a.add_argument("--samples", default="32,128,512"); a.add_argument("--tau")
    a.add_argument("--gt-spp", type=int); a.add_argument("--resolution")
    a.add_argument("-o", "--output", metavar="DIR")
    a.set_defaults(fn=cmd_tune)

    a = sub.add_parser("report", help="write the HTML accuracy report of a study folder")
    a.add_argument("results", help="study folder (holding results.jsonl)")
    a.add_argument("-o", "--output", metavar="DIR", help="report folder (default: RESULTS/report)")
    a.add_argument("--stability", metavar="FILE", help="stability.json (default: RESULTS/stability/stability.json)")
    common_args(a, quiet=False)
    a.set_defaults(fn=cmd_report)

    a = sub.add_parser("demo", help="the main job: default study + stability + report of the built-in scene")
    a.add_argument("--scene", default="sphere", help="scene (default: the built-in 'sphere')")
    a.add_argument("--gt-spp", type=int, default=256)
    a.add_argument("--res", type=int, default=64, help="image size of the study")
    a.add_argument("-o", "--output", metavar="DIR", help="folder (default: out/demo)")
    common_args(a)
    a.set_defaults(fn=cmd_demo)
