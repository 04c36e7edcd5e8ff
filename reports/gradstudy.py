"""The gradient study: where the method's gradients fail, against the ground truth's.

For each alpha and parameter, one ground-truth derivative (forward AD through the ``furprt``
integrator, ``direct`` mode) is compared (``furprt.reports.gradcheck.compare_derivatives``:
object pixels, all channels) with the method's derivative in each configuration: every
approximation off (per-point transfer, all layers, no polynomial, traced tau), then one
approximation at a time: vertex transfer, the paper's layer subset with polynomial orders 3
and 1, planar tau, fewer SH bands. A configuration gives gradients a fit can trust where the
check agrees (|z_mean| < 3 and z_l2 < 3) with a small smallest-visible error.

Run by ``python studies/gradients.py`` and ``furprt study --gradients`` (both write
``gradients.json`` and ``gradients.md``: machine, command, commit, figures); the README's
``figures:gradients`` block is made from the JSON by ``studies/readme_figures.py``.
"""
from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

from furprt.model.params import PAPER_SUBSET

from .gradcheck import compare_derivatives, study_table as table


#: The scene: the paper's plane made large (edges out of view), its own pattern and map.
SCENE = "plane-121"
BASE = {"mesh.size": 8.0, "mesh.resolution": 41}
#: (name, method settings): every approximation off, then one at a time.
CONFIGS = [
    ("all off (points, all layers, traced)", {"transfer_at": "points", "subset": "all", "poly_order": -1,
                                              "tau": "traced", "sh_bands": 4}),
    ("vertex transfer", {"transfer_at": "vertices", "subset": "all", "poly_order": -1, "tau": "traced", "sh_bands": 4}),
    ("vertex, paper subset, order 3", {"transfer_at": "vertices", "subset": PAPER_SUBSET, "poly_order": 3,
                                       "tau": "traced", "sh_bands": 4}),
    ("vertex, paper subset, order 1", {"transfer_at": "vertices", "subset": PAPER_SUBSET, "poly_order": 1,
                                       "tau": "traced", "sh_bands": 4}),
    ("vertex, planar tau", {"transfer_at": "vertices", "subset": "all", "poly_order": -1, "tau": "planar",
                            "sh_bands": 4}),
    ("vertex, 2 SH bands", {"transfer_at": "vertices", "subset": "all", "poly_order": -1, "tau": "traced",
                            "sh_bands": 2}),
]
PARAMS = ["fur.alpha", "materials.fur_albedo_tip", "lighting.sh[6]"]


#: The band-limit isolation (:func:`band_limit_rows`): the alpha derivative at alpha 10, every approximation off,
#: under the plane's map at 4, 6 and 8 SH bands and under the band-limited light at 3 (SH truncation no approximation).
BAND_LIMIT_CASES = [("plane's map", 4), ("plane's map", 6), ("plane's map", 8), ("band-limited light", 3)]

__all__ = ["run", "table", "write", "band_limit_rows", "CONFIGS", "PARAMS", "BAND_LIMIT_CASES"]


def _commit() -> str:
    try:
        here = Path(__file__).resolve().parent
        return subprocess.run(["git", "-C", str(here), "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True).stdout.strip() or "?"
    except OSError:
        return "?"


def run(quick: bool = False, progress: bool = True, command: str = "python studies/gradients.py") -> dict:
    """Run the study.

    Parameters
    ----------
    quick : bool
        8 x 8 pixels, one alpha, 32 spp (a smoke run).
    progress : bool
        Progress bars and one line per check on stderr.
    command : str
        Recorded as the command that ran it.

    Returns
    -------
    dict
        The JSON document: provenance and rows (alpha, param, config, figures).

    Examples
    --------
    >>> doc = run(quick=True)          # doctest: +SKIP
    """
    from furprt.errors import ParameterError
    from furprt.groundtruth.derivative import gt_derivative
    from furprt.method.derivative import derivative
    from furprt.model.spec import load_scene
    res = [8, 8] if quick else [12, 12]
    spp, groups, samples = (32, 4, 16) if quick else (256, 8, 64)
    alphas = [25.0] if quick else [10.0, 40.0]
    rows = []
    t0 = time.time()
    for alpha in alphas:
        s = load_scene(SCENE, dict(BASE, **{"camera.resolution": res, "fur.alpha": alpha}))
        for prm in PARAMS:
            gd = gt_derivative(s, prm, spp=spp, seed=1, progress=progress)
            for name, cfg in CONFIGS:
                row = {"alpha": alpha, "param": prm, "config": name, "settings": dict(cfg, samples=samples)}
                try:
                    md = derivative(s, prm, dict(cfg, samples=samples), groups=groups, seed=2)
                except ParameterError as e:         # e.g. an SH coefficient beyond the config's bands
                    row["skipped"] = str(e)
                    rows.append(row)
                    continue
                r = compare_derivatives(md.mean, md.variance, gd.mean, gd.variance, md.coverage > 0,
                                        cm=md.covariance, cg=gd.covariance)
                row.update({k: v for k, v in r.items()})
                rows.append(row)
                if progress:
                    print(f"alpha {alpha:g} {prm:26s} {name:38s} agree={r['agree']!s:5s} z_mean {r['z_mean']:+6.2f} "
                          f"z_l2 {r['z_l2']:+7.2f} cos {r['cosine']:.3f} rel {r['rel_l2']:.3f}", file=sys.stderr)
    from furprt.provenance import versions
    return {"command": command + (" --quick" if quick else ""), "commit": _commit(),
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "machine": {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count()},
            "versions": {k: v for k, v in versions().items() if k in ("mitsuba", "drjit", "furprt")},
            "load_average_at_start": list(os.getloadavg()), "time_s": round(time.time() - t0, 1),
            "scene": SCENE, "overrides": BASE, "resolution": res, "gt_spp": spp, "groups": groups,
            "samples": samples, "rows": rows}


def write(doc: dict, folder, quick: bool = False) -> list:
    """Write ``gradients[-quick].json`` and ``.md`` into ``folder`` (atomic); returns the paths.

    Parameters
    ----------
    doc : dict
    folder : path
    quick : bool

    Returns
    -------
    list of pathlib.Path
    """
    from furprt.io import atomic_write_text
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    stem = "gradients-quick" if quick else "gradients"
    a = atomic_write_text(out / f"{stem}.json", json.dumps(doc, indent=1, default=str))
    b = atomic_write_text(out / f"{stem}.md", f"# Gradient study\n\n`{doc['command']}`, commit {doc['commit']}, "
                                             f"{doc['date']}, {doc['machine']}, {doc['versions']}, {doc['time_s']} s; "
                                             f"scene {doc['scene']} {doc['overrides']} at {doc['resolution']}, GT "
                                             f"{doc['gt_spp']} spp, method {doc['groups']} view groups, "
                                             f"{doc['samples']} transfer directions.\n\n{table(doc)}\n")
    return [a, b]


def band_limit_rows(alpha: float = 10.0, progress: bool = False, cases=BAND_LIMIT_CASES,
                    derivatives: dict | None = None) -> list[dict]:
    """Where the alpha derivative's disagreement at low alpha comes from: the study's first configuration
    (every approximation of the transfer off) at ``alpha``, under the plane's map with more and more SH
    bands and under the validations' band-limited light (:func:`furprt.model.lighting.write_quadratic_light`,
    which 3 bands hold exactly), each against the ground truth's derivative under the same light (the
    study's sizes: 12 x 12, 256 spp, 8 view groups, 64 directions).

    Parameters
    ----------
    alpha : float
    progress : bool
        One line per case on stderr.
    cases : sequence of (light, bands)
        ``light`` "plane's map" or "band-limited light".
    derivatives : dict, optional
        Filled with ``(light, bands) -> (method derivative, GT derivative, mask)`` (for controls).

    Returns
    -------
    list of dict
        Per case: light, bands and :func:`~furprt.reports.gradcheck.compare_derivatives`' figures.

    Examples
    --------
    >>> rows = band_limit_rows()          # doctest: +SKIP
    """
    from furprt.groundtruth.derivative import gt_derivative
    from furprt.method.derivative import derivative
    from furprt.model.lighting import write_quadratic_light
    from furprt.model.spec import load_scene
    lights = {"plane's map": {}, "band-limited light": {"lighting.kind": "envmap",
                                                        "lighting.path": str(write_quadratic_light())}}
    cfg = dict(CONFIGS[0][1], samples=64)
    rows, gts = [], {}
    for light, bands in cases:
        s = load_scene(SCENE, dict(BASE, **{"camera.resolution": [12, 12], "fur.alpha": alpha}, **lights[light]))
        if light not in gts:
            gts[light] = gt_derivative(s, "fur.alpha", spp=256, seed=1, progress=False)
        gd = gts[light]
        md = derivative(s, "fur.alpha", dict(cfg, sh_bands=bands), groups=8, seed=2)
        r = compare_derivatives(md.mean, md.variance, gd.mean, gd.variance, md.coverage > 0,
                                cm=md.covariance, cg=gd.covariance)
        rows.append(dict({"light": light, "bands": bands, "alpha": alpha}, **r))
        if derivatives is not None:
            derivatives[(light, bands)] = (md, gd, md.coverage > 0)
        if progress:
            print(f"alpha {alpha:g} {light} {bands} bands: agree={r['agree']} z_mean {r['z_mean']:+.2f} "
                  f"z_l2 {r['z_l2']:+.2f}", file=sys.stderr)
    return rows
