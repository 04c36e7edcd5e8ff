"""The issue-17 case, measured on a `furprt demo` folder: the demo's best compressed row (lowest
direct RMSE; subset 1,16 at order 1 in the 2026-12-18 demo) reads better than all 16 layers without a
polynomial. The error budget's comparison (``furprt.reports.run.best_comparison``: only the layer
subset and the polynomial switched, the other approximations held on, at the budget's 24x24 over 4
seed replicates) says which interaction makes it so, or that it is noise.

    python studies/demo_best_comparison.py [out/demo] [-o benchmarks/results]

Reads the demo folder's rows (nothing is re-measured but the comparison's 4 sets per replicate) and
writes ``demo_best_comparison.json`` and ``.md`` (command, commit, machine, date) into the output
folder.
"""
import argparse
import json
import sys
import time
from pathlib import Path


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("demo", nargs="?", default="out/demo", help="a `furprt demo` folder (default: %(default)s)")
    ap.add_argument("-o", "--out", default="benchmarks/results", help="folder (default: %(default)s)")
    args = ap.parse_args()
    from furprt.io import atomic_write_json, atomic_write_text
    from furprt.provenance import git_commit, machine, utc_stamp
    from furprt.reports.run import best_comparison as _best_comparison
    from furprt.reports.study import Study
    # the demo's own sweep (furprt.cli.study.cmd_demo), so the folder's rows are read, not measured again
    st = Study(["sphere"], out=args.demo, subsets="1,4,7,10,13,16;1,6,11,16;1,16;all", poly_orders="0-5",
               sh_bands="2,4,6", samples="64,256", progress=False)
    ok = [r for r in st.rows() if r.get("status") == "ok"]
    t0 = time.perf_counter()
    b = _best_comparison(st, ok, "sphere", {"resolution": None})
    if b is None:
        sys.exit(f"{args.demo}: no compressed vertex row")
    doc = {"command": "python studies/demo_best_comparison.py " + " ".join(sys.argv[1:]), "commit": git_commit(),
           "machine": machine(), "date": utc_stamp(), "demo_rows": len(ok), "time_s": time.perf_counter() - t0, **b}
    out = Path(args.out)
    atomic_write_json(out / "demo_best_comparison.json", doc)
    c = b["comparison"]
    lines = [f"# The demo's best compressed row against all layers without a polynomial", "",
             f"Row {b['row']} ({c['config']['subset']}, order {c['config']['poly_order']}, {c['config']['sh_bands']} "
             f"bands, {c['config']['samples']} samples, {c['config']['tau']} tau): direct RMSE {b['direct_rmse']:.5g} "
             f"± {b['direct_rmse_total_se']:.2g} (total SE) in the demo's table.", "",
             f"Comparison at {b['resolution'][0]}x{b['resolution'][1]} ({b['object_pixels']} object pixels), "
             f"{b['replicates']} seed replicates, {', '.join(b['held_on'])} held on: {c['explanation']}.", "",
             "| set | dividend (MSE) | SE | sigmas |", "|---|---|---|---|"]
    lines += [f"| {' x '.join(t['set'])} | {t['dividend']:.3g} | {t['se']:.2g} | {t['sigmas']:.1f} |"
              for t in c["dividends"]]
    m = doc["machine"]
    lines += ["", f"_`{doc['command']}` — commit {doc['commit']}, {doc['date']}, {m.get('cpu', '?')}, "
                  f"{m.get('cores', '?')} cores; {doc['time_s']:.0f} s._", ""]
    atomic_write_text(out / "demo_best_comparison.md", "\n".join(lines))
    print(json.dumps({k: c[k] for k in ("difference", "difference_se", "joint_interaction", "explanation")}))


if __name__ == "__main__":
    main()
