"""The evaluation engine: the measurement of one method configuration against the ground truths.

What every measurement of a run shares is a :class:`Settings` (ground-truth spp, resolution,
view groups, view seed, ground truths, timed frames, and the view cache shared between the
alphas of a scene). What one (scene, alpha) needs once is a :class:`SceneState` (the scene,
its fur geometry, its ground truths, its lighting, its transfers). :func:`relit` renders the
relit image of a configuration with its variance and costs; :func:`evaluate` measures it:
every metric of :mod:`furprt.reports.metrics` over the object's pixels at the transfer seed
replicates (:mod:`furprt.reports.study`'s docstring says what a row holds).

The sweep (:mod:`furprt.reports.study`), the speed comparison (:mod:`furprt.reports.speed`),
the error budget (:mod:`furprt.reports.budget`) and the checks (:mod:`furprt.reports.check`)
all measure through this module; none of them imports another for it.

The transfer at the vertices is computed once per (tau, samples, seed, subset) at the largest
SH order in use, by :func:`furprt.method.precompute.precompute` uncompressed, and compressed for
each polynomial order and band count by :func:`furprt.method.precompute.fit_transfer` (the fit
``furprt precompute`` stores): a row's bytes and condition number are that fit's.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field

import numpy as np

from furprt.errors import ParameterError
from furprt.method.compress import NO_POLYNOMIAL, is_polynomial
from furprt.method.precompute import fit_transfer, precompute
from furprt.model.geometry import build_geometry
from furprt.model.lighting import Lighting
from furprt.model.params import MODES

from . import metrics as M
from .columns import metric_fields, seed_fields
from .config import Config

__all__ = ["Settings", "SceneState", "relit", "evaluate", "view_key"]


@dataclass
class Settings:
    """What every measurement of one run shares.

    Parameters
    ----------
    gt_spp : ground-truth samples per pixel (None: the scene's ``groundtruth.spp``).
    resolution : (W, H) of the images (None: the scene's camera); part of the view key.
    groups : independent view groups of the relit image (its variance has groups - 1 dof).
    modes : the ground truths compared with (:data:`furprt.model.params.MODES`).
    view_seed : seed of the relighting renderer's sub-pixel jitter.
    frames : relight repetitions timed per configuration.
    progress : show the ground truths' progress bars.
    views : the view cache (one view set at a time), shared by the scene states of a run.

    Examples
    --------
    >>> s = Settings(groups=4)
    >>> s.modes, s.view_seed, s.views
    (('direct', 'full'), 0, {})
    """
    gt_spp: int | None = None
    resolution: list | None = None
    groups: int = 4
    modes: tuple = MODES
    view_seed: int = 0
    frames: int = 5
    progress: bool = False
    views: dict = field(default_factory=dict, repr=False, compare=False)


def view_key(scene, pixel_samples: int, groups: int, resolution) -> str:
    """What a view depends on: mesh, fur geometry (not alpha: every bake passes its own), camera, sampling.

    Parameters
    ----------
    scene : the configuration's scene (:meth:`furprt.reports.config.Config.scene_for`).
    pixel_samples, groups, resolution : the view's sampling.

    Returns
    -------
    str: a JSON key, equal for scenes that differ only in ``fur.alpha`` or ``[prt]``.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> a, b = load_scene("sphere"), load_scene("sphere", {"fur.alpha": 3})
    >>> view_key(a, 4, 4, None) == view_key(b, 4, 4, None)
    True
    """
    fur = {k: v for k, v in scene.data["fur"].items() if k != "alpha"}
    return json.dumps([scene.hash(("mesh", "camera")), fur, pixel_samples, groups, resolution], sort_keys=True,
                      default=str)


class SceneState:
    """Everything one (scene, alpha) of a run needs once: scene, geometry, ground truths,
    lighting, transfers; views are shared between alphas through ``settings.views``.

    Parameters
    ----------
    settings : the run's :class:`Settings`.
    cfg : a configuration of this scene and alpha.
    base : the run's scene (its overrides applied) that ``cfg`` is applied to.
    gts : ``{mode: GroundTruth}`` rendered elsewhere (a cluster's client sends them to its
        workers, :mod:`furprt.reports.cluster`), or None to render (or read from the cache) here.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> base = load_scene("sphere", {"camera.resolution": [8, 8]})
    >>> cfg = Config.from_scene(base, "sphere", sh_bands=2, samples=8)
    >>> st = SceneState(Settings(gt_spp=2, modes=("direct",)), cfg, base)
    >>> st.alpha == cfg.alpha, sorted(st.gt_images), st.gt_images["direct"].mean.shape
    (True, ['direct'], (8, 8, 3))
    """

    def __init__(self, settings: Settings, cfg: Config, base, gts: dict | None = None):
        # lazy: the ground truth imports Mitsuba and Dr.Jit (seconds): a study's construction,
        # `furprt --help` and the folder checks must not wait for them
        from furprt.groundtruth import render_groundtruth
        self.settings, self.base = settings, base
        self.scene = cfg.scene_for(base)
        #: the hash of the run's scene with this alpha (the [prt] values are the row's own fields)
        self.scene_hash = base.with_overrides({"fur.alpha": cfg.alpha}).hash()
        #: this state's alpha (its ground truths'); every transfer and bake of it is given this value
        self.alpha = float(cfg.alpha)
        self.g = build_geometry(self.scene)
        self.gt, self.gt_images = {}, {}
        for m in settings.modes:
            gt = gts[m] if gts is not None else render_groundtruth(
                self.scene, m, settings.gt_spp or self.scene.groundtruth.spp, progress=settings.progress)
            self.gt[m] = gt
            self.gt_images[m] = M.Image(gt.mean, gt.variance, gt.variance_lum, gt.coverage,
                                        dof=max(int(gt.spp) - 1, 1))
        self.gt_hash = self.gt_hash_of(self.scene, self.gt[settings.modes[0]])
        self.lighting = Lighting.from_scene(self.scene)
        self._light = {}
        self.transfers = {}

    @staticmethod
    def gt_hash_of(scene, g0) -> str:
        """The ground-truth hash of a state of ``scene`` whose first mode's ground truth is ``g0``.

        Parameters
        ----------
        scene : furprt.model.spec.Scene
            The state's scene (its image sections are hashed).
        g0 : GroundTruth
            The first mode's ground truth (its spp, seed and integrator).

        Returns
        -------
        str
        """
        return Config.hash_of(scene.hash(("mesh", "fur", "materials", "lighting", "camera", "groundtruth")),
                              g0.spp, g0.meta.get("seed"), g0.meta.get("integrator", "volpath"))

    def views(self, pixel_samples: int):
        """The view set (camera-ray march, view groups) of this scene at ``pixel_samples``, from the run's cache.

        Parameters
        ----------
        pixel_samples : int
            Camera samples per pixel of each view group.

        Returns
        -------
        furprt.method.estimate.ViewSet
            Kept in the run's settings (one view set at a time).
        """
        from furprt.method.estimate import ViewSet       # lazy: Dr.Jit (see __init__)
        st = self.settings
        k = view_key(self.scene, pixel_samples, st.groups, st.resolution) + str(st.view_seed)
        if k not in st.views:
            st.views.clear()                     # one view set at a time (memory)
            st.views[k] = ViewSet(self.scene, self.g, groups=st.groups, pixel_samples=pixel_samples,
                                  seed=st.view_seed)
        return st.views[k]

    def light(self, bands, window):
        """The lighting's SH coefficients at ``bands`` with ``window`` (computed once).

        Parameters
        ----------
        bands : int
            SH bands.
        window : str
            The SH window (``none``, ``hanning`` or ``lanczos``: :meth:`furprt.model.lighting.Lighting.sh`).

        Returns
        -------
        np.ndarray
            (bands^2, 3) SH coefficients.
        """
        k = (bands, window)
        if k not in self._light:
            self._light[k] = self.lighting.sh(bands, window)
        return self._light[k]


def _bake_points(state: SceneState, cfg: Config, max_bands: int, views, layers) -> tuple:
    """The bake of ``cfg`` with the transfer per shading point (approximation off), and its costs."""
    from furprt.method.estimate import record_transfer      # lazy: Dr.Jit (see SceneState)
    g, n = state.g, cfg.sh_bands ** 2
    t0 = time.perf_counter()
    at = None if (cfg.subset == "all" and not is_polynomial(cfg.poly_order)) else layers
    bands = max(max_bands, cfg.sh_bands)

    def fn(view):
        # the transfer at each height is computed once per view at the sweep's largest order and shared
        # by every subset, polynomial and lower order (a prefix of the coefficients)
        if not hasattr(view, "transfer_cache"):
            view.transfer_cache = {}
        cache = view.transfer_cache
        Mr = record_transfer(view, g, bands=bands, samples=cfg.samples, tau=cfg.tau, alpha=state.alpha,
                             seed=cfg.seed, layers=at, poly_order=cfg.poly_order, cache=cache)[:, :n]
        return Mr if not cfg.bounces else _bounced_records(state, cfg, bands, view, Mr)
    baked = views.bake(record_transfer_fn=fn, alpha=state.alpha)
    info = dict(precompute_s=(time.perf_counter() - t0) / views.groups, bytes=float("nan"),
                uncompressed_bytes=float("nan"), condition=float("nan"), precompute_bands=bands,
                precompute_note="per-point transfer of one view (no precompute: approximation off)")
    return baked, info


def _bounced_records(state: SceneState, cfg: Config, bands: int, view, M):
    """Per-point rows with bounces: the records' direct transfer ``M`` (R, n) plus one bounce pass
    computed at each record's point (:func:`furprt.method.bounce.record_parts`), reading the vertex
    transfer of all layers after ``cfg.bounces - 1`` passes (uncompressed). (R, 3, n)."""
    from furprt.method.bounce import apply_operator, record_parts
    from furprt.model.optics import albedo_table
    sc, n = state.scene, M.shape[1]
    tk = ("bounce-table", cfg.tau, cfg.samples, cfg.seed, cfg.bounces - 1, bands)
    if tk not in state.transfers:
        t = precompute(sc, geometry=state.g, subset="all", poly_order=NO_POLYNOMIAL, bands=bands, samples=cfg.samples,
                       tau=cfg.tau, seed=cfg.seed, alpha=state.alpha, bounces=cfg.bounces - 1).layers()
        state.transfers[tk] = t if t.ndim == 4 else np.repeat(t[:, :, None], 3, axis=2)
    wk = ("bounce-operator", cfg.tau, cfg.samples, cfg.seed, bands)
    if wk not in view.transfer_cache:
        view.transfer_cache[wk] = record_parts(view, bands=bands, samples=cfg.samples, tau=cfg.tau, alpha=state.alpha,
                                               albedo=albedo_table(sc), skin_albedo=sc.materials.skin_albedo,
                                               seed=cfg.seed)[1]
    B = apply_operator(view.transfer_cache[wk], state.transfers[tk][..., :n])
    return (M[:, None, :] + B).astype(np.float32)


def _bake_vertices(state: SceneState, cfg: Config, max_bands: int, views, layers) -> tuple:
    """The bake of ``cfg`` from the vertex transfer (computed once at ``max_bands``, compressed by
    :func:`furprt.method.precompute.fit_transfer`), and its costs, bytes and condition number."""
    g = state.g
    if cfg.compress and cfg.bounces:
        raise ParameterError(f"compress {cfg.compress!r} with {cfg.bounces} bounces: an interreflected (RGB) transfer "
                             f"is stored raw or as the layer polynomial")
    tk = (cfg.tau, cfg.samples, cfg.seed, cfg.subset) + ((cfg.bounces,) if cfg.bounces else ())
    if tk not in state.transfers:
        state.transfers[tk] = precompute(state.scene, geometry=g, subset=layers,
                                         poly_order=NO_POLYNOMIAL,
                                         bands=max_bands, samples=cfg.samples, tau=cfg.tau, seed=cfg.seed,
                                         alpha=state.alpha, bounces=cfg.bounces)
    td = state.transfers[tk]
    info = {}
    t0 = time.perf_counter()
    if cfg.compress:
        full, cond, nbytes = _compressed(td.transfer[:, :, :cfg.sh_bands ** 2], layers, g.K, cfg, info)
    else:
        ctd = fit_transfer(td, cfg.poly_order, bands=cfg.sh_bands)
        full, cond, nbytes = ctd.layers(), float(ctd.meta.get("condition", float("nan"))), ctd.nbytes
    t_fit = time.perf_counter() - t0
    info.update(precompute_s=td.meta["transfer_time_s"] + t_fit, precompute_bands=max_bands, bytes=nbytes,
                uncompressed_bytes=int(g.K * g.base.n_vertices * cfg.sh_bands ** 2 * 4 * (3 if cfg.bounces else 1)),
                condition=cond, transfer_rays=td.meta["rays"])
    return views.bake(full, alpha=state.alpha), info


def _compressed(Msub, layers, K, cfg, info):
    """The codec ``cfg.compress`` of the computed layers: (decoded K layers, condition, bytes); its
    encode time, decode time (all K layers, the per-frame cost of a renderer that keeps only the
    codec's arrays) and round-trip error at the computed layers go into ``info``."""
    from furprt.method.codecs import encode
    enc = encode(Msub, layers, K, cfg.compress, seed=cfg.seed)
    dts = []
    for _ in range(3):                         # the fastest of 3 decodes (one is at the mercy of the machine's load)
        t1 = time.perf_counter()
        full = enc.decode()
        dts.append(time.perf_counter() - t1)
    i = enc.info
    info.update(compress_encode_s=i["encode_s"], compress_decode_ms=min(dts) * 1e3,
                compress_transfer_relrms=i["error_rms"] / i["signal_rms"] if i["signal_rms"] > 0 else float("nan"),
                compress_ratio=i["uncompressed_bytes"] / enc.nbytes)
    return full, i["condition"], enc.nbytes


def _vs_uncompressed(state, cfg, max_bands, img, mask) -> dict:
    """A compressed row's image against the image of the same transfer uncompressed (same views, same
    transfer samples: a paired difference, the view noise cancels), over ``mask``."""
    if not cfg.compress:
        return {}
    k = ("uncompressed", cfg.with_(compress="", poly_order=NO_POLYNOMIAL))
    if k not in state.transfers:
        state.transfers[k] = finite(relit(state, k[1], max_bands, timed=False)[0]).mean
    ref = state.transfers[k]
    d = (img.mean - ref)[mask]
    rms = float(np.sqrt(np.mean(d ** 2))) if d.size else float("nan")
    m = float(np.mean(ref[mask])) if d.size else float("nan")
    return {"compress_vs_uncompressed_rmse": rms, "compress_vs_uncompressed_relrmse": rms / m if m > 0 else float("nan")}


def relit(state: SceneState, cfg: Config, max_bands: int, *, timed: bool = True) -> tuple:
    """The relit image of ``cfg`` with its variance, and its costs.

    Parameters
    ----------
    state : the :class:`SceneState` of ``cfg``'s scene and alpha.
    cfg : the configuration.
    max_bands : the largest SH bands the run uses for this scene (the vertex transfer is
        computed once at it and shared by the lower orders).
    timed : time the relight frame (False, a seed replicate: ``relight_ms`` NaN).

    Returns
    -------
    (Image, dict): the relit :class:`~furprt.reports.metrics.Image` (mean of the view groups,
    its variance), and the costs (``precompute_s``, ``new_view_s``, ``relight_ms``, ``bytes``,
    ``condition``, ...).

    Raises
    ------
    ParameterError
        ``cfg``'s alpha is not the state's, or its subset cannot determine its polynomial.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> base = load_scene("sphere", {"camera.resolution": [8, 8]})
    >>> cfg = Config.from_scene(base, "sphere", sh_bands=2, samples=8, poly_order=3)
    >>> st = SceneState(Settings(gt_spp=2, modes=("direct",), frames=1), cfg, base)
    >>> img, info = relit(st, cfg, 2)
    >>> img.mean.shape, info["bytes"] < info["uncompressed_bytes"], info["condition"] >= 1
    ((8, 8, 3), True, True)
    """
    if float(cfg.alpha) != state.alpha:
        raise ParameterError(f"configuration alpha {cfg.alpha:g} evaluated against a scene state (ground truths) "
                             f"of alpha {state.alpha:g}")
    layers = cfg.layer_numbers(state.g.K)
    cfg.check_fit(state.g.K)
    views = state.views(cfg.pixel_samples)
    bake = _bake_points if cfg.transfer_at == "points" else _bake_vertices
    baked, info = bake(state, cfg, max_bands, views, layers)
    light = state.light(cfg.sh_bands, cfg.window)
    mean, var, var_lum = baked.relight_stats(light)
    info.update(view_march_s=views.march_s, bake_s=baked.bake_s, new_view_s=views.march_s + baked.bake_s,
                relight_ms=baked.frame_time(light, reps=state.settings.frames) * 1e3 if timed else float("nan"),
                groups=views.groups, pixel_samples_total=views.groups * views.S)
    return M.Image(mean, var, var_lum, views.coverage, dof=max(views.groups - 1, 1)), info


def finite(img: M.Image) -> M.Image:
    """``img`` with its non-finite pixels set to 0 (the metrics need finite images; a row counts them).

    Parameters
    ----------
    img : an :class:`~furprt.reports.metrics.Image`.

    Returns
    -------
    Image with the same variance, coverage and dof.

    Examples
    --------
    >>> im = finite(M.Image(np.array([[[np.nan, 1.0, np.inf]]])))
    >>> im.mean.tolist()
    [[[0.0, 1.0, 0.0]]]
    """
    return M.Image(np.nan_to_num(img.mean, nan=0.0, posinf=0.0, neginf=0.0), img.var, img.var_lum, img.coverage,
                   img.dof)


def _measure(img, ref, names, **kw) -> dict:
    """``M.compute`` of ``names``, with the RMSE added where PSNR is asked for without it (the total
    standard error of PSNR is taken on the MSE)."""
    out = M.compute(img, ref, names, **kw)
    if "psnr" in out and "rmse" not in out:
        out["rmse"] = M.compute(img, ref, ["rmse"], **kw)["rmse"]
    return out


def _add_metrics(row, mode, per_seed, names, sq, suffix="") -> None:
    """Row fields of the metrics measured at each seed (``per_seed[0]`` the base seed's)."""
    for name, mv in per_seed[0].items():
        if name in names:
            fields = metric_fields(mv, f"{mode}_{name}")
            if suffix:
                fields = {k.replace(f"{mode}_{name}", f"{mode}_{name}{suffix}", 1): v for k, v in fields.items()}
            row.update(fields)
        if name in sq:
            row.update(seed_fields(f"{mode}_{name}{suffix}", [r[name] for r in per_seed],
                                   [r["rmse"] for r in per_seed] if name == "psnr" else None))


def _measure_mode(row, state, mode, safe, reps, names, whole_frame, metric_names) -> None:
    """Every metric of one ground truth ``mode`` over the object's pixels (and the frame's)."""
    sq = [n for n in names if n in M.CORRECTED]        # the metrics with a standard error: at every seed
    ref = state.gt_images[mode]
    mask = M.object_mask(safe, ref)
    per_seed = [_measure(safe, ref, names, mask=mask)] + [_measure(im, ref, sq, mask=mask) for im in reps]
    _add_metrics(row, mode, per_seed, names, sq)
    frs = [M.compute(im, ref, ["rmse"], whole_frame=True)["rmse"] for im in [safe] + reps]
    fr = frs[0]
    row.update({f"{mode}_rmse_frame": fr.corrected, f"{mode}_rmse_frame_se": fr.se,
                f"{mode}_rmse_frame_raw": fr.value})
    row.update(seed_fields(f"{mode}_rmse_frame", frs, short=True))
    if whole_frame and metric_names != ["rmse"]:
        per_seed = [_measure(safe, ref, names, whole_frame=True)] + [_measure(im, ref, sq, whole_frame=True)
                                                                     for im in reps]
        _add_metrics(row, mode, per_seed, names, sq, suffix="_frame")
    row[f"{mode}_object_pixels"] = int(mask.sum())
    gv = ref.variance_lum[mask].mean()
    pv = safe.variance_lum[mask].mean()
    row[f"{mode}_gt_var_lum"] = float(gv)
    row["prt_var_lum"] = float(pv)
    row[f"{mode}_prt_to_gt_variance"] = float(pv / gv) if gv > 0 else float("nan")
    row[f"{mode}_ref_mean"] = float(ref.mean[mask].mean())


def evaluate(state: SceneState, cfg: Config, max_bands: int, modes, *, whole_frame: bool = False,
             metric_names=None, seed_replicates: int = 1) -> tuple[dict, M.Image]:
    """Measure one configuration: its row fields and its relit image (of the base seed).

    Parameters
    ----------
    state, cfg, max_bands : as :func:`relit`.
    modes : the ground truths to compare with (a subset of the state's).
    whole_frame : also every metric over the whole frame (the RMSE always is).
    metric_names : the metrics (default: all of :data:`furprt.reports.metrics.METRICS`).
    seed_replicates : N > 1 also relights at the transfer seeds ``cfg.seed + 1 .. N - 1`` (same
        view) and adds the seed SD and total standard error of each metric with a standard error
        (rmse, relmse, psnr) (:func:`furprt.reports.columns.seed_fields`); the row's values, costs
        and image are the base seed's.

    Returns
    -------
    (dict, Image): the row's configuration, costs and metric fields; the relit image.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> base = load_scene("sphere", {"camera.resolution": [8, 8]})
    >>> cfg = Config.from_scene(base, "sphere", sh_bands=2, samples=8)
    >>> st = SceneState(Settings(gt_spp=2, modes=("direct",), frames=1), cfg, base)
    >>> row, img = evaluate(st, cfg, 2, ["direct"], metric_names=["rmse"])
    >>> row["direct_object_pixels"] > 0, "direct_rmse_se" in row
    (True, True)
    """
    img, info = relit(state, cfg, max_bands)
    row = cfg.as_dict()
    row.update(info)
    row.update(n_vertices=state.g.base.n_vertices, K=state.g.K, seed_replicates=int(seed_replicates))
    x = img.mean
    row["negative_pixels"] = int(np.sum(np.any(x < 0, -1)))
    row["nonfinite_pixels"] = int(np.sum(~np.all(np.isfinite(x), -1)))
    row["min_value"] = float(np.nanmin(x)) if np.isfinite(x).any() else float("nan")
    safe = finite(img)
    # the same configuration at the other transfer seeds: only the transfer's sampling differs
    reps = [finite(relit(state, cfg.with_(seed=cfg.seed + i), max_bands, timed=False)[0])
            for i in range(1, int(seed_replicates))]
    names = list(M.METRICS) if metric_names is None else list(metric_names)
    for mode in modes:
        _measure_mode(row, state, mode, safe, reps, names, whole_frame, metric_names)
    if cfg.compress and modes:
        row.update(_vs_uncompressed(state, cfg, max_bands, safe, M.object_mask(safe, state.gt_images[modes[0]])))
    row["frame_pixels"] = int(x.shape[0] * x.shape[1])
    return row, img
