"""The report of a ``furprt calibrate`` folder (:mod:`furprt.reports.calibrate`): its own page in the
report's common head and its section inside a study report (the length x alpha section of
``studies/length_alpha.py`` is in :mod:`.studies`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["calibration_page", "calibration_folders", "calibration_sections", "calibration_report"]


def _loss_svg(doc: dict) -> str:
    """An inline SVG of the loss (± 1 SE) against the step, with its floor 0 marked."""
    import io
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    L = np.asarray([np.nan if x is None else x for x in doc["loss"]], float)
    se = np.asarray([np.nan if x is None else x for x in doc["loss_se"]], float)
    fig, ax = plt.subplots(figsize=(5.5, 3.2), dpi=100)
    s = np.arange(len(L))
    ax.plot(s, L, color="C0", label="loss")
    ax.fill_between(s, L - se, L + se, color="C0", alpha=0.25, label="± 1 SE")
    ax.axhline(0.0, color="k", lw=0.8, ls="--", label="noise floor (0)")
    ax.set_xlabel("step"); ax.set_ylabel("mean (m - g)² - var_m - var_g")
    ax.set_yscale("symlog", linthresh=max(float(np.nanmax(se)) if np.isfinite(se).any() else 1e-6, 1e-12))
    ax.legend(fontsize=8); fig.tight_layout()
    b = io.StringIO()
    fig.savefig(b, format="svg"); plt.close(fig)
    t = b.getvalue()
    return t[t.find("<svg"):]


def _png(rgb) -> str:
    import base64
    import io
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    b = io.BytesIO()
    plt.imsave(b, np.asarray(rgb, np.float64), format="png")
    return "data:image/png;base64," + base64.b64encode(b.getvalue()).decode()


def calibration_page(folder) -> str:
    """The HTML page of a calibration folder (``furprt report DIR``): the values, the loss chart,
    the trajectory table and the before / after / reference images (one exposure).

    Parameters
    ----------
    folder : path
        Written by :func:`write_calibration`.

    Returns
    -------
    str

    Examples
    --------
    >>> "<section" in calibration_page(folder)          # doctest: +SKIP
    True
    """
    import json
    from html import escape
    from furprt.io import read_exr
    from furprt.errors import InputError
    folder = Path(folder)
    p = folder / "calibration.json"
    try:
        doc = json.loads(p.read_text())
        missing = [k for k in ("fit", "start", "values", "trajectory", "loss", "loss_se", "scene", "meta")
                   if k not in doc]
    except (OSError, ValueError, TypeError) as e:
        raise InputError(f"{p}: not readable as a calibration's output ({e}); expected the calibration.json "
                         f"`furprt calibrate` writes") from None
    if missing:
        raise InputError(f"{p}: not the output of `furprt calibrate` (no {', '.join(missing)}); expected the "
                         f"calibration.json it writes (values, loss curve, trajectory)")
    f = lambda v: escape(", ".join(f"{x:.4g}" for x in v) if isinstance(v, list) else f"{v:.4g}")
    vals = "".join(f"<tr><th>{escape(k)}</th><td>{f(doc['start'][k])}</td><td>{f(doc['values'][k])}</td></tr>"
                   for k in doc["fit"])
    tr, keep = doc["trajectory"], sorted(set(np.linspace(0, len(doc["trajectory"]) - 1, 12).astype(int).tolist()))
    rows = "".join(f"<tr><td>{i}</td>" + "".join(f"<td>{f(tr[i][k])}</td>" for k in doc["fit"]) +
                   f"<td>{doc['loss'][i]:.3g} &plusmn; {doc['loss_se'][i]:.2g}</td></tr>" for i in keep)
    ims = {k: read_exr(folder / f"{k}.exr")[0] for k in ("before", "after", "reference")}
    peak = max(float(np.percentile(ims["reference"], 99)), 1e-12)
    figs = "".join(f'<figure><img alt="{k}" style="width:256px;image-rendering:pixelated" '
                   f'src="{_png(np.clip(a / peak, 0, 1) ** (1 / 2.2))}"><figcaption>{k}</figcaption></figure>'
                   for k, a in ims.items())
    state = "converged (loss within 1 SE of its floor)" if doc["converged"] else "not converged (max steps)"
    return (f'<section id="calibration"><h2>Calibration of {escape(", ".join(doc["fit"]))} on '
            f'{escape(doc["scene"])}</h2><p>Target: {escape(str(doc["meta"].get("reference")))}; '
            f'{doc["n_pixels"]} object pixels (method coverage &gt; 0), all channels; loss '
            f'{escape(doc["loss_definition"])}. {doc["steps_run"]} steps, {state}; final loss '
            f'{doc["loss_final"]:.3g} &plusmn; {doc["loss_final_se"]:.2g}.</p>'
            f'<table><tr><th>parameter</th><th>start</th><th>fitted</th></tr>{vals}</table>'
            f'<h3>Loss</h3>{_loss_svg(doc)}<h3>Trajectory</h3><table><tr><th>step</th>'
            + "".join(f"<th>{escape(k)}</th>" for k in doc["fit"]) + f"<th>loss</th></tr>{rows}</table>"
            f'<h3>Images (one exposure: the reference\'s 99th percentile, gamma 2.2)</h3>{figs}</section>')


def calibration_folders(folder) -> list:
    """The ``furprt calibrate`` results folders in ``folder``: itself and its direct subfolders, each holding a
    ``calibration.json`` of kind 'calibration' (sorted by name).

    Parameters
    ----------
    folder : path

    Returns
    -------
    list of Path

    Examples
    --------
    >>> calibration_folders("/nonexistent")
    []
    """
    folder = Path(folder)
    return [p.parent for p in [folder / "calibration.json"] + sorted(folder.glob("*/calibration.json"))
            if _calibration_kind(p) is True]      # (an unreadable one is not a calibration's output: not reported)


def _calibration_kind(p):
    """Whether the file ``p`` is a ``furprt calibrate`` output's ``calibration.json`` (kind 'calibration'):
    True, False (absent, or another JSON object), or None (present but not a readable JSON object)."""
    import json
    if not p.is_file():
        return False
    try:
        doc = json.loads(p.read_text())
    except (OSError, ValueError):
        return None
    return doc.get("kind") == "calibration" if isinstance(doc, dict) else None


def is_calibration_folder(folder) -> bool:
    """Whether ``folder`` is a ``furprt calibrate`` output: its ``calibration.json`` says ``kind``
    ``'calibration'`` (:func:`write_calibration`), or cannot be read (then :func:`calibration_page`
    names the file). A ``calibration.json`` of another kind (``studies/calibration.py``'s figures) is not.

    Parameters
    ----------
    folder : path

    Returns
    -------
    bool

    Examples
    --------
    >>> is_calibration_folder("/nonexistent")
    False
    """
    return _calibration_kind(Path(folder) / "calibration.json") is not False


def calibration_sections(folder) -> str:
    """Markup for a study report: one calibration section (:func:`calibration_page`) per folder of
    :func:`calibration_folders`; '' if none.

    Parameters
    ----------
    folder : path
        A study's results folder (``furprt calibrate -o FOLDER/cal``, say).

    Returns
    -------
    str

    Examples
    --------
    >>> calibration_sections("/nonexistent")
    ''
    """
    parts = calibration_folders(folder)
    if not parts:
        return ""
    return "<h2>Calibration</h2>" + "".join(calibration_page(p) for p in parts)


def calibration_report(folder):
    """The report page of a ``furprt calibrate`` folder, in the study report's common page (its head,
    ``report.css`` and scripts): the values, the loss chart, the trajectory and the images.

    Parameters
    ----------
    folder : path
        A folder holding ``calibration.json`` (and the EXRs :func:`write_calibration` writes).

    Returns
    -------
    furprt.reports.html.sections.Section
        The page and the assets it needs beside ``index.html``.

    Examples
    --------
    >>> calibration_report("/tmp/cal").html.startswith("<!DOCTYPE html>")      # doctest: +SKIP
    True
    """
    import json
    from html import escape
    from furprt.reports.html.common import asset
    from furprt.reports.html.sections import Section
    doc = json.loads((Path(folder) / "calibration.json").read_text())
    title = f"furprt calibration: {escape(str(doc.get('scene')))}"
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{title}</title>
<link rel="stylesheet" href="report.css"></head><body>
<h1>{title}</h1>
{calibration_page(folder)}
<h2>Provenance</h2><pre>{escape(json.dumps(doc.get("meta"), indent=2, default=str))}</pre>
<script type="application/json" id="image-data">{{}}</script>
<script src="report.js"></script>
</body></html>
"""
    return Section(page, {a: asset(a) for a in ("report.js", "report.css")}, [])

