"""Precompute the per-vertex, per-layer transfer of a scene, compress it, store it.

File format (``.npz``, written atomically, arrays checked by a SHA-256 digest stored inside):

* ``meta``: JSON string: format version, scene name and hash, K, layer heights, subset
  (1-based), poly_order (-1 = uncompressed), sh_bands, samples, alpha, tau, seed, timings,
  condition number, bytes, versions;
* ``transfer``: float32 (len(subset), V, bands^2), when uncompressed (the computed layers);
* ``coeffs``: float32 (poly_order + 1, V, bands^2), Legendre coefficients, when compressed.

``TransferData.layers()`` reconstructs the transfer of all K layers (V, bands^2 each); an
uncompressed file with a layer subset interpolates linearly between computed layers.
"""
from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .compress import PolyFit, fit_layers, parse_subset
from ..errors import InputError, ParameterError
from ..model.geometry import FurGeometry, build_geometry
from ..io import atomic_write_npz, load_npz_checked
from ..provenance import versions

__all__ = ["TransferData", "precompute", "load_transfer", "FORMAT_VERSION"]

FORMAT_VERSION = 1


@dataclass
class TransferData:
    meta: dict
    transfer: np.ndarray | None = None        # (L, V, n) computed layers (uncompressed)
    fit: PolyFit | None = None
    _full: np.ndarray | None = field(default=None, repr=False)

    @property
    def bands(self) -> int:
        return int(self.meta["sh_bands"])

    @property
    def K(self) -> int:
        return int(self.meta["K"])

    def layers(self) -> np.ndarray:
        """Transfer of all K layers: float32 (K, V, bands^2)."""
        if self._full is None:
            if self.fit is not None:
                self._full = self.fit.evaluate()
            else:
                sub = [s - 1 for s in self.meta["subset"]]
                if len(sub) == self.K:
                    self._full = self.transfer.astype(np.float32)
                else:
                    k = np.arange(self.K)
                    T = self.transfer
                    out = np.empty((self.K,) + T.shape[1:], np.float32)
                    for v in range(T.shape[1]):
                        for i in range(T.shape[2]):
                            out[:, v, i] = np.interp(k, sub, T[:, v, i])
                    self._full = out
        return self._full

    @property
    def nbytes(self) -> int:
        return int((self.fit.coeffs if self.fit is not None else self.transfer).nbytes)

    def save(self, path) -> Path:
        meta = dict(self.meta, bytes=self.nbytes)
        arrays = {"meta": np.array(json.dumps(meta, sort_keys=True, default=str))}
        if self.fit is not None:
            arrays["coeffs"] = self.fit.coeffs
        else:
            arrays["transfer"] = self.transfer.astype(np.float32)
        return atomic_write_npz(path, **arrays)


def load_transfer(path) -> TransferData:
    d = load_npz_checked(path, ("meta",), strict=True)
    try:
        meta = json.loads(str(d["meta"]))
    except ValueError:
        raise InputError(f"{path}: 'meta' is not valid JSON") from None
    if meta.get("format") != FORMAT_VERSION:
        raise InputError(f"{path}: transfer format {meta.get('format')!r}, expected {FORMAT_VERSION}")
    if "coeffs" in d:
        sub = [s - 1 for s in meta["subset"]]
        fit = PolyFit(meta["poly_order"], meta["K"], sub, d["coeffs"], meta.get("condition", float("nan")),
                      meta.get("residual_rms", float("nan")))
        return TransferData(meta, None, fit)
    if "transfer" not in d:
        raise InputError(f"{path}: neither 'coeffs' nor 'transfer' present")
    return TransferData(meta, d["transfer"], None)


def precompute(scene, *, subset=None, poly_order: int | None = None, bands: int | None = None,
               samples: int | None = None, tau: str | None = None, seed: int | None = None,
               alpha: float | None = None, geometry: FurGeometry | None = None, progress: bool = False) -> TransferData:
    """Transfer of every base vertex at the subset's layers, then (optionally) the polynomial fit.

    Defaults come from the scene's ``[prt]`` section. ``poly_order = -1`` stores the computed
    layers uncompressed.
    """
    p = scene.prt
    g = geometry or build_geometry(scene)
    subset0 = parse_subset(p.subset if subset is None else subset, g.K)
    order = p.poly_order if poly_order is None else int(poly_order)
    bands = p.sh_bands if bands is None else int(bands)
    samples = p.samples if samples is None else int(samples)
    tau = tau or p.tau
    seed = p.seed if seed is None else int(seed)
    if order >= 0 and len(subset0) < order + 1:
        raise ParameterError(f"poly_order = {order} needs at least {order + 1} layers in the subset, got "
                             f"{len(subset0)} ({[s + 1 for s in subset0]}); lower the order or add layers")
    from ..model.sh import MAX_BANDS
    if not 1 <= bands <= MAX_BANDS:
        raise ParameterError(f"sh_bands = {bands}: expected 1..{MAX_BANDS}")
    if samples < 1:
        raise ParameterError(f"samples = {samples}: expected >= 1")
    if alpha is not None:
        g.alpha = float(alpha)
    from .transfer import transfer_points_np
    V, N = g.base.V, g.base.N
    nV = len(V)
    skin = np.tile(V, (len(subset0), 1))
    nrm = np.tile(N, (len(subset0), 1))
    h = np.repeat(g.heights[subset0], nV)
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=len(h), desc=f"transfer {scene.name}", unit="pt", leave=False)
    t0 = time.perf_counter()
    M = transfer_points_np(g, skin, h, nrm, bands=bands, samples=samples, tau=tau, seed=seed,
                           progress=(bar.update if bar else None))
    t_transfer = time.perf_counter() - t0
    if bar:
        bar.close()
    M = M.reshape(len(subset0), nV, bands * bands)
    meta = {"format": FORMAT_VERSION, "scene": scene.name, "scene_hash": scene.hash(("mesh", "fur")),
            "K": g.K, "heights": g.heights.tolist(), "subset": [s + 1 for s in subset0], "poly_order": order,
            "sh_bands": bands, "samples": samples, "alpha": g.alpha, "tau": tau, "seed": seed,
            "n_vertices": nV, "rays": int(len(h) * samples), "transfer_time_s": round(t_transfer, 4),
            "uncompressed_bytes": int(g.K * nV * bands * bands * 4), "versions": versions()}
    if g.base.note:
        meta["mesh_note"] = g.base.note         # what loading the mesh dropped (zero-area, back-to-back faces)
    if order < 0:
        td = TransferData(meta, M, None)
    else:
        t1 = time.perf_counter()
        fit = fit_layers(M, subset0, g.K, order)
        meta.update(condition=fit.condition, residual_rms=fit.residual_rms,
                    fit_time_s=round(time.perf_counter() - t1, 4))
        td = TransferData(meta, None, fit)
    td.meta["precompute_time_s"] = round(time.perf_counter() - t0, 4)
    td.meta["bytes"] = td.nbytes
    return td
