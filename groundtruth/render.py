"""Render the ground truth: mean image, per-pixel variance of that mean and coverage, cached, as EXR.

``render_groundtruth(scene, mode, spp)`` renders in independent passes (progress bar; seeds
``seed * 7919 + pass``), each pass one ``mi.render`` call (one kernel: the integrators loop
symbolically); each pass records per-sample RGB moments (``momentrgb``), so the variance of
the pixel mean is (E[x^2] - E[x]^2) / (spp_total - 1) (the unbiased squared standard error; a z-score is
|x - mean| / sqrt(variance)). The ``furprt`` integrator also records the coverage: the
fraction of a pixel's samples whose camera ray hits the skin or the fur. Results live in a
content-addressed cache keyed by everything that changes the image (scene, mode, spp, seed,
resolution, the integrator with its estimator and version), with EXR metadata: scene hash,
mode, integrator, estimator, spp, seed, versions, render time.
"""
from __future__ import annotations

import hashlib
import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from furprt.cache import Cache
from furprt.errors import ParameterError
from furprt.imaging import luminance
from furprt.io import read_exr, write_exr
from furprt.provenance import versions

from .scene import INTEGRATORS, MODES, check_choice, integrator_dict, resolve_estimator

__all__ = ["GroundTruth", "Moments", "MomentAccumulator", "render_groundtruth", "render_moments", "pass_sizes",
           "check_request", "gt_cache_key", "relative_noise", "COVERAGE_INTEGRATORS", "check_coverage", "pass_seed", "merge_passes"]

#: Sections of a scene that change the ground-truth image.
IMAGE_SECTIONS = ("mesh", "fur", "materials", "lighting", "camera")
_GT_FORMAT = 7
#: Integrators that write a coverage AOV.
COVERAGE_INTEGRATORS = ("furprt",)


def check_coverage(integrator: str, where: str = "coverage") -> None:
    """A ParameterError (naming ``where``) unless ``integrator`` records a coverage AOV.

    Parameters
    ----------
    integrator : str
    where : str
        What the message names (a flag, a check).

    Examples
    --------
    >>> check_coverage("furprt")
    >>> check_coverage("volpath", "--coverage")
    Traceback (most recent call last):
    ...
    furprt.errors.ParameterError: --coverage: integrator 'volpath' has no coverage AOV; integrators with coverage: 'furprt'
    """
    if integrator not in COVERAGE_INTEGRATORS:
        raise ParameterError(f"{where}: integrator {integrator!r} has no coverage AOV; integrators with "
                             f"coverage: {', '.join(map(repr, COVERAGE_INTEGRATORS))}")


@dataclass
class GroundTruth:
    """A ground truth as :func:`render_groundtruth` returns it: the arrays, read back from the
    cache's EXR files, with their paths and metadata.

    Parameters
    ----------
    mean : numpy.ndarray, shape (H, W, 3)
        Linear RGB mean of each pixel (box filter).
    variance : numpy.ndarray, shape (H, W, 3)
        Variance of the pixel mean (the squared standard error), per channel.
    variance_lum : numpy.ndarray, shape (H, W)
        Variance of the pixel mean's luminance (the channels' covariance included).
    meta : dict
        The EXR metadata: scene hash, mode, integrator, estimator, spp, seed, versions, timings.
    mean_path, variance_path : pathlib.Path
        The EXR files (in the cache, or the copies in ``out_dir``).
    cache_hit : bool
        Whether the cache already held it.
    coverage : numpy.ndarray, shape (H, W), optional
        Fraction of each pixel's camera rays that hit the skin or the fur ('furprt' only).
    variance_lum_path, coverage_path : pathlib.Path, optional

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> s = load_scene("sphere", {"camera.resolution": [8, 8], "fur.layers": 4, "mesh.resolution": 6})
    >>> gt = render_groundtruth(s, "direct", 4)
    >>> gt.mean.shape, gt.spp, gt.integrator, gt.coverage.shape
    ((8, 8, 3), 4, 'furprt', (8, 8))
    """
    mean: np.ndarray          # (H, W, 3) linear RGB
    variance: np.ndarray      # (H, W, 3) variance of the pixel mean
    variance_lum: np.ndarray  # (H, W) variance of the pixel mean's luminance (channel covariance included)
    meta: dict
    mean_path: Path
    variance_path: Path
    cache_hit: bool
    coverage: np.ndarray | None = None        # (H, W) float32 in [0, 1]; None for 'volpath'
    variance_lum_path: Path | None = None
    coverage_path: Path | None = None

    @property
    def spp(self) -> int:
        """Samples per pixel, over all passes."""
        return int(self.meta["spp"])

    @property
    def integrator(self) -> str:
        """``'furprt'`` or ``'volpath'``."""
        return self.meta["integrator"]

    def require_coverage(self) -> np.ndarray:
        """The coverage (H, W), or a ParameterError if this integrator records none.

        Returns
        -------
        np.ndarray
            float32 (H, W) in [0, 1].

        Raises
        ------
        ParameterError
            The ground truth was rendered by an integrator that records no coverage.
        """
        check_coverage(self.integrator)
        return self.coverage

    def summary(self) -> dict:
        """What ``furprt gt --json`` prints: the files, the settings, the time and the mean relative noise.

        Returns
        -------
        dict
            JSON-able: ``mean``, ``variance``, ``variance_luminance``, ``coverage`` (paths or None),
            ``files``, ``spp``, ``mode``, ``integrator``, ``estimator``, ``time``, ``mean_relative_noise``,
            ``scene_hash``, ``seed``, ``cache_hit``.
        """
        out = {"mean": str(self.mean_path), "variance": str(self.variance_path),
               "variance_luminance": str(self.variance_lum_path) if self.variance_lum_path else None,
               "coverage": str(self.coverage_path) if self.coverage_path else None,
               "spp": self.spp, "mode": self.meta["mode"], "integrator": self.integrator,
               "estimator": self.meta.get("estimator"), "time": self.meta["render_time_s"],
               "mean_relative_noise": relative_noise(self.mean, self.variance),
               "scene_hash": self.meta["scene_hash"], "seed": self.meta["seed"], "cache_hit": self.cache_hit}
        out["files"] = [v for v in (out["mean"], out["variance"], out["variance_luminance"], out["coverage"]) if v]
        return out


@dataclass
class Moments:
    """One uncached render: the arrays of a :class:`GroundTruth` plus counters.

    Parameters
    ----------
    mean, variance, variance_lum, coverage
        As in :class:`GroundTruth` (coverage None for 'volpath').
    time_s : float
        Wall time of the passes (kernel compilation included).
    stats : dict
        ``pass_times_s``; for 'furprt' also ``rays_per_sample`` and ``capped_walks``.

    Examples
    --------
    >>> m = Moments(np.ones((2, 2, 3)), np.zeros((2, 2, 3)), np.zeros((2, 2)), None, 0.5)
    >>> m.stats, relative_noise(m.mean, m.variance)
    ({}, 0.0)
    """
    mean: np.ndarray
    variance: np.ndarray
    variance_lum: np.ndarray
    coverage: np.ndarray | None
    time_s: float                 # wall time of the passes (kernel compilation included)
    stats: dict = field(default_factory=dict)   # pass_times_s; rays_per_sample, capped_walks (furprt)


def relative_noise(mean: np.ndarray, variance: np.ndarray) -> float:
    """Mean standard error over mean value (channel average, over all pixels).

    Parameters
    ----------
    mean, variance : numpy.ndarray
        A pixel mean and the variance of that mean, same shape.

    Returns
    -------
    float
        mean(sqrt(variance)) / mean(mean); NaN for a black image.

    Examples
    --------
    >>> round(relative_noise(np.full((2, 2, 3), 0.5), np.full((2, 2, 3), 0.01)), 12)
    0.2
    """
    m = float(np.mean(mean))
    return float(np.mean(np.sqrt(np.maximum(variance, 0)))) / m if m > 0 else float("nan")


def check_request(scene, mode, spp, integrator) -> None:
    """Refuse a ground-truth request before any work: an unknown mode or integrator, or ``spp`` not an
    integer >= 1 (what :func:`render_groundtruth` and :func:`render_moments` check first).

    Parameters
    ----------
    scene : furprt.model.spec.Scene
        The scene (validated where it was read; not checked again).
    mode : str
        One of :data:`furprt.model.params.MODES`.
    spp : int
        Samples per pixel, >= 1.
    integrator : str
        One of the ground truth's integrators.

    Raises
    ------
    ParameterError
        The value named, with what was expected.

    Examples
    --------
    >>> check_request(None, "direct", 0, "furprt")
    Traceback (most recent call last):
    ...
    furprt.errors.ParameterError: spp = 0: expected an integer of at least 1
    """
    check_choice("mode", mode, MODES)
    check_choice("integrator", integrator, INTEGRATORS)
    if isinstance(spp, bool) or not isinstance(spp, (int, np.integer)) or spp < 1:
        raise ParameterError(f"spp = {spp!r}: expected an integer of at least 1")


def gt_cache_key(scene, mode: str, spp: int, seed: int, resolution=None, integrator: str | None = None,
                 estimator: str | None = None, object_rotation=None) -> str:
    """Content address of a ground truth: everything that changes its numbers (the estimator
    as the name it resolves to, default the scene's ``groundtruth.estimator``).

    Parameters
    ----------
    scene : furprt.model.spec.Scene
        Its image sections (mesh, fur, materials, lighting, camera) and ``groundtruth.passes``.
    mode, spp, seed, resolution, integrator, estimator
        As for :func:`render_groundtruth`.

    Returns
    -------
    str
        20 hex digits (versions of furprt, Mitsuba and Dr.Jit and the integrator's included).

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> s = load_scene("sphere")
    >>> k = gt_cache_key(s, "direct", 16, 0)
    >>> len(k), k == gt_cache_key(s, "direct", 16, 0, estimator="auto"), k == gt_cache_key(s, "direct", 16, 1)
    (20, True, False)
    """
    from .furpath import VERSION
    integrator = integrator or scene.groundtruth.integrator
    gt = scene.groundtruth
    blob = json.dumps({"scene": scene.hash(IMAGE_SECTIONS), "mode": mode, "spp": spp, "seed": seed,
                       "passes": min(gt.passes, spp), "res": list(resolution or scene.camera.resolution),
                       "fmt": _GT_FORMAT, "integrator": integrator_dict(scene, mode, integrator, estimator),
                       "furprt_version": VERSION if integrator == "furprt" else None,
                       "furprt": versions().get("furprt"), "mitsuba": versions().get("mitsuba"),
                       "drjit": versions().get("drjit"), **_rotation_key(object_rotation)}, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def _rotation_key(object_rotation) -> dict:
    """The cache-key part of an object rotation (none: no key, so unrotated entries keep theirs)."""
    if object_rotation is None:
        return {}
    from furprt.model.rotation import rotation_record
    return {"object_rotation": rotation_record(*object_rotation)}


class MomentAccumulator:
    """Sums the per-sample moments of the passes of one Mitsuba scene (built by
    :func:`furprt.groundtruth.scene.build_mitsuba_scene`, wrapped in ``momentrgb``).

    ``add_pass(n, seed)`` renders n samples per pixel (one ``mi.render``: one kernel) and
    returns its wall time; ``result()`` gives the :class:`Moments` of all passes so far.

    Parameters
    ----------
    mscene : mitsuba.Scene
        Its integrator is ``momentrgb``.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> from furprt.groundtruth.scene import build_mitsuba_scene
    >>> s = load_scene("sphere", {"camera.resolution": [8, 8], "fur.layers": 4, "mesh.resolution": 6})
    >>> acc = MomentAccumulator(build_mitsuba_scene(s, "direct", 2)[0])
    >>> _ = acc.add_pass(2, 0); _ = acc.add_pass(2, 1)
    >>> r = acc.result()
    >>> acc.spp, r.mean.shape, r.coverage.shape
    (4, (8, 8, 3), (8, 8))
    """

    def __init__(self, mscene):
        from .integrator import MOMENT_AOVS
        self.mscene = mscene
        names = MOMENT_AOVS + list(mscene.integrator().nested.aov_names())
        self.ch = {n: 3 + i for i, n in enumerate(names)}
        self.spp = 0
        self.sums = {}
        self.pass_times = []

    def add_pass(self, n: int, seed: int) -> float:
        """Render one pass of ``n`` spp on sampler seed ``seed``, add its moments; returns its wall time.

        Parameters
        ----------
        n : int
            Samples per pixel of the pass.
        seed : int
            The pass's sampler seed (:func:`pass_seed`).

        Returns
        -------
        float
            Seconds the pass took.
        """
        parts, dt = self.render_pass(n, seed)
        self.add_parts(parts, n, dt)
        return dt

    def render_pass(self, n: int, seed: int) -> tuple[dict, float]:
        """One pass's weighted moments ``{name: per-sample moment * n}`` (float64) and its wall time,
        without adding them (a cluster task returns them: :func:`merge_passes`).

        Parameters
        ----------
        n, seed : as :meth:`add_pass`.

        Returns
        -------
        (dict, float)
            ``s1``, ``s2`` (H, W, 3) and ``s2y`` (H, W) sums of the moments times ``n`` (and ``cov``,
            ``rays``, ``capped`` with the furprt integrator), and the pass's seconds.
        """
        from furprt.jit import mi
        t = time.perf_counter()
        img = np.asarray(mi.render(self.mscene, spp=n, seed=seed), np.float64)
        dt = time.perf_counter() - t
        ch = self.ch
        parts = {"s1": img[..., ch["m1.R"]:ch["m1.B"] + 1], "s2": img[..., ch["m2.R"]:ch["m2.B"] + 1],
                 "s2y": img[..., ch["m2.Y"]]}
        if "coverage" in ch:
            parts.update(cov=img[..., ch["coverage"]], rays=np.sum(img[..., ch["rays"]]),
                         capped=np.sum(img[..., ch["capped"]]))
        return {k: v * n for k, v in parts.items()}, dt

    def add_parts(self, parts: dict, n: int, dt: float) -> None:
        """Add one pass's weighted moments (:meth:`render_pass`): the sums are taken in the order
        the passes are added, so passes added in their index order give the sums of one render.

        Parameters
        ----------
        parts : dict
            The weighted moments of :meth:`render_pass`.
        n : int
            The pass's samples per pixel.
        dt : float
            The pass's seconds (recorded in ``pass_times_s``).
        """
        for k, v in parts.items():
            self.sums[k] = self.sums.get(k, 0.0) + v
        self.spp += n
        self.pass_times.append(dt)

    def result(self) -> Moments:
        """The :class:`Moments` of all passes so far: mean, the unbiased variance of the mean
        ((m2 - m1^2) / (spp - 1)), the luminance's, and the coverage ('furprt').

        Returns
        -------
        Moments
        """
        spp, S = self.spp, self.sums
        mean = S["s1"] / spp
        dof = max(spp - 1, 1)          # (m2 - m1^2) spp / (spp - 1): the unbiased (ddof = 1) variance, over spp
        var = np.maximum(S["s2"] / spp - mean * mean, 0.0) / dof
        Y = luminance(mean)
        var_y = np.maximum(S["s2y"] / spp - Y * Y, 0.0) / dof
        stats = {"pass_times_s": [round(t, 4) for t in self.pass_times]}
        cov = None
        if "cov" in S:
            n_samples = spp * mean.shape[0] * mean.shape[1]
            stats.update(rays_per_sample=float(S["rays"]) / n_samples, capped_walks=int(round(float(S["capped"]))))
            cov = np.clip(S["cov"] / spp, 0, 1).astype(np.float32)
        return Moments(mean.astype(np.float32), var.astype(np.float32), var_y.astype(np.float32), cov,
                       float(sum(self.pass_times)), stats)


def pass_seed(seed: int, index: int) -> int:
    """The sampler seed of pass ``index`` of a ground truth of seed ``seed``: ``seed * 7919 + index``.

    Parameters
    ----------
    seed : int
        The ground truth's seed.
    index : int
        The pass's index (0-based, in the order the passes are summed).

    Returns
    -------
    int

    Examples
    --------
    >>> pass_seed(0, 3), pass_seed(1, 0)
    (3, 7919)
    """
    return int(seed) * 7919 + int(index)


def merge_passes(passes) -> Moments:
    """The :class:`Moments` of a ground truth rendered in separate passes (e.g. one task each).

    Parameters
    ----------
    passes : iterable of dict
        Each ``{"index": i, "n": spp of the pass, "parts": weighted moments, "time_s": wall time}``,
        ``parts`` as :meth:`MomentAccumulator.render_pass` returns them. Their order does not
        matter: they are added in index order, as :func:`render_moments` adds them.

    Returns
    -------
    Moments
        Equal, to the last bit, to :func:`render_moments` with the same passes and seeds (the
        float64 sums are added in the same order; each pass renders the same samples).

    Examples
    --------
    >>> import numpy as np
    >>> p = [{"index": i, "n": 2, "time_s": 0.0, "parts": {"s1": np.full((1, 1, 3), 2.0 * v),
    ...       "s2": np.full((1, 1, 3), 2.0 * v * v), "s2y": np.full((1, 1), 2.0 * v * v)}} for i, v in enumerate([1.0, 3.0])]
    >>> m = merge_passes(reversed(p))
    >>> float(m.mean[0, 0, 0]), float(m.variance[0, 0, 0])
    (2.0, 0.3333333432674408)
    """
    acc = MomentAccumulator.__new__(MomentAccumulator)
    acc.spp, acc.sums, acc.pass_times = 0, {}, []
    for p in sorted(passes, key=lambda p: p["index"]):
        acc.add_parts(p["parts"], int(p["n"]), float(p["time_s"]))
    return acc.result()


def pass_sizes(scene, spp: int) -> list[int]:
    """Samples per pixel of each pass: ``groundtruth.passes`` passes (at most spp), as equal as possible.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
    spp : int

    Returns
    -------
    list of int
        Summing to ``spp``.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> pass_sizes(load_scene("sphere", {"groundtruth.passes": 3}), 10), pass_sizes(load_scene("sphere"), 2)
    ([4, 3, 3], [1, 1])
    """
    passes = max(1, min(scene.groundtruth.passes, spp))
    return [spp // passes + (1 if i < spp % passes else 0) for i in range(passes)]


def render_moments(scene, mode: str, spp: int, seed: int, *, integrator: str = "furprt", estimator: str | None = None,
                   resolution=None, progress: bool = False, fur: bool = True, mscene=None,
                   object_rotation=None) -> Moments:
    """Render without the cache: mean, variance of the mean, luminance variance, coverage.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
    mode : {'direct', 'full'}
    spp : int
        Total samples per pixel, split into ``groundtruth.passes`` passes.
    seed : int
        Pass i uses the sampler seed ``seed * 7919 + i``.
    integrator : {'furprt', 'volpath'}
    estimator : str, optional
        'furprt' only: one of ``scene.ESTIMATOR_CHOICES`` (default: the scene's
        ``groundtruth.estimator``, whose 'auto' is the mode's own).
    resolution : (int, int), optional
    progress, fur : bool
        Show a progress bar; False renders the skin alone (no fur mesh).
    mscene : mitsuba.Scene, optional
        A scene already built by :func:`furprt.groundtruth.scene.build_mitsuba_scene` for this
        ``mode``, ``integrator``, ``estimator``, ``resolution`` and ``fur`` (any sensor spp: each pass
        gives its own): rendered as it is, not built again (a time-to-error curve builds it once).
    object_rotation : (axis, degrees), optional: the mesh rotated rigidly (``build_mitsuba_scene``).

    Returns
    -------
    Moments
        ``time_s`` is the wall time of the passes (kernel compilation included); ``stats``
        holds each pass's time and, for 'furprt', ``rays_per_sample`` and ``capped_walks``.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> s = load_scene("sphere", {"camera.resolution": [8, 8], "fur.layers": 4, "mesh.resolution": 6})
    >>> m = render_moments(s, "direct", 4, 0)
    >>> m.mean.shape, len(m.stats["pass_times_s"]), m.stats["capped_walks"]
    ((8, 8, 3), 4, 0)
    """
    from .scene import build_mitsuba_scene
    check_request(scene, mode, spp, integrator)
    per = pass_sizes(scene, spp)
    if mscene is None:
        mscene, _ = build_mitsuba_scene(scene, mode, per[0], resolution=resolution, integrator=integrator,
                                        estimator=estimator, fur=fur, object_rotation=object_rotation)
    acc = MomentAccumulator(mscene)
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=spp, desc=f"ground truth {scene.name} [{mode}, {integrator}]", unit="spp", leave=False)
    for i, n in enumerate(per):
        acc.add_pass(n, pass_seed(seed, i))
        if bar:
            bar.update(n)
    if bar:
        bar.close()
    return acc.result()


def render_groundtruth(scene, mode: str | None = None, spp: int | None = None, seed: int | None = None, *,
                       integrator: str | None = None, estimator: str | None = None, resolution=None, out_dir=None,
                       progress: bool = False, refresh: bool = False, object_rotation=None,
                       moments: Moments | None = None) -> GroundTruth:
    """Render (or fetch from the cache) the ground truth of ``scene``.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
    mode : {'direct', 'full'}, optional
        Default: ``groundtruth.mode``.
    spp, seed : int, optional
        Default: ``groundtruth.spp`` and ``groundtruth.seed``.
    integrator : {'furprt', 'volpath'}, optional
        Default: ``groundtruth.integrator``.
    estimator : str, optional
        'furprt' only: 'auto' (the mode's own: select-nee in direct, select-mix in full),
        'select-mix', 'select-nee', 'all' or 'analog'. Default: ``groundtruth.estimator``
        ('volpath' ignores the key; naming one for it is a ParameterError). Part of the cache
        key (as the name it resolves to: 'auto' shares the entry of the mode's own).
    resolution : (int, int), optional: default the scene camera's.
    out_dir : path, optional
        Also copy the EXR files there, as ``gt-SCENE-MODE-INTEGRATOR[-ESTIMATOR]-WxH-SPPspp-seedS-KEY-
        {mean,variance,variance-luminance,coverage}.exr``, KEY the first 8 digits of the cache key
        (:func:`gt_cache_key`: whatever else changes the image), so ground truths of different
        settings written to one folder keep their own files.
    progress, refresh : bool
        Progress bar; render again even when cached.
    object_rotation : (axis, degrees), optional
        The mesh rotated rigidly (:func:`furprt.model.rotation.rotation_matrix`); in the cache key and the metadata.
    moments : Moments, optional
        Made elsewhere with this call's spp and seeds (:func:`merge_passes`): cached instead of rendering.

    Returns
    -------
    GroundTruth
    """
    mode, spp, seed, integrator = _settings(scene, mode, spp, seed, integrator)
    estimator = resolve_estimator(scene, mode, integrator, estimator)
    key = gt_cache_key(scene, mode, spp, seed, resolution, integrator, estimator, object_rotation)

    def make(tmp: Path):
        r = moments if moments is not None else render_moments(
            scene, mode, spp, seed, integrator=integrator, estimator=estimator, resolution=resolution,
            progress=progress, object_rotation=object_rotation)
        meta = dict(_gt_meta(scene, r, mode=mode, integrator=integrator, estimator=estimator, spp=spp, seed=seed,
                             resolution=resolution), **_rotation_key(object_rotation))
        _write_gt_files(tmp, r, meta)
        return meta

    folder, man, hit = Cache("groundtruth").get_or_make(key, make, refresh=refresh)
    files = _entry_files(folder, integrator)
    mean, var, var_y, cov = _read_gt(files)
    if out_dir is not None:
        stem = _out_stem(scene, man["meta"], key, mode=mode, integrator=integrator, spp=spp, seed=seed,
                         resolution=resolution)
        files = _copy_out(files, Path(out_dir), stem)
    return GroundTruth(mean, var, var_y, man["meta"], files["mean"], files["variance"], hit, coverage=cov,
                       variance_lum_path=files["variance-luminance"], coverage_path=files.get("coverage"))


def _entry_files(folder: Path, integrator: str) -> dict:
    """The EXR files of a ground truth's cache entry (coverage for the integrators that write one)."""
    files = {"mean": folder / "mean.exr", "variance": folder / "variance.exr",
             "variance-luminance": folder / "variance-luminance.exr"}
    if integrator in COVERAGE_INTEGRATORS:
        files["coverage"] = folder / "coverage.exr"
    return files


def _settings(scene, mode, spp, seed, integrator):
    """``(mode, spp, seed, integrator)``: each given value, checked, or the scene's ``[groundtruth]`` one."""
    mode = mode or scene.groundtruth.mode
    integrator = integrator or scene.groundtruth.integrator
    spp = scene.groundtruth.spp if spp is None else spp
    seed = scene.groundtruth.seed if seed is None else int(seed)
    check_request(scene, mode, spp, integrator)
    return mode, int(spp), seed, integrator


def _read_gt(files: dict):
    """``(mean, variance, luminance variance, coverage or None)`` from a ground truth's EXR files."""
    mean, _ = read_exr(files["mean"])
    var, _ = read_exr(files["variance"])
    var_y = read_exr(files["variance-luminance"])[0][..., 0]
    cov = read_exr(files["coverage"])[0][..., 0] if "coverage" in files else None
    return mean, var, var_y, cov


def _gt_meta(scene, r: Moments, *, mode, integrator, estimator, spp, seed, resolution) -> dict:
    """The metadata of a ground truth (its EXR files' and its cache manifest's)."""
    nested = integrator_dict(scene, mode, integrator, estimator)["nested"]
    meta = {"scene": scene.name, "scene_hash": scene.hash(IMAGE_SECTIONS), "mode": mode, "integrator": integrator,
            "estimator": nested.get("estimator"), "integrator_params": nested, "spp": spp, "seed": seed,
            "resolution": list(resolution or scene.camera.resolution), "render_time_s": round(r.time_s, 4),
            "versions": versions(), "quantity": "mean of pixel (box filter), linear RGB", **r.stats}
    if integrator == "furprt":
        from .furpath import VERSION
        meta["integrator_version"] = VERSION
    return meta


def _write_gt_files(tmp: Path, r: Moments, meta: dict) -> None:
    """The EXR files of one render into the cache's temporary folder, each saying its quantity."""
    write_exr(tmp / "mean.exr", r.mean, meta)
    write_exr(tmp / "variance.exr", r.variance, dict(meta, quantity="variance of the pixel mean (squared standard error)"))
    write_exr(tmp / "variance-luminance.exr", r.variance_lum,
              dict(meta, quantity="variance of the pixel mean's luminance Y = 0.2126 R + 0.7152 G + 0.0722 B"))
    if r.coverage is not None:
        write_exr(tmp / "coverage.exr", r.coverage,
                  dict(meta, quantity="fraction of the pixel's samples whose camera ray hits the skin or the fur"))


def _out_stem(scene, meta: dict, key: str, *, mode, integrator, spp, seed, resolution) -> str:
    """``gt-SCENE-MODE-INTEGRATOR[-ESTIMATOR]-WxH-SPPspp-seedS-KEY``: the name of a ground truth's
    copies in an output folder (see :func:`render_groundtruth`)."""
    est = meta.get("estimator")
    W, H = meta.get("resolution") or list(resolution or scene.camera.resolution)
    return (f"gt-{scene.name}-{mode}-{integrator}" + (f"-{est}" if est else "")
            + f"-{W}x{H}-{spp}spp-seed{seed}-{key[:8]}")


def _copy_out(files: dict, out: Path, stem: str) -> dict:
    """Copy the cached files to ``out`` as ``{stem}-{name}.exr`` (each atomically); the copies' paths."""
    out.mkdir(parents=True, exist_ok=True)
    copied = {}
    for k, src in files.items():
        dst = out / f"{stem}-{k}.exr"
        tmp = dst.with_name("." + dst.name + ".tmp")
        shutil.copyfile(src, tmp)
        tmp.replace(dst)
        copied[k] = dst
    return copied
