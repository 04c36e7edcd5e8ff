"""Shared helpers of the study scripts: what a study's output records and how its README block is replaced.

A study script (``python studies/NAME.py``) imports this module from its own folder (the script's
folder is first on ``sys.path``), as the benchmarks import ``benchmarks/_common.py``.
"""
from __future__ import annotations

import os
import platform
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


def run_info(command: str) -> dict:
    """What every study's JSON records about its run: the command, the commit, the date and the machine.

    Parameters
    ----------
    command : str
        The command line that made the figures.

    Returns
    -------
    dict
        ``command``, ``commit`` (``-dirty`` when tracked files differ), ``date`` (UTC), ``machine``
        (processor and core count) and ``load_average_at_start``.
    """
    from furprt.provenance import git_commit
    return {"command": command, "commit": git_commit(), "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
            "load_average_at_start": [round(x, 2) for x in os.getloadavg()]}


def readme_block(readme, body: str, name: str) -> None:
    """Replace the README's ``<!-- figures:NAME -->`` block with ``body`` (atomically; the same blocks
    ``studies/readme_figures.py`` fills).

    Parameters
    ----------
    readme : str or pathlib.Path
        The README file.
    body : str
        The block's new content (Markdown).
    name : str
        The block's name.

    Raises
    ------
    SystemExit
        The README has no such block (nothing is written).
    """
    from furprt.io import atomic_write_text
    readme = Path(readme)
    pat = re.compile(rf"(<!-- figures:{re.escape(name)} -->\n)(.*?)(<!-- /figures:{re.escape(name)} -->)", re.S)
    text = readme.read_text()
    if not pat.search(text):
        raise SystemExit(f"{readme}: no <!-- figures:{name} --> block")
    atomic_write_text(readme, pat.sub(lambda m: m.group(1) + body.rstrip() + "\n" + m.group(3), text))
    print(f"updated {readme}", file=sys.stderr)
