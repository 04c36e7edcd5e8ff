"""The sections of the studies beyond the paper (issue 21) in a report: each reads one study script's
JSON from the results folder (``python studies/NAME.py --out FOLDER``) and shows its tables, with every
figure's standard error and what it is (metric, region, reference, noise), its command, commit and
date, and an inline SVG chart (:mod:`.charts`):

* :func:`length_alpha_section`: ``length_alpha.json`` (``studies/length_alpha.py``, fur length and alpha
  without recompute);
* :func:`rotation_section`: ``rotation.json`` (``studies/rotation.py``, object rotation without recompute);
* :func:`interreflection_section`: ``interreflection.json`` (``studies/interreflection.py``, the bounce passes).

A study's results folder holding one of these files gets its section (:func:`study_sections`); a folder
holding only these files is reported on its own page (:func:`studies_report`).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from .charts import chart_interreflection, chart_rotation
from .common import E

__all__ = ["STUDY_FILES", "length_alpha_section", "rotation_section", "interreflection_section", "study_sections",
           "is_studies_folder", "studies_report", "bounce_share"]

#: The studies' JSON files a results folder may hold (each gets its section).
STUDY_FILES = ("length_alpha.json", "rotation.json", "interreflection.json")


def _pm(v, se, f=".3g", g=".2g") -> str:
    """``v ± se`` (HTML); without a finite SE (:mod:`furprt.reports.metrics` gives none where the
    corrected MSE is not resolved from the noise), the value is marked as at the noise floor."""
    if se is None or not math.isfinite(se):
        from ..metrics import DETECT_SIGMAS
        return f"{format(v, f)} (at the noise floor: its MSE within {DETECT_SIGMAS:g} SE of 0; no SE)"
    return f"{format(v, f)} &plusmn; {format(se, g)}"


def _read(folder, name: str, expected: str, build):
    """``build(doc)`` of ``folder/name``'s JSON, or '' where the folder holds no such file.

    Raises
    ------
    furprt.errors.InputError
        The file is there but not the study's output (named, with ``expected``).
    """
    from furprt.errors import InputError
    p = Path(folder) / name
    if not p.is_file():
        return ""
    script = "studies/" + name.replace(".json", ".py")
    try:
        return build(json.loads(p.read_text()))
    except (OSError, ValueError, KeyError, TypeError, AttributeError, IndexError) as e:
        raise InputError(f"{p}: not the output of {script} ({e!r}); expected its {name} ({expected})") from None


def _run(doc) -> str:
    """The study's command, commit, date and machine (HTML)."""
    return (f'<code>{E(str(doc.get("command", "")))}</code>, commit {E(str(doc.get("commit", "")))}, '
            f'{E(str(doc.get("date", "")))}, {E(str(doc.get("machine", "")))}')


def length_alpha_section(folder) -> str:
    """Markup for a report: the error against fur length and alpha of the fitted transfer
    (:mod:`furprt.method.paramfit`) and of a recompute, from ``folder/length_alpha.json``
    (``python studies/length_alpha.py --out FOLDER``), with its chart ``length_alpha.svg`` inline when
    present; '' if the folder holds no such JSON.

    Parameters
    ----------
    folder : path

    Returns
    -------
    str

    Raises
    ------
    furprt.errors.InputError
        ``length_alpha.json`` is present but not the study's output (named, with what was expected).

    Examples
    --------
    >>> length_alpha_section("/nonexistent")
    ''
    """
    svg_p = Path(folder) / "length_alpha.svg"
    svg = svg_p.read_text() if svg_p.is_file() else ""
    svg = svg[svg.find("<svg"):] if "<svg" in svg else ""

    def build(doc):
        rows = [(c["scene"], c["tau"], r) for c in doc["configs"] for r in c["rows"]]
        cells = "".join(f"<tr><td>{E(str(s))} ({E(str(t))})</td><td>{r['length']:.4g}</td>"
                        f"<td>{r['alpha']:.4g}</td><td>{_pm(r['fit']['rmse'], r['fit']['rmse_se'], '.4g')}</td>"
                        f"<td>{_pm(r['recompute']['rmse'], r['recompute']['rmse_se'], '.4g')}</td>"
                        f"<td>{'yes' if r.get('within') else 'no'}</td></tr>" for s, t, r in rows)
        return (f'<section id="length-alpha"><h2>Fur length and alpha without recompute</h2><p>'
                f'{E(str(doc.get("metric", "")))}; {E(str(doc.get("region", "")))}; against '
                f'{E(str(doc.get("reference", "")))}; {_run(doc)}.</p><div class="chart">{svg}</div>'
                f'<table><tr><th>configuration</th><th>length</th><th>alpha</th><th>fit RMSE</th>'
                f'<th>recompute RMSE</th><th>within bound</th></tr>{cells}</table></section>')
    return _read(folder, "length_alpha.json", "configs, each with rows of length, alpha, fit and recompute RMSE", build)


def _rotation_tables(doc) -> str:
    """The rotation study's tables: each angle against the unrotated level, the controls, the paper's rows."""
    sig = doc["sigmas"]
    head = (f"<tr><th>rotation about ({E(', '.join(f'{a:g}' for a in doc['axis']))})</th><th>relMSE vs rotated GT "
            f"&plusmn; SE</th><th>vs unrotated (combined SE)</th><th>agrees within {sig:g} SE</th><th>pixels</th></tr>")
    rows = "".join(f"<tr><td>{r['degrees']:g} deg</td><td>{_pm(r['relmse'], r['relmse_se'])}</td><td>{r['z']:+.1f} SE</td>"
                   f"<td>{'yes' if r['same'] else '<b>NO</b>'}</td><td>{r['pixels']}</td></tr>" for r in doc["rows"])
    ctl = ""
    for name in dict.fromkeys(c["control"] for c in doc["controls"]):
        cs = [c for c in doc["controls"] if c["control"] == name]
        fail = [f"{c['degrees']:g}" for c in cs if not c["same"]]
        ctl += (f"<tr><td>{E(name)}</td><td>{', '.join(fail) or '<b>none</b>'} of {len(cs)}</td>"
                f"<td>{min(abs(c['z']) for c in cs):.1f} SE</td></tr>")
    out = (f"<table>{head}{rows}</table><h3>Controls (each must fail: differ from the unrotated level by more "
           f"than {sig:g} SE)</h3><table><tr><th>control</th><th>angles failing</th><th>smallest shift</th></tr>"
           f"{ctl}</table>")
    if doc.get("vertex_rows"):
        v0 = doc["vertex_rows"][0]
        out += (f"<h3>The paper's method, reported, not asserted</h3><p>Vertex transfer: layers "
                f"{E(str(v0['subset']))}, order {E(str(v0['poly_order']))}, {E(str(v0['tau']))} tau, precomputed "
                f"once for the unrotated object; the same rotated ground truths, metric and region.</p><table><tr>"
                f"<th>rotation</th><th>relMSE vs rotated GT &plusmn; SE</th><th>vs unrotated</th></tr>"
                + "".join(f"<tr><td>{r['degrees']:g} deg</td><td>{_pm(r['relmse'], r['relmse_se'])}</td>"
                          f"<td>{r['z']:+.1f} SE</td></tr>" for r in doc["vertex_rows"]) + "</table>")
    if doc.get("rotation_cost"):
        rc = doc["rotation_cost"]
        out += (f"<p>Turning the lighting (<code>object_lighting</code>, {rc['bands']} bands): "
                f"{1e3 * rc['seconds']:.2f} ms per lighting change (median of 20, wall clock), on top of the "
                f"frame's relight.</p>")
    return out


def rotation_section(folder) -> str:
    """Markup for a report: object rotation without recompute (issue 21), from ``folder/rotation.json``
    (``python studies/rotation.py --out FOLDER``): each angle's noise-corrected relMSE (± SE) against the
    ground truth rendered with the rotated mesh, against the unrotated level, the controls that must fail
    with their smallest shift, the paper's vertex-transfer rows, the cost of turning the lighting, and
    the chart (:func:`chart_rotation`); '' if the folder holds no such JSON.

    Parameters
    ----------
    folder : path

    Returns
    -------
    str

    Raises
    ------
    furprt.errors.InputError
        ``rotation.json`` is present but not the study's output (named, with what was expected).

    Examples
    --------
    >>> rotation_section("/nonexistent")
    ''
    """
    def build(doc):
        st = doc["settings"]
        return (f'<section id="rotation"><h2>Object rotation without recompute</h2><p>The method relights the '
                f'unrotated object\'s transfer under the lighting turned by the inverse rotation; the reference is '
                f'rendered with the rotated mesh. Metric: {E(str(doc["metric"]))}; region: {E(str(doc["region"]))}; '
                f'reference: {E(str(doc["reference"]))}. A rotated error agrees when it is within {doc["sigmas"]:g} '
                f'combined standard errors of the unrotated one. {st["resolution"]}x{st["resolution"]} pixels, '
                f'{st["groups"]} view groups x {st["pixel_samples"]} sub-pixel samples, {st["samples"]} directions '
                f'per point, ground truth {st["spp"]} spp; {_run(doc)}; {doc["time_s"]} s.</p>'
                f'<div class="chart{" wide" if doc.get("vertex_rows") else ""}">{chart_rotation(doc)}</div>'
                f'{_rotation_tables(doc)}</section>')
    return _read(folder, "rotation.json", "axis, sigmas, settings, rows and controls of relMSE with its SE per angle",
                 build)


def bounce_share(sd, r) -> tuple[float, float]:
    """The light the N passes add, (D_0 - D_N), as a share of the ground truth's interreflection
    D_GT = mean lum(full - direct), and its SE (the three means taken as independent).

    Parameters
    ----------
    sd : dict
        One scene of ``interreflection.json`` (``rows``, ``gt_full_over_direct``).
    r : dict
        One of its rows (N = ``r["bounces"]``).

    Returns
    -------
    (float, float)
        The share and its standard error (0 and 0 at N = 0).

    Examples
    --------
    >>> d = lambda m, s: {"mean_diff": m, "mean_diff_se": s}
    >>> sd = {"rows": [{"full": d(0.01, 0.0)}, {"full": d(0.002, 0.0)}], "gt_full_over_direct": d(0.01, 0.0)}
    >>> round(bounce_share(sd, sd["rows"][1])[0], 6)
    0.8
    """
    import numpy as np
    f0, fn, gt = sd["rows"][0]["full"], r["full"], sd["gt_full_over_direct"]
    share = (f0["mean_diff"] - fn["mean_diff"]) / gt["mean_diff"]
    se = np.hypot(np.hypot(f0["mean_diff_se"], fn["mean_diff_se"]) if r is not sd["rows"][0] else 0.0,
                  share * gt["mean_diff_se"]) / abs(gt["mean_diff"])
    return float(share), float(se)


def _interreflection_tables(doc) -> str:
    """The interreflection study's tables: per scene and N, and the approximation-off rows."""
    head = ("<tr><th>scene (tau)</th><th>N</th><th>RMSE vs full &plusmn; SE</th><th>D = mean lum(full - method) "
            "&plusmn; SE</th><th>share removed</th><th>bounce / D_GT</th><th>RMSE vs direct &plusmn; SE</th>"
            "<th>precompute</th><th>vs N = 0</th></tr>")
    rows, gts = "", []
    for sd in doc["scenes"]:
        for r in sd["rows"]:
            f, d = r["full"], r["direct"]
            a, b = bounce_share(sd, r)
            rows += (f"<tr><td>{E(str(sd['scene']))} ({E(str(sd['tau']))})</td><td>{r['bounces']}</td>"
                     f"<td>{_pm(f['rmse'], f['rmse_se'])}</td><td>{_pm(f['mean_diff'], f['mean_diff_se'], '+.3g')}</td>"
                     f"<td>{_pm(100 * r['share_removed'], 100 * r['share_removed_se'], '.0f', '.0f')} %</td>"
                     f"<td>{_pm(100 * a, 100 * b, '.0f', '.0f')} %</td><td>{_pm(d['rmse'], d['rmse_se'])}</td>"
                     f"<td>{r['precompute_s']:.3f} s</td><td>{r['cost_ratio']:.2f}x</td></tr>")
        g = sd["gt_full_over_direct"]
        gts.append(f"{E(str(sd['scene']))} {_pm(g['mean_diff'], g['mean_diff_se'], '+.3g')} (of a mean {g['ref_mean']:.3g})")
    out = (f"<table>{head}{rows}</table><p>The interreflection itself, D_GT = mean lum(full - direct) over the same "
           f"pixels: {'; '.join(gts)}. Share removed = {E(str(doc['share']))}; bounce / D_GT = (D_0 - D_N) / D_GT, "
           "the light the passes add as a share of the ground truth's interreflection (apart from the method's "
           "own error against <code>direct</code>, which share removed includes). Precompute: wall-clock "
           "seconds, median of repeats, its ratio to N = 0 in the same process.</p>")
    pts = [sd for sd in doc["scenes"] if sd.get("points_rows")]
    if pts:
        out += ("<h3>Approximation off (transfer at every shading point, all layers, no polynomial)</h3><table><tr>"
                "<th>scene</th><th>N</th><th>RMSE vs full &plusmn; SE</th><th>D = mean lum(full - method) &plusmn; SE"
                "</th></tr>" + "".join(f"<tr><td>{E(str(sd['scene']))}</td><td>{r['bounces']}</td><td>"
                                       f"{_pm(r['full']['rmse'], r['full']['rmse_se'])}</td><td>"
                                       f"{_pm(r['full']['mean_diff'], r['full']['mean_diff_se'], '+.3g')}</td></tr>"
                                       for sd in pts for r in sd["points_rows"]) + "</table>")
    return out


def interreflection_section(folder) -> str:
    """Markup for a report: interreflected transfer (issue 21, ``--bounces``), from
    ``folder/interreflection.json`` (``python studies/interreflection.py --out FOLDER``): per scene and
    N, the noise-corrected RMSE (± SE) against the `full` ground truth, the missing-interreflection term
    D, the share removed, bounce / D_GT, the RMSE against `direct`, the precompute's time and ratio, the
    approximation-off rows, and the chart (:func:`chart_interreflection`); '' if the folder holds no such
    JSON.

    Parameters
    ----------
    folder : path

    Returns
    -------
    str

    Raises
    ------
    furprt.errors.InputError
        ``interreflection.json`` is present but not the study's output (named, with what was expected).

    Examples
    --------
    >>> interreflection_section("/nonexistent")
    ''
    """
    def build(doc):
        st = doc["settings"]
        return (f'<section id="interreflection"><h2>Interreflected transfer (<code>--bounces</code>)</h2><p>The '
                f'paper\'s method (each scene\'s own [prt] settings) precomputed with N bounce passes. Metric: RMSE, '
                f'noise-corrected (both images\' variance removed), with its standard error; D with the SE of the two '
                f'images\' pixel variances; region: {E(str(doc["region"]))}; reference: {E(str(doc["reference"]))}. '
                f'{st["resolution"]}x{st["resolution"]} pixels, {st["groups"]} view groups x {st["pixel_samples"]} '
                f'sub-pixel samples, {st["samples"]} directions per point, ground truth {st["spp"]} spp; {_run(doc)}; '
                f'{doc["time_s"]} s.</p><div class="chart wide">{chart_interreflection(doc)}</div>'
                f'{_interreflection_tables(doc)}</section>')
    return _read(folder, "interreflection.json", "settings, share, and scenes, each with rows of RMSE vs full and "
                 "direct, D and share removed per N", build)


def study_sections(folder) -> str:
    """The sections of every study JSON (:data:`STUDY_FILES`) the folder holds: length x alpha, rotation,
    interreflection; '' if none.

    Parameters
    ----------
    folder : path

    Returns
    -------
    str

    Examples
    --------
    >>> study_sections("/nonexistent")
    ''
    """
    return length_alpha_section(folder) + rotation_section(folder) + interreflection_section(folder)


def is_studies_folder(folder) -> bool:
    """Whether ``folder`` holds only study JSONs (:data:`STUDY_FILES`, at least one) and no study's results,
    stability study, calibration or check (those have their own report).

    Parameters
    ----------
    folder : path

    Returns
    -------
    bool

    Examples
    --------
    >>> is_studies_folder("/nonexistent")
    False
    """
    from .. import layout
    from .calibration import is_calibration_folder
    f = Path(folder)
    own = (layout.RESULTS, "stability.json", "check.json")
    return (any((f / n).is_file() for n in STUDY_FILES) and not any((f / n).is_file() for n in own)
            and not is_calibration_folder(f))


def studies_report(folder):
    """The report page of a folder holding only study JSONs (``python studies/rotation.py --out DIR``, say):
    their sections (:func:`study_sections`) in the study report's common page (its head and ``report.css``).

    Parameters
    ----------
    folder : path

    Returns
    -------
    furprt.reports.html.sections.Section
        The page and the assets it needs beside ``index.html``.

    Raises
    ------
    furprt.errors.InputError
        A study JSON that is not its study's output.

    Examples
    --------
    >>> studies_report("/tmp/rotq").html.startswith("<!DOCTYPE html>")      # doctest: +SKIP
    True
    """
    from .common import asset
    from .sections import Section
    present = [n for n in STUDY_FILES if (Path(folder) / n).is_file()]
    title = f"furprt studies: {E(', '.join(n.replace('.json', '') for n in present))}"
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<link rel="stylesheet" href="report.css"></head><body>
<h1>{title}</h1>
<p>From <code>{E(str(folder))}</code>.</p>
{study_sections(folder)}
<script type="application/json" id="image-data">{{}}</script>
<script src="report.js"></script>
</body></html>
"""
    return Section(page, {a: asset(a) for a in ("report.js", "report.css")}, [])
