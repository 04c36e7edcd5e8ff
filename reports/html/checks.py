"""The report of a check's output (``furprt check --out DIR``; :mod:`furprt.reports.check_results`).

``furprt report DIR`` recognises the folder by its ``check.json`` and renders: a table of the checks
sorted by the largest regression first (the largest share of a bound used,
:func:`furprt.reports.ci.check_use`), each
with its verdict, its signed mean ratio to the baseline image with the 95 % CI and detection limit,
mean z, z-pass, and its distances to the ground truth; every bound of every check; and the viewer, in
which a row click shows the check's images side by side: A the baseline image, B this run, the ground
truth, and the maps of B against A (the z map is the check's z). A missing or unreadable image is a
warning naming the file (the check stays in the tables, without images).
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from furprt.imaging import luminance

from ..ci import bound_use
from ..layout import CHECK_JSON
from .common import E, asset
from .images import IMG_DIR, Z_RANGE, colour_maps, encode_payload
from .sections import Section, viewer_section

__all__ = ["is_check_folder", "check_page"]


def is_check_folder(folder) -> bool:
    """Whether ``folder`` is a check's output (it has ``check.json`` and no study rows).

    Parameters
    ----------
    folder : a results folder.

    Returns
    -------
    bool

    Examples
    --------
    >>> is_check_folder("/nonexistent")
    False
    """
    from .. import layout
    folder = Path(folder)
    return (folder / CHECK_JSON).is_file() and not (folder / layout.RESULTS).is_file()


def _read_exr(path: Path) -> dict | None:
    """The channels of a check image (R, G, B, Y.se, mask / Y), or None where missing or unreadable."""
    import OpenEXR
    if not path.is_file():
        return None
    try:
        with OpenEXR.File(str(path)) as f:
            ch = {k: np.asarray(v.pixels, np.float64) for k, v in f.channels().items()}
    except Exception:                                   # a damaged file is reported, never raised
        return None
    if "RGB" in ch:
        rgb = ch.pop("RGB")
        ch.update(R=rgb[..., 0], G=rgb[..., 1], B=rgb[..., 2])
    return ch


def _rgb(ch):
    return np.stack([ch["R"], ch["G"], ch["B"]], -1)


def _load_check(folder: Path, e: dict, missing: list) -> dict | None:
    """The images of one check entry (``test``, ``a``: the baseline image or the ground truth, ``gt``)."""
    names = e.get("images") or {}
    want = [k for k in ("test", "gt", "baseline") if k in names]
    chans = {}
    for k in want:
        chans[k] = _read_exr(folder / names[k])
        if chans[k] is None:
            missing.append(f"check {e['check']!r}: {folder / names[k]} (its {k} image)")
    if not want or any(chans[k] is None for k in want) or "test" not in chans:
        return None
    return chans


def _files(e, chans, scales) -> tuple[dict, dict]:
    """The viewer's files of one check and its index entry; ``scales`` gathers the error maps' magnitudes."""
    from ..metrics import flip_exposure, flip_map
    a = "baseline" if "baseline" in chans else "gt"
    t, r = chans["test"], chans[a]
    mask = t.get("mask", np.ones_like(t["R"])) > 0.5
    yt, yr = luminance(_rgb(t)), luminance(_rgb(r))
    scales["signed"].append(np.abs(yt - yr)[mask])
    ok = mask & (yr > 0)
    scales["relative"].append(np.abs(yt - yr)[ok] / yr[ok])
    fm = flip_map(_rgb(t), _rgb(r), flip_exposure(_rgb(r)[mask]))
    stem = Path(e["images"]["test"]).stem.rsplit("-", 1)[0]
    files, entry = {}, {"norm": 1.0 / max(float(np.percentile(yr[mask], 99)) if mask.any() else 0.0, 1e-6)}
    for kind, ch in chans.items():
        name = f"{stem}-{kind}"
        halves = {c: ch[c] for c in ("R", "G", "B", "Y.se")}
        extra = ({"flip": np.clip(np.rint(np.nan_to_num(fm) * 255), 0, 255), "mask": mask.astype(np.uint8)}
                 if kind == "test" else None)
        files[f"{IMG_DIR}/{name}.js"] = encode_payload(name, halves, extra).encode()
        entry[{"test": "test", a: "ref"}.get(kind, "base")] = name
    entry["a"] = a
    return files, entry


def _copy(src: Path):
    def write(path):
        from furprt.io import atomic_write_bytes
        atomic_write_bytes(path, src.read_bytes())
    return write


def _p99(xs) -> float:
    a = np.concatenate(xs) if xs else np.zeros(0)
    a = a[np.isfinite(a)]
    v = float(np.percentile(a, 99)) if a.size else 0.0
    return v if v > 0 else 1.0


def _num(v, f="{:.4g}") -> str:
    return f.format(v) if isinstance(v, (int, float)) and math.isfinite(v) else ("n/a" if v is None else str(v))


def _row(e, metric):
    return next((x for x in e.get("rows") or [] if x["metric"] == metric), None)


def _cell(x, *, pct=False) -> str:
    """One bounded row as a table cell: its display, its bound, pass/fail."""
    if x is None:
        return "<td>n/a</td>"
    cls = "" if x.get("kind") == "info" else ("pass" if x.get("ok") else "fail")
    b = x.get("bound")
    bound = "" if not isinstance(b, (int, float)) or not math.isfinite(b) else (
        f"<br><small>bound ±{b:.2%}</small>" if pct else f"<br><small>bound {b:.4g}</small>")
    return f'<td class="{cls}" data-v="{_num(x.get("value"), "{:.6g}")}">{E(str(x.get("display")))}{bound}</td>'


def _tables(entries) -> str:
    """The checks' table (one row per check, largest regression first) and the table of every bound."""
    dist = sorted({x["metric"] for e in entries for x in e.get("rows") or [] if x.get("kind") in ("baseline", "absolute")})
    heads = ["check", "scene", "result", "largest share of a bound used", "change of the mean vs the baseline image "
             "[95 % CI]", "change over the core", "mean z", "z-pass", *[f"{d} (to the ground truth)" for d in dist],
             "bias to the ground truth"]
    trs = []
    for e in entries:
        st = e["status"]
        cls = {"ok": "pass", "failed": "fail"}.get(st, "invalid")
        use = e.get("regression")
        bias = next((x for x in e.get("rows") or [] if x["metric"].endswith("_bias")), None)
        cells = [f"<td>{E(e['check'])}</td><td>{E(str(e.get('scene')))}</td>",
                 f'<td class="{cls}">{E(st)}{"<br><small>" + E(e["reason"]) + "</small>" if e.get("reason") else ""}</td>',
                 f'<td data-v="{_num(use, "{:.6g}")}">{_num(use, "{:.0%}")}</td>',
                 _cell(_row(e, "image_change"), pct=True), _cell(_row(e, "image_core_change"), pct=True),
                 _cell(_row(e, "image_mean_z")), _cell(_row(e, "image_z_pass")),
                 *[_cell(_row(e, d)) for d in dist], _cell(bias)]
        key = f' data-key="{E(e["check"])}"' if e.get("_viewable") else ""
        trs.append(f'<tr{key} data-regression="{_num(use, "{:.6g}")}" data-status="{E(st)}">{"".join(cells)}</tr>')
    th = "".join(f"<th>{E(h)}</th>" for h in heads)
    allrows = "".join(
        f'<tr><td>{E(e["check"])}</td><td>{E(x["metric"])}</td><td>{E(str(x.get("display")))}</td>'
        f'<td>{_num(x.get("bound"))}</td><td>{_num(x.get("baseline"))}</td><td>{_num(x.get("margin"))}</td>'
        f'<td>{_num(bound_use(x), "{:.0%}")}</td><td class="{"" if x.get("kind") == "info" else "pass" if x.get("ok") else "fail"}">'
        f'{"shown" if x.get("kind") == "info" else "ok" if x.get("ok") else "EXCEEDED"}</td>'
        f'<td style="text-align:left;white-space:normal">{E(str(x.get("note") or ""))}</td></tr>'
        for e in entries for x in e.get("rows") or [])
    return (f'<div class="scroll"><table class="sortable" id="checks"><thead><tr>{th}</tr></thead><tbody>{"".join(trs)}'
            f'</tbody></table></div><h2>Every bound</h2><div class="scroll"><table class="sortable" id="check-bounds">'
            f"<thead><tr><th>check</th><th>metric</th><th>value</th><th>bound</th><th>baseline</th><th>margin</th>"
            f"<th>share of the bound used</th><th>result</th><th>note</th></tr></thead><tbody>{allrows}</tbody></table></div>")


def _caption(e) -> str:
    cfg = (e.get("meta") or {}).get("config") or {}
    cmp = e.get("baseline_image") or {}
    ref = (f"A = the baseline image (mean of {cmp.get('reference')} of {cmp.get('replicates')} seed replicates)"
           if cmp else "A = the ground truth (no baseline image)")
    return (f"check {e['check']} ({e['status']}): scene {e.get('scene')}, subset {cfg.get('subset')}, order "
            f"{cfg.get('poly_order')}, {cfg.get('sh_bands')} SH bands, {cfg.get('samples')} samples, tau {cfg.get('tau')}, "
            f"alpha {cfg.get('alpha')}, {(e.get('meta') or {}).get('resolution')}; {ref}, B = this run")


def _viewer(folder, entries, warnings) -> Section:
    """The viewer of every check with images, and its files."""
    missing, files, index, scales = [], {}, {}, {"signed": [], "relative": []}
    for e in entries:
        chans = _load_check(folder, e, missing)
        if chans is None:
            continue
        f, entry = _files(e, chans, scales)
        files.update(f)
        for kind, rel in e["images"].items():
            files[f"{IMG_DIR}/{Path(rel).name}"] = _copy(folder / rel)
        index[e["check"]] = entry
        e["_viewable"] = True
    warnings += [f"missing image: {m}" for m in missing]
    sc = {"signed": _p99(scales["signed"]), "relative": _p99(scales["relative"]), "z": Z_RANGE, "flip": 1.0}
    first = next((e["check"] for e in entries if e["check"] in index), None)
    has_base = any(v["a"] == "baseline" for v in index.values())
    labels = {"a": "A: the baseline image" if has_base else "A: the ground truth",
              "b": "B: this run (the method)", "base": "the ground truth (direct)",
              "split": "split: this run (left) | the baseline image (right)"}
    for v in index.values():            # a check without a baseline image shows its ground truth as A
        v.pop("a")
    v = viewer_section([], index, sc, colour_maps(), first, missing, labels=labels,
                       captions={e["check"]: _caption(e) for e in entries if e["check"] in index})
    return Section(v.html, files)


#: What the check report's table says (above it).
_INTRO = """<p>Sorted by the largest regression first: the largest share of a bound any of the check's rows uses (1 - margin /
|bound|; 100 % at the bound, above it exceeded; for the change of the mean, |change| / detection limit). The change of
the mean is the signed ratio - 1 of this run's luminance summed over the object to the baseline image's (the mean of
the baseline's seed replicates at other seed offsets), with its 95 % CI (Student t over the seed replicates); its
bound is the detection limit (the smallest uniform change caught at 3 sigma). Mean z and z-pass are per object pixel
against the baseline image; the distances are to the ground truth over the object's pixels, noise-corrected (both
images' noise removed). Click a row for its images.</p>"""


def check_page(folder) -> Section:
    """The report page of a check's output.

    Parameters
    ----------
    folder : a folder :func:`is_check_folder` recognises.

    Returns
    -------
    Section (``warnings``: each missing image file, named).

    Raises
    ------
    furprt.errors.InputError
        ``check.json`` is not a check's output (named, with what was expected).

    Examples
    --------
    >>> import tempfile
    >>> from furprt.reports.check_results import write_check_results
    >>> r = {"check": "plane", "scene": "plane-121", "status": "skipped", "reason": "data not present", "rows": [],
    ...      "images": None, "meta": {}}
    >>> d = write_check_results(tempfile.mkdtemp(), [r]).parent
    >>> s = check_page(d)
    >>> 'id="checks"' in s.html and "1 skipped" in s.html, s.warnings
    (True, [])
    """
    from furprt.errors import InputError
    folder = Path(folder)
    try:
        doc = json.loads((folder / CHECK_JSON).read_text())
        entries = sorted(doc["checks"], key=lambda e: (e["status"] == "skipped", -float(e.get("regression", 0))))
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise InputError(f"{folder / CHECK_JSON}: not a check's output ({e}); expected the file `furprt check --out "
                         f"DIR` writes") from None
    warnings = []
    viewer = _viewer(folder, entries, warnings)
    n = {s: sum(e["status"] == s for e in entries) for s in ("ok", "failed", "skipped")}
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>furprt check: {E(str(doc.get('thresholds')))}</title>
<link rel="stylesheet" href="report.css"></head><body>
<h1>furprt check</h1>
<p id="check-verdict" class="{'pass' if doc.get('ok') else 'fail'}">{'all bounds held' if doc.get('ok') else 'FAILED'}:
{len(entries)} checks, {n['ok']} ok, {n['failed']} failed, {n['skipped']} skipped. Thresholds
<code>{E(str(doc.get('thresholds')))}</code>, baseline <code>{E(str(doc.get('baseline')))}</code>, seed offset
{E(str(doc.get('seed')))}; furprt {E(str(doc.get('furprt')))}, commit {E(str(doc.get('commit')))}, {E(str(doc.get('date')))}.</p>
{_INTRO}
<h2>Checks</h2>
{_tables(entries)}
<h2>Images</h2>
{viewer.html}
<h2>Provenance</h2><pre>{E(json.dumps({e['check']: e.get('meta') for e in entries}, indent=2, default=str))}</pre>
<script type="application/json" id="image-data">{{}}</script>
<script src="report.js"></script>
<script src="viewer.js"></script>
</body></html>
"""
    files = dict(viewer.files, **{a: asset(a) for a in ("report.js", "report.css", "viewer.js")})
    return Section(page, files, warnings)
