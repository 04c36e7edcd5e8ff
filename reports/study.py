"""Error studies: the cartesian sweep over layer subset, polynomial order, SH bands, samples,
alpha, tau and transfer mode, each configuration measured against the ground truths.

Per configuration one row: every metric of :mod:`furprt.reports.metrics` over the object's
pixels (value, noise floor, noise-corrected value with its standard error) against the
``direct`` and ``full`` ground truths, with both images' noise (the relit image's own
variance comes from independent groups of stratified sub-pixel samples,
:class:`furprt.method.estimate.ViewSet`); the costs measured separately (precompute, new view
= camera-ray march + bake, fixed-view relight frame); bytes; provenance (scene and ground
truth hashes, seeds, spp, integrator, versions, machine, commit); every column is listed in
:mod:`furprt.reports.columns` (``furprt keys --columns``). A configuration is a
:class:`furprt.reports.config.Config`: unset sweep axes take the scene's ``[prt]`` values.

The transfer of a (scene, alpha, tau, samples, seed, subset) is computed once at the sweep's
largest SH order and shared by the polynomial orders and lower orders (a prefix of the
coefficients); its measured time is reported for each of them (``precompute_bands`` says at
which order it was measured).

Transfer seed replicates (``seed_replicates``, ``furprt study --seed-replicates N``)
-----------------------------------------------------------------------------------
The pixel standard errors (``R_M_se``) hold the noise of both images' pixels: the ground
truth's and the relit image's view groups. They do not hold the transfer's own sampling: its S
directions are drawn with the fixed ``prt.seed``, so their error is in every view group alike.
Each configuration's relit image is therefore computed at N transfer seeds, ``prt.seed + 0 ..
N - 1``, with the same view (same view seed, same view groups, same ground truth), so that only
the transfer's sampling varies between them; every metric with a standard error (rmse, relmse,
psnr: :data:`~furprt.reports.metrics.CORRECTED`) is computed for each of the N images over the
same pixels. The metrics without one (ssim, flip, delta_e_2000, z_pass) have no ± to widen and
are measured at the base seed only: at the tests' 16x16 sizes FLIP's three evaluations per
image made 3 seeds cost 4.5x the CPU time of one; without them, 1.1-1.3x (measured: 8
configurations of the sphere at 16x16, on a loaded 2-core machine). The row's value columns stay those of the **base seed** ``prt.seed`` (the
image saved, the one ``furprt render`` draws, and rows of older folders): a row reports one
draw of the transfer, so its uncertainty from the transfer is the spread of one draw, the seed
standard deviation ``R_M_seed_sd`` over the N seeds (ddof 1), not that divided by sqrt(N) (which
is the error of a mean over seeds, a quantity no row reports). Its total standard error is
``R_M_total_se = sqrt(R_M_se^2 + R_M_seed_sd^2)`` (the two terms are independent: the seeds
share the pixels' noise, the pixels share the transfer). The noise-floor decision is taken
again against the total, on the squared error as :mod:`furprt.reports.metrics` takes it on the
pixel noise: ``R_M_total_at_floor`` when the corrected squared error (MSE for rmse and psnr,
relmse itself) is below 2 total standard errors, then ``R_M_total_upper`` is its limit and
``R_M_total_display`` reads "at the noise floor (< x)", else "value ± total SE". ``R_M_at_floor``
stays the pixel noise floor's (what more ground-truth spp or view samples would resolve).
Tables, the report, :func:`furprt.reports.results.certified` and ``tune`` use the total ones.

The default is :data:`DEFAULT_SEED_REPLICATES` = 3: the smallest N whose spread has more than
one degree of freedom (with 2 the seed SD is one difference's), at three times the transfer and
bake cost of a row (the ground truths and views, most of a small study's time, are shared). The
seed SD of 3 seeds is itself uncertain by about half its value: it tells a transfer noise that
dominates the pixel noise from one that does not, and larger N sharpens it. N = 1 is the
behaviour before replicates: ``R_M_seed_sd`` and ``R_M_total_se`` are NaN (not estimated), the
``_total_`` decision columns equal the pixel ones and ``R_M_total_display`` says "transfer seed
not sampled". Replicates change what a row means: ``seed_replicates`` is a row setting (a folder
measured before replicates counts as 1) and, unless it is 1, part of every row's key.
"""
from __future__ import annotations

import dataclasses
import itertools
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from furprt.errors import EnvironmentProblem, FurprtError, InputError, ParameterError
from furprt.io import atomic_write_json
from furprt.model.params import MODES
from furprt.model.spec import Scene, load_scene
from furprt.provenance import git_commit, machine, utc_stamp, versions

from . import layout
from . import metrics as M
from .columns import ROW_FORMAT
from .config import Config, parse_subsets
from .evaluate import SceneState, Settings, evaluate
from .results import ResultsTable


__all__ = ["Study", "parse_range", "STUDY_FORMAT", "ROW_SETTINGS", "invalid_reasons", "move_aside",
           "DEFAULT_SEED_REPLICATES"]

#: Version of the row format (part of every row's key: a new format measures again). The columns'
#: naming (:data:`furprt.reports.columns.ROW_FORMAT`) is not part of it: a row of an older naming
#: holds the same quantities and is translated on read (:func:`furprt.reports.columns.upgrade_row`).
STUDY_FORMAT = 2

#: The settings that give a study's rows their meaning (:meth:`Study.settings`): every row of a
#: folder was measured with the same ones, and a rerun with others is refused.
ROW_SETTINGS = ("format", "gt_spp", "resolution", "modes", "groups", "view_seed", "metrics", "whole_frame",
                "overrides", "scene_hash", "seed_replicates")
#: Transfer seeds per configuration of a study (see the module docstring: why 3).
DEFAULT_SEED_REPLICATES = 3
_PER_SCENE = ("gt_spp", "resolution", "overrides", "scene_hash")


def parse_range(text, kind=int) -> list:
    """'0-6' -> [0..6]; '50,200,800' -> [50, 200, 800]; '-1,0-3' -> [-1, 0, 1, 2, 3]; a list passes through.

    Parameters
    ----------
    text : comma-separated numbers and (for whole numbers) ranges ``a-b``, or a list.
    kind : the numbers' type (``int`` or ``float``; ranges only for ``int``).

    Returns
    -------
    list of ``kind``.

    Raises
    ------
    ParameterError
        An item that is neither a number nor a range, or an empty list.

    Examples
    --------
    >>> parse_range("-1,1-3"), parse_range("0,40", float)
    ([-1, 1, 2, 3], [0.0, 40.0])
    """
    if isinstance(text, (list, tuple, range)):
        return [kind(x) for x in text]
    out = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        neg = part.startswith("-")
        body = part[1:] if neg else part
        try:
            if "-" in body and kind is int:
                a, b = body.split("-", 1)
                out.extend(range(int(("-" if neg else "") + a), int(b) + 1))
            else:
                out.append(kind(part))
        except ValueError:
            raise ParameterError(f"list {text!r}: {part!r} is not a number or a range like 0-6") from None
    if not out:
        raise ParameterError(f"empty list {text!r}")
    return out


class Study:
    """A resumable sweep of method configurations over one or more scenes.

    Parameters
    ----------
    scenes : scene names, TOML paths or :class:`~furprt.model.spec.Scene` objects (what
        :func:`furprt.load_scene` returns, overrides included), or one of these. A scene object
        is studied as it is and keyed by the name or path it was loaded by (``source_name``),
        so its rows are those of ``furprt study NAME --set ...`` with the same values; its
        source, its overrides relative to that source and its full contents are recorded in
        ``study.json`` (``scene_sources``).
    out : the study folder (see :mod:`furprt.reports.layout`); rows already there are kept.
    subsets, poly_orders, sh_bands, samples, alphas, taus, transfer_at, windows, pixel_samples :
        the sweep axes (lists, or text like "1,4,7;all", "0-6", "2,4"); None = the scene's value.
    bounces : bounce counts of the interreflected transfer to sweep (a list or "0,1,2"; None = the
        scene's ``prt.bounces``).
    compress : transfer compressions to sweep (:mod:`furprt.method.codecs` specs, a list or
        "poly:3,pca-layers:2,cpca:32x4+u8"); each replaces the polynomial of ``poly_orders``
        (None = the polynomial only, as before). An unknown method is refused at once; a rank the
        subset's layers cannot hold or more clusters than vertices is an 'invalid' row, as an
        impossible polynomial order is.
    gt_spp : ground-truth samples per pixel (None = the scene's ``groundtruth.spp``).
    resolution : (W, H) image size (None = the scene's camera).
    groups : independent view groups of the relit image (its variance has groups - 1 dof).
    modes : ground truths to compare with (:data:`furprt.model.params.MODES`: "direct", "full").
    overrides : scene overrides ``{"section.key": value}`` applied to every scene.
    progress : show progress bars (tqdm.auto).
    frames : relight repetitions timed per configuration.
    whole_frame : also record every metric over the whole frame (RMSE always is).
    view_seed : seed of the relighting renderer's sub-pixel jitter.
    metrics : metric names to compute (default: all of :data:`furprt.reports.metrics.METRICS`).
    new : start afresh: at the first :meth:`run`, an existing study in ``out`` is moved aside,
        the whole folder in one rename, to ``OUT.replaced-YYYYmmddTHHMMSSZ`` beside it (nothing
        is deleted; an interrupted move leaves either the old folder or the moved one).
    extend : add the configurations of a grown sweep (more subsets, orders, bands, samples,
        alphas, taus, ... or scenes) to the folder's study; its row settings must be equal.
    seed_replicates : transfer seeds per configuration (``prt.seed + 0 .. N - 1``, same view):
        each metric's seed SD and total standard error (module docstring); default
        :data:`DEFAULT_SEED_REPLICATES`; 1 leaves the transfer's sampling out (not estimated).
    client : a ``distributed.Client`` (:func:`furprt.reports.cluster.connect`): :meth:`run` measures
        the configurations on its cluster, the same rows as in-process (:mod:`furprt.reports.cluster`).
    jit_threads : Dr.Jit threads of each cluster task (default: the worker's ``FURPRT_JIT_THREADS``).

    A study folder holds one study. Rerunning into it with the same settings resumes (rows
    already measured are kept, none is measured twice). Settings that change what a row means
    (:data:`ROW_SETTINGS`: ground-truth spp, resolution, modes, groups, view seed, metrics,
    whole_frame, overrides, the scenes' hashes, the row format, seed replicates) must equal the folder's, else
    a :class:`~furprt.errors.ParameterError` names each differing setting with its old and new
    value (``new=True`` starts afresh instead). A sweep that is a part of the folder's (fewer
    values) resumes and :meth:`run` returns its rows only; a sweep with configurations the
    folder's study lacks is refused unless ``extend=True``. ``study.json`` records the
    folder's settings, its sweep (the union of the runs' sweeps) and the history of the runs.

    Examples
    --------
    >>> import furprt
    >>> st = furprt.Study(["sphere"], out=__import__("tempfile").mkdtemp(), subsets="1,4,7,10,13,16;all", poly_orders="1,3",
    ...                   sh_bands=[2], samples=[16], gt_spp=4, resolution=[8, 8], modes=["direct"], progress=False)
    >>> len(st.configs())
    4
    >>> rows = st.run()
    >>> sorted({r["status"] for r in rows}), "direct_rmse_raw" in rows[0]
    (['ok'], True)
    >>> sc = furprt.load_scene("sphere", {"fur.alpha": 10, "camera.resolution": [8, 8]})
    >>> st = furprt.Study(sc, out=__import__("tempfile").mkdtemp(), subsets="1,16", poly_orders=[1], sh_bands=[2],
    ...                   samples=[16], gt_spp=4, modes=["direct"], progress=False)
    >>> st.scenes, sorted(st.describe()["scene_sources"]["sphere"]["overrides"].items())
    (['sphere'], [('camera.resolution', [8, 8]), ('fur.alpha', 10.0)])
    """

    def __init__(self, scenes, *, out, subsets=None, poly_orders=None, sh_bands=None, samples=None, alphas=None,
                 taus=None, transfer_at=None, windows=None, pixel_samples=None, gt_spp=None, resolution=None,
                 groups: int | None = None, modes=MODES, overrides=None, progress=True, frames=5,
                 whole_frame: bool = False, view_seed: int = 0, metrics=None, new: bool = False,
                 extend: bool = False, seed_replicates: int | None = None, compress=None, bounces=None, client=None,
                 jit_threads: int | None = None):
        # lazy: furprt.method.estimate imports Dr.Jit (seconds); the study's default is the renderer's
        from furprt.method.estimate import DEFAULT_GROUPS
        if new and extend:
            raise ParameterError("new=True starts the study afresh and extend=True adds to it: give one of them")
        self.new, self.extend = bool(new), bool(extend)
        self._given, self.scenes = _scene_names(scenes)   # _given: name -> the Scene object given for it
        self.out = Path(out)
        self.axes = _axes(subset=subsets, poly_order=poly_orders, sh_bands=sh_bands, samples=samples, alpha=alphas,
                          tau=taus, transfer_at=transfer_at, window=windows, pixel_samples=pixel_samples,
                          compress=compress, bounces=bounces)
        self.gt_spp = None if gt_spp is None else int(gt_spp)
        if self.gt_spp is not None and self.gt_spp < 1:
            raise ParameterError(f"gt_spp = {gt_spp}: expected at least 1")
        self.resolution = None if resolution is None else [int(x) for x in resolution]
        self.groups = int(groups or DEFAULT_GROUPS)
        self.modes = tuple(modes)
        for m in self.modes:
            if m not in MODES:
                raise ParameterError(f"mode {m!r}: expected {' or '.join(MODES)}")
        self.overrides = dict(overrides or {})
        self.progress, self.frames, self.whole_frame = progress, int(frames), whole_frame
        self.view_seed = int(view_seed)
        self.seed_replicates = _seed_replicates(seed_replicates)
        self.metrics = None if metrics is None else _words(metrics)
        if self.metrics is not None:
            for m in self.metrics:
                M.metric(m)
        self._bases = {}
        self._views = {}
        self.last_run = None                  # the history entry of the latest run() (see study.json)
        self.client = client                  # a distributed.Client: run() on its cluster (furprt.reports.cluster)
        self.jit_threads = jit_threads        # Dr.Jit threads of each cluster task (None: the worker's)
        for name in self.scenes:              # validate every scene and axis value now (bad input fails early)
            self.base_scene(name)
        self.configs()
        if not self.new:
            self._check_folder()              # a rerun with other settings fails before anything is rendered

    @property
    def evaluation(self) -> Settings:
        """The settings every measurement of this study shares (:class:`furprt.reports.evaluate.Settings`),
        with the study's view cache."""
        return Settings(gt_spp=self.gt_spp, resolution=self.resolution, groups=self.groups, modes=self.modes,
                        view_seed=self.view_seed, frames=self.frames, progress=self.progress, views=self._views)

    def state(self, cfg: Config) -> SceneState:
        """The :class:`~furprt.reports.evaluate.SceneState` (scene, geometry, ground truths) of ``cfg``'s
        scene and alpha in this study.

        Parameters
        ----------
        cfg : Config
            A configuration of this study.

        Returns
        -------
        SceneState
        """
        base = self.base_scene(cfg.scene)
        gts = None
        if self.client is not None:             # the ground truths' passes on the study's cluster
            from .cluster import groundtruths_on
            scene = cfg.scene_for(base)
            spp = self.gt_spp or scene.groundtruth.spp
            gts = dict(zip(self.modes, groundtruths_on(self.client, [{"scene": scene, "mode": m, "spp": spp}
                                                                     for m in self.modes], progress=self.progress)))
        return SceneState(self.evaluation, cfg, base, gts=gts)

    def base_scene(self, name):
        """The study's scene ``name`` with the study's overrides (loaded and validated once).

        Parameters
        ----------
        name : one of :attr:`scenes`.

        Returns
        -------
        Scene: the scene object given for it, or the one loaded by name, with ``overrides`` and the
        ``resolution`` applied.
        """
        if name not in self._bases:
            ov = dict(self.overrides)
            if self.resolution:
                ov["camera.resolution"] = list(self.resolution)
            given = self._given.get(name)
            if given is None:
                self._bases[name] = load_scene(name, ov)
            else:
                self._bases[name] = given.with_overrides(ov) if ov else given
        return self._bases[name]

    def _scene_sources(self) -> dict:
        """For each scene given as an object: its source, its overrides relative to the source as
        loaded now (None if the source cannot be loaded) and its full contents (what was studied).
        Computed once per study (each source is loaded from disk)."""
        if getattr(self, "_sources", None) is not None:
            return self._sources
        out = {}
        for name, sc in self._given.items():
            try:
                src = load_scene(name).data
                ov = {f"{sec}.{k}": v for sec, d in sc.data.items() for k, v in d.items()
                      if src.get(sec, {}).get(k) != v}
            except FurprtError:
                ov = None
            out[name] = {"source": name, "overrides": ov, "scene": sc.to_dict(), "hash": sc.hash()}
        self._sources = out
        return out

    def configs(self) -> list[Config]:
        """Every configuration of the sweep (an impossible fit is kept: it becomes an 'invalid' row).

        Returns
        -------
        list of :class:`~furprt.reports.config.Config`: the cartesian product of the axes per scene
        (an unset axis: the scene's value).
        """
        out = []
        keys = list(self.axes)
        for name in self.scenes:
            base = self.base_scene(name)
            vals = [self.axes[k] or [None] for k in keys]
            for combo in itertools.product(*vals):
                d = {k: v for k, v in zip(keys, combo) if v is not None}
                # an impossible fit (order >= layers in the subset) is kept: it becomes an 'invalid' row
                cfg = Config.from_scene(base, name=name, check=False, **d)
                if cfg not in out:
                    out.append(cfg)
        return out

    def context(self, cfg: Config) -> list:
        """What a row's key depends on besides the configuration.

        Parameters
        ----------
        cfg : a configuration of this study.

        Returns
        -------
        list: the row format, the scene's hash, ground-truth spp, modes, groups, resolution, view seed,
        metrics (and the seed replicates when not 1): :meth:`Config.key`'s context.
        """
        base = self.base_scene(cfg.scene)
        ctx = [STUDY_FORMAT, base.hash(), self.gt_spp or base.groundtruth.spp, list(self.modes), self.groups,
               self.resolution, self.view_seed, self.metrics]
        # 1 replicate keeps the keys of the rows measured before replicates (they are such rows)
        return ctx + ([{"seed_replicates": self.seed_replicates}] if self.seed_replicates != 1 else [])

    def rows(self) -> list[dict]:
        """The result rows in the folder (each with ``study_folder``).

        Returns
        -------
        list of dict, under the current column names (:meth:`ResultsTable.rows`).
        """
        return ResultsTable(self.out).rows()

    def dataframe(self):
        """The result rows as a pandas DataFrame (needs the optional dependency pandas).

        Parameters
        ----------
        (none: the rows already in the study folder)

        Returns
        -------
        pandas.DataFrame, one row per configuration, one column per row field.

        Examples
        --------
        >>> import furprt
        >>> st = furprt.Study(["sphere"], out=__import__("tempfile").mkdtemp(), subsets="1,16", poly_orders=[0, 1],
        ...                   sh_bands=[1], samples=[8], gt_spp=2, resolution=[6, 6], modes=["direct"], progress=False)
        >>> _ = st.run()
        >>> df = st.dataframe()
        >>> len(df), sorted(df["poly_order"])
        (2, [0, 1])
        """
        try:
            import pandas as pd
        except ModuleNotFoundError:
            raise EnvironmentProblem("Study.dataframe() needs pandas: pip install 'furprt[pandas]'") from None
        return pd.DataFrame(self.rows())

    def describe(self) -> dict:
        """What this study is (scenes, axes, settings, row format; the scene objects' sources): the
        body of ``study.json`` besides its settings, sweep and history.

        Returns
        -------
        dict
            JSON-able.
        """
        return {"scenes": self.scenes, "axes": self.axes, "gt_spp": self.gt_spp, "resolution": self.resolution,
                "groups": self.groups, "modes": list(self.modes), "overrides": self.overrides,
                "whole_frame": self.whole_frame, "view_seed": self.view_seed, "metrics": self.metrics,
                "seed_replicates": self.seed_replicates, "format": STUDY_FORMAT, **({"scene_sources": self._scene_sources()} if self._given else {})}

    def settings(self) -> dict:
        """The settings that give this study's rows their meaning (:data:`ROW_SETTINGS`).

        Returns
        -------
        dict with ``format``, ``modes``, ``groups``, ``view_seed``, ``metrics``, ``whole_frame``,
        ``seed_replicates``, ``overrides``, and per scene (a dict by scene name) the ground truth's ``gt_spp``, the
        ``resolution`` ("WxH") and the ``scene_hash`` of the scene with the study's overrides.

        Examples
        --------
        >>> import furprt
        >>> st = furprt.Study(["sphere"], out=__import__("tempfile").mkdtemp(), gt_spp=4, resolution=[8, 8],
        ...                   progress=False)
        >>> s = st.settings()
        >>> s["gt_spp"], s["resolution"], s["modes"]
        ({'sphere': 4}, {'sphere': '8x8'}, ['direct', 'full'])
        """
        bases = {n: self.base_scene(n) for n in self.scenes}
        return _jsonable({"format": STUDY_FORMAT,
                          "gt_spp": {n: int(self.gt_spp or b.groundtruth.spp) for n, b in bases.items()},
                          "resolution": {n: "{}x{}".format(*b.camera.resolution) for n, b in bases.items()},
                          "modes": list(self.modes), "groups": self.groups, "view_seed": self.view_seed,
                          "metrics": self.metrics, "whole_frame": bool(self.whole_frame),
                          "seed_replicates": self.seed_replicates,
                          "overrides": {n: self._effective_overrides(n) for n in self.scenes},
                          "scene_hash": {n: b.hash() for n, b in bases.items()}})

    def _effective_overrides(self, name) -> dict:
        """The overrides that make scene ``name`` of this study from its source: the study's own, on top of
        (for a scene given as an object) the object's differences from its source as loaded now. A scene
        given by name with ``overrides`` and the same scene given as an object are then the same study.
        ``camera.resolution`` is left out (the ``resolution`` setting compares it)."""
        ov = {}
        if name in self._given:
            ov.update(self._scene_sources()[name]["overrides"] or {})
        ov.update(self.overrides)
        ov.pop("camera.resolution", None)
        return dict(sorted(ov.items()))

    def _folder(self):
        """What the folder holds: (study.json or None, its row settings, its sweep's configuration keys,
        its sweep's values per axis); a folder of an older furprt (study.json without ``settings``) is
        read from its study.json and its rows."""
        p = self.out / layout.STUDY_JSON
        doc = None
        if p.is_file():
            try:
                doc = json.loads(p.read_text())
            except (OSError, ValueError) as e:
                raise InputError(f"{p}: not a readable study description ({e})",
                                 hint="rerun with --new (Study(new=True)) to move the folder aside and start afresh") from None
        rows = _read_rows(self.out / layout.RESULTS)
        if doc is None and not rows:
            return None, {}, set(), {}
        doc = doc or {}
        if "settings" in doc:
            return doc, doc["settings"], set(doc.get("configurations", [])), doc.get("sweep", {})
        old = {k: doc[k] for k in ("modes", "groups", "view_seed", "metrics", "whole_frame", "overrides",
                                   "seed_replicates") if k in doc}
        if "format" in doc:
            old["format"] = doc["format"]
        for k, col in (("gt_spp", "gt_spp"), ("resolution", "resolution")):
            per = {}
            for r in rows:
                if col in r and "scene" in r:
                    per.setdefault(r["scene"], set()).add(r[col])
            old[k] = {n: (v.pop() if len(v) == 1 else "mixed: " + ", ".join(sorted(map(str, v))))
                      for n, v in per.items()}
        cfgs = [c for c in (_config_of(r) for r in rows) if c is not None]
        return doc, _jsonable(old), {c.key() for c in cfgs}, _sweep_of(cfgs)

    def _check_folder(self):
        """Refuse a rerun that would mix studies in the folder; returns :meth:`_folder`'s answer and
        the configurations of this sweep the folder's lacks."""
        doc, old, keys, sweep = self._folder()
        if doc is None:
            return doc, old, keys, sweep, []
        old = dict(old)
        old.setdefault("seed_replicates", 1)          # a folder measured before replicates: one seed
        new = self.settings()
        diffs = []
        for k in ROW_SETTINGS:
            if k not in old:
                continue
            if k in _PER_SCENE:
                a = old[k] if isinstance(old[k], dict) else {}
                # a folder of an older furprt holds one study-wide dict {"section.key": value}; per-scene
                # overrides are dicts by scene name (a TOML path's name has dots too: tell them by the values)
                if k == "overrides" and a and not all(isinstance(v, dict) for v in a.values()):
                    a = {n: {x: v for x, v in a.items() if x != "camera.resolution"} for n in self.scenes}
                diffs += [(f"{k} ({n})", a[n], new[k][n]) for n in self.scenes if n in a and a[n] != new[k][n]]
            elif old[k] != new[k]:
                diffs.append((k, old[k], new[k]))
        if any(d[0].startswith(("overrides", "resolution")) for d in diffs):
            diffs = [d for d in diffs if not d[0].startswith("scene_hash")]   # explained by those
        if diffs:
            raise ParameterError(
                f"{self.out}: the folder holds a study whose rows were measured with other settings: "
                + "; ".join(f"{k}: {_show(a)} in the folder, {_show(b)} now" for k, a, b in diffs)
                + " (a study folder holds one study: its rows would not be comparable)",
                hint=f"rerun with --new (Study(new=True)) to move {self.out} aside and start afresh, or write to "
                     f"another folder (-o); --extend (extend=True) adds sweep values only to a study of equal settings")
        cfgs = self.configs()
        grown = [c for c in cfgs if c.key() not in keys]
        if grown and not self.extend:
            added = {k: sorted({getattr(c, k) for c in grown} - set(map(_hashable, sweep.get(k, []))), key=str)
                     for k in _SWEEP_FIELDS}
            what = "; ".join(f"{k} {', '.join(map(str, v))}" for k, v in added.items() if v)
            raise ParameterError(
                f"{self.out}: {len(grown)} of the {len(cfgs)} configurations asked for {'is' if len(grown) == 1 else 'are'} "
                f"not in the folder's study "
                f"({len(keys)} configurations)" + (f": new values {what}" if what else ": new combinations of its values"),
                hint="rerun with --extend (Study(extend=True)) to add them to the study, or --new (Study(new=True)) "
                     "to move the folder aside and start afresh; a sweep within the folder's resumes as it is")
        return doc, old, keys, sweep, grown

    def _start_doc(self, doc, keys, sweep, cfgs, todo, how, replaced) -> tuple[dict, dict]:
        """Write study.json with this run's entry in its history (updated as rows are measured); (doc, entry)."""
        all_keys = sorted(set(keys) | {c.key() for c in cfgs})
        mine = _sweep_of(cfgs)
        union = {k: sorted({_hashable(v) for v in list(sweep.get(k, [])) + list(mine.get(k, []))}, key=str)
                 for k in _SWEEP_FIELDS}
        history = list((doc or {}).get("history", []))     # an entry with "finished": null was interrupted
        entry = {"started": utc_stamp(), "finished": None, "how": how, "argv": list(sys.argv),
                 "replaced": str(replaced) if replaced else None, "run": _jsonable(self.describe()),
                 "configurations": len(cfgs), "to_measure": len(todo), "measured": 0, "ok": 0, "invalid": 0,
                 "commit": git_commit(), "versions": versions(), "machine": machine()["cpu"]}
        history.append(entry)
        self.last_run = entry                  # this run's entry of the history (updated as rows are measured)
        doc = dict(self.describe(), axes=_jsonable(union), sweep=_jsonable(union), settings=self.settings(),
                   configurations=all_keys, n_configs=len(all_keys), versions=versions(), machine=machine(),
                   commit=git_commit(), history=history)
        atomic_write_json(self.out / layout.STUDY_JSON, doc)
        return doc, entry

    def _scene_state(self, cfg) -> SceneState:
        """The scene state of ``cfg``, its ground-truth images saved in the folder (once)."""
        st = self.state(cfg)
        for m, img in st.gt_images.items():
            p = layout.gt_image(self.out, st.gt_hash, m)
            if layout.load_image(p) is None:
                layout.save_image(p, img)
        return st

    def measure_row(self, st, cfg, max_bands) -> tuple[dict, object]:
        """Measure one configuration of this study (in-process, or in a cluster's task).

        Parameters
        ----------
        st : the :class:`~furprt.reports.evaluate.SceneState` of ``cfg``'s scene and alpha.
        cfg : the configuration.
        max_bands : the sweep's largest SH bands for the scene.

        Returns
        -------
        (dict, Image or None): the row with its provenance (:meth:`row_fields`) and its image; an
        impossible configuration gives an ``invalid: ...`` row and None.
        """
        t0 = time.perf_counter()
        key = cfg.key(*self.context(cfg))
        img = None
        try:
            row, img = evaluate(st, cfg, max_bands, self.modes, whole_frame=self.whole_frame,
                                metric_names=self.metrics, seed_replicates=self.seed_replicates)
            row["status"] = "ok"
        except FurprtError as e:
            row = dict(cfg.as_dict(), status=f"invalid: {e}")
        row.update(self.row_fields(st, key, t0))
        return row, img

    def _move_aside(self) -> Path | None:
        """Rename the folder (if it holds a study) to ``OUT.replaced-STAMP`` beside it; returns the new path."""
        if not ((self.out / layout.STUDY_JSON).exists() or (self.out / layout.RESULTS).exists()):
            return None
        return move_aside(self.out)

    def run(self, callback=None) -> list[dict]:
        """Measure every configuration of the sweep not yet in the folder (resumable).

        Parameters
        ----------
        callback : callable, optional
            ``callback(row)`` after each row is written (e.g. a progress display).

        Returns
        -------
        list of dict: the rows of this study's configurations (measured now or before), in the
        order they were written; :meth:`rows` gives every row of the folder.

        Raises
        ------
        ParameterError
            The folder holds a study of other row settings, or (without ``extend``) a smaller
            sweep (see the class docstring).
        InputError
            Another live furprt run holds the folder (:func:`furprt.reports.cluster.study_lock`).
        """
        from .cluster import study_lock
        with study_lock(self.out):
            return self._run(callback)

    def row_fields(self, st: SceneState, key: str, t0: float) -> dict:
        """The provenance fields of a row measured on scene state ``st`` from ``time.perf_counter() = t0``.

        Parameters
        ----------
        st : the row's :class:`SceneState`.
        key : the row's key (``cfg.key(*self.context(cfg))``).
        t0 : when its measurement started (``wall_s`` is the time since).

        Returns
        -------
        dict: key, row format, scene and ground-truth hashes, spp, seed, integrator, resolution,
        wall time, folder, versions, machine, commit and time stamp.
        """
        gt0 = st.gt[self.modes[0]]
        return dict(key=key, row_format=ROW_FORMAT, scene_name=st.scene.name, scene_hash=st.scene_hash,
                    gt_hash=st.gt_hash, gt_spp=gt0.spp, gt_seed=st.scene.groundtruth.seed,
                    gt_integrator=gt0.meta.get("integrator", "volpath"),
                    resolution=f"{st.scene.camera.resolution[0]}x{st.scene.camera.resolution[1]}",
                    wall_s=time.perf_counter() - t0, study_folder=str(self.out.resolve()),
                    versions=json.dumps(versions(), sort_keys=True), machine=machine()["cpu"], commit=git_commit(),
                    timed_at=utc_stamp())

    def _record_to(self, table, doc, entry, callback, bar):
        """The one writer of the folder (in-process, or a cluster's client): ``record(row, img)``."""
        def record(row, img):
            if img is not None:
                layout.save_image(layout.config_image(self.out, row["key"]), img)
            table.append(row)
            entry["measured"] += 1
            st = row["status"]
            entry["ok" if st == "ok" else "failed" if st.startswith("failed") else "invalid"] += 1
            atomic_write_json(self.out / layout.STUDY_JSON, doc)    # an interrupted run's entry counts its rows
            if callback:
                callback(row)
            if bar:
                bar.update(1)
        return record

    def _run(self, callback=None) -> list[dict]:
        """:meth:`run`, in the folder's lock."""
        replaced = None
        if self.new:
            replaced = self._move_aside()
            self.new = False                   # the next run() of this object resumes its own rows
            doc, keys, sweep = None, set(), {}
        else:
            doc, _, keys, sweep, _ = self._check_folder()
        how = "new" if replaced else ("first" if doc is None else "extend" if self.extend else "resume")
        table = ResultsTable(self.out)
        done = table.done_keys()
        cfgs = self.configs()
        todo = [c for c in cfgs if c.key(*self.context(c)) not in done]
        doc, entry = self._start_doc(doc, keys, sweep, cfgs, todo, how, replaced)
        bar = tqdm(total=len(cfgs), initial=len(cfgs) - len(todo), desc="study", unit="cfg") if self.progress else None
        max_bands = {}
        for c in cfgs:
            max_bands[c.scene] = max(max_bands.get(c.scene, 0), c.sh_bands)
        states = {}
        record = self._record_to(table, doc, entry, callback, bar)
        if self.client is not None:
            from .cluster import run_configs
            entry["failed"] = 0
            entry["cluster"] = run_configs(self, todo, max_bands, record, bar=bar)
            todo = []
        for cfg in sorted(todo, key=lambda c: (c.scene, c.alpha, c.pixel_samples, c.tau, c.samples, c.subset,
                                               c.transfer_at, c.poly_order)):
            sk = (cfg.scene, cfg.alpha)
            if sk not in states:
                states.clear()
                states[sk] = self._scene_state(cfg)
            record(*self.measure_row(states[sk], cfg, max_bands[cfg.scene]))
        if bar:
            bar.close()
        table.export()
        entry["finished"] = utc_stamp()
        atomic_write_json(self.out / layout.STUDY_JSON, doc)
        wanted = {c.key(*self.context(c)) for c in cfgs}
        return [r for r in table.rows() if r.get("key") in wanted]


def _scene_names(scenes) -> tuple[dict, list]:
    """The scene objects given (by name) and every scene's name, in order; two different scenes of one
    name are refused."""
    if isinstance(scenes, (str, Path, Scene)):
        scenes = [scenes]
    given, names = {}, []
    for sc in scenes:
        if isinstance(sc, Scene):
            name = sc.source_name
            old = given.get(name)
            if (old is not None and old.hash() != sc.hash()) or (old is None and name in names):
                raise ParameterError(f"two different scenes named {name!r} in one study",
                                     hint="sweep alpha with the study's alphas, or give each variant its own "
                                          "scene.name in its own TOML file")
            given[name] = sc
        elif isinstance(sc, (str, Path)):
            name = str(sc)
            if name in given:
                raise ParameterError(f"scene {name!r} given both by name and as a scene object")
        else:
            raise ParameterError(f"scene {sc!r}: expected a scene name, a TOML path or a Scene "
                                 f"(furprt.load_scene), got {type(sc).__name__}")
        if name not in names:
            names.append(name)
    if not names:
        raise ParameterError("a study needs at least one scene")
    return given, names


def _axes(**given) -> dict:
    """The sweep axes from their lists or text ("1,4,7;all", "0-6", "2,4"); None = the scene's value."""
    parse = {"subset": parse_subsets, "poly_order": parse_range, "sh_bands": parse_range, "samples": parse_range,
             "alpha": lambda v: parse_range(v, float), "tau": _words, "transfer_at": _words, "window": _words,
             "pixel_samples": parse_range, "compress": _words, "bounces": parse_range}
    return {k: None if given[k] is None else parse[k](given[k]) for k in parse}


def _seed_replicates(seed_replicates) -> int:
    """The transfer seeds per configuration (default :data:`DEFAULT_SEED_REPLICATES`), checked."""
    n = DEFAULT_SEED_REPLICATES if seed_replicates is None else seed_replicates
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ParameterError(f"seed_replicates = {seed_replicates!r}: expected a whole number of transfer seeds "
                             f">= 1 (1 = the transfer's sampling not estimated)")
    return int(n)


def move_aside(folder) -> Path | None:
    """Rename ``folder`` (when it exists and is not empty) to ``FOLDER.replaced-YYYYmmddTHHMMSSZ``
    beside it, in one rename: an interruption leaves it either here or there, whole.

    Parameters
    ----------
    folder : path of the folder to move aside.

    Returns
    -------
    pathlib.Path of the moved folder, or None when there was nothing to move.

    Examples
    --------
    >>> import pathlib, tempfile
    >>> d = pathlib.Path(tempfile.mkdtemp()) / "s"; d.mkdir(); _ = (d / "study.json").write_text("{}")
    >>> moved = move_aside(d)
    >>> d.exists(), moved.name.startswith("s.replaced-"), (moved / "study.json").is_file()
    (False, True, True)
    """
    folder = Path(folder)
    if not folder.is_dir() or not any(folder.iterdir()):
        return None
    stamp = utc_stamp().replace("-", "").replace(":", "")
    dst = folder.with_name(f"{folder.name}.replaced-{stamp}")
    i = 1
    while dst.exists():
        i += 1
        dst = folder.with_name(f"{folder.name}.replaced-{stamp}-{i}")
    try:
        os.rename(folder, dst)
    except OSError as e:
        raise InputError(f"{folder}: could not move it aside to {dst} ({e})") from None
    return dst


#: The fields of a configuration that a sweep varies (the scene included).
_SWEEP_FIELDS = tuple(f.name for f in dataclasses.fields(Config))


def _jsonable(x):
    """``x`` as it reads back from JSON (tuples as lists), for comparisons with a stored study.json."""
    return json.loads(json.dumps(x, sort_keys=True, default=str))


def _hashable(v):
    return tuple(v) if isinstance(v, list) else v


def _show(v) -> str:
    return json.dumps(v, sort_keys=True, default=str) if isinstance(v, (dict, list)) or v is None else str(v)


def _read_rows(path: Path) -> list[dict]:
    """The rows of a results.jsonl, read without repairing it (a torn or bad line is skipped)."""
    if not path.is_file():
        return []
    out = []
    for ln in path.read_text().splitlines():
        try:
            out.append(json.loads(ln))
        except ValueError:
            continue
    return out


def _config_of(row):
    try:
        return Config.from_row(row)
    except (FurprtError, TypeError):
        return None


def _sweep_of(cfgs) -> dict:
    """The values each configuration field takes over ``cfgs``."""
    return {k: sorted({getattr(c, k) for c in cfgs}, key=str) for k in _SWEEP_FIELDS}


def invalid_reasons(rows) -> dict:
    """How many rows failed for each reason: ``{reason: count}``, most frequent first.

    Parameters
    ----------
    rows : result rows (:meth:`Study.run`); those with status ``ok`` are not counted.

    Returns
    -------
    dict mapping each non-ok status (without its ``invalid: `` prefix) to its number of rows.

    Examples
    --------
    >>> invalid_reasons([{"status": "ok"}, {"status": "invalid: too few layers"}, {"status": "invalid: too few layers"}])
    {'too few layers': 2}
    """
    n = {}
    for r in rows:
        st = str(r.get("status", "?"))
        if st != "ok":
            k = st.split(": ", 1)[1] if st.startswith("invalid: ") else st
            n[k] = n.get(k, 0) + 1
    return dict(sorted(n.items(), key=lambda kv: -kv[1]))


def _words(v) -> list[str]:
    if isinstance(v, str):
        return [w.strip() for w in v.split(",") if w.strip()]
    return list(v)
