"""A check's output as a results folder: what ``furprt check --out DIR`` writes and ``furprt report DIR`` reports.

::

    DIR/
      check.json                  every check: its verdicts, bounds, detection limits, the signed mean
                                  ratio to the baseline image with its CI, mean z, z-pass, the distances
                                  to the ground truth, provenance, and the names of its images
      img/<check>-<digest>-test.exr       the method's relit image (this run)
      img/<check>-<digest>-baseline.exr   the baseline image (mean of the reference seed replicates)
      img/<check>-<digest>-gt.exr         the check's ground truth (direct, or its first mode)
      img/<check>-<digest>-z.exr          the check's per-pixel z against the baseline image

Every image is an EXR of half floats with channels R, G, B and ``Y.se`` (the standard error of the
pixel's luminance; the z map: Y and mask), as the report's viewer stores a study's images. With a
baseline image, ``Y.se`` of the test and baseline images is the check's own noise model
(:func:`furprt.reports.check.compare_to_baseline`: sqrt(g sigma^2) and sqrt(sigma^2 / n), sigma^2 the
pooled seed variance), so the viewer's z = (Y_test - Y_base) / sqrt(se_test^2 + se_base^2) is the
check's z; the test image also holds the object mask the check used (channel ``mask``).

**Nothing half-written.** Each image is written atomically under a name that holds the digest of its
pixels, and ``check.json`` (written atomically, last) names them: a folder always holds a complete
``check.json`` and every file it names, from one run or the one before; the images no ``check.json``
names any more are removed afterwards.
"""
from __future__ import annotations

import hashlib
import time
from pathlib import Path

import numpy as np

from furprt.imaging import luminance
from furprt.io import atomic_write_json, write_exr

from .ci import check_use, safe_name
from .layout import CHECK_JSON
from .metrics import Image, object_mask

__all__ = ["CHECK_JSON", "CHECK_FORMAT", "write_check_results", "baseline_maps"]

#: The format number of ``check.json`` (:data:`furprt.reports.layout.CHECK_JSON`).
CHECK_FORMAT = 1
_IMG = "img"


def baseline_maps(test: Image, reps: dict, seed_offset: int = 0) -> dict:
    """The baseline image and the per-pixel noise of the check's comparison with it, full-size.

    The same model as :func:`furprt.reports.check.compare_to_baseline` (whose fields it does not
    repeat): the reference is the mean of the replicates at other seed offsets (n of them), sigma^2
    the pooled seed variance over the object's pixels, g the run's view-group noise over the
    baseline's, z = (Y_run - Y_ref) / sqrt(sigma^2 (g + 1/n)).

    Parameters
    ----------
    test : the method's image of this run.
    reps : the baseline's seed replicates (:func:`furprt.reports.check.load_baseline_images`).
    seed_offset : the run's seed offset.

    Returns
    -------
    dict: ``rgb`` (H, W, 3) the reference mean, ``se_ref`` and ``se_test`` (H, W) the luminance standard
    errors of the reference and of the run under that model, ``z`` (H, W; 0 outside the mask), ``mask``.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> mean = 0.5 + 0.005 * rng.normal(size=(6, 8, 8, 1)) * np.ones(3)
    >>> reps = {"mean": mean, "var_lum": np.full((6, 8, 8), 0.005 ** 2), "mask": np.ones((8, 8), bool),
    ...         "seed_offsets": np.arange(6)}
    >>> from furprt.reports.check import compare_to_baseline
    >>> m = baseline_maps(Image(mean[0]), reps, 0)
    >>> bool(np.isclose(m["z"].mean(), compare_to_baseline(Image(mean[0]), reps, 0)["mean_z"]))
    True
    """
    from .check import _replicate_luminance, _run_noise_factor, _seed_noise
    Yk_full, vk_full, offs = _replicate_luminance(test, reps)
    m = np.asarray(reps["mask"], bool) | object_mask(test)
    ref = [k for k, o in enumerate(offs) if o != int(seed_offset)]
    n = len(ref)
    Yk, vk = Yk_full[:, m], vk_full[:, m]
    vbar = vk.mean(0)
    _, _, sig2 = _seed_noise(vbar, Yk.var(0, ddof=1), Yk.mean(0) ** 2, int(m.sum()))
    g = _run_noise_factor(test, m, vbar)
    rgb = np.asarray(reps["mean"], np.float64)[ref].mean(0)
    s2 = vk_full.mean(0)                          # outside the object: the view groups' variance
    s2[m] = sig2
    y = np.nan_to_num(luminance(test.mean))
    z = np.zeros(m.shape)
    z[m] = (y[m] - Yk_full[ref].mean(0)[m]) / np.sqrt(sig2 * (g + 1.0 / n))
    return {"rgb": rgb, "se_ref": np.sqrt(s2 / n), "se_test": np.sqrt(s2 * g), "z": z, "mask": m}


def _digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(np.asarray(a, np.float32)).tobytes())
    return h.hexdigest()[:12]


def _exr(path: Path, rgb, se, meta: dict, extra: dict | None = None) -> None:
    rgb = np.nan_to_num(np.asarray(rgb, np.float64))
    ch = {"R": rgb[..., 0], "G": rgb[..., 1], "B": rgb[..., 2], "Y.se": np.nan_to_num(np.asarray(se, np.float64))}
    ch.update(extra or {})
    write_exr(path, {k: np.asarray(v, np.float32) for k, v in ch.items()}, meta, half=True)


def _check_images(out: Path, r: dict) -> dict:
    """Write one check's images (test, baseline, ground truth, z); their names relative to ``out``."""
    im = r["images"]
    test = Image(im["test"], im.get("test_var"), im.get("test_var_lum"))
    reps = im.get("baseline_reps")
    maps = baseline_maps(test, reps, int(r["meta"].get("seed_offset") or 0)) if reps is not None else None
    stem = f"{safe_name(r['check'])}-{_digest(im['test'], im['reference'], *([maps['rgb']] if maps else []))}"
    meta = {"check": r["check"], "scene": r.get("scene"), "status": r.get("status"), "gt_spp": r["meta"].get("gt_spp"),
            "config": r["meta"].get("config")}
    mask = maps["mask"] if maps else np.asarray(im["mask"], bool)
    names = {}

    def put(kind, rgb, se, quantity, extra=None):
        names[kind] = f"{_IMG}/{stem}-{kind}.exr"
        _exr(out / names[kind], rgb, se, dict(meta, quantity=quantity), extra)
    se_t = maps["se_test"] if maps else np.sqrt(np.maximum(np.nan_to_num(test.variance_lum), 0))
    put("test", im["test"], se_t, "the method's relit image, linear RGB; Y.se: " + (
        "its luminance's seed standard error sqrt(g sigma^2) (the check's noise model)" if maps else
        "the view groups' standard error of its luminance"), {"mask": mask.astype(np.float32)})
    ref_lum = im.get("ref_var_lum")
    se_gt = np.sqrt(np.maximum(np.nan_to_num(ref_lum if ref_lum is not None else
                                             Image(im["reference"], im["ref_var"]).variance_lum), 0))
    put("gt", im["reference"], se_gt, "the check's ground truth, linear RGB; Y.se: its luminance's standard error")
    if maps:
        put("baseline", maps["rgb"], maps["se_ref"], "the baseline image: the mean of the seed replicates at other "
            "seed offsets, linear RGB; Y.se: sqrt(sigma^2 / n)")
        names["z"] = f"{_IMG}/{stem}-z.exr"
        write_exr(out / names["z"], {"Y": maps["z"].astype(np.float32), "mask": mask.astype(np.float32)},
                  dict(meta, quantity="z = (Y_test - Y_baseline) / sqrt(sigma^2 (g + 1/n)); 0 outside the mask"),
                  half=True)
    return names


def _entry(r: dict, images: dict) -> dict:
    cmp = dict(r.get("baseline_image") or {})
    cmp.pop("null", None)
    return {"check": r["check"], "scene": r.get("scene"), "status": r["status"], "reason": r.get("reason"),
            "rows": r.get("rows") or [], "meta": r.get("meta") or {}, "baseline_image": cmp or None,
            "regression": check_use(r), "images": images}


def write_check_results(out, results: list[dict], *, thresholds=None, baseline=None, seed: int = 0) -> Path:
    """Write check results as a results folder (the module docstring gives its layout).

    Parameters
    ----------
    out : the folder (created).
    results : :func:`furprt.reports.check.run_checks` results.
    thresholds, baseline : the thresholds TOML and baseline JSON the checks ran with (recorded).
    seed : the run's seed offset (recorded).

    Returns
    -------
    pathlib.Path of ``check.json``.

    Examples
    --------
    >>> import tempfile
    >>> r = {"check": "plane", "scene": "plane-121", "status": "skipped", "reason": "data not present", "rows": [],
    ...      "images": None, "meta": {}}
    >>> p = write_check_results(tempfile.mkdtemp(), [r])
    >>> import json; d = json.loads(p.read_text()); d["ok"], d["checks"][0]["status"], d["checks"][0]["images"]
    (True, 'skipped', {})
    """
    from furprt import __version__
    from furprt.provenance import git_commit
    out = Path(out)
    (out / _IMG).mkdir(parents=True, exist_ok=True)
    entries = [_entry(r, _check_images(out, r) if r.get("images") is not None else {}) for r in results]
    doc = {"format": CHECK_FORMAT, "kind": "furprt check", "furprt": __version__, "commit": git_commit(),
           "date": time.strftime("%Y-%m-%d %H:%M:%S"), "thresholds": None if thresholds is None else str(thresholds),
           "baseline": None if baseline is None else str(baseline), "seed": int(seed),
           "ok": not any(r["status"] == "failed" for r in results), "checks": entries}
    p = atomic_write_json(out / CHECK_JSON, doc)
    keep = {Path(n).name for e in entries for n in e["images"].values()}
    for f in (out / _IMG).glob("*.exr"):          # images of an earlier run that check.json no longer names
        if f.name not in keep:
            f.unlink(missing_ok=True)
    return p
