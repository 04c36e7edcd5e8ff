"""Error study of the paper's cases: the Fig. 4 plane (121 vertices, 200 samples) and the Fig. 5
bunny (986 vertices, 800 samples), at the scenes' own cameras: the paper's layer subset against
all layers, polynomial orders 0-6 and no polynomial, planar and traced tau, against both ground
truths, with the path tracer's time-to-error curve, the error budget and the report.

    python studies/paper.py [plane-121] [bunny-1000] [-o out/paper] [--gt-spp N] [--resolution WxH]
                            [--budget-resolution WxH] [--budget-replicates R] [--no-budget] [--no-fig3]
                            [--no-speed]

Interrupt it at any time: a rerun resumes where it stopped. The scenes need their data files
(`furprt data fetch`).
"""
import argparse
from pathlib import Path

CASES = {"plane-121": 200, "bunny-1000": 800}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenes", nargs="*", help=f"some of {', '.join(CASES)} (default: both)")
    ap.add_argument("-o", "--out", dest="output", default="out/paper", help="folder (default: %(default)s)")
    ap.add_argument("--output", dest="output", help=argparse.SUPPRESS)     # the old spelling
    ap.add_argument("--gt-spp", type=int, help="ground-truth spp (default: the scene's)")
    ap.add_argument("--resolution", help="WxH (default: the scene's camera)")
    ap.add_argument("--budget-resolution", default="24x24", help="WxH of the error budget (default: %(default)s)")
    ap.add_argument("--budget-replicates", type=int, default=4,
                    help="seed replicates of the error budget (its standard errors; default: %(default)s)")
    ap.add_argument("--no-budget", action="store_true", help="keep the folder's error budget (do not recompute it)")
    ap.add_argument("--no-fig3", action="store_true", help="keep the folder's Fig. 3 data")
    ap.add_argument("--no-speed", action="store_true", help="keep the folder's speed study (do not time it again)")
    args = ap.parse_args()
    bad = [s for s in args.scenes if s not in CASES]
    if bad:              # (nargs="*" with choices refuses an empty list on Python 3.11)
        ap.error(f"unknown scene(s) {', '.join(bad)}: expected some of {', '.join(CASES)}")
    from furprt.io import atomic_write_json
    from furprt.reports import layout
    from furprt.reports.budget import error_budget
    from furprt.reports.config import Config
    from furprt.reports.html import write_report
    from furprt.reports.picks import budget_row
    from furprt.reports.run import best_comparison, run_study, uncompressed_twin
    from furprt.reports.study import Study
    res = [int(x) for x in args.resolution.split("x")] if args.resolution else None
    bres = [int(x) for x in args.budget_resolution.split("x")]
    for scene in args.scenes or list(CASES):
        out = Path(args.output) / scene
        st = Study([scene], out=out, subsets="1,4,7,10,13,16;all", poly_orders="-1,0-6", samples=[CASES[scene]],
                   sh_bands=[4], taus="planar,traced", gt_spp=args.gt_spp, resolution=res)
        info = run_study(st, budget=False, fig3=not args.no_fig3, speed=not args.no_speed)
        ok = [r for r in st.rows() if r.get("status") == "ok"]
        row = budget_row(ok, scene)
        if not args.no_budget and row is not None:
            cfg = Config.from_row(row)
            b = error_budget(st, cfg, resolution=bres, replicates=args.budget_replicates, progress=True,
                             compare=uncompressed_twin(cfg))
            b["best_comparison"] = best_comparison(st, ok, scene, {"resolution": bres,
                                                                  "replicates": args.budget_replicates})
            atomic_write_json(out / layout.BUDGET_JSON, b)
            info["files"].append(layout.BUDGET_JSON)
            for w in b["warnings"]:
                print(f"{scene}: error budget: warning: {w}")
        print(scene, info)
        print("report:", write_report(out, out / "report"))


if __name__ == "__main__":
    main()
