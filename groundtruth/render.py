"""Render the ground truth: mean image and per-pixel variance of that mean, cached, as EXR.

``render_groundtruth(scene, mode, spp)`` renders in independent passes (progress bar; seeds
``seed * 7919 + pass``); each pass records per-sample RGB moments (``momentrgb``), so the
variance of the pixel mean is (E[x^2] - E[x]^2) / spp_total (the squared standard error;
a z-score is |x - mean| / sqrt(variance)). Results live in a content-addressed cache keyed
by everything that changes the image, with EXR metadata: scene hash, mode, spp, seed,
versions, render time.
"""
from __future__ import annotations

import hashlib
import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from furprt.cache import Cache
from furprt.errors import ParameterError
from furprt.imaging import luminance
from furprt.io import read_exr, write_exr
from furprt.provenance import versions

from .scene import integrator_dict

__all__ = ["GroundTruth", "render_groundtruth", "gt_cache_key", "relative_noise"]

#: Sections of a scene that change the ground-truth image.
IMAGE_SECTIONS = ("mesh", "fur", "materials", "lighting", "camera")
_GT_FORMAT = 4


@dataclass
class GroundTruth:
    mean: np.ndarray          # (H, W, 3) linear RGB
    variance: np.ndarray      # (H, W, 3) variance of the pixel mean
    variance_lum: np.ndarray  # (H, W) variance of the pixel mean's luminance (channel covariance included)
    meta: dict
    mean_path: Path
    variance_path: Path
    cache_hit: bool

    @property
    def spp(self) -> int:
        return int(self.meta["spp"])

    def summary(self) -> dict:
        return {"mean": str(self.mean_path), "variance": str(self.variance_path), "spp": self.spp,
                "mode": self.meta["mode"], "time": self.meta["render_time_s"],
                "mean_relative_noise": relative_noise(self.mean, self.variance),
                "scene_hash": self.meta["scene_hash"], "seed": self.meta["seed"], "cache_hit": self.cache_hit}


def relative_noise(mean: np.ndarray, variance: np.ndarray) -> float:
    """Mean standard error over mean value (luminance-like channel average, over all pixels)."""
    m = float(np.mean(mean))
    return float(np.mean(np.sqrt(np.maximum(variance, 0)))) / m if m > 0 else float("nan")


def gt_cache_key(scene, mode: str, spp: int, seed: int, resolution=None) -> str:
    gt = scene.groundtruth
    blob = json.dumps({"scene": scene.hash(IMAGE_SECTIONS), "mode": mode, "spp": spp, "seed": seed,
                       "passes": min(gt.passes, spp), "max_depth": gt.max_depth if mode == "full" else 2,
                       "res": list(resolution or scene.camera.resolution), "fmt": _GT_FORMAT,
                       "integrator": integrator_dict(mode, gt.max_depth),
                       "mitsuba": versions().get("mitsuba"), "drjit": versions().get("drjit")}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def _render_passes(scene, mode, spp, seed, resolution, progress):
    from furprt.jit import mi
    from .scene import build_mitsuba_scene
    passes = max(1, min(scene.groundtruth.passes, spp))
    per = [spp // passes + (1 if i < spp % passes else 0) for i in range(passes)]
    mscene, _ = build_mitsuba_scene(scene, mode, per[0], resolution=resolution)
    s1 = s2 = s2y = None
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=spp, desc=f"ground truth {scene.name} [{mode}]", unit="spp", leave=False)
    for i, n in enumerate(per):
        img = np.asarray(mi.render(mscene, spp=n, seed=seed * 7919 + i), np.float64)
        m1, m2, m2y = img[..., 3:6], img[..., 6:9], img[..., 9]
        s1 = m1 * n if s1 is None else s1 + m1 * n
        s2 = m2 * n if s2 is None else s2 + m2 * n
        s2y = m2y * n if s2y is None else s2y + m2y * n
        if bar:
            bar.update(n)
    if bar:
        bar.close()
    mean = s1 / spp
    var = np.maximum(s2 / spp - mean * mean, 0.0) / spp
    Y = luminance(mean)
    var_y = np.maximum(s2y / spp - Y * Y, 0.0) / spp
    return mean.astype(np.float32), var.astype(np.float32), var_y.astype(np.float32)


def render_groundtruth(scene, mode: str | None = None, spp: int | None = None, seed: int | None = None, *,
                       resolution=None, out_dir=None, progress: bool = False, refresh: bool = False) -> GroundTruth:
    """Render (or fetch from the cache) the ground truth of ``scene``."""
    mode = mode or scene.groundtruth.mode
    spp = int(spp or scene.groundtruth.spp)
    seed = scene.groundtruth.seed if seed is None else int(seed)
    if spp < 1:
        raise ParameterError(f"spp = {spp}: expected at least 1")
    key = gt_cache_key(scene, mode, spp, seed, resolution)
    scene_hash = scene.hash(IMAGE_SECTIONS)

    def make(tmp: Path):
        t0 = time.perf_counter()
        mean, var, var_y = _render_passes(scene, mode, spp, seed, resolution, progress)
        dt = time.perf_counter() - t0
        meta = {"scene": scene.name, "scene_hash": scene_hash, "mode": mode, "spp": spp, "seed": seed,
                "resolution": list(resolution or scene.camera.resolution), "render_time_s": round(dt, 4),
                "versions": versions(), "quantity": "mean of pixel (box filter), linear RGB"}
        write_exr(tmp / "mean.exr", mean, meta)
        write_exr(tmp / "variance.exr", var, dict(meta, quantity="variance of the pixel mean (squared standard error)"))
        write_exr(tmp / "variance-luminance.exr", var_y,
                  dict(meta, quantity="variance of the pixel mean's luminance Y = 0.2126 R + 0.7152 G + 0.0722 B"))
        return meta

    cache = Cache("groundtruth")
    folder, man, hit = cache.get_or_make(key, make, refresh=refresh)
    mean, _ = read_exr(folder / "mean.exr")
    var, _ = read_exr(folder / "variance.exr")
    var_y = read_exr(folder / "variance-luminance.exr")[0][..., 0]
    mp, vp = folder / "mean.exr", folder / "variance.exr"
    if out_dir is not None:
        out = Path(out_dir); out.mkdir(parents=True, exist_ok=True)
        stem = f"gt-{scene.name}-{mode}-{spp}spp"
        for src, dst in ((mp, out / f"{stem}-mean.exr"), (vp, out / f"{stem}-variance.exr")):
            tmp = dst.with_name("." + dst.name + ".tmp")
            shutil.copyfile(src, tmp)
            tmp.replace(dst)
        mp, vp = out / f"{stem}-mean.exr", out / f"{stem}-variance.exr"
    return GroundTruth(mean, var, var_y, man["meta"], mp, vp, hit)
