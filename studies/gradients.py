"""Where the method's gradients fail (``furprt.reports.gradstudy``): writes the study's results.

    python studies/gradients.py [--quick] [--out benchmarks/results]
    python studies/gradients.py --band-limit [--out benchmarks/results] [--readme README.md]

writes ``gradients.json`` and ``gradients.md``; ``python studies/readme_figures.py`` then puts
the README's ``figures:gradients`` block from the JSON. ``furprt study --gradients`` runs the same.
``--band-limit`` runs only the isolation of the alpha derivative's disagreement at alpha 10
(:func:`furprt.reports.gradstudy.band_limit_rows`: more SH bands, and a band-limited light) into
``gradients_band_limit.{json,md}`` and, with ``--readme``, the README's ``figures:gradients-band-limit``
block.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def band_limit_markdown(doc: dict) -> str:
    """The isolation's table and provenance (Markdown)."""
    lines = ["| light | SH bands | agrees | z mean | z L2 | rel. L2 error | cosine |", "|---|---|---|---|---|---|---|"]
    for r in doc["rows"]:
        lines.append(f"| {r['light']} | {r['bands']} | {'yes' if r['agree'] else '**no**'} | {r['z_mean']:+.1f} | "
                     f"{r['z_l2']:+.1f} | {r['rel_l2']:.3g} ± {r['rel_l2_se']:.2g} | {r['cosine']:.4f} ± {r['cosine_se']:.1g} |")
    alpha = ", ".join(sorted({f"{r['alpha']:g}" for r in doc["rows"]}))
    lines.append(f"\n_`fur.alpha` at alpha {alpha}, every approximation of the transfer off (points, all layers, traced tau); "
                 f"plane-121 made large (size 8) at 12 x 12, ground-truth derivative 256 spp under the same light, "
                 f"method 8 view groups, 64 directions; object pixels, all channels; `{doc['command']}` — commit "
                 f"{doc['commit']}, {doc['date']}, {doc['machine']}; {doc['time_s']} s_")
    return "\n".join(lines)


def _band_limit(a) -> int:
    """``--band-limit``: the isolation run, its files and README block."""
    import json
    import time
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from _common import readme_block, run_info
    from furprt.io import atomic_write_text
    from furprt.reports.gradstudy import band_limit_rows
    t0 = time.time()
    doc = dict(run_info("python studies/gradients.py --band-limit"), rows=band_limit_rows(progress=True))
    doc["time_s"] = round(time.time() - t0, 1)
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "gradients_band_limit.json", json.dumps(doc, indent=1, default=str))
    md = band_limit_markdown(doc)
    atomic_write_text(out / "gradients_band_limit.md", "# Gradient study: the band-limit isolation\n\n" + md + "\n")
    if a.readme:
        readme_block(a.readme, md, "gradients-band-limit")
    print(md)
    return 0


def main(argv=None) -> int:
    from furprt.reports.gradstudy import run, table, write
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="8x8, one alpha, 32 spp (a smoke run)")
    ap.add_argument("--band-limit", action="store_true",
                    help="only the isolation of the alpha derivative at alpha 10 (SH bands, band-limited light)")
    ap.add_argument("--readme", help="with --band-limit: replace this README's figures:gradients-band-limit block")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    a = ap.parse_args(argv)
    if a.readme and not a.band_limit:
        ap.error("--readme is for --band-limit (the study's own block is written by studies/readme_figures.py)")
    if a.band_limit:
        return _band_limit(a)
    doc = run(a.quick)
    write(doc, a.out, a.quick)
    print(table(doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
