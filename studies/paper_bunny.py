"""Error study of the paper's Fig. 5 bunny (986 vertices, 800 samples): the paper's layer subset against all layers,
polynomial orders 0-6 (and uncompressed), against both ground truths, with the path tracer's
time-to-error curve, the error budget and the HTML report.

    python studies/paper_bunny.py [-o out/paper-bunny]

Interrupt it at any time: a rerun resumes where it stopped.
"""
import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from reports.cli import run_full_study  # noqa: E402
from reports.html import write_report  # noqa: E402
from reports.study import Study  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-o", "--output", default="out/paper-bunny")
    ap.add_argument("--gt-spp", type=int, default=256)
    args = ap.parse_args()
    st = Study(["bunny-1000"], out=args.output, subsets="1,4,7,10,13,16;all", poly_orders="-1,0-6",
               samples="800", sh_bands="4", taus="planar,traced", gt_spp=args.gt_spp)
    run_full_study(st)
    print("report:", write_report(args.output, Path(args.output) / "report"))


if __name__ == "__main__":
    main()
