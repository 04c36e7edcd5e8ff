"""``furprt study | tune | report | demo``: error studies, tuning, reports and the main job."""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

from ..model.params import MODES, PAPER_SUBSET
from .common import common_args, emit, out_arg, overrides_of, resolution_arg, scene_args
from .common import parse_resolution as _resolution

__all__ = ["add_commands"]


def _study_from_args(args, scenes, **extra):
    from ..reports.study import Study
    from .common import check_override_keys
    check_override_keys(args, overrides_of(args))
    kw = dict(subsets=args.subsets, poly_orders=args.poly_orders, sh_bands=args.sh_bands, samples=args.samples,
              alphas=getattr(args, "alpha", None), taus=args.tau, transfer_at=getattr(args, "transfer_at", None),
              windows=getattr(args, "window", None), pixel_samples=getattr(args, "pixel_samples", None),
              gt_spp=args.gt_spp, resolution=_resolution(args.resolution), overrides=overrides_of(args),
              progress=not args.quiet, groups=args.groups, metrics=args.metrics,
              new=getattr(args, "new", False), extend=getattr(args, "extend", False),
              seed_replicates=getattr(args, "seed_replicates", None), compress=getattr(args, "compress", None),
              bounces=getattr(args, "bounces", None))
    kw.update(extra)
    return Study(scenes, **kw)


def _gradients(args, out):
    """``study --gradients``: the gradient study (its own scene), written into ``out``."""
    from ..reports.gradstudy import run, write
    quick = bool(getattr(args, "gradients_quick", False))
    doc = run(quick, progress=not args.quiet, command="furprt study --gradients")
    paths = write(doc, out, quick)
    rows = [r for r in doc["rows"] if "skipped" not in r]
    n_ok = sum(1 for r in rows if r["agree"])
    emit(args, {"gradients": str(paths[0]), "checks": len(rows), "agree": n_ok, "rows": doc["rows"]},
         f"gradient study: {n_ok} of {len(rows)} checks agree\n  -> {paths[0]}")
    return 0


def cmd_study(args):
    """``furprt study``: the sweep of configurations against the ground truths, into a results folder.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``furprt study --help``).

    Returns
    -------
    int or None
        The exit status (None: 0); bad input raises a FurprtError (exit 2).
    """
    from ..reports.stability import run_stability
    from ..reports.run import run_study
    if args.jobs:
        from ..jit import dr
        dr.set_thread_count(args.jobs)
    out = Path(args.output or f"out/study-{'-'.join(Path(s).stem for s in args.scene)}")
    if getattr(args, "gradients", False):
        return _gradients(args, out)
    if args.stability:
        summary = run_stability(args.scene[0], out / "stability", gt_spp=args.gt_spp,
                                resolution=_resolution(args.resolution), overrides=overrides_of(args),
                                progress=not args.quiet, new=args.new, extend=args.extend)
        n_fail = sum(1 for c in summary["cases"].values() for r in c["rows"] if r["failures"])
        s = {"stability": str(out / "stability" / "stability.json"), "cases": len(summary["cases"]),
             "failing_configurations": n_fail}
        emit(args, s, f"stability study of {args.scene[0]}: {len(summary['cases'])} cases, {n_fail} failing "
                      f"configurations\n  -> {s['stability']}")
        return
    modes = tuple(args.modes.split(",")) if args.modes else MODES
    st = _study_from_args(args, args.scene, out=out, modes=modes, whole_frame=args.whole_frame)
    from .cluster import cluster_client
    with cluster_client(args) as client:
        st.jit_threads = args.jobs if client is not None else None
        info = run_study(st, speed=not args.no_speed, budget=not args.no_budget, progress=not args.quiet,
                         budget_resolution=_resolution(args.budget_resolution), client=client)
    s = {"results": str(out / "results.csv"), "results_json": str(out / "results.json"), "folder": str(out), **info}
    line = f"study: {info['ok']} of {info['rows']} configurations measured"
    if info["invalid"]:
        line += f": {info['invalid']} invalid ({_reasons(info['reasons'])})"
    emit(args, s, f"{line}\n  -> {s['results']}")
    if not info["ok"]:
        return 1                               # nothing measured: the reasons are above (and in the CSV)


def _reasons(reasons: dict, most: int = 3) -> str:
    """'2: reason A; 1: reason B' (the ``most`` most frequent, then how many more)."""
    items = list(reasons.items())
    text = "; ".join(f"{n}: {k}" for k, n in items[:most])
    return text + (f"; and {len(items) - most} other reasons" if len(items) > most else "")


_FOLDER_HELP = ("A folder holds one study: a rerun with the same settings resumes (rows already there are not "
                "measured again; a sweep within the folder's resumes and reports its own rows). A rerun whose row "
                "settings differ (ground-truth spp, resolution, modes, groups, metrics, --whole-frame, --set "
                "overrides, the scene files) is refused with exit 2, naming each; so is a grown sweep without "
                "--extend. study.json records the settings, the sweep and the history of the runs.")


def _folder_args(a):
    g = a.add_mutually_exclusive_group()
    g.add_argument("--new", action="store_true",
                   help="start afresh: move an existing study in the folder aside, whole, to DIR.replaced-STAMP "
                        "(one rename, nothing deleted; with --stability: DIR/stability)")
    g.add_argument("--extend", action="store_true",
                   help="add a grown sweep's configurations (more subsets, orders, bands, samples, alphas, taus, "
                        "scenes) to the folder's study; its row settings must be equal")


_TUNE_SPACE = {"subsets": "1,K;1,K/3,2K/3,K;1,4,7,...,K;all", "poly_orders": "0-5", "sh_bands": "1-6",
               "samples": "32,128,512"}


def _tune_subsets(K: int) -> str:
    """The default subsets of tune for K layers: the ends, 4 evenly spread, every 3rd layer, all."""
    cands = [[1, K], sorted({1, round(1 + (K - 1) / 3), round(1 + 2 * (K - 1) / 3), K}),
             sorted(set(range(1, K + 1, 3)) | {K})]
    out = []
    for c in cands:
        t = ",".join(map(str, c))
        if t not in out and len(c) < K:
            out.append(t)
    return ";".join(out + ["all"])
_COST = {"bytes": "bytes", "precompute": "precompute_s", "relight": "relight_ms", "new-view": "new_view_s"}


def _col(m):
    return m if m.startswith(("direct_", "full_")) else f"direct_{m}"


def _certain(r, kind, m):
    """The value of metric ``m`` in row ``r`` that a bound of ``kind`` can be certified against:
    the row's ``m`` (the corrected value where there is one), or at the noise floor its upper (max)
    or lower (min) limit; the noise floor is the total one (pixels and the transfer's sampling over
    the study's seeds, :func:`furprt.reports.results.certified`)."""
    from ..reports.results import certified
    return certified(r, _col(m))


def cmd_tune(args):
    """``furprt tune``: the cheapest configuration whose certified metrics meet the bounds (exit 1: none).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``furprt tune --help``).

    Returns
    -------
    int or None
        The exit status (None: 0); bad input raises a FurprtError (exit 2).
    """
    from ..errors import ParameterError
    bounds = _tune_bounds(args)
    budget = getattr(args, "max_bytes", None)
    out = Path(args.output or f"out/tune-{Path(args.scene).stem}")
    _tune_space(args)
    st = _study_from_args(args, [args.scene], out=out, modes=MODES)
    all_rows = st.run()
    rows = [r for r in all_rows if r.get("status") == "ok"]
    if not rows:
        from ..reports.study import invalid_reasons
        raise ParameterError(f"no valid configuration in the search space ({len(st.configs())} tried: "
                             f"{_reasons(invalid_reasons(all_rows))})")
    cost_key = _COST[args.cost]
    warnings = _noise_warnings(bounds, rows)
    if rows[0].get("seed_replicates", 1) < 2:
        warnings.append("the transfer's own sampling was not estimated (--seed-replicates 1): each bound is "
                        "certified against the pixels' noise alone")

    def meets(r):
        for kind, m, v in bounds:
            x = _certain(r, kind, m)
            if (kind == "max" and not x <= v) or (kind == "min" and not x >= v):
                return False
        return True
    if budget is not None:
        return _tune_budget(args, rows, budget, meets, bounds, warnings, out)
    good = sorted([r for r in rows if meets(r)], key=lambda r: (r[cost_key], r["bytes"] if r["bytes"] == r["bytes"]
                                                                 else float("inf")))
    bdesc = ", ".join(f"{_col(m)} {'<=' if k == 'max' else '>='} {v}" for k, m, v in bounds)
    if not good:
        best = {_col(m): (min if k == "max" else max)(_certain(r, k, m) for r in rows) for k, m, v in bounds}
        s = {"found": False, "bounds": bdesc, "searched": len(rows), "best_values": best, "warnings": warnings}
        emit(args, s, "\n".join([f"no configuration of the {len(rows)} searched meets {bdesc}; best certified values: "
                                 + ", ".join(f"{k}={v:.4g}" for k, v in best.items())] +
                                [f"warning: {w}" for w in warnings]))
        return 1
    _tune_found(args, good[0], bounds, summary={"found": True, "bounds": bdesc, "cost": args.cost,
                                                "searched": len(rows), "meeting": len(good)}, warnings=warnings,
                out=out)


def _tune_bounds(args) -> list[tuple[str, str, float]]:
    """``[(kind, metric, value)]`` of ``--max`` / ``--min``: at least one, each on a known metric
    and in the direction that metric improves."""
    from ..errors import ParameterError
    from ..reports.metrics import HIGHER_IS_BETTER, METRICS
    bounds = [("max",) + _bound(b) for b in args.max or []] + [("min",) + _bound(b) for b in args.min or []]
    budget = getattr(args, "max_bytes", None)
    if budget is not None and not budget > 0:
        raise ParameterError(f"--max-bytes {budget}: expected a positive number of bytes")
    if not bounds and budget is None:
        raise ParameterError("give at least one bound: --max METRIC=VALUE, --min METRIC=VALUE or --max-bytes N")
    for kind, m, v in bounds:
        name = _col(m).split("_", 1)[1]
        if name not in METRICS:
            raise ParameterError(f"unknown metric {m!r}; valid metrics: {', '.join(METRICS)} "
                                 f"(optionally prefixed direct_ or full_)")
        if (kind == "max") == (name in HIGHER_IS_BETTER):
            raise ParameterError(f"--{kind} {m}={v}: {name} is {'higher' if name in HIGHER_IS_BETTER else 'lower'} "
                                 f"for better images; use --{'min' if kind == 'max' else 'max'}")
    return bounds


def _tune_space(args) -> None:
    """The search space into ``args``: the flags given, else the default candidates plus the
    scene's own ``[prt]`` value."""
    from .common import load_scene_args
    from ..reports.config import Config
    from ..reports.study import parse_range
    sc = load_scene_args(args)
    base = Config.from_scene(sc, check=False)
    K = sc.fur.layers
    for flag, key, kind in (("subsets", "subset", None), ("poly_orders", "poly_order", int),
                            ("sh_bands", "sh_bands", int), ("samples", "samples", int)):
        if getattr(args, flag) is None:
            dflt = _tune_subsets(K) if flag == "subsets" else _TUNE_SPACE[flag]
            own = getattr(base, key)
            if kind is None:
                vals = dflt.split(";") + ([own] if own not in dflt.split(";") else [])
                setattr(args, flag, ";".join(vals))
            else:
                setattr(args, flag, sorted(set(parse_range(dflt)) | {own}))


def _noise_warnings(bounds, rows) -> list[str]:
    """A warning for each ``--max`` rmse / relmse bound below the smallest value the noise lets
    any row certify (2 total standard errors: pixels and transfer), with the spp that would."""
    warnings = []
    for kind, m, v in bounds:
        c = _col(m)
        name = c.split("_", 1)[1]
        if name in ("rmse", "relmse") and kind == "max":
            def se_sq(r):
                t = r.get(f"{c}_mse_total_se" if name == "rmse" else f"{c}_total_se", float("nan"))
                return t if t == t else r[f"{c}_mse_se" if name == "rmse" else f"{c}_se"]
            lim = min((math.sqrt(2 * se_sq(r)) if name == "rmse" else 2 * se_sq(r)) for r in rows)
            if v < lim:
                spp = rows[0]["gt_spp"]
                need = int(math.ceil(spp * (lim / v) ** (2 if name == "rmse" else 1))) if v > 0 else None
                warnings.append(f"{c} <= {v:g} is below what the noise resolves at {spp} spp "
                                f"(noise floor of the corrected value: {lim:.3g}); about {need} spp would make it "
                                f"reachable (--gt-spp {need}) where the pixels' noise dominates (the seed SD "
                                f"columns say how much is the transfer's sampling; more --samples lower that)")
    return warnings


def _tune_found(args, r, bounds, *, summary, warnings, out) -> None:
    """Print the cheapest configuration ``r`` meeting the bounds, with the measured evidence."""
    keys = ["subset", "poly_order", "sh_bands", "samples", "tau", "alpha", "transfer_at", "bytes", "precompute_s",
            "relight_ms", "new_view_s"]
    ev = {}
    for _, m, _ in bounds:
        c = _col(m)
        ev[c] = r.get(f"{c}_total_display", r.get(f"{c}_display", r[c]))
        floor = f"{c}_raw_floor" if f"{c}_raw_floor" in r else f"{c}_floor"      # the noise floor's own column
        ev[floor] = r.get(floor)
    s = {**summary, "configuration": {k: r[k] for k in keys}, "evidence": ev, "results": str(out / "results.csv"),
         "warnings": warnings}
    emit(args, s, "\n".join([f"cheapest by {args.cost} of {summary['meeting']}/{summary['searched']} configurations "
                             f"meeting {summary['bounds']}:",
                             "  " + ", ".join(f"{k}={r[k]}" for k in keys),
                             "  measured (object pixels, noise-corrected, ± total SE): " + ", ".join(f"{k}={v}" for k, v in ev.items()
                                                                                         if v is not None)] +
                            [f"warning: {w}" for w in warnings]))


_TUNE_KEYS = ["subset", "poly_order", "compress", "sh_bands", "samples", "tau", "alpha", "transfer_at", "bytes",
              "precompute_s", "relight_ms", "new_view_s"]


def _tune_budget(args, rows, budget, meets, bounds, warnings, out):
    """``tune --max-bytes N``: the most accurate row (lowest certified ``--accuracy`` metric) of at most N
    bytes that also meets the bounds given; exit 1 with the closest candidates when none fits."""
    from ..errors import ParameterError
    from ..reports.metrics import HIGHER_IS_BETTER, METRICS
    if args.accuracy == "vs-uncompressed":
        # the compression alone: the image against the same transfer uncompressed (paired; codec rows only)
        acc = "compress_vs_uncompressed_relrmse"
        score = lambda r: r[acc] if r.get(acc) == r.get(acc) and r.get(acc) is not None else math.inf
    else:
        acc = _col(args.accuracy)
        name = acc.split("_", 1)[1]
        if name not in METRICS:
            raise ParameterError(f"--accuracy {args.accuracy!r}: unknown metric; valid: {', '.join(METRICS)} "
                                 "(optionally prefixed direct_ or full_), or vs-uncompressed")
        kind = "min" if name in HIGHER_IS_BETTER else "max"
        sign = -1.0 if kind == "min" else 1.0
        score = lambda r: sign * _certain(r, kind, acc)
    sized = [r for r in rows if r.get("bytes") == r.get("bytes")]          # points rows store no transfer
    fits = sorted((r for r in sized if r["bytes"] <= budget and meets(r)), key=lambda r: (score(r), r["bytes"]))
    bdesc = f"bytes <= {budget:g}" + "".join(f", {_col(m)} {'<=' if k == 'max' else '>='} {v}" for k, m, v in bounds)
    show = lambda r: {k: r.get(k) for k in ("compress", "subset", "poly_order", "sh_bands", "bytes")} | {acc: r.get(acc)}
    if not fits:
        near = sorted(sized, key=lambda r: (max(r["bytes"] - budget, 0), score(r)))[:3]
        s = {"found": False, "bounds": bdesc, "searched": len(rows), "closest": [show(r) for r in near],
             "warnings": warnings}
        emit(args, s, "\n".join([f"no configuration of the {len(rows)} searched meets {bdesc}; closest:"]
                                + ["  " + ", ".join(f"{k}={v}" for k, v in show(r).items()) for r in near]
                                + [f"warning: {w}" for w in warnings]))
        return 1
    r = fits[0]
    ev = {acc: r.get(f"{acc}_total_display", r.get(f"{acc}_display", r.get(acc)))}
    s = {"found": True, "bounds": bdesc, "accuracy": acc, "searched": len(rows), "meeting": len(fits),
         "configuration": {k: r.get(k) for k in _TUNE_KEYS}, "evidence": ev, "results": str(out / "results.csv"),
         "warnings": warnings}
    emit(args, s, "\n".join([f"most accurate by {acc} of {len(fits)}/{len(rows)} configurations meeting {bdesc}:",
                             "  " + ", ".join(f"{k}={r.get(k)}" for k in _TUNE_KEYS),
                             f"  measured (object pixels, noise-corrected, ± total SE): {acc}={ev[acc]}"]
                            + [f"warning: {w}" for w in warnings]))


def _bound(text):
    from ..errors import ParameterError
    if "=" not in text:
        raise ParameterError(f"bound {text!r}: expected METRIC=VALUE")
    m, v = text.split("=", 1)
    try:
        return m.strip(), float(v)
    except ValueError:
        raise ParameterError(f"bound {text!r}: {v!r} is not a number") from None


def cmd_report(args):
    """``furprt report``: the HTML report of a results folder.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``furprt report --help``).

    Returns
    -------
    int or None
        The exit status (None: 0); bad input raises a FurprtError (exit 2).
    """
    from ..reports.html import build_report
    out = Path(args.output or Path(args.results) / "report")
    res = build_report(args.results, out, stability=args.stability, baseline=args.baseline)
    p = res["report"]
    for w in res["warnings"]:
        print(f"furprt: warning: {w}", file=sys.stderr)
    bad = _failed_configurations(args.results)
    lines = [f"report written: {p}", f"  open file://{p.resolve()}"]
    if bad:
        lines.append(f"{len(bad)} failed configurations (their task raised):")
        lines += [f"  {r['key'][:12]} {r.get('scene')} subset {r.get('subset')} order {r.get('poly_order')} "
                  f"bands {r.get('sh_bands')} samples {r.get('samples')}: {r['error']}" for r in bad]
    emit(args, {"report": str(p), "warnings": res["warnings"], "failed": bad}, "\n".join(lines))


def _failed_configurations(folder) -> list[dict]:
    """The failed rows of a study folder (none for a folder without rows, e.g. a stability study's)."""
    from ..errors import FurprtError
    from ..reports.picks import failed_rows
    from ..reports.results import ResultsTable
    try:
        return failed_rows(ResultsTable(folder).rows())
    except FurprtError:
        return []


def cmd_demo(args):
    """The main job: a default study of the built-in scene, its stability study, and the report.

    Parameters
    ----------
    args : argparse.Namespace
        ``furprt demo``'s options: output folder, resolution, quiet, json.

    Returns
    -------
    int
        0 when everything was written; bad input raises a FurprtError (exit 2).
    """
    from ..reports.html import write_report
    from ..reports.stability import run_stability
    from ..reports.run import run_study
    from ..reports.study import Study
    t0 = time.perf_counter()
    from ..cache import Cache
    cached_at_start = {k: sum(1 for _ in Cache(k).root.iterdir()) for k in ("groundtruth", "cells")}
    load_at_start = list(os.getloadavg()) if hasattr(os, "getloadavg") else None
    out = Path(args.output or "out/demo")
    res = _resolution(args.resolution)
    if args.res:
        from ..errors import ParameterError
        if res:
            raise ParameterError("give --resolution WxH only (--res N is its deprecated spelling)")
        print(f"furprt: warning: --res is deprecated; use --resolution {args.res}x{args.res}", file=sys.stderr)
        res = [args.res, args.res]
    st = Study([args.scene], out=out, subsets=f"{PAPER_SUBSET};1,6,11,16;1,16;all", poly_orders="0-5",
               sh_bands="2,4,6", samples="64,256", gt_spp=args.gt_spp, resolution=res, progress=not args.quiet,
               new=args.new)
    run_study(st, progress=not args.quiet)
    base = st.base_scene(args.scene)
    W = base.camera.resolution[0]
    run_stability(args.scene, out / "stability", gt_spp=min(args.gt_spp or base.groundtruth.spp, 128),
                  resolution=[max(24, W // 4)] * 2, progress=not args.quiet)
    p = write_report(out, out / "report")
    dt = time.perf_counter() - t0
    from ..io import atomic_write_json
    from ..provenance import git_commit, machine, versions
    atomic_write_json(out / "run.json", {"command": "furprt demo", "scene": args.scene, "time_s": dt,
                                         "commit": git_commit(), "versions": versions(), "machine": machine(),
                                         "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
                                         "cache_entries_at_start": cached_at_start, "load_average_at_start": load_at_start,
                                         "load_average_at_end": list(os.getloadavg()) if hasattr(os, "getloadavg") else None})
    emit(args, {"report": str(p), "time_s": dt, "results": str(out / "results.csv"), "run": str(out / "run.json")},
         f"demo finished in {dt:.0f} s\n  report: {p}\n  open file://{p.resolve()}")


def _sweep_args(a, *, defaults: dict):
    d = defaults
    a.add_argument("--subsets", default=d.get("subsets"),
                   help="';'-separated layer subsets (1-based) or 'all' (default: %(default)s; none = the scene's)")
    a.add_argument("--poly-orders", default=d.get("poly_orders"),
                   help="e.g. 0-6 or -1,1,3 (-1 = no polynomial) (default: %(default)s; none = the scene's)")
    a.add_argument("--sh-bands", default=d.get("sh_bands"), help="e.g. 2-6 (default: %(default)s; none = the scene's)")
    a.add_argument("--samples", default=d.get("samples"),
                   help="e.g. 50,200,800 (default: %(default)s; none = the scene's)")
    a.add_argument("--tau", help="traced,planar (default: the scene's)")
    a.add_argument("--transfer-at", help="vertices,points (default: the scene's)")
    a.add_argument("--window", help="SH windows, e.g. none,hanning (default: the scene's)")
    a.add_argument("--pixel-samples", help="sub-pixel samples per view group (default: the scene's)")
    a.add_argument("--bounces", help="bounce passes of the interreflected transfer to sweep, e.g. 0,1,2 "
                                     "(default: the scene's prt.bounces)")
    a.add_argument("--gt-spp", type=int, help="ground-truth spp (default: the scene's)")
    resolution_arg(a)
    a.add_argument("--groups", type=int, help="independent view groups of the relit image, for its variance (default: 4)")
    a.add_argument("--metrics", help="metrics to compute, e.g. rmse,flip (default: all)")
    a.add_argument("--compress", metavar="SPECS",
                   help="transfer compressions to sweep instead of the polynomial, comma-separated: poly:P, "
                        "pca-layers:R, cpca:CxR, none, each optionally +f16 or +u8 (e.g. poly:3,pca-layers:2,"
                        "cpca:32x4+u8) (default: the polynomial of --poly-orders only)")
    a.add_argument("--seed-replicates", type=int, metavar="N",
                   help="transfer seeds per configuration (prt.seed + 0..N-1, same view): every ± and noise-floor "
                        "claim then holds the transfer's own sampling (default: 3; 1 = not estimated)")


def add_commands(sub):
    """Add ``study``, ``tune``, ``report`` and ``demo`` to the subparsers ``sub``.

    Parameters
    ----------
    sub : the subparsers of ``furprt``'s parser.
    """
    for add in (_add_study, _add_tune, _add_report, _add_demo):
        add(sub)


def _add_study(sub):
    """``furprt study``'s options."""
    a = sub.add_parser("study", help="sweep configurations, measure every metric against both ground truths")
    scene_args(a, many=True)
    _sweep_args(a, defaults={})
    a.add_argument("--alpha", help="e.g. 0,10,40 (default: the scene's)")
    a.add_argument("--modes", help="ground truths to compare with: direct,full (default: both)")
    a.add_argument("--whole-frame", action="store_true", help="also record every metric over the whole frame")
    a.add_argument("--jobs", type=int, help="worker threads of the Dr.Jit kernels (default: all cores; with --cluster: "
                                            "of each task, default the worker's share of its machine's cores)")
    from .cluster import cluster_args
    cluster_args(a, "the configurations and the ground truths' passes")
    a.add_argument("--stability", action="store_true", help="run the stability study of the first scene instead")
    a.add_argument("--gradients", action="store_true",
                   help="run the gradient study instead (furprt.reports.gradstudy: its own large plane; "
                        "--gradients-quick for a smoke run): writes DIR/gradients.json and .md")
    a.add_argument("--gradients-quick", action="store_true", help=argparse.SUPPRESS)
    a.add_argument("--no-speed", action="store_true", help="skip the path tracer's time-to-error curve")
    a.add_argument("--no-budget", action="store_true", help="skip the error budget")
    a.add_argument("--budget-resolution", help="WxH of the error budget's images (default: at most 48x48)")
    out_arg(a, metavar="DIR", help="results folder (default: out/study-SCENES)", folder=True)
    _folder_args(a)
    a.epilog = _FOLDER_HELP + " Exit 1 when no configuration could be measured (the reasons are named by count)."
    a.set_defaults(fn=cmd_study)


def _add_tune(sub):
    """``furprt tune``'s options."""
    a = sub.add_parser("tune", help="find the cheapest configuration that meets an error bound")
    scene_args(a)
    a.add_argument("--max", action="append", metavar="METRIC=VALUE", help="upper bound, e.g. rmse=0.01 (repeatable)")
    a.add_argument("--min", action="append", metavar="METRIC=VALUE", help="lower bound, e.g. ssim=0.9 (repeatable)")
    a.add_argument("--cost", choices=tuple(_COST), default="bytes", help="what 'cheapest' means (default: %(default)s)")
    a.add_argument("--max-bytes", type=float, metavar="N",
                   help="memory budget: the most accurate configuration (by --accuracy) whose stored transfer is at "
                        "most N bytes, among those meeting any --max/--min bounds; sweep codecs with --compress "
                        "(exit 1 with the closest candidates when none fits)")
    a.add_argument("--accuracy", default="rmse", metavar="METRIC",
                   help="with --max-bytes: the metric 'most accurate' is judged by, certified against the noise "
                        "(default: %(default)s, against the direct ground truth; full_rmse for the full one; "
                        "vs-uncompressed: the image's relative RMSE against the same transfer uncompressed, the "
                        "compression alone, --compress rows only)")
    _sweep_args(a, defaults={})
    a.epilog = ("search space by default: subsets " + _TUNE_SPACE["subsets"] + ", orders " + _TUNE_SPACE["poly_orders"]
                + ", bands " + _TUNE_SPACE["sh_bands"] + ", samples " + _TUNE_SPACE["samples"]
                + ", each with the scene's own [prt] value added")
    out_arg(a, metavar="DIR", help="results folder (default: out/tune-SCENE)", folder=True)
    _folder_args(a)
    a.epilog += ". " + _FOLDER_HELP
    a.set_defaults(fn=cmd_tune)


def _add_report(sub):
    """``furprt report``'s options."""
    a = sub.add_parser("report", help="write the HTML accuracy report of a study folder")
    a.add_argument("results", help="study folder (holding results.jsonl), a stability study's folder (holding "
                   "stability.json), a calibration's or a check's output, or a folder of the studies' outputs "
                   "(length_alpha.json, rotation.json, interreflection.json: python studies/NAME.py --out DIR); a "
                   "study folder holding those too gets their sections")
    out_arg(a, metavar="DIR", help="report folder (default: RESULTS/report)", folder=True,
            default=lambda args: Path(args.results) / "report")
    a.add_argument("--stability", metavar="FILE", help="stability.json (default: RESULTS/stability/stability.json)")
    a.add_argument("--baseline", metavar="DIR", help="a results folder to compare with: adds the regression view "
                   "(per configuration, the change of each metric and its significance, largest regression first)")
    common_args(a, quiet=False)
    a.set_defaults(fn=cmd_report)


def _add_demo(sub):
    """``furprt demo``'s options."""
    a = sub.add_parser("demo", help="the main job: default study + stability + report of the built-in scene")
    a.add_argument("--scene", default="sphere", help="scene (default: the built-in 'sphere')")
    a.add_argument("--gt-spp", type=int, help="ground-truth spp (default: the scene's)")
    resolution_arg(a)
    a.add_argument("--res", type=int, help=argparse.SUPPRESS)      # deprecated: --resolution NxN
    out_arg(a, metavar="DIR", help="folder (default: out/demo)", folder=True)
    a.add_argument("--new", action="store_true",
                   help="start afresh: move an earlier demo in the folder aside, whole, to DIR.replaced-STAMP (one "
                        "rename, nothing deleted); without it a rerun resumes, and one with other settings "
                        "(--gt-spp, --resolution) is refused (exit 2)")
    common_args(a)
    a.set_defaults(fn=cmd_demo)
