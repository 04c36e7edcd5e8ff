"""CI regression thresholds: render at CI size, compare with bounds, fail loudly.

``thresholds.toml`` holds ``[[check]]`` tables::

    [[check]]
    name = "plane-paper"                 # shown in the table
    scene = "plane-121"
    set = { "camera.resolution" = [32, 32] }
    gt_spp = 64
    config = { subset = "1,4,7,10,13,16", poly_order = 3, sh_bands = 4, samples = 128, tau = "planar" }
    bounds = { direct_rmse = 0.02, direct_z_pass = 0.5 }

A bound is an upper bound, except for metrics where larger is better (psnr, ssim, z_pass),
where it is a lower bound. ``margin`` is how far inside the bound the value is (negative:
exceeded by that much).
"""
from __future__ import annotations

import tempfile
import tomllib
from pathlib import Path

import numpy as np

from furprt.errors import SpecError

from .metrics import HIGHER_IS_BETTER, METRICS

__all__ = ["load_thresholds", "run_checks", "DEFAULT_THRESHOLDS"]

def _default_thresholds() -> Path:
    from importlib.resources import files
    return Path(str(files("furprt.reports") / "thresholds.toml"))


DEFAULT_THRESHOLDS = _default_thresholds()
_CFG_KEYS = {"subset", "poly_order", "sh_bands", "samples", "tau", "alpha", "transfer_at", "window"}


def load_thresholds(path) -> list[dict]:
    path = Path(path)
    if not path.is_file():
        raise SpecError(f"{path}: thresholds file not found")
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as e:
        raise SpecError(f"{path}: not valid TOML: {e}") from None
    checks = doc.get("check")
    if not isinstance(checks, list) or not checks:
        raise SpecError(f"{path}: expected one or more [[check]] tables")
    for i, c in enumerate(checks):
        for k in ("scene", "config", "bounds"):
            if k not in c:
                raise SpecError(f"{path}: check {i + 1}: key '{k}' is required")
        bad = set(c["config"]) - _CFG_KEYS
        if bad:
            raise SpecError(f"{path}: check {i + 1}: unknown config keys {sorted(bad)}; valid: {sorted(_CFG_KEYS)}")
        for b, v in c["bounds"].items():
            mode, _, m = b.partition("_")
            if mode not in ("direct", "full") or m not in METRICS:
                raise SpecError(f"{path}: check {i + 1}: bound '{b}': expected direct_METRIC or full_METRIC with "
                                f"METRIC one of {', '.join(METRICS)}")
            if not isinstance(v, (int, float)):
                raise SpecError(f"{path}: check {i + 1}: bound '{b}': expected a number, got {v!r}")
    return checks


def run_checks(path=DEFAULT_THRESHOLDS, progress=False) -> tuple[list[dict], Path | None]:
    from .study import Config, Study, _SceneState, evaluate_config
    from furprt.io import write_exr
    from furprt.imaging import false_colour, save_png, to_srgb8
    table, failed_dir = [], None
    for i, c in enumerate(load_thresholds(path)):
        modes = tuple(sorted({b.split("_", 1)[0] for b in c["bounds"]}))
        st = Study([c["scene"]], out=tempfile.mkdtemp(prefix="furprt-check-"), gt_spp=c.get("gt_spp"),
                   resolution=c.get("resolution"), pixel_samples=c.get("pixel_samples", 4), modes=modes,
                   overrides=c.get("set", {}), progress=progress)
        from furprt.model.spec import load_scene
        sc = load_scene(c["scene"], st.overrides)
        cfgd = dict(subset="all", poly_order=sc.prt.poly_order, sh_bands=sc.prt.sh_bands, samples=sc.prt.samples,
                    tau=sc.prt.tau, alpha=sc.fur.alpha)
        if sc.prt.subset:
            cfgd["subset"] = ",".join(map(str, sc.prt.subset))
        cfgd.update(c["config"])
        if isinstance(cfgd["subset"], list):
            cfgd["subset"] = ",".join(map(str, cfgd["subset"]))
        cfg = Config(c["scene"], str(cfgd["subset"]), int(cfgd["poly_order"]), int(cfgd["sh_bands"]),
                     int(cfgd["samples"]), float(cfgd["alpha"]), cfgd["tau"], cfgd.get("transfer_at", "vertices"),
                     cfgd.get("window", "none"))
        state = _SceneState(st, c["scene"], cfg.alpha)
        row, img = evaluate_config(state, cfg, cfg.sh_bands, modes, frames=1)
        ok_all = True
        for b, bound in c["bounds"].items():
            v = row[b]
            m = b.split("_", 1)[1]
            if m in HIGHER_IS_BETTER:
                ok, margin = v >= bound, v - bound
            else:
                ok, margin = v <= bound, bound - v
            ok_all &= bool(ok)
            table.append({"check": c.get("name", f"check{i + 1}"), "metric": b, "value": v, "bound": bound,
                          "margin": margin, "ok": bool(ok), "noise_floor": row.get(b + "_floor")})
        if not ok_all:
            failed_dir = failed_dir or Path(tempfile.mkdtemp(prefix="furprt-check-failed-"))
            name = c.get("name", f"check{i + 1}")
            gt = state.gt[modes[0]]
            from furprt.provenance import versions
            meta = {"check": name, "config": cfg.__dict__, "scene_hash": state.scene.hash(), "gt_spp": gt.spp,
                    "gt_seed": state.scene.groundtruth.seed, "versions": versions()}
            write_exr(failed_dir / f"{name}-prt.exr", img, meta)
            write_exr(failed_dir / f"{name}-gt.exr", gt.mean, meta)
            err = np.abs(img - gt.mean).mean(-1)
            write_exr(failed_dir / f"{name}-error.exr", err, dict(meta, quantity="|PRT - GT| averaged over RGB"))
            s = max(float(np.percentile(gt.mean, 99)), 1e-6)
            save_png(failed_dir / f"{name}.png", np.concatenate(
                [to_srgb8(gt.mean / s), to_srgb8(img / s), (false_colour(err) * 255).astype(np.uint8)], 1))
    return table, failed_dir
