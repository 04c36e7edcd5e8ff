"""Precompute the per-vertex, per-layer transfer of a scene, compress it, store it.

File format (``.npz``, written atomically, arrays checked by a SHA-256 digest stored inside):

* ``meta``: JSON string: format version, scene name and hash, K, layer heights, subset
  (1-based), poly_order (-1 = uncompressed), sh_bands, samples, alpha, tau, seed, timings,
  condition number, bytes, versions, and ``depends``: the scene keys the transfer was made
  from (every ``mesh.*`` and ``fur.*`` value, flattened, alpha included, plus the SHA-256 of
  each data file they name as ``KEY@sha256``), so that a reader can refuse a transfer that
  no longer matches its scene (:func:`stale_keys`). A file written before ``depends`` was
  recorded still loads; :func:`stale_keys` then says it cannot be checked (None);
* ``transfer``: float32 (len(subset), V, bands^2), when uncompressed (the computed layers);
* ``coeffs``: float32 (poly_order + 1, V, bands^2), Legendre coefficients, when compressed.
* ``c_*``: the arrays of a codec of :mod:`furprt.method.codecs` when written with
  ``compress=SPEC`` (``furprt precompute --compress poly:3+f16``); ``meta`` then holds
  ``compress`` (the canonical spec), ``codec_shape`` (L, V, bands^2) and ``codec`` (its figures:
  round-trip error, condition, encode time). ``bytes`` is the codec's byte count.

``TransferData.layers()`` reconstructs the transfer of all K layers (V, bands^2 each); an
uncompressed file with a layer subset interpolates linearly between computed layers.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .compress import PolyFit, check_fit, fit_layers, interpolate_layers, is_polynomial, subset_layers, take_layers
from ..errors import InputError, ParameterError, StaleInputError
from ..model.geometry import FurGeometry, build_geometry
from ..io import atomic_write_npz, load_npz_checked
from ..provenance import versions

__all__ = ["TransferData", "precompute", "fit_transfer", "load_transfer", "read_transfer_file", "in_box", "FORMAT_VERSION", "DEPENDS_SECTIONS", "transfer_depends",
           "stale_keys", "check_current", "SETTINGS_KEYS"]

FORMAT_VERSION = 1

#: The scene sections a transfer depends on (lighting, materials, camera and [prt] do not change it;
#: the transfer's own [prt] settings are recorded as its settings, :data:`SETTINGS_KEYS`).
DEPENDS_SECTIONS = ("mesh", "fur")

#: The transfer's own settings, recorded in its meta (reported by a reader, never compared with a scene's).
SETTINGS_KEYS = ("subset", "poly_order", "sh_bands", "samples", "tau", "seed", "alpha", "compress")


def transfer_depends(scene) -> dict:
    """The scene keys a transfer of ``scene`` depends on, flattened: ``{"fur.alpha": 25.0, ...}``.

    Every value of the :data:`DEPENDS_SECTIONS` sections, as JSON would store it, plus
    ``"SECTION.KEY@sha256"`` for each data file those sections name (the file's content, or
    the registry's digest of a registry key). With ``prt.bounces`` > 0 (an interreflected
    transfer) also ``prt.bounces`` and every ``materials.*`` value (the albedos inside the
    bounced term); a scene without bounces records exactly the keys it did before.

    Parameters
    ----------
    scene : a validated :class:`furprt.model.spec.Scene`.

    Returns
    -------
    dict of flattened key -> value (JSON-able).

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> from furprt.method.precompute import transfer_depends
    >>> d = transfer_depends(load_scene("sphere", {"fur.alpha": 5}))
    >>> d["fur.alpha"], d["mesh.kind"]
    (5.0, 'sphere')
    """
    from ..data import entry, is_key
    from ..io import file_digest
    from ..model.spec import SCHEMA
    out = {}
    for sec in DEPENDS_SECTIONS:
        for k, v in scene.data.get(sec, {}).items():
            out[f"{sec}.{k}"] = v
            f = SCHEMA.get(sec, {}).get(k)
            if f is not None and f.kind == "data" and v:
                out[f"{sec}.{k}@sha256"] = (entry(v).sha256 if is_key(v) else
                                            file_digest(v) if Path(v).is_file() else "missing")
    nb = int(getattr(scene.prt, "bounces", 0) or 0)
    if nb:          # an interreflected transfer: its bounce count and the albedos inside it
        out["prt.bounces"] = nb
        for k, v in scene.data.get("materials", {}).items():
            out[f"materials.{k}"] = v
    return json.loads(json.dumps(out, sort_keys=True, default=str))


def stale_keys(meta: dict, scene) -> dict | None:
    """The keys whose value in a transfer's record differs from ``scene``'s.

    Parameters
    ----------
    meta : the transfer's meta (:attr:`TransferData.meta`).
    scene : the scene it is about to be used with.

    Returns
    -------
    ``{key: [value in the transfer, value in the scene]}`` (empty when the transfer is current;
    a key missing on one side has the value None there), or None when the transfer records no
    ``depends`` (written before furprt recorded them): it cannot be checked.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> from furprt.method.precompute import stale_keys, transfer_depends
    >>> meta = {"depends": transfer_depends(load_scene("sphere"))}
    >>> stale_keys(meta, load_scene("sphere", {"fur.alpha": 5}))
    {'fur.alpha': [25.0, 5.0]}
    >>> stale_keys(meta, load_scene("sphere")), stale_keys({}, load_scene("sphere"))
    ({}, None)
    """
    rec = meta.get("depends")
    if not isinstance(rec, dict):
        return None
    now = transfer_depends(scene)
    # a transfer fitted over a box of alpha and length (furprt.method.paramfit) is current inside it
    return {k: [rec.get(k), now.get(k)] for k in sorted(set(rec) | set(now))
            if rec.get(k) != now.get(k) and not in_box(meta, k, now.get(k))}


def check_current(meta: dict, scene, *, source="transfer", allow_stale: bool = False) -> dict | None:
    """Refuse a transfer made from other scene keys than ``scene``'s (see :func:`stale_keys`).

    Parameters
    ----------
    meta : the transfer's meta.
    scene : the scene it is about to be used with.
    source : the file (named in the message).
    allow_stale : return the differences instead of raising.

    Returns
    -------
    ``{}`` when the transfer is current; with ``allow_stale``, the differing keys
    ``{key: [transfer value, scene value]}``, or None when the file records none (unchecked).

    Raises
    ------
    StaleInputError
        (without ``allow_stale``) naming each differing key and both values, or saying that the
        file records no scene keys.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> from furprt.method.precompute import check_current, transfer_depends
    >>> meta = {"depends": transfer_depends(load_scene("sphere"))}
    >>> check_current(meta, load_scene("sphere", {"fur.alpha": 5}), source="t.npz")
    Traceback (most recent call last):
    ...
    furprt.errors.StaleInputError: t.npz: transfer made for other scene values than scene 'sphere': fur.alpha = 25.0 in the transfer, 5.0 in the scene
    """
    diff = stale_keys(meta, scene)
    hint = (f"compute it again for this scene (`furprt precompute {scene.source_name} ...` with the same --set "
            f"values), or pass --allow-stale to use it anyway")
    if diff is None:
        if allow_stale:
            return None
        raise StaleInputError(f"{source}: the transfer records no scene keys (written before furprt recorded "
                              f"them), so it cannot be checked against scene {scene.name!r}", hint=hint)
    if diff and not allow_stale:
        raise StaleInputError(f"{source}: transfer made for other scene values than scene {scene.name!r}: "
                              + "; ".join(f"{k} = {a!r} in the transfer, {b!r} in the scene"
                                          for k, (a, b) in diff.items()), hint=hint, keys=diff)
    return diff


@dataclass
class TransferData:
    """The transfer of every base vertex at the computed layers, stored raw or as a polynomial fit.

    Attributes
    ----------
    meta : dict
        What produced it (scene and its hash, K, heights, 1-based ``subset``, ``poly_order``,
        ``sh_bands``, samples, alpha, tau, seed, versions, timings, bytes, ``depends``).
    transfer : np.ndarray or None
        (L, V, bands**2) float32 transfer of the subset's L layers (``poly_order`` -1).
    fit : PolyFit or None
        The Legendre fit over the subset's layers (``poly_order`` >= 0).

    Examples
    --------
    >>> td = precompute(load_scene("plane-121"), samples=32)   # doctest: +SKIP
    >>> td.layers().shape == (td.K, td.meta["n_vertices"], td.bands ** 2)  # doctest: +SKIP
    True
    """
    meta: dict
    transfer: np.ndarray | None = None        # (L, V, n) computed layers (uncompressed)
    fit: PolyFit | None = None
    codec: object | None = None               # a furprt.method.codecs.Encoded (``compress=``)
    _full: np.ndarray | None = field(default=None, repr=False)

    @property
    def bands(self) -> int:
        """SH bands of the transfer (bands**2 coefficients)."""
        return int(self.meta["sh_bands"])

    @property
    def K(self) -> int:
        """Number of layers of the geometry."""
        return int(self.meta["K"])

    def layers(self) -> np.ndarray:
        """Transfer of all K layers (the fit evaluated, or the computed layers interpolated linearly).

        Returns
        -------
        np.ndarray
            float32 (K, V, bands^2), computed once.

        Examples
        --------
        >>> td.layers()[0].shape == (td.meta["n_vertices"], td.bands ** 2)  # doctest: +SKIP
        True
        """
        if self._full is None:
            if self.codec is not None:
                self._full = self.codec.decode()
            elif self.fit is not None:
                self._full = self.fit.evaluate()
            else:
                self._full = interpolate_layers(self.transfer, tuple(self.meta["subset"]), self.K)
            if self.rgb:
                self._full = self._full.reshape(self._full.shape[0], self._full.shape[1], 3, -1)
        return self._full

    @property
    def rgb(self) -> bool:
        """True for an interreflected transfer (``bounces`` > 0): one transfer per colour channel."""
        return self.meta.get("colour") == "rgb"

    @property
    def nbytes(self) -> int:
        """Bytes of the stored arrays (the fit's coefficients, or the computed layers)."""
        if self.codec is not None:
            return self.codec.nbytes
        return int((self.fit.coeffs if self.fit is not None else self.transfer).nbytes)

    def save(self, path) -> Path:
        """Write the transfer file (``.npz``, atomically; ``meta`` as JSON).

        Parameters
        ----------
        path : str or Path

        Returns
        -------
        Path
            The file written.

        Examples
        --------
        >>> td.save(tmp_path / "plane.npz")  # doctest: +SKIP
        """
        meta = dict(self.meta, bytes=self.nbytes)
        arrays = {"meta": np.array(json.dumps(meta, sort_keys=True, default=str))}
        if self.codec is not None:
            arrays.update(self.codec.file_arrays())
        elif self.fit is not None:
            arrays["coeffs"] = self.fit.coeffs
        else:
            arrays["transfer"] = self.transfer.astype(np.float32)
        return atomic_write_npz(path, **arrays)


def read_transfer_file(path) -> tuple:
    """The meta and arrays of a transfer file, its integrity and format version checked.

    Parameters
    ----------
    path : str or pathlib.Path
        The ``.npz`` file.

    Returns
    -------
    tuple
        (meta dict, the file's arrays).

    Raises
    ------
    InputError
        A damaged file, invalid metadata or another format version.
    """
    d = load_npz_checked(path, ("meta",), strict=True)
    try:
        meta = json.loads(str(d["meta"]))
    except ValueError:
        raise InputError(f"{path}: 'meta' is not valid JSON") from None
    if meta.get("format") != FORMAT_VERSION:
        raise InputError(f"{path}: transfer format {meta.get('format')!r}, expected {FORMAT_VERSION}")
    return meta, d


def in_box(meta: dict, key: str, value) -> bool | None:
    """Whether ``value`` of scene key ``key`` is inside the fitted range of a box transfer's ``meta``
    (:mod:`furprt.method.paramfit`)
    (None: ``key`` is not a fitted parameter, or ``meta`` has no box).

    Parameters
    ----------
    meta : dict
        A transfer's meta.
    key : str
        A scene key (``fur.alpha``, ``fur.length``).
    value : Any
        The scene's value of ``key``.

    Returns
    -------
    bool or None

    Examples
    --------
    >>> m = {"fit_box": {"ranges": {"fur.alpha": [10.0, 40.0], "fur.length": [0.05, 0.15]}}}
    >>> in_box(m, "fur.alpha", 25.0), in_box(m, "fur.length", 0.2), in_box(m, "fur.layers", 16)
    (True, False, None)
    """
    rng = ((meta.get("fit_box") or {}).get("ranges") or {}).get(key)
    if rng is None or not isinstance(value, (int, float)) or isinstance(value, bool):
        return None
    lo, hi = rng
    return bool(lo <= float(value) <= hi)


def load_transfer(path) -> TransferData:
    """Read a transfer file written by :meth:`TransferData.save`.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    TransferData

    Raises
    ------
    InputError
        A damaged file, invalid metadata, another format version, or no transfer arrays; a file
        fitted over a box (``precompute --fit-box``), which :func:`furprt.method.paramfit.load_any` reads.

    Examples
    --------
    >>> td = load_transfer("plane.npz")  # doctest: +SKIP
    """
    meta, d = read_transfer_file(path)
    if "fit_box" in meta:                      # fitted over (alpha, length): furprt.method.paramfit reads it
        raise InputError(f"{path}: a transfer fitted over a box of fur.alpha and fur.length (precompute --fit-box): "
                         f"read it with furprt.method.paramfit.load_any and evaluate it at a point (or `furprt render "
                         f"--transfer {path} --alpha A --length L`)")
    if "compress" in meta:
        return _load_codec(path, meta, d)
    if "coeffs" in d:
        fit = PolyFit(meta["poly_order"], meta["K"], tuple(int(k) for k in meta["subset"]), d["coeffs"],
                      meta.get("condition", float("nan")),
                      meta.get("residual_rms", float("nan")))
        return TransferData(meta, None, fit)
    if "transfer" not in d:
        raise InputError(f"{path}: neither 'coeffs' nor 'transfer' present")
    return TransferData(meta, d["transfer"], None)


def _check_counts(bands: int, samples: int):
    """ParameterError unless 1 <= bands <= MAX_BANDS and samples >= 1."""
    from ..model.sh import MAX_BANDS
    if not 1 <= bands <= MAX_BANDS:
        raise ParameterError(f"sh_bands = {bands}: expected 1..{MAX_BANDS}")
    if samples < 1:
        raise ParameterError(f"samples = {samples}: expected >= 1")


def _meta(scene, g, layers, settings: dict, t_transfer: float) -> dict:
    """A transfer's metadata: the scene, the geometry's layers, ``settings`` (poly_order,
    sh_bands, samples, alpha, tau, seed), sizes, timing, versions and what it depends on."""
    nV = len(g.base.V)
    bands, samples = settings["sh_bands"], settings["samples"]
    meta = {"format": FORMAT_VERSION, "scene": scene.name, "scene_hash": scene.hash(("mesh", "fur")),
            "K": g.K, "heights": g.heights.tolist(), "subset": list(layers), **settings,
            "n_vertices": nV, "rays": int(len(layers) * nV * samples), "transfer_time_s": round(t_transfer, 4),
            "uncompressed_bytes": int(g.K * nV * bands * bands * 4 * (3 if settings.get("colour") == "rgb" else 1)),
            "versions": versions(),
            "depends": transfer_depends(scene)}
    if g.base.note:
        meta["mesh_note"] = g.base.note         # what loading the mesh dropped (zero-area, back-to-back faces)
    return meta


def _layer_transfer(g, layers, *, bands: int, samples: int, tau: str, alpha: float, seed: int,
                    desc: str | None = None) -> np.ndarray:
    """(len(layers), V, bands**2) transfer of every base vertex at the 1-based ``layers``
    (a progress bar titled ``desc`` unless None or empty)."""
    from .transfer import transfer_points_np
    V, N = g.base.V, g.base.N
    nV = len(V)
    skin = np.tile(V, (len(layers), 1))
    nrm = np.tile(N, (len(layers), 1))
    h = np.repeat(take_layers(g.heights, layers, g.K), nV)
    bar = None
    if desc:
        from tqdm.auto import tqdm
        bar = tqdm(total=len(h), desc=desc, unit="pt", leave=False)
    M = transfer_points_np(g, skin, h, nrm, bands=bands, samples=samples, tau=tau, alpha=alpha, seed=seed,
                           progress=(bar.update if bar else None))
    if bar:
        bar.close()
    return M.reshape(len(layers), nV, bands * bands)


def _load_codec(path, meta, d) -> TransferData:
    """A transfer file written with ``compress=``: its codec's arrays, checked by decoding them."""
    from .codecs import Encoded, from_file_arrays
    from ..errors import FurprtError
    try:
        shape = tuple(int(x) for x in meta["codec_shape"])
        enc = Encoded(str(meta["compress"]), int(meta["K"]), tuple(int(s) for s in meta["subset"]), shape,
                      from_file_arrays(d), dict(meta.get("codec") or {}))
        if len(enc.layers) != shape[0]:
            raise InputError(f"{path}: subset of {len(enc.layers)} layers, codec_shape {list(shape)}")
        td = TransferData(meta, None, None, enc)
        td.layers()
    except FurprtError as e:
        raise InputError(f"{path}: compressed transfer refused: {e}") from None
    except (KeyError, TypeError, ValueError) as e:
        raise InputError(f"{path}: compressed transfer's meta lacks or mangles {e} "
                         "(expected compress, codec_shape, K, subset)") from None
    return td


def precompute(scene, *, subset=None, poly_order: int | None = None, bands: int | None = None,
               samples: int | None = None, tau: str | None = None, seed: int | None = None,
               alpha: float | None = None, geometry: FurGeometry | None = None, progress: bool = False,
               compress: str | None = None, bounces: int | None = None) -> TransferData:
    """Transfer of every base vertex at the subset's layers, then (optionally) the polynomial fit.

    Parameters
    ----------
    scene : Scene
    subset, poly_order, bands, samples, tau, seed : optional
        Default: the scene's ``[prt]`` section. ``poly_order`` :data:`~furprt.method.compress.NO_POLYNOMIAL` (-1)
        stores the computed layers uncompressed.
    alpha : float, optional
        Default the scene's ``fur.alpha``; another value is computed (and recorded) as the
        scene with that ``fur.alpha``.
    geometry : FurGeometry, optional
        Built from the scene's mesh and fur (alpha aside); read, never changed.
    progress : bool
        A progress bar.

    Returns
    -------
    TransferData

    Examples
    --------
    >>> td = precompute(load_scene("plane-121"), subset="1,4,7,10,13,16", poly_order=3)  # doctest: +SKIP
    compress : str, optional
        A spec of :mod:`furprt.method.codecs` (e.g. ``"cpca:32x4"``, ``"poly:3+f16"``): that codec
        is stored instead of the polynomial (``poly_order`` must then be left unset).
    bounces : int, optional
        Bounce passes of the interreflected transfer (:mod:`furprt.method.bounce`); default the
        scene's ``prt.bounces`` (0: the direct transfer, as before). N > 0 stores an RGB
        transfer ((L, V, 3 * bands^2), channel-major; :meth:`TransferData.layers` gives
        (K, V, 3, bands^2)); another value than the scene's is recorded as the scene with it.
    """
    scene, nb = _bounce_scene(scene, bounces, compress)
    if compress is not None:
        poly_order = _codec_order(compress, poly_order)
    if alpha is not None and float(alpha) != float(scene.fur.alpha):
        scene = scene.with_overrides({"fur.alpha": float(alpha)})
    alpha = float(scene.fur.alpha)
    p = scene.prt
    g = geometry or build_geometry(scene)
    layers = subset_layers(p.subset if subset is None else subset, g.K)
    order = p.poly_order if poly_order is None else int(poly_order)
    bands = p.sh_bands if bands is None else int(bands)
    samples = p.samples if samples is None else int(samples)
    tau = tau or p.tau
    seed = p.seed if seed is None else int(seed)
    check_fit(order, len(layers), list(layers))
    _check_counts(bands, samples)
    if compress is not None:
        from .codecs import check_spec
        check_spec(compress, len(layers), g.base.n_vertices, bands * bands)
    t0 = time.perf_counter()
    M = None if nb else _layer_transfer(g, layers, bands=bands, samples=samples, tau=tau,
                                                            alpha=alpha, seed=seed, desc=progress and f"transfer {scene.name}")
    return _finish(scene, g, M, layers, dict(poly_order=order, sh_bands=bands, samples=samples, alpha=alpha, tau=tau,
                                              seed=seed), nb=nb, compress=compress, t0=t0, progress=progress)


def _finish(scene, g, M, layers, settings: dict, *, nb: int, compress, t0: float, progress) -> TransferData:
    """The TransferData of the direct transfer ``M`` (computed from ``t0`` on): its ``nb`` bounce
    passes, its meta, and its fit or codec. ``M`` None (with bounces, either tau): the bounce pass's
    own march gives the direct transfer too (:func:`furprt.method.bounce.interreflect`)."""
    t_direct = time.perf_counter() - t0
    if nb:
        fused = M is None
        M = _bounced(scene, g, M, layers, nb, samples=settings["samples"], tau=settings["tau"],
                     alpha=settings["alpha"], seed=settings["seed"], progress=progress, bands=settings["sh_bands"])
        settings = dict(settings, bounces=nb, colour="rgb")
    meta = _meta(scene, g, layers, settings, time.perf_counter() - t0)
    if nb and not fused:
        meta["direct_time_s"] = round(t_direct, 4)
    elif nb:
        meta["direct_in_bounce_pass"] = True      # the direct transfer came from the bounce pass's rays (and march)
    if compress is not None:
        td = _encoded(meta, M, layers, g.K, compress, settings["seed"])
    else:
        td = fit_transfer(TransferData(meta, M, None), settings["poly_order"])
    td.meta["precompute_time_s"] = round(time.perf_counter() - t0, 4)
    return td


def _bounce_scene(scene, bounces, compress):
    """(scene with ``prt.bounces`` = the bounce count, the count): checked, and refused with a codec."""
    from .bounce import check_bounces
    nb = check_bounces(scene.prt.bounces if bounces is None else bounces)
    if nb != scene.prt.bounces:
        scene = scene.with_overrides({"prt.bounces": nb})
    if nb and compress is not None:
        raise ParameterError(f"bounces = {nb} and compress = {compress!r}: an interreflected (RGB) transfer is stored "
                             f"raw or as the layer polynomial; leave compress unset")
    return scene, nb


def _bounced(scene, g, M0, layers, nb: int, *, samples, tau, alpha, seed, progress, bands) -> np.ndarray:
    """(L, V, 3 * n) RGB transfer after ``nb`` bounce passes (:func:`furprt.method.bounce.interreflect`;
    ``M0`` None: the direct transfer from the bounce pass's own march)."""
    from .bounce import interreflect
    from ..model.optics import albedo_table
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=len(layers) * g.base.n_vertices, desc=f"bounces {scene.name}", unit="pt", leave=False)
    T = interreflect(g, M0, tuple(layers), nb, samples=samples, tau=tau, alpha=alpha, albedo=albedo_table(scene),
                     skin_albedo=np.asarray(scene.materials.skin_albedo, np.float64), seed=seed,
                     progress=(bar.update if bar else None), bands=bands)
    if bar:
        bar.close()
    return T.reshape(T.shape[0], T.shape[1], -1)


def _codec_order(spec: str, poly_order) -> int:
    """The ``poly_order`` a codec ``spec`` implies (``poly:P``: P, others NO_POLYNOMIAL); refuses both given."""
    from .codecs import parse_compress
    cname, cparams, _ = parse_compress(spec)
    if poly_order is not None:
        raise ParameterError(f"poly_order = {poly_order} and compress = {spec!r}: give one of them "
                             f"(poly:{poly_order} is the polynomial as a compression)")
    return cparams[0] if cname == "poly" else -1


def _encoded(meta: dict, M: np.ndarray, layers, K: int, spec: str, seed: int) -> TransferData:
    """The computed layers ``M`` stored by the codec ``spec`` (:mod:`furprt.method.codecs`)."""
    from .codecs import encode
    enc = encode(M, layers, K, spec, seed=seed)
    meta = dict(meta, compress=enc.spec, codec_shape=list(M.shape), condition=enc.info["condition"],
                codec=json.loads(json.dumps(enc.info, default=float)), fit_time_s=round(enc.info["encode_s"], 4))
    td = TransferData(meta, None, None, enc)
    td.meta["bytes"] = td.nbytes
    return td


def fit_transfer(td: TransferData, poly_order: int, *, bands: int | None = None) -> TransferData:
    """The uncompressed transfer ``td`` at its first ``bands`` SH bands, fitted by the layer
    polynomial of ``poly_order`` (:func:`~furprt.method.compress.fit_layers`) or kept as computed
    (:data:`~furprt.method.compress.NO_POLYNOMIAL`): what :func:`precompute` stores, and what a
    study measures (its transfer is computed once at the sweep's largest order and compressed
    for each order and band count).

    Parameters
    ----------
    td : an uncompressed :class:`TransferData` (``poly_order`` -1 at :func:`precompute`).
    poly_order : the polynomial order (checked: order p needs p + 1 layers in the subset).
    bands : SH bands kept (a prefix of the coefficients; default: all of ``td``'s).

    Returns
    -------
    TransferData whose ``meta`` records ``poly_order``, ``sh_bands``, ``bytes`` and, for a
    polynomial, the fit's ``condition``, ``residual_rms`` and ``fit_time_s``.

    Examples
    --------
    >>> import numpy as np
    >>> M = np.ones((2, 3, 4), np.float32)                          # 2 layers, 3 vertices, 2 bands
    >>> td = TransferData({"K": 4, "subset": [1, 4], "sh_bands": 2, "poly_order": -1}, M)
    >>> c = fit_transfer(td, 1, bands=1)
    >>> c.meta["poly_order"], c.meta["sh_bands"], c.meta["bytes"], c.layers().shape
    (1, 1, 24, (4, 3, 1))
    """
    if td.transfer is None:
        raise ParameterError(f"transfer of scene {td.meta.get('scene', '?')!r} is already compressed (poly_order "
                             f"{td.meta.get('poly_order')}); compress the uncompressed one")
    bands = td.bands if bands is None else int(bands)
    M = td.transfer if bands == td.bands else td.transfer[:, :, :bands * bands]
    if td.rgb and bands != td.bands:       # channel-major RGB: each channel's prefix
        L, V, _ = td.transfer.shape
        M = td.transfer.reshape(L, V, 3, -1)[:, :, :, :bands * bands].reshape(L, V, -1)
    meta = dict(td.meta, poly_order=int(poly_order), sh_bands=bands)
    if is_polynomial(poly_order):
        t1 = time.perf_counter()
        fit = fit_layers(M, tuple(meta["subset"]), int(meta["K"]), int(poly_order))
        meta.update(condition=fit.condition, residual_rms=fit.residual_rms,
                    fit_time_s=round(time.perf_counter() - t1, 4))
        out = TransferData(meta, None, fit)
    else:
        out = TransferData(meta, M, None)
    out.meta["bytes"] = out.nbytes
    return out
