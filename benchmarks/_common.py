"""Shared helpers of the benchmark scripts: where figures go and what they record."""
from __future__ import annotations

import shlex
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
RESULTS = ROOT / "benchmarks" / "results"


def record(name: str, rows: list[dict], extra: dict | None = None) -> Path:
    from furprt.io import atomic_write_json, atomic_write_text
    from furprt.provenance import git_commit, machine, versions
    doc = {"benchmark": name, "date": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
           "command": " ".join(shlex.quote(a) for a in [Path(sys.executable).name] + sys.argv),
           "machine": machine(), "versions": versions(), "commit": git_commit(), "rows": rows}
    doc.update(extra or {})
    p = atomic_write_json(RESULTS / f"{name}.json", doc)
    # a markdown table beside it
    keys = list(rows[0].keys()) if rows else []
    lines = [f"# {name}", "", f"- date: {doc['date']}", f"- command: `{doc['command']}`",
             f"- machine: {doc['machine']['cpu']}, {doc['machine']['cores']} cores", f"- commit: {doc['commit']}",
             f"- versions: mitsuba {doc['versions'].get('mitsuba')}, drjit {doc['versions'].get('drjit')}, "
             f"{doc['versions'].get('libllvm')}", ""]
    for k, v in (extra or {}).items():
        lines.append(f"- {k}: {v}")
    lines += ["", "| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        lines.append("| " + " | ".join(_fmt(r[k]) for k in keys) + " |")
    atomic_write_text(RESULTS / f"{name}.md", "\n".join(lines) + "\n")
    return p


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def table(rows: list[dict]) -> str:
    keys = list(rows[0].keys())
    w = {k: max(len(k), *(len(_fmt(r[k])) for r in rows)) for k in keys}
    out = ["  ".join(k.ljust(w[k]) for k in keys)]
    for r in rows:
        out.append("  ".join(_fmt(r[k]).ljust(w[k]) for k in keys))
    return "\n".join(out)
