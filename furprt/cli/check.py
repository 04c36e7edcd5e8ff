"""``furprt check``: CI regression thresholds on image error."""
from __future__ import annotations

from . import common_args, emit

__all__ = ["add_commands"]


def cmd_check(args):
    from furprt.reports.check import DEFAULT_THRESHOLDS, run_checks
    table, failed = run_checks(args.thresholds or DEFAULT_THRESHOLDS, progress=not args.quiet)
    ok = all(r["ok"] for r in table)
    s = {"ok": ok, "checks": table, "failed_images": str(failed) if failed else None}
    lines = [f"{'check':34s} {'metric':22s} {'value':>10s} {'bound':>10s} {'margin':>10s} {'floor':>10s}  result"]
    for r in table:
        fl = r["noise_floor"]
        lines.append(f"{r['check']:34s} {r['metric']:22s} {r['value']:10.4g} {r['bound']:10.4g} {r['margin']:10.3g} "
                     f"{(fl if fl is not None else float('nan')):10.4g}  {'ok' if r['ok'] else 'EXCEEDED'}")
    if failed:
        lines.append(f"failing images (PRT, ground truth, error map): {failed}")
    emit(args, s, "\n".join(lines))
    if not ok:
        return 1


def add_commands(sub):
    a = sub.add_parser("check", help="CI regression thresholds on image error")
    a.add_argument("--thresholds", metavar="FILE", help="thresholds TOML (default: thresholds.toml)")
    common_args(a)
    a.set_defaults(fn=cmd_check)

