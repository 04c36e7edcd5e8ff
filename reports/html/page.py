"""The report page: load a results folder -> pick the rows to single out -> render -> write."""
from __future__ import annotations

import json
from pathlib import Path

from furprt.io import atomic_write_bytes, atomic_write_text

from dataclasses import dataclass

from .. import layout
from .calibration import calibration_sections
from ..gradcheck import report_sections
from ..pareto import chart_compression
from ..picks import paper_target, report_picks
from ..results import ResultsTable
from .charts import (PARETO_COSTS, SLICE_KEYS, chart_fig3, chart_pareto, chart_poly, chart_speed, chart_subset,
                     default_slice)
from .common import E, asset
from .baseline import baseline_section, comparability, regressions
from .images import baseline_files, colour_maps, image_files, shared_scales
from .studies import is_studies_folder, study_sections
from .sections import (Section, budget_section, configs_table, failed_section, provenance, slice_selectors, speed_section,
                       stability_section, summary_table, viewer_section)

__all__ = ["Inputs", "load", "pick", "render", "folder_warnings", "write_report", "build_report"]


@dataclass
class Inputs:
    """What a report reads from a results folder.

    Parameters
    ----------
    folder : the results folder.
    rows_all : every row (ok, invalid, failed).
    rows : the ok rows.
    meta : ``study.json`` ({} where absent).
    speed, budget, fig3, stab : the documents of :mod:`furprt.reports.layout` (None / {} where absent).

    Examples
    --------
    >>> Inputs(Path("s"), [], [], {}, {}, None, None, None).folder.name
    's'
    """
    folder: Path
    rows_all: list
    rows: list
    meta: dict
    speed: dict
    budget: dict | None
    fig3: dict | None
    stab: dict | None

    @classmethod
    def of_rows(cls, rows: list, folder=".") -> "Inputs":
        """A folder that holds only ``rows`` (all ok): no ``study.json`` and no speed, budget, Fig. 3 or
        stability document.

        Parameters
        ----------
        rows : result rows.
        folder : the folder named in messages.

        Returns
        -------
        Inputs

        Examples
        --------
        >>> Inputs.of_rows([{"key": "a"}], "s").rows_all
        [{'key': 'a'}]
        """
        return cls(Path(folder), list(rows), list(rows), {}, {}, None, None, None)


def _json(p: Path):
    return json.loads(p.read_text()) if p.is_file() else None


def load(folder, stability=None, *, require_rows: bool = True) -> Inputs:
    """Read a results folder for its report.

    Parameters
    ----------
    folder : the study folder.
    stability : a ``stability.json`` (default: the folder's ``stability/stability.json``).
    require_rows : raise where the folder has no ok row (a baseline needs none).

    Returns
    -------
    Inputs

    Raises
    ------
    furprt.errors.InputError
        where the folder has no ok row.

    Examples
    --------
    >>> import tempfile
    >>> from furprt.errors import InputError
    >>> try:
    ...     load(tempfile.mkdtemp())
    ... except InputError as e:
    ...     print("no successful study rows" in str(e))
    True
    """
    folder = Path(folder)
    if not (folder / layout.RESULTS).is_file() and (folder / "stability.json").is_file():
        return _load_stability(folder)
    if not (folder / layout.RESULTS).is_file() and not require_rows:
        from furprt.errors import InputError
        raise InputError(f"{folder}: no {layout.RESULTS}; expected a results folder (a study, a stability case, "
                         "a check's output)")
    rows_all = ResultsTable(folder).rows()
    rows = [r for r in rows_all if r.get("status") == "ok"]
    if not rows and require_rows:
        from furprt.errors import InputError
        raise InputError(f"{folder}: no successful study rows to report")
    stab_path = Path(stability) if stability else folder / layout.STABILITY / "stability.json"
    stab = _json(stab_path)
    if stab:
        stab["folders"] = {k: str(stab_path.parent / k) for k in stab["cases"]}
    return Inputs(folder, rows_all, rows, _json(folder / layout.STUDY_JSON) or {},
                  _json(folder / layout.SPEED_JSON) or {}, _json(folder / layout.BUDGET_JSON),
                  _json(folder / layout.FIG3_JSON), stab)


def _load_stability(folder: Path) -> Inputs:
    """A stability study's folder (``stability.json`` and one study folder per case) as one report:
    every case's rows (each row's images are in its case's folder, ``_folder``)."""
    stab = _json(folder / "stability.json")
    stab["folders"] = {k: str(folder / k) for k in stab["cases"]}
    rows_all = []
    for case in stab["cases"]:
        if (folder / case / layout.RESULTS).is_file():
            rows_all += [dict(r, _folder=str(folder / case), stability_case=case)
                         for r in ResultsTable(folder / case).rows()]
    rows = [r for r in rows_all if r.get("status") == "ok"]
    if not rows:
        from furprt.errors import InputError
        raise InputError(f"{folder}: a stability study with no successful rows in its cases "
                         f"({', '.join(stab['cases'])}) to report")
    meta = _json(folder / next(iter(stab["cases"])) / layout.STUDY_JSON) or {}
    return Inputs(folder, rows_all, rows, meta, {}, None, None, stab)


def _scene_defaults(scene: str, inputs: Inputs):
    """The scene's own ``[prt]`` values (with the study's overrides), or None where it cannot be read."""
    from furprt.errors import FurprtError
    from furprt.model.spec import load_scene
    ov = dict((inputs.meta.get("settings") or {}).get("overrides", {}).get(scene) or {})
    try:
        sc = load_scene(scene, ov or None)
    except (FurprtError, OSError):
        return None, scene
    return dict(sc.data.get("prt", {})), sc.name


def pick(inputs: Inputs) -> list:
    """The rows the report singles out (:func:`furprt.reports.picks.report_picks`): the best, the
    worst and each scene's paper configuration (its ``[prt]`` values with the study's overrides).

    Parameters
    ----------
    inputs : the folder's :class:`Inputs` (its ok rows and study settings are read).

    Returns
    -------
    list of :class:`furprt.reports.picks.Pick`; a pick with no row where none matches.

    Examples
    --------
    >>> r = dict(scene="no-such-scene.toml", key="a", subset="all", poly_order=-1, transfer_at="vertices", sh_bands=2,
    ...          samples=16, direct_rmse=0.1)
    >>> [(p.label, p.row is not None) for p in pick(Inputs.of_rows([r]))]
    [('best', True), ("paper's configuration", False), ('worst', True)]
    """
    targets = {}
    for scene in sorted({r["scene"] for r in inputs.rows}):
        defaults, name = _scene_defaults(scene, inputs)
        targets[scene] = paper_target(name, defaults)
    return report_picks(inputs.rows, targets)


def _counts(inputs: Inputs) -> str:
    from collections import Counter
    n = Counter(str(r.get("status", "?")).split(":")[0] for r in inputs.rows_all)
    rest = ", ".join(f"{v} {k}" for k, v in sorted(n.items()) if k != "ok")
    return f"{len(inputs.rows_all)} configurations: {n.get('ok', 0)} ok" + (f", {rest}" if rest else "")


def _intro(inputs: Inputs) -> str:
    rows, meta = inputs.rows, inputs.meta
    npx = sorted({r.get("direct_object_pixels") for r in rows} - {None})
    return f"""<p>Scenes: {E(', '.join(meta.get('scenes', [])))}. {E(_counts(inputs))}.
Unless said otherwise, an error is the <b>RMSE of linear radiance over the object's pixels</b> ({', '.join(map(str, npx))}
of {rows[0].get('frame_pixels', '?')} pixels: where either image's coverage is non-zero) against the <b>direct</b>
(single-scattering) Mitsuba ground truth, <b>noise-corrected</b>: the expected contribution of both images' Monte Carlo
noise (the ground truth's, and the relit image's own, estimated from {meta.get('groups', '?')} independent view groups) is
removed, and "± x" is its <b>total</b> standard error: that pixel noise and the transfer's own sampling (the spread of
the value over {meta.get('seed_replicates', 1)} transfer seeds with the same view, the seed SD column; the value is the
first seed's; "transfer seed not sampled" where a row was measured at one seed). A value that cannot be told apart from
this noise (below twice its total standard error) is shown as <i>at the noise floor (&lt; upper limit)</i>. The noise
floor column is what the raw RMSE reads from the two images' noise alone. "Raw" is a value as measured, "corrected" with
that noise removed; radiance is the scene's linear unit. The <b>full</b> ground truth is multiple scattering of the same
shell model (whose material is lit from the upper hemisphere of the base normal), not a different physical model.</p>"""


def _row_versions(r) -> dict:
    v = r.get("versions") or {}
    if isinstance(v, str):
        try:
            v = json.loads(v)
        except ValueError:
            v = {}
    return v if isinstance(v, dict) else {}


def folder_warnings(inputs: Inputs) -> list:
    """What is mixed inside one results folder: rows of several furprt versions or image sizes.

    Parameters
    ----------
    inputs : the folder's :class:`Inputs` (the ok rows' ``versions`` and ``resolution`` are read).

    Returns
    -------
    list of str, one sentence a mix (empty where the rows agree).

    Examples
    --------
    >>> rows = [{"resolution": "16x16"}, {"resolution": "8x8"}]
    >>> folder_warnings(Inputs.of_rows(rows, "s"))[0]
    's: the rows have 2 image sizes (16x16, 8x8); their errors are over different pixels'
    """
    out = []
    vs = sorted({str(_row_versions(r).get("furprt")) for r in inputs.rows})
    if len(vs) > 1:
        out.append(f"{inputs.folder}: the rows come from {len(vs)} furprt versions ({', '.join(vs)})")
    px = sorted({str(r.get("resolution") or r.get("frame_pixels")) for r in inputs.rows})
    if len(px) > 1:
        out.append(f"{inputs.folder}: the rows have {len(px)} image sizes ({', '.join(px)}); their errors are over "
                   "different pixels")
    return out


def _baseline(inputs: Inputs, base: Inputs, index: dict) -> tuple:
    """The regression view's markup, its warnings, and the baseline's image files (added to ``index``)."""
    reg = regressions(inputs.rows, base.rows)
    notes = comparability(inputs.rows, base.rows, inputs.meta, base.meta)
    same_size = not any("image sizes differ" in n for n in notes)
    files, missing = (baseline_files(base.folder, reg["pairs"], index) if same_size else ({}, []))
    notes += [f"baseline image missing: {m}" for m in missing]
    html = (f"<h2>Regressions against the baseline</h2><p>Baseline: <code>{E(str(base.folder))}</code> "
            f"({E(_counts(base))}).</p>" + baseline_section(reg, notes, bool(files)))
    return html, notes, files


def _charts(inputs: Inputs) -> tuple[list, str]:
    """The charts of the method's parameters (SVG each) and the Pareto fronts' markup."""
    rows = inputs.rows
    charts = [chart_poly(rows), chart_subset(rows, rows[0].get("K", 16))]
    pareto = "".join(f'<div class="chart pareto" data-cost="{c}">{svg}</div>' for c in PARETO_COSTS
                     for svg in [chart_pareto(rows, c)] if svg)
    if inputs.speed:
        charts.append(chart_speed(inputs.speed))
    if inputs.fig3:
        charts.append(chart_fig3(inputs.fig3))
    if (svg := chart_compression(rows)) is not None:     # the codecs at equal bytes (issue 22), when swept
        charts.append(svg)
    return charts, pareto


def render(inputs: Inputs, picks: list, base: Inputs | None = None) -> Section:
    """The page's markup, the files it needs beside ``index.html``, and its warnings.

    Parameters
    ----------
    inputs : :class:`Inputs`.
    picks : :func:`pick`'s rows.
    base : a baseline's :class:`Inputs` (adds the regression view), or None.

    Returns
    -------
    Section (``warnings``: what is missing or not comparable).
    """
    rows, meta = inputs.rows, inputs.meta
    img_files, index, missing = image_files(inputs.folder, rows)
    warnings = folder_warnings(inputs) + [f"missing image: {m}" for m in missing]
    reg_html = ""
    if base is not None:
        reg_html, notes, bfiles = _baseline(inputs, base, index)
        warnings += notes
        img_files.update(bfiles)
    first = next((p.row["key"] for p in picks if p.row is not None and p.row["key"] in index), None)
    viewer = viewer_section(rows, index, shared_scales(inputs.folder, rows, index), colour_maps(), first, missing)
    charts, pareto = _charts(inputs)
    stab = stability_section(inputs.stab)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>furprt accuracy report: {E(', '.join(meta.get('scenes', [])))}</title>
<link rel="stylesheet" href="report.css"></head><body>
<h1>furprt accuracy report</h1>
{_intro(inputs)}
{reg_html}
<h2>Summary</h2>
{summary_table(picks)}
<h2>Charts</h2><h3>Error against cost</h3>{slice_selectors(rows, SLICE_KEYS, default_slice(rows))}<div class="charts">{pareto}</div>
<h3>Error against the method's parameters</h3><div class="charts">{''.join(f'<div class="chart">{c}</div>' for c in charts)}</div>
<h2>Images</h2>
{viewer.html}
<h2>Speed against accuracy</h2>{speed_section(inputs.speed, rows)}
<h2>Error budget</h2>{budget_section(inputs.budget)}
<h2>Stability</h2>{stab.html}
{report_sections(inputs.folder)}
{calibration_sections(inputs.folder)}
{study_sections(inputs.folder)}
{failed_section(inputs.rows_all)}
<h2>All configurations</h2>{configs_table(rows)}
<h2>Provenance</h2>{provenance(meta, rows, inputs.rows_all)}
<script type="application/json" id="image-data">{{}}</script>
<script src="report.js"></script>
<script src="viewer.js"></script>
</body></html>
"""
    files = dict(stab.files, **img_files)
    for a in ("report.js", "report.css", "viewer.js"):
        files[a] = asset(a)
    return Section(page, files, warnings)


def write_report(folder, out, *, stability=None, baseline=None) -> Path:
    """Write the HTML report of a study folder.

    Parameters
    ----------
    folder : the study folder (``results.jsonl`` and the files of :mod:`furprt.reports.layout`), a stability
        study's folder, or a check's output (``check.json``, :mod:`furprt.reports.html.checks`).
    out : the report folder (created; ``index.html``, ``report.js``, ``report.css``, images).
    stability : a ``stability.json`` (default: the study's ``stability/stability.json``).
    baseline : a results folder to compare with (adds the regression view), or None.

    Returns
    -------
    Path of ``index.html``; ``report.json`` beside it records the inputs and the warnings (what is
    missing or not comparable).

    Examples
    --------
    >>> import furprt
    >>> import pathlib, tempfile
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> st = furprt.Study(["sphere"], out=d, subsets="1,4,7,10,13,16", poly_orders=[1], sh_bands=[2], samples=[16],
    ...                   gt_spp=4, resolution=[8, 8], modes=["direct"], progress=False)
    >>> _ = st.run()
    >>> furprt.write_report(d, d / "report").name
    'index.html'
    """
    return build_report(folder, out, stability=stability, baseline=baseline)["report"]


def build_report(folder, out, *, stability=None, baseline=None) -> dict:
    """:func:`write_report`, returning the warnings too (what the CLI prints).

    Parameters
    ----------
    folder, out, stability, baseline : as :func:`write_report`.

    Returns
    -------
    dict with ``report`` (Path of ``index.html``) and ``warnings`` (list of str).

    Examples
    --------
    A study folder ``d`` as in :func:`write_report`'s example (which runs it), compared with itself:

    >>> res = build_report(d, d / "report", baseline=d)          # doctest: +SKIP
    >>> res["report"].name, res["warnings"]                     # doctest: +SKIP
    ('index.html', [])
    """
    out = Path(out)
    from .calibration import is_calibration_folder
    calibration = is_calibration_folder(folder) and not (Path(folder) / layout.RESULTS).is_file()
    from furprt import __version__
    from .checks import check_page, is_check_folder
    if calibration:                              # a `furprt calibrate` folder: its own page, the common head
        from .calibration import calibration_report
        section = calibration_report(folder)
        section.files["report.json"] = json.dumps({"furprt": __version__, "folder": str(folder), "kind": "calibration",
                                                   "warnings": section.warnings}, indent=2).encode()
    elif is_studies_folder(folder):              # only the studies' JSONs (`python studies/rotation.py --out DIR`)
        from .studies import studies_report
        section = studies_report(folder)
        section.warnings += [f"--baseline {baseline} not used: {folder} holds only studies' outputs"] if baseline else []
        section.files["report.json"] = json.dumps({"furprt": __version__, "folder": str(folder), "kind": "studies",
                                                   "warnings": section.warnings}, indent=2).encode()
    elif is_check_folder(folder):                # a check's output (`furprt check --out`): its own baseline
        section = check_page(folder)
        if baseline is not None:
            section.warnings.append(f"--baseline {baseline} not used: {folder} is a check's output, compared with "
                                    "the baseline of its thresholds")
        section.files["report.json"] = json.dumps({"furprt": __version__, "folder": str(folder), "kind": "check",
                                                   "warnings": section.warnings}, indent=2).encode()
    else:
        inputs = load(folder, stability)
        base = load(baseline, None, require_rows=False) if baseline is not None else None
        section = render(inputs, pick(inputs), base)
        section.files["report.json"] = json.dumps({"furprt": __version__, "folder": str(inputs.folder),
                                                   "stability": None if stability is None else str(stability),
                                                   "baseline": None if base is None else str(base.folder),
                                                   "rows": len(inputs.rows_all), "ok_rows": len(inputs.rows),
                                                   "warnings": section.warnings}, indent=2).encode()
    out.mkdir(parents=True, exist_ok=True)
    for name, blob in section.files.items():
        (out / name).parent.mkdir(parents=True, exist_ok=True)
        if callable(blob):
            blob(out / name)
        else:
            atomic_write_bytes(out / name, blob)
    return {"report": atomic_write_text(out / "index.html", section.html), "warnings": section.warnings}
