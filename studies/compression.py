"""Compression methods compared at equal bytes (issue 22): is the paper's polynomial the best use of memory?

On plane-121 (200 samples), bunny-1000 (800 samples) and the default sphere (its own samples), at
4 SH bands and planar tau, a study (:class:`furprt.reports.study.Study`) sweeps the transfer
compressions of :mod:`furprt.method.codecs` over the paper's layer subset and all layers, and
measures each row's image against the direct ground truth (noise-corrected RMSE over the object's
pixels, with its total standard error over 3 transfer seeds). From the saved images it also
measures each row against the image of the **uncompressed transfer of all layers** (the same
views and transfer samples: a paired difference, in which the view and transfer noise cancel).

It answers, per scene:

* at the paper's byte count (its cubic from 6 layers, float32: 1/4 of all layers uncompressed),
  which method has the least error (against the ground truth, and against the uncompressed image);
* how many bytes each method needs to reach the paper's error: against the ground truth, "not
  resolvably worse" (its RMSE at most the paper's plus 2 standard errors of the difference,
  sqrt(SE_a^2 + SE_b^2), which overstates the noise of rows sharing the ground truth and views:
  lenient), and against the uncompressed image, "as close to it as the paper's" (paired: strict).

    python studies/compression.py [SCENES...] [-o out/compression] [--resolution 64x64] [--gt-spp N]
                                  [--seed-replicates 3] [--results benchmarks/results]

Writes ``RESULTS/compression.json`` (every number below, with the command, commit, machine and load)
and ``RESULTS/compression.md`` (the README block, inserted by ``studies/readme_figures.py``). The
default size, 64x64, keeps a run affordable on a loaded 2-core machine; a rerun resumes the study
folders.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

CASES = {"plane-121": 200, "bunny-1000": 800, "sphere": None}
PAPER_SUBSET = "1,4,7,10,13,16"
PAPER = "poly:3"
#: the codecs swept (each on the paper's subset and on all layers)
CODECS = ("none,f16,u8,poly:1,poly:2,poly:3,poly:5,poly:1+f16,poly:2+f16,poly:3+f16,poly:2+u8,poly:3+u8,"
          "pca-layers:1,pca-layers:2,pca-layers:3,pca-layers:4,pca-layers:1+f16,pca-layers:2+f16,pca-layers:3+f16,"
          "pca-layers:2+u8,pca-layers:3+u8,cpca:8x2,cpca:16x4,cpca:32x4,cpca:32x8,cpca:16x4+f16,cpca:32x8+f16,"
          "cpca:32x4+u8")


def _num(v) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return float("nan")


def _paired(folder: Path, rows: list[dict]) -> dict:
    """key -> relative RMSE of the row's image against the all-layers uncompressed image, object pixels
    (the union of both images' coverage and the ground truth's, :func:`furprt.reports.metrics.object_mask`)."""
    from furprt.reports import layout
    from furprt.reports import metrics as M
    ref_row = next(r for r in rows if r["compress"] == "none" and r["subset"] == "all")
    ref = layout.load_image(layout.config_image(folder, ref_row["key"]))
    gt = layout.load_image(layout.gt_image(folder, ref_row["gt_hash"], "direct"))
    mask = M.object_mask(ref, gt)             # the rows share the views: the same coverage
    out = {}
    for r in rows:
        img = layout.load_image(layout.config_image(folder, r["key"]))
        d = (img.mean - ref.mean)[mask]
        m = float(np.mean(ref.mean[mask]))
        out[r["key"]] = float(np.sqrt(np.mean(d ** 2)) / m) if d.size and m > 0 else float("nan")
    return out


def _family(spec: str) -> str:
    from furprt.method.codecs import parse_compress
    return parse_compress(spec)[0]


def analyse(scene: str, folder: Path) -> dict:
    """The answer for one scene's study folder (rows: codec rows; paper; per-method bytes to reach it)."""
    from furprt.reports.results import ResultsTable, certified, total_se
    rows = [r for r in ResultsTable(folder).rows() if r.get("status") == "ok" and r.get("compress")]
    paired = _paired(folder, rows)
    paper = next(r for r in rows if r["compress"] == PAPER and r["subset"] == PAPER_SUBSET)
    unc = paper["uncompressed_bytes"]
    pe, pse, pp = certified(paper, "direct_rmse"), total_se(paper, "direct_rmse"), paired[paper["key"]]
    table = []
    for r in rows:
        e, se = certified(r, "direct_rmse"), total_se(r, "direct_rmse")
        sd = math.sqrt(se ** 2 + pse ** 2) if math.isfinite(se) and math.isfinite(pse) else float("nan")
        table.append({"compress": r["compress"], "subset": r["subset"], "family": _family(r["compress"]),
                      "bytes": int(r["bytes"]), "fraction": r["bytes"] / unc, "rmse": e, "rmse_se": se,
                      "at_floor": bool(r.get("direct_rmse_total_at_floor", r.get("direct_rmse_at_floor"))),
                      "vs_uncompressed_relrmse": paired[r["key"]],
                      "transfer_relrms": _num(r.get("compress_transfer_relrms")),
                      "encode_s": _num(r.get("compress_encode_s")), "decode_ms": _num(r.get("compress_decode_ms")),
                      "reaches_gt": bool(e <= pe + 2 * sd) if math.isfinite(sd) else bool(e <= pe),
                      "reaches_paired": bool(paired[r["key"]] <= pp)})
    table.sort(key=lambda t: (t["bytes"], t["compress"], t["subset"]))
    at = [t for t in table if t["bytes"] <= paper["bytes"]]
    best_gt = dict(min(at, key=lambda t: (t["rmse"], t["bytes"])))
    best_gt["diff_vs_paper"] = best_gt["rmse"] - pe
    best_gt["diff_se"] = math.sqrt(best_gt["rmse_se"] ** 2 + pse ** 2)
    best_gt["resolved"] = bool(abs(best_gt["diff_vs_paper"]) > 2 * best_gt["diff_se"])
    u = next(t for t in table if t["compress"] == "none" and t["subset"] == "all")
    du, su = best_gt["rmse"] - u["rmse"], math.sqrt(best_gt["rmse_se"] ** 2 + u["rmse_se"] ** 2)
    # closer to the ground truth than the uncompressed transfer itself: the codec's error offsets the method's own
    best_gt["offsets_method_error"] = bool(du < -2 * su)
    best_pair = min(at, key=lambda t: (t["vs_uncompressed_relrmse"], t["bytes"]))
    need = {}
    for fam in sorted({t["family"] for t in table}):
        ft = [t for t in table if t["family"] == fam]
        need[fam] = {k: (lambda hit: {"bytes": hit["bytes"], "fraction": hit["fraction"], "compress": hit["compress"],
                                      "subset": hit["subset"]} if hit else None)(
                         next((t for t in ft if t[k]), None)) for k in ("reaches_gt", "reaches_paired")}
    target = {k: min((v[k]["fraction"] for v in need.values() if v[k]), default=None)
              for k in ("reaches_gt", "reaches_paired")}
    r0 = paper
    return {"scene": scene, "folder": str(folder), "uncompressed_bytes": unc, "paper_bytes": int(paper["bytes"]),
            "paper_rmse": pe, "paper_rmse_se": pse, "uncompressed_rmse": u["rmse"], "uncompressed_rmse_se": u["rmse_se"], "paper_vs_uncompressed_relrmse": pp,
            "noise_floor": _num(r0.get("direct_rmse_raw_floor")), "object_pixels": r0.get("direct_object_pixels"),
            "resolution": r0.get("resolution"), "gt_spp": r0.get("gt_spp"), "samples": r0.get("samples"),
            "sh_bands": r0.get("sh_bands"), "n_vertices": r0.get("n_vertices"),
            "seed_replicates": r0.get("seed_replicates"), "rows_commits": sorted({str(r.get("commit")) for r in rows}),
            "rows_wall_s": float(sum(_num(r.get("wall_s")) for r in rows)),
            "rows_timed": [min(str(r.get("timed_at")) for r in rows), max(str(r.get("timed_at")) for r in rows)],
            "best_at_paper_bytes_gt": best_gt,
            "best_at_paper_bytes_paired": best_pair, "bytes_to_reach": need,
            "smallest_fraction_reaching": target, "rows": table}


def _f(x, nd=3):
    x = _num(x)
    return "-" if not math.isfinite(x) else f"{x:.{nd}g}"


def _frac(x):
    return "never" if x is None else f"1/{1 / x:.3g}"


def markdown(doc: dict) -> str:
    """The README block from the results JSON."""
    out = ["Transfer compressions of the same computed transfer, 4 SH bands, planar tau, at "
           f"{doc['resolution']} ({doc['seed_replicates']} transfer seeds). **Error vs GT**: noise-corrected RMSE of "
           "linear radiance over the object's pixels against the direct ground truth (± total standard error: pixels "
           "and transfer sampling); *reaches* = not resolvably worse than the paper's (at most its RMSE + 2 SE of the "
           "difference: lenient). **vs uncompressed**: relative RMSE against the image of the all-layers "
           "uncompressed transfer, same views and transfer samples (paired, no noise floor: strict); *reaches* = "
           "at most the paper's own. Bytes: everything the decoder reads (`furprt.method.codecs`).", ""]
    out += ["| scene | paper (poly:3, 6 layers) | least error vs GT at the paper's bytes | least vs uncompressed at "
            "the paper's bytes | smallest reaching the paper vs GT | smallest reaching the paper vs uncompressed |",
            "|---|---|---|---|---|---|"]
    for s in doc["scenes"]:
        g, p = s["best_at_paper_bytes_gt"], s["best_at_paper_bytes_paired"]

        def smallest(k):
            hits = [(v[k]["bytes"], v[k]) for v in s["bytes_to_reach"].values() if v[k]]
            if not hits:
                return "none"
            h = min(hits, key=lambda x: x[0])[1]
            return f"{h['compress']} ({h['subset']}): {h['bytes']} B, {_frac(h['fraction'])}"
        out.append(f"| {s['scene']} ({s['n_vertices']} vertices, {s['samples']} samples; {s['object_pixels']} px, "
                   f"{s['gt_spp']} spp) | {s['paper_bytes']} B (1/4): RMSE {_f(s['paper_rmse'], 4)} ± "
                   f"{_f(s['paper_rmse_se'], 2)}, vs uncompressed {_f(s['paper_vs_uncompressed_relrmse'])} | "
                   f"{g['compress']} ({g['subset']}, {g['bytes']} B): {_f(g['rmse'], 4)} ± {_f(g['rmse_se'], 2)}"
                   f"{' (at noise floor)' if g['at_floor'] else ''}, {_f(g['diff_vs_paper'], 2)} ± {_f(g['diff_se'], 2)} "
                   f"from the paper's ({'resolved' if g['resolved'] else 'not resolved'}) | {p['compress']} ({p['subset']}, {p['bytes']} B): "
                   f"{_f(p['vs_uncompressed_relrmse'])} | {smallest('reaches_gt')} | {smallest('reaches_paired')} |")
    out += ["", "Bytes each method needs to reach the paper's error (fraction of all layers uncompressed; "
            "vs GT / vs uncompressed):", "",
            "| method | " + " | ".join(s["scene"] for s in doc["scenes"]) + " |",
            "|---|" + "---|" * len(doc["scenes"])]
    fams = sorted({f for s in doc["scenes"] for f in s["bytes_to_reach"]})
    for fam in fams:
        cells = []
        for s in doc["scenes"]:
            v = s["bytes_to_reach"].get(fam, {})
            c = [f"{v[k]['compress']} {_frac(v[k]['fraction'])}" if v.get(k) else "never"
                 for k in ("reaches_gt", "reaches_paired")]
            cells.append(" / ".join(c))
        out.append(f"| {fam} | " + " | ".join(cells) + " |")
    off = [s for s in doc["scenes"] if s["best_at_paper_bytes_gt"]["offsets_method_error"]]
    for s in off:
        g = s["best_at_paper_bytes_gt"]
        out += ["", f"On {s['scene']}, {g['compress']} ({g['subset']}) is closer to the ground truth ({_f(g['rmse'], 4)} ± "
                    f"{_f(g['rmse_se'], 2)}) than the uncompressed transfer of all layers itself ({_f(s['uncompressed_rmse'], 4)}"
                    f" ± {_f(s['uncompressed_rmse_se'], 2)}) while {_f(100 * g['vs_uncompressed_relrmse'], 2)} % away from "
                    "its image: the codec's error offsets the method's own there, it is not a better transfer; the "
                    "error against the uncompressed image is the one that measures the compression."]
    tg = doc["target"]
    out += ["", f"Target (some method reaches the paper's error in at most 1/8 of the uncompressed bytes): vs GT "
                f"**{'met' if tg['gt'] else 'not met'}** on {tg['gt_scenes']}, vs uncompressed "
                f"**{'met' if tg['paired'] else 'not met'}** on {tg['paired_scenes']}.",
            "", f"_`{doc['command']}` — commit {doc['commit']}, {doc['date']}, {doc['machine']}, load average at start "
                f"{', '.join(f'{x:.2f}' for x in doc.get('load_average_at_start') or [])}; {doc['time_s']:.0f} s; rows "
                f"measured at commit {', '.join(sorted({c for s in doc['scenes'] for c in s['rows_commits']}))}, "
                f"{min(s['rows_timed'][0] for s in doc['scenes'])} to {max(s['rows_timed'][1] for s in doc['scenes'])} "
                f"({sum(s['rows_wall_s'] for s in doc['scenes']):.0f} s of row wall time); "
                "every row in `benchmarks/results/compression.json`, study folders under "
                f"`{doc['out']}/<scene>/`._"]
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scenes", nargs="*", help=f"of {', '.join(CASES)} (default: all three)")
    ap.add_argument("-o", "--out", default="out/compression", help="study folders (default: %(default)s)")
    ap.add_argument("--resolution", default="64x64", help="WxH (default: %(default)s)")
    ap.add_argument("--gt-spp", type=int, help="ground-truth spp (default: the scene's)")
    ap.add_argument("--seed-replicates", type=int, default=3, help="transfer seeds per row (default: %(default)s)")
    ap.add_argument("--codecs", default=CODECS, help="comma-separated codec specs (default: the full list)")
    ap.add_argument("--results", default=str(Path(__file__).resolve().parent.parent / "benchmarks" / "results"))
    a = ap.parse_args(argv)
    bad = [s for s in a.scenes if s not in CASES]
    if bad:
        ap.error(f"scenes {bad}: expected some of {', '.join(CASES)}")
    from furprt.io import atomic_write_json, atomic_write_text
    from furprt.provenance import git_commit, machine
    from furprt.reports.study import Study
    t0 = time.perf_counter()
    load = list(os.getloadavg())
    res = [int(x) for x in a.resolution.lower().split("x")]
    docs = []
    for scene in a.scenes or list(CASES):
        folder = Path(a.out) / scene
        st = Study([scene], out=folder, subsets=f"{PAPER_SUBSET};all", compress=a.codecs, sh_bands=[4],
                   samples=None if CASES[scene] is None else [CASES[scene]], taus="planar", modes=["direct"],
                   resolution=res, gt_spp=a.gt_spp, metrics=["rmse"], seed_replicates=a.seed_replicates,
                   progress=sys.stderr.isatty(), frames=3)
        st.run()
        docs.append(analyse(scene, folder))
        print(f"{scene}: done ({time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    eighth = lambda k: [s["scene"] for s in docs if s["smallest_fraction_reaching"][k] is not None
                        and s["smallest_fraction_reaching"][k] <= 1 / 8 + 1e-12]
    doc = {"command": "python studies/compression.py " + " ".join(argv if argv is not None else sys.argv[1:]),
           "commit": git_commit(), "date": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()),
           "machine": f"{machine()['cpu']}, {os.cpu_count()} cores", "load_average_at_start": load,
           "load_average_at_end": list(os.getloadavg()), "time_s": time.perf_counter() - t0, "out": a.out,
           "resolution": a.resolution, "seed_replicates": a.seed_replicates, "codecs": a.codecs.split(","),
           "scenes": docs,
           "target": {"gt": bool(eighth("reaches_gt")), "gt_scenes": ", ".join(eighth("reaches_gt")) or "none",
                      "paired": bool(eighth("reaches_paired")),
                      "paired_scenes": ", ".join(eighth("reaches_paired")) or "none"}}
    out = Path(a.results)
    atomic_write_json(out / "compression.json", doc)
    atomic_write_text(out / "compression.md", markdown(doc) + "\n")
    print(markdown(doc))


if __name__ == "__main__":
    main()
