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
"""
from __future__ import annotations

import math
import statistics
import tempfile
import time
from pathlib import Path

from furprt.errors import ParameterError, SpecError, StaleInputError

from .metrics import CORRECTED, HIGHER_IS_BETTER, METRICS

__all__ = ["load_thresholds", "run_checks", "default_thresholds", "default_baseline", "load_baseline",
           "write_baseline", "check_definition", "stale_entries", "NOISE_SIGMAS", "DEFINITION_KEYS"]

NOISE_SIGMAS = 3.0
_CFG_KEYS = {"subset", "poly_order", "sh_bands", "samples", "tau", "alpha", "transfer_at", "window", "pixel_samples",
             "seed"}
_CHECK_KEYS = {"name", "scene", "set", "gt_spp", "config", "metrics", "margin", "bounds", "groups"}

#: What a baseline entry's values were made from (its provenance keys compared with the check's definition).
DEFINITION_KEYS = ("scene_hash", "config", "gt_spp", "gt_seed", "resolution", "groups")


def default_thresholds() -> Path:
    """The thresholds shipped with furprt (package data ``furprt.reports/thresholds.toml``)."""
    from importlib.resources import files
    return Path(str(files("furprt.reports") / "thresholds.toml"))


def default_baseline(thresholds: Path) -> Path:
    """The baseline file beside a thresholds file: ``<stem>.baseline.json``."""
    thresholds = Path(thresholds)
    return thresholds.with_name(thresholds.stem + ".baseline.json")


def _metric_name(b, where):
    mode, _, m = b.partition("_")
    if mode not in ("direct", "full") or m not in METRICS:
        raise SpecError(f"{where}: '{b}': expected direct_METRIC or full_METRIC with METRIC one of "
                        f"{', '.join(METRICS)}")
    return mode, m


def load_thresholds(path) -> list[dict]:
    """The validated ``[[check]]`` tables of a thresholds file."""
    from furprt.io import read_toml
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
    """The stored baseline ({check name: {...}}), or {} when there is none."""
    import json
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
    """Store the measured values of ``results`` as the new baseline (with provenance).

    ``replicas``: the same checks run with other seed offsets (``run_checks(seed=k)``). Their
    spread is every source of run-to-run noise at once (the ground truth's, the relit image's
    and the method's own sampling of the transfer, which a fixed seed freezes into one image but
    a new seed redraws); it is stored per metric (``seed_sd``, in the bound's space) and the bound
    is then never inside it.
    """
    from furprt.io import atomic_write_json
    from furprt.provenance import git_commit, machine, versions
    checks = dict(previous or {})
    for r in results:
        if r["status"] == "skipped":
            continue
        values = {k: dict(v) for k, v in r["measured"].items()}
        reps = [x for rep in replicas for x in rep if x["check"] == r["check"] and x["status"] != "skipped"]
        for key, mv in values.items():
            name = key.split("_", 1)[1]
            if name not in CORRECTED or name == "psnr":
                continue
            sq = [_sq_value(mv, name)] + [_sq_value(x["measured"][key], name) for x in reps if key in x["measured"]]
            if len(sq) >= 3:
                mv["seed_values"] = sq
                mv["seed_sd"] = float(statistics.stdev(sq))
        prov = {k: v for k, v in r["meta"].items() if k != "time_s"}     # a run's duration is not provenance
        checks[r["check"]] = {"values": values, "provenance": dict(prov, commit=git_commit(),
                                                                 versions=versions(), machine=machine()["cpu"],
                                                                 seeds=1 + len(reps),
                                                                 date=time.strftime("%Y-%m-%d %H:%M:%S"))}
    return atomic_write_json(path, {"format": 1, "checks": checks})


def _check_overrides(c, sc, seed: int = 0) -> tuple[dict, dict]:
    """(scene overrides, configuration values) of check ``c`` at seed offset ``seed`` (``sc``: its scene)."""
    ov = dict(c.get("set", {}))
    if seed:
        ov["groundtruth.seed"] = sc.groundtruth.seed + seed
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
    from furprt.model.spec import load_scene
    from .config import Config
    ov, cfgd = _check_overrides(c, load_scene(c["scene"], dict(c.get("set", {}))), seed)
    base = load_scene(c["scene"], ov)
    cfg = Config.from_scene(base, name=c["scene"], check=False, **cfgd)
    W, H = base.camera.resolution
    return {"scene_hash": base.with_overrides({"fur.alpha": cfg.alpha}).hash(), "config": cfg.as_dict(),
            "gt_spp": int(c.get("gt_spp") or base.groundtruth.spp), "gt_seed": base.groundtruth.seed,
            "resolution": f"{W}x{H}", "groups": int(c.get("groups") or DEFAULT_GROUPS)}


def stale_entries(checks: list[dict], base: dict) -> dict:
    """The baseline entries that no longer match their check's definition.

    Parameters
    ----------
    checks : validated checks (:func:`load_thresholds`).
    base : the stored baseline (:func:`load_baseline`).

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
                    if prov[k].get(f) != now[k].get(f):
                        diff[f"config.{f}"] = [prov[k].get(f), now[k].get(f)]
            elif prov[k] != now[k]:
                diff[k] = [prov[k], now[k]]
        if diff:
            out[c["name"]] = diff
    return out


def _sq_value(mv: dict, name: str) -> float:
    """The corrected value in its bound's space; for RMSE the corrected MSE itself (may be < 0)."""
    return mv["mse_corrected"] if name == "rmse" else mv["corrected"]


def _bound_row(key, mv_now: dict, base: dict | None, margin: float) -> dict:
    name = key.split("_", 1)[1]
    val, se = mv_now["corrected"], mv_now["se_sq"]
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


def _missing_data(sc) -> list[str]:
    from furprt.data import locate
    return [k for k in sc.data_keys().values() if locate(k)[0] is None]


def run_checks(path=None, *, baseline=None, progress: bool = False, seed: int = 0, only=None,
               work_dir=None, refuse_stale: bool = True) -> list[dict]:
    """Run every check of ``path``; returns one result per check (see :mod:`furprt.reports.ci`).

    Parameters
    ----------
    path : thresholds TOML (default: :func:`default_thresholds`).
    baseline : baseline JSON (default: beside the thresholds); missing -> baseline bounds fail.
    seed : offsets every seed (ground truth, transfer directions, pixel jitter): a new seed
        changes only the noise.
    only : names of the checks to run (default: all).
    work_dir : folder for the studies (default: a temporary folder, removed afterwards).
    refuse_stale : refuse (before any rendering) baseline entries made from another definition of
        their check (:func:`stale_entries`); False when the baseline is about to be rewritten.

    Raises
    ------
    StaleInputError
        A baseline entry no longer matches its check (names each check, key and both values).
    """
    from .config import Config
    from .study import Study
    from furprt.model.spec import load_scene
    from . import layout
    path = Path(path or default_thresholds())
    checks = load_thresholds(path)
    if only:
        unknown = set(only) - {c["name"] for c in checks}
        if unknown:
            raise ParameterError(f"unknown check names {sorted(unknown)}; {path} has {[c['name'] for c in checks]}")
        checks = [c for c in checks if c["name"] in only]
    base_path = Path(baseline) if baseline else default_baseline(path)
    base = load_baseline(base_path)
    stale = stale_entries(checks, base) if refuse_stale else {}
    if stale:
        raise StaleInputError(
            f"{base_path}: baseline made from another definition of " + "; ".join(
                f"check {n!r} (" + ", ".join(f"{k} = {a!r} in the baseline, {b!r} now" for k, (a, b) in d.items()) + ")"
                for n, d in stale.items()),
            hint="measure the changed checks again with `furprt check --update-baseline` (add --only NAME for one), "
                 "or restore their definition in " + str(path),
            keys={f"{n}:{k}": v for n, d in stale.items() for k, v in d.items()})
    results = []
    tmp = None
    if work_dir is None:
        tmp = tempfile.TemporaryDirectory(prefix="furprt-check-")
        work_dir = tmp.name
    try:
        for c in checks:
            t0 = time.perf_counter()                 # the check's measured duration (meta["time_s"], JUnit)
            name = c["name"]
            ov = dict(c.get("set", {}))
            sc = load_scene(c["scene"], ov)
            missing = _missing_data(sc)
            if missing:
                results.append({"check": name, "scene": c["scene"], "status": "skipped",
                                "reason": f"data not present: {', '.join(missing)} (`furprt data fetch`)",
                                "rows": [], "images": None, "meta": {"time_s": time.perf_counter() - t0},
                                "measured": {}})
                continue
            ov, cfgd = _check_overrides(c, sc, seed)
            modes = sorted({k.split("_", 1)[0] for k in list(c["metrics"]) + list(c["bounds"])})
            st = Study([c["scene"]], out=Path(work_dir) / name, gt_spp=c.get("gt_spp"), modes=modes, overrides=ov,
                       progress=progress, frames=1, groups=c.get("groups"), view_seed=seed,
                       **{("subsets" if k == "subset" else "alphas" if k == "alpha" else
                           "poly_orders" if k == "poly_order" else "taus" if k == "tau" else
                           "windows" if k == "window" else k): [v] for k, v in cfgd.items()})
            rows = st.run()
            r = rows[0]
            if r["status"] != "ok":
                raise ParameterError(f"{path}: check {name!r}: {r['status']}")
            cfg = Config.from_row(r)
            table, measured = [], {}
            for key in c["metrics"]:
                mv = _measured(r, key)
                measured[key] = mv
                table.append(_bound_row(key, mv, (base.get(name) or {}).get("values", {}).get(key), c["margin"]))
            for key, bound in c["bounds"].items():
                mv = _measured(r, key)
                measured[key] = mv
                table.append(_abs_row(key, mv, float(bound)))
            ok = all(x["ok"] for x in table)
            images = layout.load_images(r, st.out, modes[0])
            meta = {"check": name, "scene": c["scene"], "scene_hash": r["scene_hash"], "gt_hash": r["gt_hash"],
                    "gt_spp": r["gt_spp"], "gt_seed": r["gt_seed"], "gt_integrator": r["gt_integrator"],
                    "config": cfg.as_dict(), "resolution": r["resolution"], "seed_offset": seed, "groups": st.groups,
                    "object_pixels": r.get(f"{modes[0]}_object_pixels"), "time_s": time.perf_counter() - t0}
            results.append({"check": name, "scene": c["scene"], "status": "ok" if ok else "failed", "reason": None,
                            "rows": table, "images": images, "meta": meta, "measured": measured})
    finally:
        if tmp is not None:
            tmp.cleanup()
    return results
