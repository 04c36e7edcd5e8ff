"""The report's size budget (issue 20): index.html < 2 MB and the folder < 20 MB for the default
study (``furprt demo``: 144 configurations at the scene's 128x128) at its default size.

    python benchmarks/bench_report_size.py out/demo            # a demo's study folder

writes the report to a temporary folder and records, in benchmarks/results/report_size.{json,md},
the bytes of index.html, of the image files (EXR + browser payloads) and of the whole folder,
with the study folder's row counts and image size.
"""
from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from _common import record

INDEX_BUDGET, FOLDER_BUDGET = 2_000_000, 20_000_000


def measure(study: Path, out: Path) -> dict:
    """Write the report of ``study`` to ``out`` and return its sizes (bytes) and the time taken (s)."""
    from furprt.reports.html import build_report
    t0 = time.perf_counter()
    res = build_report(study, out)
    dt = time.perf_counter() - t0
    files = [p for p in out.rglob("*") if p.is_file()]
    rows = [json.loads(ln) for ln in (study / "results.jsonl").read_text().splitlines() if ln.strip()]
    return {"study": str(study), "rows": len(rows), "ok_rows": sum(r.get("status") == "ok" for r in rows),
            "resolution": sorted({str(r.get("resolution")) for r in rows}),
            "index_html_bytes": (out / "index.html").stat().st_size,
            "img_exr_bytes": sum(p.stat().st_size for p in files if p.parent.name == "img" and p.suffix == ".exr"),
            "img_js_bytes": sum(p.stat().st_size for p in files if p.parent.name == "img" and p.suffix == ".js"),
            "folder_bytes": sum(p.stat().st_size for p in files), "files": len(files), "write_s": round(dt, 1),
            "warnings": len(res["warnings"])}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("study", type=Path, help="a study folder (the demo's: out/demo)")
    ap.add_argument("--keep", type=Path, metavar="DIR", help="write the report here and keep it (default: a temporary "
                    "folder)")
    args = ap.parse_args()
    if args.keep:
        m = measure(args.study, args.keep)
    else:
        with tempfile.TemporaryDirectory() as d:
            m = measure(args.study, Path(d) / "report")
    m["index_within_budget"] = m["index_html_bytes"] < INDEX_BUDGET
    m["folder_within_budget"] = m["folder_bytes"] < FOLDER_BUDGET
    print(json.dumps(m, indent=2))
    record("report_size", [m], {"budget": f"index.html < {INDEX_BUDGET} B, folder < {FOLDER_BUDGET} B"})


if __name__ == "__main__":
    main()
