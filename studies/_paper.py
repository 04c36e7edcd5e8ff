"""Shared body of the paper-case study scripts."""
import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))


def run(scene: str, samples: int, default_out: str, doc: str):
    from furprt.reports.study import run_study
    from furprt.reports.html import write_report
    from furprt.reports.study import Study
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", default=default_out)
    ap.add_argument("--gt-spp", type=int, default=256)
    args = ap.parse_args()
    st = Study([scene], out=args.output, subsets="1,4,7,10,13,16;all", poly_orders="-1,0-6",
               samples=str(samples), sh_bands="4", taus="planar,traced", gt_spp=args.gt_spp)
    run_study(st)
    print("report:", write_report(args.output, Path(args.output) / "report"))
