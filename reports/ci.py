"""What ``furprt check`` leaves for a CI system: failing images, JUnit XML, a step summary.

Each writer takes check results in one schema, a list with one dict per check::

    {"check": str, "scene": str, "status": "ok" | "failed" | "skipped", "reason": str | None,
     "rows": [{"metric": str, "value": float, "bound": float, "baseline": float | None,
               "margin": float, "ok": bool, "noise_floor": float | None, "display": str,
               "kind": "baseline" | "absolute" | "image" | "info" (optional), "note": str (optional)}],
     "images": None | {"test": (H, W, 3), "reference": (H, W, 3), "ref_var": (H, W, 3),
                       "test_var": (H, W, 3) | None, "mask": (H, W) bool},
     "meta": dict, "baseline_image": None | dict (optional, furprt.reports.check.compare_to_baseline)}

``margin`` is how far inside its bound a value is (negative: exceeded by that much); rows of
kind ``info`` (the signed bias to the ground truth) are shown, never bounded. Images
are linear RGB; ``ref_var`` and ``test_var`` are the variances of the pixel means (squared
standard errors). Every file is written atomically (:mod:`furprt.io`) with the user's umask.
"""
from __future__ import annotations

import math
import os
import re
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from furprt.errors import InputError
from furprt.imaging import false_colour, luminance, save_png, to_srgb8
from furprt.io import atomic_write_bytes, write_exr

from .metrics import Image, z_map as _z


__all__ = ["write_failure_images", "z_map", "write_junit", "append_step_summary", "safe_name", "Z_DISPLAY_RANGE",
           "bound_use", "check_use"]

#: The z value shown fully saturated in the z-map PNG (blue -Z..red +Z); the EXR holds the values.
Z_DISPLAY_RANGE = 4.0
_STATUSES = ("ok", "failed", "skipped")


def safe_name(name: str) -> str:
    """A file-name stem from a check name: letters, digits, ``.``, ``_`` and ``-`` only.

    Parameters
    ----------
    name : str
        A check name (from ``thresholds.toml``; any text).

    Returns
    -------
    str
        ``name`` with every other run of characters replaced by ``_`` (never empty, never
        starting with a dot, so never a hidden file or a path).

    Examples
    --------
    >>> safe_name("plane paper/../x")
    'plane_paper_.._x'
    >>> safe_name("..")
    'check'
    """
    s = re.sub(r"[^A-Za-z0-9._-]+", "_", str(name)).strip("._")
    return s or "check"


def _check_images(name: str, im: dict) -> tuple[np.ndarray, ...]:
    try:
        test, ref, ref_var = (np.asarray(im[k], np.float64) for k in ("test", "reference", "ref_var"))
        test_var = None if im.get("test_var") is None else np.asarray(im["test_var"], np.float64)
        mask = np.asarray(im["mask"], bool) if im.get("mask") is not None else np.ones(test.shape[:2], bool)
    except KeyError as e:
        raise InputError(f"check {name!r}: images lack {e.args[0]!r}; expected test, reference, ref_var, "
                         f"test_var, mask") from None
    if test.ndim != 3 or test.shape[-1] != 3:
        raise InputError(f"check {name!r}: test image has shape {test.shape}; expected (H, W, 3)")
    for k, a in (("reference", ref), ("ref_var", ref_var), ("test_var", test_var)):
        if a is not None and a.shape != test.shape:
            raise InputError(f"check {name!r}: {k} has shape {a.shape}; expected {test.shape} like the test image")
    if mask.shape != test.shape[:2]:
        raise InputError(f"check {name!r}: mask has shape {mask.shape}; expected {test.shape[:2]}")
    return test, ref, ref_var, test_var, mask


def z_map(images: dict) -> np.ndarray:
    """Per-pixel z score of the test image's luminance against the reference's, 0 outside the mask.

    The one definition is :func:`furprt.reports.metrics.z_map` (both variances, the luminance's
    own variance with the channel covariance where the images carry it, ``ref_var_lum`` /
    ``test_var_lum``, else sum_c LUMINANCE_c^2 var_c).

    Parameters
    ----------
    images : dict
        ``test``, ``reference``, ``ref_var`` (H, W, 3); optional ``test_var`` (H, W, 3),
        ``ref_var_lum``, ``test_var_lum`` (H, W); ``mask`` (H, W) bool.

    Returns
    -------
    numpy.ndarray
        (H, W) float64.

    Examples
    --------
    >>> import numpy as np
    >>> im = {"test": np.full((1, 2, 3), 0.6), "reference": np.full((1, 2, 3), 0.5),
    ...       "ref_var": np.full((1, 2, 3), 0.01), "test_var": None, "mask": np.array([[True, False]])}
    >>> [round(float(z), 4) for z in z_map(im)[0]]       # 0.1 / sqrt(0.01 * sum(LUMINANCE^2)), masked
    [1.334, 0.0]
    """
    test, ref, ref_var, test_var, mask = _check_images("z_map", images)
    z = _z(Image(test, test_var, images.get("test_var_lum")), Image(ref, ref_var, images.get("ref_var_lum")))
    return np.where(mask, z, 0.0)


def _z_colour(z: np.ndarray) -> np.ndarray:
    from matplotlib import colormaps
    t = np.clip(np.nan_to_num(z, posinf=Z_DISPLAY_RANGE, neginf=-Z_DISPLAY_RANGE) / Z_DISPLAY_RANGE, -1, 1)
    return colormaps["RdBu_r"](0.5 + 0.5 * t)[..., :3]


def write_failure_images(out_dir, result: dict) -> list[Path]:
    """Write the images of one check: test, reference, difference and z map, as EXR and PNG.

    Parameters
    ----------
    out_dir : str or path-like
        Folder for the files (created if needed).
    result : dict
        One check result (the schema in this module's docstring); its ``images`` are written,
        whatever its status. ``meta`` goes into every EXR header as ``furprt.<key>``.

    Returns
    -------
    list of pathlib.Path
        The files written, ``<check>-test``, ``-reference``, ``-difference`` (test - reference,
        signed), ``-z`` (:func:`z_map`, channel Y, plus the mask) in ``.exr`` (linear, float32)
        and ``.png`` (sRGB; test and reference share one exposure; the difference as a magma
        map of |Y difference|; z as blue-white-red over +-:data:`Z_DISPLAY_RANGE`). Empty when
        the result has no images. ``<check>`` is :func:`safe_name` of the check name.

    Raises
    ------
    InputError
        Missing images or shapes that disagree (the message names the check).

    Examples
    --------
    >>> import numpy as np, tempfile
    >>> im = {"test": np.full((4, 4, 3), 0.6), "reference": np.full((4, 4, 3), 0.5),
    ...       "ref_var": np.full((4, 4, 3), 1e-3), "test_var": None, "mask": np.ones((4, 4), bool)}
    >>> r = {"check": "plane paper", "scene": "plane-121", "status": "failed", "reason": None, "rows": [],
    ...      "images": im, "meta": {"gt_spp": 64}}
    >>> [p.name for p in write_failure_images(tempfile.mkdtemp(), r)][:2]
    ['plane_paper-test.exr', 'plane_paper-test.png']
    """
    im = result.get("images")
    if im is None:
        return []
    name = str(result.get("check", "check"))
    test, ref, ref_var, test_var, mask = _check_images(name, im)
    out, stem = Path(out_dir), safe_name(name)
    out.mkdir(parents=True, exist_ok=True)
    meta = dict(result.get("meta") or {}, check=name, scene=result.get("scene"), status=result.get("status"))
    diff, z = test - ref, z_map(im)
    scale = max(float(np.percentile(ref, 99)), 1e-6)   # one exposure for test and reference
    ydiff = np.abs(luminance(diff))
    files = []

    def put(kind, channels, png, quantity):
        files.append(write_exr(out / f"{stem}-{kind}.exr", channels, dict(meta, quantity=quantity)))
        save_png(png_path := out / f"{stem}-{kind}.png", png)
        files.append(png_path)

    put("test", test.astype(np.float32), to_srgb8(test / scale), "the image under test (linear RGB)")
    put("reference", ref.astype(np.float32), to_srgb8(ref / scale), "the reference mean (linear RGB)")
    put("difference", diff.astype(np.float32), false_colour(ydiff), "test - reference (linear RGB, signed)")
    put("z", {"Y": z.astype(np.float32), "mask": mask.astype(np.float32)}, _z_colour(z),
        "z = (Y_test - Y_ref) / sqrt(var_ref_Y + var_test_Y), var_Y = sum_c LUMINANCE_c^2 var_c; 0 outside mask"
        + ("" if test_var is not None else "; test variance 0 (not given)"))
    return files


# ---------------------------------------------------------------------------- JUnit XML

_XML_BAD = re.compile("[^\u0009\u000a\u000d\u0020-\ud7ff\ue000-\ufffd\U00010000-\U0010ffff]")


def _x(text) -> str:
    """Text made valid for XML 1.0 (characters XML cannot hold become U+FFFD); escaping is ElementTree's."""
    return _XML_BAD.sub("\ufffd", str(text))


def _num(v) -> str:
    if v is None:
        return "-"
    try:
        f = float(v)
    except (TypeError, ValueError):
        return str(v)
    return f"{f:.6g}" if math.isfinite(f) else str(f)


def _failing(result: dict) -> list[dict]:
    return [r for r in result.get("rows") or [] if not r.get("ok")]


def _failure_message(result: dict) -> str:
    parts = [f"{r['metric']} = {_num(r['value'])} (bound {_num(r['bound'])}, margin {_num(r['margin'])})"
             for r in _failing(result)]
    if result.get("reason"):
        parts.append(str(result["reason"]))
    return "; ".join(parts) or "failed"


def _rows_text(result: dict) -> str:
    lines = []
    for r in result.get("rows") or []:
        lines.append(f"{r['metric']}: value {_num(r['value'])}, bound {_num(r['bound'])}, margin {_num(r['margin'])}, "
                     f"noise floor {_num(r.get('noise_floor'))}, baseline {_num(r.get('baseline'))}: "
                     f"{'shown' if r.get('kind') == 'info' else 'ok' if r.get('ok') else 'EXCEEDED'}"
                     + (f" [{r['display']}]" if r.get("display") else "")
                     + (f" ({r['note']})" if r.get("kind") in ("image", "info") and r.get("note") else ""))
    cmp = result.get("baseline_image")
    if cmp:
        lines.append(f"detection limit: {_num(cmp['detection_limit'])} (a uniform change caught at 3 sigma, Student t, "
                     f"{cmp['dof']} dof)")
    return "\n".join(lines)


def _status(result: dict) -> str:
    s = result.get("status")
    if s not in _STATUSES:
        raise InputError(f"check {result.get('check')!r}: status {s!r}; expected one of {', '.join(_STATUSES)}")
    return s


def write_junit(path, results: list[dict], report=None) -> Path:
    """Write check results as JUnit XML (one test suite ``furprt check``, one test case per check).

    Parameters
    ----------
    path : str or path-like
        The XML file (written atomically; its folder is created).
    results : list of dict
        Check results (this module's schema).
    report : str or path-like, optional
        The check's HTML report (``furprt check --out DIR``): recorded as the suite's property
        ``report`` and named in every failure, so that a CI failure links to it.

    Returns
    -------
    pathlib.Path
        ``path``. A failed check has a ``<failure>`` whose message names each failing metric
        with its value, bound and margin; a skipped check has ``<skipped>`` with the reason;
        every case's ``<system-out>`` lists all its rows. Times come from ``meta["time_s"]``.

    Examples
    --------
    >>> import tempfile, xml.etree.ElementTree as ET
    >>> r = {"check": "plane", "scene": "plane-121", "status": "failed", "reason": None, "images": None,
    ...      "meta": {}, "rows": [{"metric": "direct_rmse", "value": 0.03, "bound": 0.02, "baseline": None,
    ...      "margin": -0.01, "ok": False, "noise_floor": 0.001, "display": "0.03 > 0.02"}]}
    >>> p = write_junit(tempfile.mkdtemp() + "/junit.xml", [r])
    >>> ET.parse(p).find("testsuite/testcase/failure").get("message")
    'direct_rmse = 0.03 (bound 0.02, margin -0.01)'
    """
    statuses = [_status(r) for r in results]
    n_fail, n_skip = statuses.count("failed"), statuses.count("skipped")
    total = sum(float((r.get("meta") or {}).get("time_s") or 0.0) for r in results)
    root = ET.Element("testsuites", name="furprt check", tests=str(len(results)), failures=str(n_fail),
                      errors="0", skipped=str(n_skip), time=f"{total:.3f}")
    suite = ET.SubElement(root, "testsuite", name="furprt check", tests=str(len(results)), failures=str(n_fail),
                          errors="0", skipped=str(n_skip), time=f"{total:.3f}")
    if report is not None:
        ET.SubElement(ET.SubElement(suite, "properties"), "property", name="report", value=_x(str(report)))
    for r, st in zip(results, statuses):
        t = float((r.get("meta") or {}).get("time_s") or 0.0)
        case = ET.SubElement(suite, "testcase", name=_x(r.get("check", "")),
                             classname=_x(f"furprt.check.{r.get('scene') or 'scene'}"), time=f"{t:.3f}")
        if st == "failed":
            msg = _failure_message(r)
            f = ET.SubElement(case, "failure", message=_x(msg), type="BoundExceeded")
            f.text = _x(msg + (f"\nthe check's report: {report}" if report is not None else ""))
        elif st == "skipped":
            ET.SubElement(case, "skipped", message=_x(r.get("reason") or "skipped"))
        text = _rows_text(r)
        if text:
            ET.SubElement(case, "system-out").text = _x(text)
    ET.indent(root)
    data = ET.tostring(root, encoding="utf-8", xml_declaration=True) + b"\n"
    return atomic_write_bytes(path, data)


# ---------------------------------------------------------------------------- GitHub step summary

def _md(text) -> str:
    """A Markdown table cell: control characters dropped, line breaks as spaces, pipes escaped."""
    s = "".join(c if c.isprintable() or c.isspace() else "" for c in str(text))
    return " ".join(s.split()).replace("|", "\\|")


def append_step_summary(results: list[dict], path=None, report=None) -> Path | None:
    """Append a Markdown table of check results to the GitHub Actions step summary.

    Parameters
    ----------
    results : list of dict
        Check results (this module's schema).
    path : str or path-like, optional
        The summary file; default ``GITHUB_STEP_SUMMARY`` from the environment.
    report : str or path-like, optional
        The check's HTML report (``furprt check --out DIR``), named under the table.

    Returns
    -------
    pathlib.Path or None
        The file appended to (its earlier content is kept, never truncated), or None when
        neither ``path`` nor ``GITHUB_STEP_SUMMARY`` is set (nothing is written).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "summary.md"
    >>> _ = p.write_text("earlier step\\n")
    >>> r = {"check": "sphere", "scene": "sphere", "status": "skipped", "reason": "no data", "rows": [],
    ...      "images": None, "meta": {}}
    >>> _ = append_step_summary([r], p)
    >>> p.read_text().splitlines()[0], p.read_text().count("| sphere |")
    ('earlier step', 1)
    """
    p = path if path is not None else os.environ.get("GITHUB_STEP_SUMMARY")
    if not p:
        return None
    p = Path(p)
    statuses = [_status(r) for r in results]
    lines = ["", "### furprt check", "",
             f"{len(results)} checks: {statuses.count('ok')} ok, {statuses.count('failed')} failed, "
             f"{statuses.count('skipped')} skipped", "",
             "| check | metric | value | bound | margin | noise floor | result |",
             "|---|---|---:|---:|---:|---:|---|"]
    for r, st in zip(results, statuses):
        name = _md(r.get("check", ""))
        if st == "skipped" or not r.get("rows"):
            why = r.get("reason") or st
            lines.append(f"| {name} | | | | | | {'skipped' if st == 'skipped' else st}: {_md(why)} |")
            continue
        for row in r["rows"]:
            res = "ok" if row.get("ok") else "**EXCEEDED**"
            lines.append(f"| {name} | {_md(row['metric'])} | {_num(row['value'])} | {_num(row['bound'])} | "
                         f"{_num(row['margin'])} | {_num(row.get('noise_floor'))} | {res} |")
    if report is not None:
        lines += ["", f"The check's report (every check's images, ordered by regression): `{_md(report)}`"]
    data = ("\n".join(lines) + "\n").encode()
    p.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(p, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o666)   # appended in one write, mode & ~umask
    try:
        os.write(fd, data)
    finally:
        os.close(fd)
    return p


# ---------------------------------------------------------------------------- how far a check is from its bounds

def bound_use(row: dict) -> float:
    """How much of its bound a check's table row uses: 1 - margin / |bound| (1 at the bound, above 1
    exceeded; for the two-sided image change |change| / detection limit). NaN for a row that is shown,
    not bounded (kind ``info``); inf for a failing row without a bound (no baseline).

    Parameters
    ----------
    row : one row of a check result (:mod:`furprt.reports.ci`'s schema).

    Returns
    -------
    float

    Examples
    --------
    >>> bound_use({"metric": "direct_rmse", "bound": 0.02, "margin": 0.005, "ok": True})
    0.75
    >>> bound_use({"metric": "image_change", "bound": 0.01, "margin": -0.01, "ok": False})
    2.0
    """
    if row.get("kind") == "info":
        return float("nan")
    b, mg = row.get("bound"), row.get("margin")
    if not isinstance(b, (int, float)) or not isinstance(mg, (int, float)) or not math.isfinite(b) or b == 0 \
            or not math.isfinite(mg):
        return float("inf") if not row.get("ok") else float("nan")
    return 1.0 - mg / abs(b)


def check_use(result: dict) -> float:
    """The largest :func:`bound_use` of a check's rows: the check's regression, what its report sorts by.

    Parameters
    ----------
    result : one check result (this module's schema).

    Returns
    -------
    float (-inf for a check without bounded rows: a skipped one).

    Examples
    --------
    >>> rows = [{"metric": "direct_rmse", "bound": 0.02, "margin": 0.005, "ok": True},
    ...         {"metric": "image_change", "bound": 0.01, "margin": -0.01, "ok": False}]
    >>> check_use({"rows": rows}), check_use({"rows": []})
    (2.0, -inf)
    """
    us = [bound_use(r) for r in result.get("rows") or []]
    us = [u for u in us if u == u]
    return max(us) if us else -math.inf
