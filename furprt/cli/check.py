"""``furprt check``: CI regression thresholds on image error."""
from __future__ import annotations

import os
import sys
from pathlib import Path

from .common import common_args, emit, out_arg

__all__ = ["add_commands"]

#: Seed replicates of ``--update-baseline`` (Student t with N - 1 dof: 10 gives 4.1 at 3 sigma, 5 gives 6.6).
BASELINE_SEEDS = 10


def _table(results) -> str:
    from ..reports.check import DETECTION_LIMIT_MAX
    lines = [f"{'check':28s} {'metric':18s} {'value':>26s} {'bound':>10s} {'baseline':>10s} {'margin used':>11s}  result"]
    for r in results:
        if r["status"] == "skipped":
            lines.append(f"{r['check']:28s} {'-':18s} {'':>26s} {'':>10s} {'':>10s} {'':>11s}  skipped: {r['reason']}")
            continue
        for x in r["rows"]:
            mu = x.get("margin_used")
            mu = "" if mu is None else (f"{mu:.0%}" if mu == mu and mu != float("inf") else "inf")
            base = x.get("baseline")
            kind = x.get("kind")
            res = "shown" if kind == "info" else ("ok" if x["ok"] else "EXCEEDED")
            bound = f"{'+-' if x['metric'] in ('image_change', 'image_core_change') else ''}{x['bound']:.4g}" if x["bound"] == x["bound"] \
                else "-"
            lines.append(f"{r['check']:28s} {x['metric']:18s} {x['display']:>26s} {bound:>10s} "
                         f"{(base if base is not None else float('nan')):10.4g} {mu:>11s}  {res}"
                         + (f"  ({x['note']})" if (not x["ok"] or kind == "info") and x.get("note") else ""))
        cmp = r.get("baseline_image")
        if cmp:
            lim = cmp["detection_limit"]
            lines.append(f"{r['check']:28s} detection limit: a uniform change of {lim:.2%} is caught at 3 sigma "
                         f"(Student t, {cmp['dof']} dof; {cmp['reference']} of {cmp['replicates']} seed replicates"
                         f" in the reference)" + ("" if lim <= DETECTION_LIMIT_MAX else
                                                  f"  ABOVE {DETECTION_LIMIT_MAX:.0%}: enlarge the check"))
            lines.append(f"{r['check']:28s} detection limit over the object's core ({cmp['core_pixels']} pixels, away "
                         f"from the silhouette): {cmp['core_detection_limit']:.2%}")
    return "\n".join(lines)


def _summary(results):
    out = []
    for r in results:
        d = {k: v for k, v in r.items() if k not in ("images", "measured")}
        out.append(d)
    return out


def cmd_check(args):
    """``furprt check``: the CI regression checks against their baseline (exit 1 when a bound is exceeded).

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line (``furprt check --help``).

    Returns
    -------
    int or None
        The exit status (None: 0); bad input raises a FurprtError (exit 2).
    """
    from ..reports.check import default_baseline, default_thresholds, load_baseline, run_checks, write_baseline
    th = Path(args.thresholds) if args.thresholds else default_thresholds()
    bl = Path(args.baseline) if args.baseline else default_baseline(th)
    # --update-baseline rewrites the entries it runs, so a stale one is measured again, not refused
    from .cluster import cluster_client
    with cluster_client(args) as client:
        results = run_checks(th, baseline=bl, progress=not args.quiet, seed=args.seed, only=args.only or None,
                             refuse_stale=not args.update_baseline, client=client)
    written = {}
    if args.update_baseline:
        if args.baseline_seeds < 1:
            from ..errors import ParameterError
            raise ParameterError(f"--baseline-seeds {args.baseline_seeds}: expected at least 1")
        # the replicates redraw the method's seeds (transfer, view jitter) against the run's ground truth:
        # the comparison with the baseline image does not involve the ground truth
        replicas = [run_checks(th, baseline=bl, progress=not args.quiet, seed=args.seed + k, only=args.only or None,
                               refuse_stale=False, gt_seed=args.seed)
                    for k in range(1, args.baseline_seeds)]
        written["baseline"] = str(write_baseline(bl, results, load_baseline(bl), replicas))
        # with the new baseline every baseline bound is re-evaluated against it
        results = run_checks(th, baseline=bl, progress=False, seed=args.seed, only=args.only or None) \
            if args.verify else results
    failed = [r for r in results if r["status"] == "failed"]
    if args.out:
        written.update(_write_out(args, th, bl, results, failed))
    if args.junit:
        from ..reports.ci import write_junit
        written["junit"] = str(write_junit(args.junit, results, report=written.get("report")))
    if os.environ.get("GITHUB_STEP_SUMMARY"):
        from ..reports.ci import append_step_summary
        append_step_summary(results, report=written.get("report"))
        written["step_summary"] = os.environ["GITHUB_STEP_SUMMARY"]
    ok = not failed and not (args.require_data and any(r["status"] == "skipped" for r in results))
    text = _table(results)
    if args.update_baseline:
        text += f"\nbaseline written: {written['baseline']}"
    text += _out_text(args, failed, written)
    emit(args, {"ok": ok, "thresholds": str(th), "baseline": str(bl), "checks": _summary(results), "written": written},
         text)
    if args.update_baseline and not args.verify:
        return 0
    return 0 if ok else 1


def _out_text(args, failed, written) -> str:
    """What the table is followed by: where the failing images and the check's report are (or how to get them)."""
    if failed and not args.out:
        return ("\nfailing images: rerun with --out DIR to write them (EXR and PNG: test, reference, difference, z map)"
                " and the check's report")
    text = f"\nfailing images written to {args.out}" if written.get("images") else ""
    if written.get("report"):
        text += (f"\n{'FAILED: see ' if failed else ''}the check's report: {written['report']}"
                 f"\n  open file://{Path(written['report']).resolve()}")
    return text


def _write_out(args, th, bl, results, failed) -> dict:
    """``--out DIR``: the failing checks' images, the results folder (``check.json``, every check's images)
    and its report (``DIR/report/index.html``, what a CI failure links to); the paths written."""
    from ..reports.check_results import write_check_results
    from ..reports.ci import write_failure_images
    from ..reports.html import build_report
    out = Path(args.out)
    written = {"images": [str(p) for r in failed for p in write_failure_images(out, r)]}
    written["results"] = str(write_check_results(out, results, thresholds=th, baseline=bl, seed=args.seed))
    rep = build_report(out, out / "report")
    for w in rep["warnings"]:
        print(f"furprt: warning: {w}", file=sys.stderr)
    written["report"] = str(rep["report"])
    return written


def _writes(args):
    """What ``furprt check`` writes (checked before any work): --out, --junit, the baseline."""
    out = [(args.out, True, "-o/--out"), (args.junit, False, "--junit")]
    if args.update_baseline:
        from ..reports.check import default_baseline, default_thresholds
        th = Path(args.thresholds) if args.thresholds else default_thresholds()
        out.append((Path(args.baseline) if args.baseline else default_baseline(th), False, "--baseline"))
    return [o for o in out if o[0]]


def add_commands(sub):
    """Add ``check`` to the subparsers ``sub``.

    Parameters
    ----------
    sub : the subparsers of ``furprt``'s parser.
    """
    a = sub.add_parser("check", help="CI regression thresholds on image error (relative to a stored baseline)")
    a.add_argument("--thresholds", metavar="FILE", help="thresholds TOML (default: the one shipped with furprt)")
    a.add_argument("--baseline", metavar="FILE", help="baseline JSON (default: THRESHOLDS' stem + .baseline.json)")
    a.add_argument("--update-baseline", action="store_true",
                   help="store the measured values as the new baseline (with provenance) and exit 0")
    a.add_argument("--verify", action="store_true", help="with --update-baseline: check again against it")
    a.add_argument("--baseline-seeds", type=int, default=BASELINE_SEEDS, metavar="N",
                   help="with --update-baseline: run every check with N seed offsets, store the method's image of "
                        "each (the baseline image: their mean, their spread) and the metrics' spread, so that no "
                        f"bound sits inside the run-to-run noise (default {BASELINE_SEEDS}; at least 3 for the image)")
    out_arg(a, metavar="DIR", help="write the results folder here (check.json, every check's images as EXR, the report in "
            "DIR/report/; the failing checks' images also as EXR and PNG)", folder=True, dest="out")
    a.add_argument("--junit", metavar="FILE", help="write JUnit XML (each check's measured duration)")
    a.add_argument("--seed", type=int, default=0, help="offset every seed (a new seed changes only the noise)")
    a.add_argument("--only", action="append", metavar="NAME", help="run only this check (repeatable)")
    a.add_argument("--require-data", action="store_true", help="a check skipped for missing data fails")
    from .cluster import cluster_args
    cluster_args(a, "the checks' ground truths (their passes in parallel; the method in this process)")
    common_args(a)
    a.set_defaults(fn=cmd_check, writes=_writes)
