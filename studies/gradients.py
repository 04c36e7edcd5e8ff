"""Where the method's gradients fail (``furprt.reports.gradstudy``): writes the study's results.

    python studies/gradients.py [--quick] [--out benchmarks/results]

writes ``gradients.json`` and ``gradients.md``; ``python studies/readme_figures.py`` then puts
the README's ``figures:gradients`` block from the JSON. ``furprt study --gradients`` runs the same.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    from furprt.reports.gradstudy import run, table, write
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="8x8, one alpha, 32 spp (a smoke run)")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    a = ap.parse_args(argv)
    doc = run(a.quick)
    write(doc, a.out, a.quick)
    print(table(doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
