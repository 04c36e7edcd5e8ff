"""CI regression thresholds: render at CI size, compare with a stored baseline, fail loudly.

``thresholds.toml`` holds ``[[check]]`` tables::

    [[check]]
    name = "plane-paper-config"          # shown in the table, key of the baseline
    scene = "plane-121"
    set = { "camera.resolution" = [32, 32] }   # scene overrides
    gt_spp = 64
    config = { subset = "1,4,7,10,13,16", poly_order = 3, sh_bands = 4, samples = 128, tau = "planar" }
    metrics = ["direct_rmse", "direct_relmse"]   # bounded relative to the baseline
    margin = 0.10                        # bound = baseline x (1 + margin), see below
    bounds = { direct_z_pass = 0.99 }    # absolute bounds (optional)

Every metric is the noise-corrected value over the object's pixels (both images' noise
removed, :mod:`furprt.reports.metrics`). A baseline (``furprt check --update-baseline``)
stores each check's values with their standard errors and provenance (commit, versions,
scene hash, seeds, spp). The bound of a squared-error metric (rmse is bounded as MSE, relmse
as itself) is baseline + max(margin x baseline, 3 sqrt(2) max(SE, seed SD)): the margin can
never be set below what noise explains at 3 sigma (two independent renders of the same size,
each with the baseline's standard error, or each with the spread of the metric over the
baseline's seeds: ``--update-baseline`` reruns every check with ``--baseline-seeds`` seed
offsets, and that spread includes the method's own sampling of the transfer, which the
images' variances do not hold); the margin used is shown. A bound in ``bounds`` is absolute:
an upper bound, or a lower bound for metrics where larger is better (psnr, ssim, z_pass).
A check whose scene needs data that is not present is skipped, with the reason.

A baseline entry records what it was made from (:data:`DEFINITION_KEYS`: the scene hash of the
check's scene with its overrides, the configuration, the ground truth's spp and seed, the
resolution, the view groups, at the entry's seed offset). A check whose definition no longer
gives those values is refused (:class:`~furprt.errors.StaleInputError`, naming the check and
each differing key, exit 2) instead of being compared with a baseline of something else;
``furprt check --update-baseline`` measures it again. An entry written before a key was
recorded (``groups`` in the shipped baseline) is compared on the keys it has.

**The baseline image.** Every bound above is on a distance to the ground truth, which cannot
tell the direction of an error (a method already 3 % bright passes when scaled by 0.95). So
``--update-baseline`` also stores, per check, the method's relit image of each of its seed
replicates (``<baseline stem>/<check>.npz``, compressed, its digest in the entry: a changed or
missing file makes the entry stale), and every run compares its own image with them, per object
pixel, on luminance (:func:`compare_to_baseline`):

* The replicates are the check at seed offsets s, s+1, ..., s+K-1 (K = ``--baseline-seeds``,
  default 10): the transfer's seed ``prt.seed`` and the view jitter move, the ground truth's seed
  stays (the comparison with the baseline image does not involve the ground truth, and one
  ground truth is rendered instead of K).
* The transfer is drawn once with the fixed ``prt.seed``; its error is shared by every pixel of
  a vertex's neighbourhood and is in no view-group variance. Two numbers come from the replicates:
  (a) per pixel, the seed variance, pooled: sigma^2 = rho v + b Y^2, the view groups' variance
  map v (averaged over the replicates) scaled by rho >= 1 plus a transfer noise relative to the
  pixel's luminance Y, the two fitted (non-negative least squares) to the per-pixel variances over
  the replicates (those alone would make z Student-t with K - 1 dof); (b) the seed-to-seed SD of the image mean itself (sum over the object, every pixel's
  correlation included), with K - 1 degrees of freedom.
* The reference is the mean of the replicates whose seed offset differs from the run's: a run at
  offset 0 is the very draw of replicate 0 (same transfer, same jitter), so it is left out and the
  reference is independent of the run (K - 1 replicates; a new seed uses all K).
* The signed mean ratio r = sum Y_run / sum Y_ref has SE = sd_b sqrt(g + 1/n) (n replicates in the
  reference; g >= 1 the run's own view-group noise over the baseline's, pooled over the object: a
  noisier run widens its own interval). Its 95 % CI and its **detection limit**, the smallest
  uniform change caught at 3 sigma, use Student t with K - 1 dof (t = 4.1 for K = 10; 6.6 for
  K = 5): limit = t_{K-1}(0.99865) SE. The check fails when |r - 1| > limit. The shipped checks'
  size, spp and samples are chosen so that the limit is at most :data:`DETECTION_LIMIT_MAX`.
* The same ratio over the object's **core** (its pixels farther from the silhouette than the
  :data:`CORE_QUANTILE` = 30 % quantile of their distances to it), with its own seed spread and
  detection limit. A change of the fur's optical depth moves the core and the silhouette in opposite
  directions (more fur: a darker core, a brighter rim), so the whole image's mean partly cancels it
  (sphere, alpha x1.05, measured: core -0.55 %, silhouette pixels +0.8 %, whole -0.38 %), and the
  silhouette's pixels carry the coverage noise of the view jitter (their seed spread is about 10x
  the core's), so the core's limit is the smaller one. Uniform changes are still the ratio's.
  False alarms: each of the five image statistics (ratio, core ratio, mean z, mean z^2, z-pass) is
  bounded at 3 sigma of its own null spread (Student t for the two ratios: 0.27 % each, two-sided),
  so noise alone fails a check's image rows at most 1.35 % of the time (the statistics are
  correlated: less). Measured: five new seeds on each shipped check, none failed.
* Per pixel z = (Y_run - Y_ref) / sqrt(sigma^2 (g + 1/n)). The
  mean z, the mean z^2 (a zero-mean pattern, a checkerboard, moves it and not the ratio) and the
  z-pass (fraction |z| < 3) are bounded by their null distribution measured on the replicates
  themselves (each against the mean of the others): mean +- t_{K-1}(0.99865) x their SD, never
  tighter than 3 x the pixel-independent SD (1/sqrt(N), sqrt(2/N), the binomial one).

The signed bias to the ground truth (mean luminance ratio - 1 over the object) is shown beside
the distances (rows of kind ``info``, not bounded). ``run_checks(perturb=..., method_overrides=...)``
inject a regression into the method alone through the same code path (tests: x0.98, x1.02, a
+-3 % checkerboard, a rotated light, another alpha must fail).
"""
from __future__ import annotations

import dataclasses
import io
import json
import math
import statistics
import tempfile
import time
from importlib.resources import files
from pathlib import Path

import numpy as np

from furprt.data import locate
from furprt.errors import FurprtError, ParameterError, SpecError, StaleInputError
from furprt.imaging import LUMINANCE, luminance
from furprt.io import arrays_digest, atomic_write_bytes, atomic_write_json, load_npz_checked, read_toml
from furprt.model.geometry import build_geometry
from furprt.model.lighting import Lighting
from furprt.model.params import MODES
from furprt.model.spec import load_scene
from furprt.provenance import git_commit, machine, versions

from . import metrics as M
from .ci import safe_name
from .columns import metric_fields
from .config import Config
from .evaluate import SceneState, relit
from .metrics import CORRECTED, HIGHER_IS_BETTER, METRICS, Image, object_mask
from .study import Study


__all__ = ["load_thresholds", "run_checks", "default_thresholds", "default_baseline", "load_baseline",
           "write_baseline", "check_definition", "stale_entries", "NOISE_SIGMAS", "DEFINITION_KEYS",
           "baseline_images_dir", "load_baseline_images", "compare_to_baseline", "DETECTION_LIMIT_MAX"]

NOISE_SIGMAS = 3.0
#: The largest detection limit (uniform change caught at 3 sigma) a shipped check may have.
DETECTION_LIMIT_MAX = 0.01
_CFG_KEYS = {"subset", "poly_order", "sh_bands", "samples", "tau", "alpha", "transfer_at", "window", "pixel_samples",
             "seed"}
_CHECK_KEYS = {"name", "scene", "set", "gt_spp", "config", "metrics", "margin", "bounds", "groups"}

#: What a baseline entry's values were made from (its provenance keys compared with the check's definition).
DEFINITION_KEYS = ("scene_hash", "config", "gt_spp", "gt_seed", "resolution", "groups")
#: Configuration fields added after baselines were recorded, with the value a baseline without them meant.
_FIELD_ADDED = {"compress": "", "bounces": 0}


def default_thresholds() -> Path:
    """The thresholds shipped with furprt (package data ``furprt.reports/thresholds.toml``).

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> default_thresholds().name
    'thresholds.toml'
    """
    return Path(str(files("furprt.reports") / "thresholds.toml"))


def default_baseline(thresholds: Path) -> Path:
    """The baseline file beside a thresholds file: ``<stem>.baseline.json``.

    Parameters
    ----------
    thresholds : the thresholds TOML.

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> default_baseline("ci/thresholds.toml").as_posix()
    'ci/thresholds.baseline.json'
    """
    thresholds = Path(thresholds)
    return thresholds.with_name(thresholds.stem + ".baseline.json")


def _metric_name(b, where):
    mode, _, m = b.partition("_")
    if mode not in MODES or m not in METRICS:
        raise SpecError(f"{where}: '{b}': expected direct_METRIC or full_METRIC with METRIC one of "
                        f"{', '.join(METRICS)}")
    return mode, m


def load_thresholds(path) -> list[dict]:
    """The validated ``[[check]]`` tables of a thresholds file.

    Parameters
    ----------
    path : the thresholds TOML (module docstring: its keys).

    Returns
    -------
    list of dict, one per check (defaults filled in).

    Raises
    ------
    SpecError
        A table with an unknown key, a bad metric name or a missing value (file and check named).

    Examples
    --------
    >>> len(load_thresholds(default_thresholds())) > 0
    True
    """
    path = Path(path)
    doc = read_toml(path, "thresholds file")
    checks = doc.get("check")
    if not isinstance(checks, list) or not checks:
        raise SpecError(f"{path}: expected one or more [[check]] tables")
    names = set()
    for i, c in enumerate(checks):
        where = f"{path}: check {i + 1}"
        bad = set(c) - _CHECK_KEYS
        if bad:
            raise SpecError(f"{where}: unknown keys {sorted(bad)}; valid: {sorted(_CHECK_KEYS)}")
        for k in ("scene", "config"):
            if k not in c:
                raise SpecError(f"{where}: key '{k}' is required")
        c.setdefault("name", f"check{i + 1}")
        if c["name"] in names:
            raise SpecError(f"{where}: name {c['name']!r} is used twice")
        names.add(c["name"])
        bad = set(c["config"]) - _CFG_KEYS
        if bad:
            raise SpecError(f"{where}: unknown config keys {sorted(bad)}; valid: {sorted(_CFG_KEYS)}")
        c.setdefault("metrics", [])
        c.setdefault("bounds", {})
        if not c["metrics"] and not c["bounds"]:
            raise SpecError(f"{where}: give 'metrics' (relative to the baseline) or 'bounds' (absolute)")
        for m in c["metrics"]:
            _, name = _metric_name(m, where)
            if name not in CORRECTED or name == "psnr":
                raise SpecError(f"{where}: metric '{m}': baseline-relative bounds are for noise-corrected error "
                                f"metrics ({', '.join(sorted(CORRECTED - {'psnr'}))}); use 'bounds' for {name}")
        for b, v in c["bounds"].items():
            _metric_name(b, where)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise SpecError(f"{where}: bound '{b}': expected a number, got {v!r}")
        m = c.get("margin", 0.10)
        if isinstance(m, bool) or not isinstance(m, (int, float)) or m < 0:
            raise SpecError(f"{where}: margin: expected a number >= 0, got {m!r}")
        c["margin"] = float(m)
    return checks


def load_baseline(path) -> dict:
    """The stored baseline ({check name: {...}}), or {} when there is none.

    Parameters
    ----------
    path : the baseline JSON (:func:`write_baseline`).

    Returns
    -------
    dict by check name: ``values`` (measured), ``provenance``, ``image`` (the replicates' file).

    Examples
    --------
    >>> load_baseline("/nonexistent/thresholds.baseline.json")
    {}
    """
    path = Path(path)
    if not path.is_file():
        return {}
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise SpecError(f"{path}: not a readable baseline ({e}); delete it and run `furprt check --update-baseline`") \
            from None
    if not isinstance(doc, dict) or not isinstance(doc.get("checks"), dict):
        raise SpecError(f"{path}: not a furprt baseline (expected an object with 'checks')")
    return doc["checks"]


def write_baseline(path, results: list[dict], previous: dict | None = None, replicas: list[list[dict]] = ()) -> Path:
    """Store the measured values of ``results`` as the new baseline (with provenance), and the
    method's image of every seed replicate beside it (:func:`baseline_images_dir`).

    Parameters
    ----------
    path : the baseline JSON (written atomically; the images first, the JSON records their digest).
    results : :func:`run_checks` results (the baseline's seed offset).
    previous : the entries kept for checks not in ``results`` (``--only``).
    replicas : the same checks run with other seed offsets (``run_checks(seed=k)``). Their
        spread is every source of run-to-run noise at once (the ground truth's, the relit image's
        and the method's own sampling of the transfer, which a fixed seed freezes into one image but
        a new seed redraws); it is stored per metric (``seed_sd``, in the bound's space) and the bound
        is then never inside it. With at least 3 replicates in all, their images (mean, luminance
        variance, object mask, seed offsets) are stored as ``<check>.npz`` and the entry's ``image``
        records the file's digest, the detection limit and the spread of the image mean.

    Returns
    -------
    pathlib.Path : ``path``.

    Raises
    ------
    ParameterError
        A result made with an injected error (``perturb``/``method_overrides``): never a baseline.
    """
    checks = dict(previous or {})
    for r in [r for rep in [results, *replicas] for r in rep]:
        if (r.get("meta") or {}).get("perturbed"):
            raise ParameterError(f"check {r['check']!r}: a result with an injected error (perturb or "
                                 f"method_overrides) cannot become a baseline")
    for r in results:
        if r["status"] == "skipped":
            continue
        reps = [x for rep in replicas for x in rep if x["check"] == r["check"] and x["status"] != "skipped"]
        prov = {k: v for k, v in r["meta"].items() if k != "time_s"}     # a run's duration is not provenance
        entry = {"values": _seed_values(r, reps),
                 "provenance": dict(prov, commit=git_commit(), versions=versions(), machine=machine()["cpu"],
                                    seeds=1 + len(reps), date=time.strftime("%Y-%m-%d %H:%M:%S"))}
        allr = [r] + reps
        if len(allr) >= 3 and all(x.get("images") is not None for x in allr):
            entry["image"] = _baseline_image_entry(path, r, allr)
        checks[r["check"]] = entry
    return atomic_write_json(path, {"format": 1, "checks": checks})


def _seed_values(r, reps) -> dict:
    """The measured values of result ``r``; with 3 seeds or more (``reps`` the replicates), each squared-error
    metric's values at every seed (``seed_values``) and their SD (``seed_sd``)."""
    values = {k: dict(v) for k, v in r["measured"].items()}
    for key, mv in values.items():
        name = key.split("_", 1)[1]
        if name not in CORRECTED or name == "psnr":
            continue
        sq = [_sq_value(mv, name)] + [_sq_value(x["measured"][key], name) for x in reps if key in x["measured"]]
        if len(sq) >= 3:
            mv["seed_values"] = sq
            mv["seed_sd"] = float(statistics.stdev(sq))
    return values


def _baseline_image_entry(path, r, allr) -> dict:
    """Write the method's image of every seed replicate of ``r``'s check beside the baseline ``path``;
    the entry that records the file's digest, the detection limit and the seed spread."""
    arrays = _replicate_arrays(allr)
    f = _image_file(path, r["check"])
    digest = _write_images(f, arrays)
    im = r["images"]
    cmp = compare_to_baseline(Image(im["test"], im.get("test_var"), im.get("test_var_lum")), arrays,
                              int(r["meta"]["seed_offset"]))
    return {"file": f"{baseline_images_dir(path).name}/{f.name}", "sha256": digest,
            "seed_offsets": [int(o) for o in arrays["seed_offsets"]],
            "quantity": "the method's relit image of each seed replicate (mean RGB, luminance "
                        "variance of the view groups, object mask)",
            "detection_limit": cmp["detection_limit"], "seed_sd_ratio": cmp["seed_sd_ratio"],
            "seed_factor": cmp["seed_factor"]}


def _check_overrides(c, sc, seed: int = 0, gt_seed: int | None = None) -> tuple[dict, dict]:
    """(scene overrides, configuration values) of check ``c`` at seed offset ``seed`` (``sc``: its scene;
    ``gt_seed``: the ground truth's offset, default ``seed``)."""
    ov = dict(c.get("set", {}))
    gt = seed if gt_seed is None else gt_seed
    if gt:
        ov["groundtruth.seed"] = sc.groundtruth.seed + gt
    cfgd = dict(c["config"])
    if "seed" in cfgd or seed:
        ov["prt.seed"] = int(cfgd.pop("seed", sc.prt.seed)) + seed
    return ov, cfgd


def check_definition(c: dict, seed: int = 0) -> dict:
    """What check ``c`` (a validated ``[[check]]`` table) measures, as its baseline records it.

    Parameters
    ----------
    c : one check of :func:`load_thresholds`.
    seed : the seed offset (every seed moved by it, as :func:`run_checks` does).

    Returns
    -------
    dict with the :data:`DEFINITION_KEYS`: ``scene_hash`` (the check's scene with its overrides
    and the configuration's alpha, as a study row's), ``config`` (the configuration, scene
    defaults filled in), ``gt_spp``, ``gt_seed``, ``resolution`` ("WxH"), ``groups``.

    Examples
    --------
    >>> from furprt.reports.check import check_definition
    >>> c = {"scene": "sphere", "set": {"camera.resolution": [24, 24]}, "gt_spp": 64, "config": {"samples": 32}}
    >>> d = check_definition(c)
    >>> d["config"]["samples"], d["gt_spp"], d["resolution"], d["groups"]
    (32, 64, '24x24', 4)
    >>> check_definition(c, seed=2)["gt_seed"] - d["gt_seed"]
    2
    """
    from furprt.method.estimate import DEFAULT_GROUPS
    ov, cfgd = _check_overrides(c, load_scene(c["scene"], dict(c.get("set", {}))), seed)
    base = load_scene(c["scene"], ov)
    cfg = Config.from_scene(base, name=c["scene"], check=False, **cfgd)
    W, H = base.camera.resolution
    return {"scene_hash": base.with_overrides({"fur.alpha": cfg.alpha}).hash(), "config": cfg.as_dict(),
            "gt_spp": int(c.get("gt_spp") or base.groundtruth.spp), "gt_seed": base.groundtruth.seed,
            "resolution": f"{W}x{H}", "groups": int(c.get("groups") or DEFAULT_GROUPS)}


def stale_entries(checks: list[dict], base: dict, baseline=None) -> dict:
    """The baseline entries that no longer match their check's definition.

    Parameters
    ----------
    checks : validated checks (:func:`load_thresholds`).
    base : the stored baseline (:func:`load_baseline`).
    baseline : the baseline JSON's path: an entry that records a baseline image (``image.sha256``)
        is also compared with the image file (key ``image``: the recorded digest, the file's or None).

    Returns
    -------
    ``{check name: {key: [value in the baseline, value of the definition now]}}``; a ``config``
    field is named ``config.FIELD``; only the keys an entry records are compared.
    """
    out = {}
    for c in checks:
        prov = (base.get(c["name"]) or {}).get("provenance")
        if not isinstance(prov, dict):
            continue
        now = check_definition(c, int(prov.get("seed_offset") or 0))
        diff = {}
        for k in DEFINITION_KEYS:
            if k not in prov:
                continue
            if k == "config" and isinstance(prov[k], dict):
                for f in sorted(set(prov[k]) | set(now[k])):
                    old, new = prov[k].get(f, _FIELD_ADDED.get(f)), now[k].get(f)
                    if old != new:
                        diff[f"config.{f}"] = [old, new]
            elif prov[k] != now[k]:
                diff[k] = [prov[k], now[k]]
        want = ((base.get(c["name"]) or {}).get("image") or {}).get("sha256")
        if baseline is not None and want:
            d = load_npz_checked(_image_file(baseline, c["name"]))
            have = None if d is None else arrays_digest(d)
            if have != want:
                diff["image"] = [want, have]
        if diff:
            out[c["name"]] = diff
    return out


def _sq_value(mv: dict, name: str) -> float:
    """The corrected value in its bound's space; for RMSE the corrected MSE itself (may be < 0)."""
    return mv["mse_corrected"] if name == "rmse" else mv["corrected"]


def _bound_row(key, mv_now: dict, base: dict | None, margin: float) -> dict:
    name = key.split("_", 1)[1]
    val = mv_now["corrected"]
    row = {"metric": key, "value": val, "display": mv_now["display"], "noise_floor": mv_now["noise_floor"],
           "kind": "baseline"}
    if base is None:
        row.update(bound=float("nan"), baseline=None, margin=float("nan"), ok=False, margin_used=None,
                   note="no baseline: run `furprt check --update-baseline`")
        return row
    b, bse = base["corrected"], base["se_sq"]
    b_sq = _sq_value(base, name)
    seed_sd = base.get("seed_sd") or 0.0
    noise = NOISE_SIGMAS * math.sqrt(2.0) * max(bse, seed_sd)
    extra = max(margin * max(b_sq, 0.0), noise)
    bound_sq = max(b_sq, 0.0) + extra
    bound = math.sqrt(bound_sq) if name == "rmse" else bound_sq
    now_sq = _sq_value(mv_now, name)
    ok = now_sq <= bound_sq
    used = extra / b_sq if b_sq > 0 else float("inf")
    row.update(bound=bound, baseline=b, margin=bound - val, ok=bool(ok), margin_used=used,
               margin_asked=margin, noise_margin=(noise / b_sq if b_sq > 0 else float("inf")),
               seed_sd=seed_sd or None,
               note=(f"bound = baseline + max({margin:.0%} of baseline, {NOISE_SIGMAS:g} sigma of noise"
                     + (", noise from the spread over seeds" if seed_sd > bse else "") + ")"
                     + (" (noise-limited)" if noise > margin * max(b_sq, 0.0) else "")))
    return row


def _abs_row(key, mv_now: dict, bound: float) -> dict:
    name = key.split("_", 1)[1]
    v = mv_now["best"]
    hib = name in HIGHER_IS_BETTER
    ok = v >= bound if hib else v <= bound
    note = "lower bound" if hib else "upper bound"
    fl, fse = mv_now.get("noise_floor"), mv_now.get("floor_se")
    if hib and fl is not None and fse is not None and math.isfinite(fl) and bound > fl - 3 * fse:
        # noise alone reads `fl` +- `fse`: a bound above fl - 3 SE fails on noise (often, above fl)
        note += f"; inside the noise (floor {fl:.4g} +- {fse:.2g}): can fail on noise alone"
    return {"metric": key, "value": v, "display": mv_now["display"], "bound": bound, "baseline": None,
            "margin": (v - bound) if hib else (bound - v), "ok": bool(ok), "noise_floor": mv_now["noise_floor"],
            "kind": "absolute", "note": note}


def _measured(row, key) -> dict:
    """The fields of one metric of a study row that a check and a baseline use."""
    name = key.split("_", 1)[1]
    # row columns (furprt.reports.columns): `key` is the corrected value where the metric has one,
    # `key`_raw the raw one; the stored fields keep the metric module's names (value = raw)
    raw = f"{key}_raw" if name in CORRECTED else key
    se = row.get(f"{key}_se")
    se_sq = row[f"{key}_mse_se"] if name == "rmse" else se
    best = row[key]
    return {"value": row[raw], "corrected": best, "se": se, "se_sq": se_sq, "best": best,
            "mse_corrected": row.get(f"{key}_mse"),
            "noise_floor": row.get(f"{raw}_floor"), "floor_se": row.get(f"{raw}_floor_se"), "display": row.get(f"{key}_display", f"{row[key]:.4g}"),
            "at_floor": bool(row.get(f"{key}_at_floor", False))}


def _missing_data(sc):
    return [k for k in sc.data_keys().values() if locate(k)[0] is None]


# ---------------------------------------------------------------------------- the baseline image

def baseline_images_dir(baseline) -> Path:
    """The folder of a baseline's images: the baseline JSON's path without its suffix
    (``thresholds.baseline.json`` -> ``thresholds.baseline/``), one ``<check>.npz`` per check.

    Parameters
    ----------
    baseline : the baseline JSON.

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> baseline_images_dir("ci/thresholds.baseline.json").as_posix()
    'ci/thresholds.baseline'
    """
    baseline = Path(baseline)
    return baseline.with_suffix("") if baseline.suffix else baseline.with_name(baseline.name + ".images")


def _image_file(baseline, name: str) -> Path:
    return baseline_images_dir(baseline) / f"{safe_name(name)}.npz"


def _write_images(path: Path, arrays: dict) -> str:
    """Write a compressed npz atomically (with the digest inside); returns the digest."""
    d = arrays_digest(arrays)
    buf = io.BytesIO()
    np.savez_compressed(buf, __digest__=np.array(d), **arrays)
    atomic_write_bytes(path, buf.getvalue())
    return d


def _replicate_arrays(reps: list[dict]) -> dict:
    """The stored arrays of a check's seed replicates (results of :func:`run_checks` at several seed offsets)."""
    ims = [r["images"] for r in reps]
    shapes = {np.shape(im["test"]) for im in ims}
    if len(shapes) != 1:
        raise ParameterError(f"check {reps[0]['check']!r}: seed replicates of different sizes {sorted(shapes)}")
    mean = np.stack([np.asarray(im["test"], np.float32) for im in ims])
    var_lum = np.stack([np.asarray(im["test_var_lum"] if im.get("test_var_lum") is not None else
                                   (np.asarray(im["test_var"]) * _W2()).sum(-1) if im.get("test_var") is not None
                                   else np.zeros(mean.shape[1:3]), np.float32) for im in ims])
    mask = np.any(np.stack([np.asarray(im["test_mask"], bool) for im in ims]), 0)
    return {"mean": mean, "var_lum": var_lum, "mask": mask,
            "seed_offsets": np.asarray([r["meta"]["seed_offset"] for r in reps], np.int64)}


def _W2():
    return np.asarray(LUMINANCE) ** 2


def load_baseline_images(baseline, name: str, entry: dict | None = None) -> dict | None:
    """The stored seed replicates of check ``name`` (None when the baseline has none).

    Parameters
    ----------
    baseline : the baseline JSON (the images lie in :func:`baseline_images_dir`).
    name : the check's name.
    entry : its baseline entry; its ``image.sha256`` must match the file's digest.

    Returns
    -------
    dict with ``mean`` (K, H, W, 3), ``var_lum`` (K, H, W), ``mask`` (H, W), ``seed_offsets`` (K,).

    Raises
    ------
    StaleInputError
        The file is damaged, or is not the one the entry records.
    """
    p = _image_file(baseline, name)
    if not p.is_file():
        return None
    d = load_npz_checked(p, ("mean", "var_lum", "mask", "seed_offsets"))
    want = ((entry or {}).get("image") or {}).get("sha256")
    if d is None or (want is not None and arrays_digest(d) != want):
        raise StaleInputError(f"{p}: the baseline image of check {name!r} is damaged or not the one "
                              f"{Path(baseline).name} records", hint="run `furprt check --update-baseline`")
    return d


def _tq(dof: int, p: float) -> float:
    from scipy.stats import t as student_t
    return float(student_t.ppf(p, max(int(dof), 1)))


#: The one-sided tail probability of NOISE_SIGMAS standard deviations (two-sided: 0.27 %).
_P3 = 0.5 * (1.0 + math.erf(NOISE_SIGMAS / math.sqrt(2.0)))


def _z_stats(z: "np.ndarray") -> tuple[float, float, float]:
    return float(np.mean(z)), float(np.mean(z * z)), float(np.mean(np.abs(z) < NOISE_SIGMAS))


def _replicate_luminance(test, reps) -> tuple:
    """The baseline replicates' luminance (K, H, W), its view-group variance and the seed offsets, checked."""
    Yk = luminance(np.asarray(reps["mean"], np.float64))                  # (K, H, W)
    vk = np.asarray(reps["var_lum"], np.float64)
    offs = [int(o) for o in np.asarray(reps["seed_offsets"]).ravel()]
    if len(offs) < 3:
        raise ParameterError(f"a baseline image of {len(offs)} seed replicate(s): at least 3 are needed "
                             f"(`furprt check --update-baseline --baseline-seeds 8`)")
    if Yk.shape[1:] != test.mean.shape[:2]:
        raise ParameterError(f"image of {test.mean.shape[1]}x{test.mean.shape[0]} pixels, the baseline's "
                             f"{Yk.shape[2]}x{Yk.shape[1]}")
    return Yk, vk, offs


def _seed_noise(vbar, s2, ybar2, N) -> tuple:
    """The per-pixel seed variance, pooled: sigma^2 = rho vbar + b Y^2 (the view groups' variance ``vbar``
    scaled by the seeds' excess, plus a transfer noise relative to the pixel), fitted to the replicates'
    variance ``s2``; (rho, b, sigma^2)."""
    if vbar.sum() > 0:
        # non-negative least squares over the object's pixels: two parameters, many degrees of freedom
        from scipy.optimize import nnls        # lazy: scipy.optimize takes ~0.5 s to import (CLI startup)
        A = np.stack([vbar, ybar2], 1)
        sc = np.maximum(A.max(0), 1e-300)
        (rho, b), _ = nnls(A / sc, s2)
        rho, b = max(float(rho / sc[0]), 1.0), float(b / sc[1])
        sig2 = rho * vbar + b * ybar2
    else:
        rho, b, sig2 = float("nan"), float("nan"), np.full(N, float(s2.mean()))
    return rho, b, np.where(sig2 > 0, sig2, max(float(sig2.mean()), 1e-30))


def _run_noise_factor(test, m, vbar) -> float:
    """The run's view-group variance over the baseline's (at least 1; 1 without a variance)."""
    vrun = None if test.var_lum is None and test.var is None else test.variance_lum[m]
    return max(float(vrun.sum() / vbar.sum()), 1.0) if vrun is not None and vbar.sum() > 0 else 1.0


def _z_bounds(Yk, sig2, t3) -> tuple:
    """The null distribution of the z statistics (each replicate against the mean of the others) and
    the bounds of mean z, mean z^2 and the z pass rate it gives."""
    K, N = Yk.shape[0], Yk.shape[1]
    loo = np.array([_z_stats((Yk[k] - np.delete(Yk, k, 0).mean(0)) / np.sqrt(sig2 * (1.0 + 1.0 / (K - 1))))
                    for k in range(K)])
    p0 = math.erf(NOISE_SIGMAS / math.sqrt(2.0))
    sd_mz = float(np.std(loo[:, 0], ddof=1))
    sd_mz2 = float(np.std(loo[:, 1], ddof=1))
    sd_zp = float(np.std(loo[:, 2], ddof=1))
    b_mz = max(t3 * sd_mz, NOISE_SIGMAS / math.sqrt(N))
    b_mz2 = float(loo[:, 1].mean()) + max(t3 * sd_mz2, NOISE_SIGMAS * math.sqrt(2.0 / N))
    b_zp = float(loo[:, 2].mean()) - max(t3 * sd_zp, NOISE_SIGMAS * math.sqrt(p0 * (1 - p0) / N))
    return loo, b_mz, b_mz2, b_zp


#: The object's core: its pixels farther from the silhouette than this quantile of their distances to it.
CORE_QUANTILE = 0.3


def _core(m: "np.ndarray") -> "np.ndarray":
    """Which of the object pixels ``m`` (H, W) lie in its core (flat, in ``m``'s order): distance to the nearest
    non-object pixel (the image's border counts as one) above :data:`CORE_QUANTILE` of the object's distances."""
    from scipy.ndimage import distance_transform_edt   # lazy: scipy.ndimage takes ~0.3 s to import
    d = distance_transform_edt(np.pad(m, 1))[1:-1, 1:-1][m]
    return d > np.quantile(d, CORE_QUANTILE)


def _core_ratio(Yk, Y, B, core, g, n, t3, t95) -> dict:
    """The run's ratio to the baseline over the object's ``core`` (away from its silhouette), with its own
    seed spread, standard error, 95 % interval and detection limit (``t3`` SE)."""
    Sc = Yk[:, core].sum(1)
    sd = float(np.std(Sc / Sc.mean(), ddof=1))
    r, se = float(Y[core].sum() / B[core].sum()), sd * math.sqrt(g + 1.0 / n)
    return {"core_ratio": r, "core_ratio_se": se, "core_ratio_ci": [r - t95 * se, r + t95 * se],
            "core_detection_limit": t3 * se, "core_seed_sd_ratio": sd, "core_pixels": int(core.sum())}


def compare_to_baseline(test, reps: dict, seed_offset: int = 0) -> dict:
    """Compare a method image with the baseline's seed replicates, per object pixel (luminance).

    Parameters
    ----------
    test : :class:`~furprt.reports.metrics.Image` of the method (its ``var_lum`` from the view groups).
    reps : the baseline's replicates (:func:`load_baseline_images`): K images at seed offsets.
    seed_offset : the run's seed offset; a replicate at the same offset is the same draw of the
        transfer (and of every other seed) and is left out of the reference mean.

    Returns
    -------
    dict: ``ratio`` (sum of the run's luminance over the object / the reference mean's), its
    ``ratio_se`` and 95 % ``ratio_ci``, ``detection_limit`` (the smallest uniform change caught at
    3 sigma, Student t with K - 1 degrees of freedom), the same over the object's core (``core_*``,
    :func:`_core_ratio`), ``mean_z``, ``mean_z2``, ``z_pass`` with their bounds (``*_bound``), ``ok`` per statistic, and the noise model's numbers (``replicates``,
    ``reference``, ``dof``, ``seed_factor``, ``noise_ratio``, ``pixels``).

    Examples
    --------
    >>> import numpy as np
    >>> from furprt.reports.metrics import Image
    >>> rng = np.random.default_rng(1)
    >>> mean = 0.5 + 0.005 * rng.normal(size=(6, 16, 16, 1)) * np.ones(3)
    >>> reps = {"mean": mean, "var_lum": np.full((6, 16, 16), 0.005 ** 2), "mask": np.ones((16, 16), bool),
    ...         "seed_offsets": np.arange(6)}
    >>> ok = compare_to_baseline(Image(mean[0]), reps, seed_offset=0)
    >>> bool(ok["ok"]["ratio"]), ok["reference"]
    (True, 5)
    >>> bad = compare_to_baseline(Image(mean[0] * 0.98), reps, seed_offset=0)
    >>> bool(bad["ok"]["ratio"]), round(bad["ratio"], 2)
    (False, 0.98)
    """
    Yk, vk, offs = _replicate_luminance(test, reps)
    K, m = len(offs), np.asarray(reps["mask"], bool) | object_mask(test)
    Y, Yk, vk, N = np.nan_to_num(luminance(test.mean))[m], Yk[:, m], vk[:, m], int(m.sum())
    ref = [k for k, o in enumerate(offs) if o != int(seed_offset)]   # the run's own draw left out
    n = len(ref)
    # (b) the seed-to-seed spread of the image mean (K - 1 dof): the transfer's error is shared by pixels
    sd_ratio = float(np.std(Yk.sum(1) / Yk.sum(1).mean(), ddof=1))
    # (a) per-pixel seed variance, pooled: the view groups' variance map scaled by the seeds' excess
    vbar = vk.mean(0)
    rho, b, sig2 = _seed_noise(vbar, Yk.var(0, ddof=1), Yk.mean(0) ** 2, N)
    g = _run_noise_factor(test, m, vbar)
    B = Yk[ref].mean(0)
    ratio, se = float(Y.sum() / B.sum()), sd_ratio * math.sqrt(g + 1.0 / n)
    t3, t95 = _tq(K - 1, _P3), _tq(K - 1, 0.975)      # Student t, K - 1 dof
    limit = t3 * se                     # (a) the ratio's detection limit; (c) the same over the object's core:
    core = _core_ratio(Yk, Y, B, _core(m), g, n, t3, t95)
    mz, mz2, zp = _z_stats((Y - B) / np.sqrt(sig2 * (g + 1.0 / n)))
    loo, b_mz, b_mz2, b_zp = _z_bounds(Yk, sig2, t3)
    ok = {"ratio": abs(ratio - 1.0) <= limit, "core_ratio": abs(core["core_ratio"] - 1.0) <= core["core_detection_limit"],
          "mean_z": abs(mz) <= b_mz, "mean_z2": mz2 <= b_mz2, "z_pass": zp >= b_zp}
    return {"ratio": ratio, "ratio_se": se, "ratio_ci": [ratio - t95 * se, ratio + t95 * se],
            "detection_limit": limit, "seed_sd_ratio": sd_ratio, **core, "mean_z": mz, "mean_z_bound": b_mz,
            "mean_z2": mz2, "mean_z2_bound": b_mz2, "z_pass": zp, "z_pass_bound": b_zp,
            "null": {"mean_z": loo[:, 0].tolist(), "mean_z2": loo[:, 1].tolist(), "z_pass": loo[:, 2].tolist()},
            "ok": {k: bool(v) for k, v in ok.items()}, "replicates": K, "reference": n, "dof": K - 1,
            "t_3sigma": t3, "seed_factor": rho, "seed_relative_sd": math.sqrt(b) if b == b else b,
            "noise_ratio": g, "pixels": N, "seed_offsets": offs}


def _image_rows(cmp: dict | None, note: str | None = None) -> list[dict]:
    """The table rows of :func:`compare_to_baseline` (or one failing row when there is no baseline image)."""
    if cmp is None:
        return [{"metric": "image_change", "value": float("nan"), "bound": float("nan"), "baseline": None,
                 "margin": float("nan"), "ok": False, "noise_floor": None, "kind": "image",
                 "display": "no baseline image", "note": note or "no baseline image: run `furprt check "
                 "--update-baseline`"}]
    d, lim = cmp["ratio"] - 1.0, cmp["detection_limit"]
    lo, hi = (x - 1.0 for x in cmp["ratio_ci"])
    dc, lc = cmp["core_ratio"] - 1.0, cmp["core_detection_limit"]
    clo, chi = (x - 1.0 for x in cmp["core_ratio_ci"])
    ref = f"mean of {cmp['reference']} of {cmp['replicates']} seed replicates"
    return [
        {"metric": "image_change", "value": d, "bound": lim, "baseline": 0.0, "margin": lim - abs(d),
         "ok": cmp["ok"]["ratio"], "noise_floor": cmp["ratio_se"], "kind": "image", "ci": [lo, hi],
         "detection_limit": lim,
         "display": f"{d:+.2%} [{lo:+.2%}, {hi:+.2%}]",
         "note": f"signed mean ratio - 1 to the baseline image ({ref}), 95 % CI; bound: the detection limit "
                 f"+-{lim:.2%} (3 sigma, Student t, {cmp['dof']} dof)"},
        {"metric": "image_core_change", "value": dc, "bound": lc, "baseline": 0.0, "margin": lc - abs(dc),
         "ok": cmp["ok"]["core_ratio"], "noise_floor": cmp["core_ratio_se"], "kind": "image", "ci": [clo, chi],
         "detection_limit": lc,
         "display": f"{dc:+.2%} [{clo:+.2%}, {chi:+.2%}]",
         "note": f"the same over the object's core ({cmp['core_pixels']} of {cmp['pixels']} pixels, away from the "
                 f"silhouette); bound: its detection limit +-{lc:.2%}"},
        {"metric": "image_mean_z", "value": cmp["mean_z"], "bound": cmp["mean_z_bound"], "baseline": 0.0,
         "margin": cmp["mean_z_bound"] - abs(cmp["mean_z"]), "ok": cmp["ok"]["mean_z"], "noise_floor": None,
         "kind": "image", "display": f"{cmp['mean_z']:+.3f}", "note": f"|mean z| <= {cmp['mean_z_bound']:.3g}"},
        {"metric": "image_mean_z2", "value": cmp["mean_z2"], "bound": cmp["mean_z2_bound"], "baseline": None,
         "margin": cmp["mean_z2_bound"] - cmp["mean_z2"], "ok": cmp["ok"]["mean_z2"], "noise_floor": None,
         "kind": "image", "display": f"{cmp['mean_z2']:.3f}", "note": f"mean z^2 <= {cmp['mean_z2_bound']:.3g}"},
        {"metric": "image_z_pass", "value": cmp["z_pass"], "bound": cmp["z_pass_bound"], "baseline": None,
         "margin": cmp["z_pass"] - cmp["z_pass_bound"], "ok": cmp["ok"]["z_pass"], "noise_floor": None,
         "kind": "image", "display": f"{cmp['z_pass']:.4f}", "note": f"z-pass >= {cmp['z_pass_bound']:.4g}"},
    ]


def _bias_row(mode: str, test, ref, mask) -> dict:
    """The signed bias of the method to the ground truth: mean luminance ratio - 1 over the object (not bounded)."""
    y, r = luminance(np.nan_to_num(test.mean))[mask], luminance(ref.mean)[mask]
    b = float(y.sum() / r.sum() - 1.0) if r.sum() > 0 else float("nan")
    se = float(math.sqrt(test.variance_lum[mask].sum() + ref.variance_lum[mask].sum()) / r.sum()) \
        if r.sum() > 0 else float("nan")
    return {"metric": f"{mode}_bias", "value": b, "bound": float("nan"), "baseline": None, "margin": float("nan"),
            "ok": True, "noise_floor": se, "kind": "info", "display": f"{b:+.2%} ± {se:.2%}",
            "note": "signed bias to the ground truth (mean luminance ratio - 1; the SE holds the images' "
                    "noise, not the transfer's); shown, not bounded"}


# ---------------------------------------------------------------------------- running the checks

def _method_state(state, cfg, overrides: dict):
    """The method's side of a scene state with ``overrides`` applied to its scene only (the check's
    ground truths kept): a test-only way to inject an error into the method (a rotated light, another
    alpha) while the check's definition and its baseline stay valid."""
    ov = dict(overrides)
    if "fur.alpha" in ov:
        cfg = dataclasses.replace(cfg, alpha=float(ov.pop("fur.alpha")))
    scene = cfg.scene_for(state.base)
    if ov:
        scene = scene.with_overrides(ov)
    ms = SceneState.__new__(SceneState)
    ms.__dict__.update(state.__dict__)
    ms.scene, ms.alpha = scene, float(cfg.alpha)
    ms.g = build_geometry(scene)
    ms.lighting, ms._light, ms.transfers = Lighting.from_scene(scene), {}, {}
    return ms, cfg


def run_checks(path=None, *, baseline=None, progress: bool = False, seed: int = 0, only=None,
               work_dir=None, refuse_stale: bool = True, gt_seed: int | None = None, perturb=None,
               method_overrides: dict | None = None, memo: dict | None = None, client=None) -> list[dict]:
    """Run every check of ``path``; returns one result per check (see :mod:`furprt.reports.ci`).

    Parameters
    ----------
    path : thresholds TOML (default: :func:`default_thresholds`).
    baseline : baseline JSON (default: beside the thresholds); missing -> baseline bounds fail.
    seed : offsets every seed (ground truth, transfer directions, pixel jitter): a new seed
        changes only the noise.
    only : names of the checks to run (default: all).
    work_dir : folder for the checks' scratch files (default: a temporary folder, removed afterwards).
    refuse_stale : refuse (before any rendering) baseline entries made from another definition of
        their check (:func:`stale_entries`); False when the baseline is about to be rewritten.
    gt_seed : the ground truth's seed offset (default ``seed``): the comparison with the baseline
        image does not involve the ground truth, so a run on new method noise may reuse it.
    perturb : test-only: a function (:class:`~furprt.reports.metrics.Image` -> Image) applied to the
        method's relit image before it is compared (an injected regression).
    method_overrides : test-only: scene overrides (``{"lighting.rotation": 5}``, ``{"fur.alpha": a}``)
        applied to the method's scene alone; the ground truth and the check's definition are kept.
    memo : a dict the caller keeps between calls: the scene states (ground truths) and relit images
        are reused from it for the same check, seeds and method overrides (the comparison and the
        metrics are computed again each call); tests inject several errors into one render this way.
    client : a ``distributed.Client``: the checks' ground truths are rendered on its cluster, their
        passes in parallel (:func:`furprt.reports.cluster.groundtruths_on`; the same numbers).

    Returns
    -------
    list of dict, one per check: ``check``, ``scene``, ``status`` (``ok``, ``failed``, ``skipped``),
    ``reason``, ``rows`` (each bound's table row), ``images``, ``meta`` (provenance, ``time_s``),
    ``measured`` and ``baseline_image`` (:func:`compare_to_baseline`, None without one).

    Raises
    ------
    StaleInputError
        A baseline entry no longer matches its check (names each check, key and both values).
    """
    path = Path(path or default_thresholds())
    checks = _select_checks(path, only)
    base_path = Path(baseline) if baseline else default_baseline(path)
    base = load_baseline(base_path)
    if refuse_stale:
        _refuse_stale(checks, base, base_path, path)
    run = _CheckRun(path=path, base=base, base_path=base_path, progress=progress, seed=seed, gt_seed=gt_seed,
                    perturb=perturb, method_overrides=method_overrides, memo=memo, work_dir=work_dir, client=client)
    tmp = None
    if work_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="furprt-check-")
        run.work_dir = tmp.name
    try:
        return [_run_check(c, run) for c in checks]
    finally:
        if tmp is not None:
            tmp.cleanup()


@dataclasses.dataclass
class _CheckRun:
    """The options of one :func:`run_checks` call, shared by its checks."""
    path: Path
    base: dict
    base_path: Path
    progress: bool
    seed: int
    gt_seed: int | None
    perturb: object
    method_overrides: dict | None
    memo: dict | None
    work_dir: object
    client: object = None


def _select_checks(path, only) -> list[dict]:
    """The checks of ``path`` (``only`` those named; an unknown name is refused)."""
    checks = load_thresholds(path)
    if only:
        unknown = set(only) - {c["name"] for c in checks}
        if unknown:
            raise ParameterError(f"unknown check names {sorted(unknown)}; {path} has {[c['name'] for c in checks]}")
        checks = [c for c in checks if c["name"] in only]
    return checks


def _refuse_stale(checks, base, base_path, path) -> None:
    """Refuse, before any rendering, baseline entries made from another definition of their check."""
    stale = stale_entries(checks, base, base_path)
    if stale:
        raise StaleInputError(
            f"{base_path}: baseline made from another definition of " + "; ".join(
                f"check {n!r} (" + ", ".join(f"{k} = {a!r} in the baseline, {b!r} now" for k, (a, b) in d.items()) + ")"
                for n, d in stale.items()),
            hint="measure the changed checks again with `furprt check --update-baseline` (add --only NAME for one), "
                 "or restore their definition in " + str(path),
            keys={f"{n}:{k}": v for n, d in stale.items() for k, v in d.items()})


def _check_image(c, sc, run: _CheckRun) -> tuple:
    """The check's study (one configuration), scene state (its ground truths) and the method's relit image
    (from ``run.memo`` when it holds them for the same check, seeds and method overrides)."""
    ov, cfgd = _check_overrides(c, sc, run.seed, run.gt_seed)
    modes = sorted({k.split("_", 1)[0] for k in list(c["metrics"]) + list(c["bounds"])})
    axis = {"subset": "subsets", "alpha": "alphas", "poly_order": "poly_orders", "tau": "taus", "window": "windows"}
    st = Study([c["scene"]], out=Path(run.work_dir) / "study", gt_spp=c.get("gt_spp"), modes=modes, overrides=ov,
               progress=run.progress, frames=1, groups=c.get("groups"), view_seed=run.seed, client=run.client,
               **{axis.get(k, k): [v] for k, v in cfgd.items()})
    (cfg,) = st.configs()
    mkey = json.dumps([c["name"], c, run.seed, run.gt_seed, run.method_overrides], sort_keys=True, default=str)
    if run.memo is not None and mkey in run.memo:
        st, state, img = run.memo[mkey]
        return st, cfg, state, img
    state = st.state(cfg)                        # the check's ground truths (cached), geometry, lighting
    mo = run.method_overrides
    mstate, mcfg = _method_state(state, cfg, mo) if mo else (state, cfg)
    try:
        img, _ = relit(mstate, mcfg, mcfg.sh_bands)
    except FurprtError as e:
        raise ParameterError(f"{run.path}: check {c['name']!r}: {e}") from None
    if run.memo is not None:
        run.memo[mkey] = (st, state, img)
    return st, cfg, state, img


def _score(c, test, state, modes, run: _CheckRun) -> tuple:
    """The check's table (its metric bounds, absolute bounds, baseline image and bias rows), its measured
    values, the comparison with the baseline image (None without one) and the baseline's replicates."""
    names = sorted({k.split("_", 1)[1] for k in list(c["metrics"]) + list(c["bounds"])})
    row, info_rows = {}, []
    for mode in modes:                           # the distances to the ground truth, as a study row holds them
        ref = state.gt_images[mode]
        mask = M.object_mask(test, ref)
        for mname, mv in M.compute(test, ref, names, mask=mask).items():
            row.update(metric_fields(mv, f"{mode}_{mname}"))
        info_rows.append(_bias_row(mode, test, ref, mask))
    table, measured = [], {}
    entry = run.base.get(c["name"]) or {}
    for key in c["metrics"]:
        measured[key] = mv = _measured(row, key)
        table.append(_bound_row(key, mv, entry.get("values", {}).get(key), c["margin"]))
    for key, bound in c["bounds"].items():
        measured[key] = mv = _measured(row, key)
        table.append(_abs_row(key, mv, float(bound)))
    reps = load_baseline_images(run.base_path, c["name"], entry) if entry else None
    cmp = compare_to_baseline(test, reps, run.seed) if reps is not None else None
    if cmp is not None or entry or c["metrics"]:     # an absolute-bounds-only check may have no baseline
        table.extend(_image_rows(cmp))
    table.extend(info_rows)
    return table, measured, cmp, reps


def _run_check(c, run: _CheckRun) -> dict:
    """One check's result (see :func:`run_checks`)."""
    t0 = time.perf_counter()                     # the check's measured duration (meta["time_s"], JUnit)
    name = c["name"]
    sc = load_scene(c["scene"], dict(c.get("set", {})))
    missing = _missing_data(sc)
    if missing:
        return {"check": name, "scene": c["scene"], "status": "skipped",
                "reason": f"data not present: {', '.join(missing)} (`furprt data fetch`)",
                "rows": [], "images": None, "meta": {"time_s": time.perf_counter() - t0}, "measured": {}}
    st, cfg, state, img = _check_image(c, sc, run)
    modes = list(st.modes)
    if run.perturb is not None:
        img = run.perturb(img)
    test = M.Image(np.nan_to_num(img.mean, nan=0.0, posinf=0.0, neginf=0.0), img.var, img.var_lum,
                   img.coverage, img.dof)
    table, measured, cmp, reps = _score(c, test, state, modes, run)
    ref0 = state.gt_images[modes[0]]
    mask0 = M.object_mask(test, ref0)
    images = {"test": test.mean, "test_var": test.var, "test_var_lum": test.var_lum,
              "reference": ref0.mean, "ref_var": ref0.var, "ref_var_lum": ref0.var_lum, "mask": mask0,
              "test_mask": M.object_mask(test), "baseline_reps": reps}
    g0 = state.gt[modes[0]]
    W, H = state.scene.camera.resolution
    meta = {"check": name, "scene": c["scene"], "scene_hash": state.scene_hash, "gt_hash": state.gt_hash,
            "gt_spp": g0.spp, "gt_seed": state.scene.groundtruth.seed,
            "gt_integrator": g0.meta.get("integrator", "volpath"), "config": cfg.as_dict(),
            "resolution": f"{W}x{H}", "seed_offset": run.seed, "groups": st.groups,
            "object_pixels": int(mask0.sum()), "time_s": time.perf_counter() - t0}
    if run.perturb is not None or bool(run.method_overrides):
        meta["perturbed"] = True
    return {"check": name, "scene": c["scene"], "status": "ok" if all(x["ok"] for x in table) else "failed",
            "reason": None, "rows": table, "images": images, "meta": meta, "measured": measured,
            "baseline_image": cmp}
