"""The relighting renderer: stored transfer + lighting + colours -> image from the scene camera.

Primary visibility is computed once per view (``View``): every camera sub-pixel ray is
marched through the fur mesh (shells and fins) to the skin, recording each crossing (which
fur vertices, barycentrics, optical depth before and at the crossing) and the skin hit. The
compositing is front to back with the ground truth's opacity model: a crossing of optical
depth od after an accumulated od_b contributes exp(-alpha od_b) (1 - exp(-alpha od)) times its
radiance; the skin contributes exp(-alpha od_total) times its radiance. A point's radiance is
albedo * (transfer . lighting), the transfer interpolated from its triangle's vertices
('vertices', the method) or computed at the point itself ('points', approximation off).

``View.bake`` folds transfer and weights into per-pixel transfer matrices G_b (P x bands^2),
one per colour basis b (skin; fur root and tip, or one per layer), so that a relit frame is
``sum_b colour_b * (G_b @ lighting)``: new lighting, rotation or colours cost only that
product (``Frame.relight``). Everything is Dr.Jit and differentiable in the lighting
coefficients, the colours and alpha.
"""
from __future__ import annotations

import time
import numpy as np

from ..jit import dr, mi
from ..model.camera import sensor_dict
from ..model.geometry import FurGeometry
from ..model.optics import colour_basis, layer_index_np
from ..model.rng import mix32_dr, seed_key_dr, unit_float_dr
from .march import march
from .transfer import alpha_dr, transfer_points

__all__ = ["View", "Baked"]


class Records:
    """The records of a view (fur crossings, then skin hits), one row each.

    Eager (every bake reads them): ``lane`` (sub-pixel lane), ``rows`` (R, 3) rows of the
    (K * V) transfer table, ``bary`` (R, 3), ``od_before``, ``od_self`` (0 for skin records),
    ``layer`` (albedo layer, -1 = skin), ``gate`` (1, or 0 where the skin is seen from below its
    shading normal) and ``height``. Computed on first use (only per-point transfer reads them):
    ``skin`` (R, 3) skin point, ``normal`` (R, 3) interpolated base normal and ``point`` (R, 3)
    the crossing (or skin hit) point itself.

    Parameters
    ----------
    parts : list of dict
        The record arrays of each part (the EAGER keys, and ``geometry``: a function returning
        (skin, normal, point)).

    Examples
    --------
    >>> r = View(scene, g).records      # doctest: +SKIP
    >>> r.rows.shape == (len(r.lane), 3)  # doctest: +SKIP
    True
    """

    EAGER = ("lane", "rows", "bary", "od_before", "od_self", "layer", "gate", "height")

    def __init__(self, parts):
        for k in self.EAGER:
            setattr(self, k, np.concatenate([p[k] for p in parts]))
        self._lazy = [p["geometry"] for p in parts]
        self._geom = None

    def _geometry(self):
        if self._geom is None:
            outs = [f() for f in self._lazy]
            self._geom = tuple(np.concatenate([o[i] for o in outs]) for i in range(3))
        return self._geom

    skin = property(lambda self: self._geometry()[0])
    normal = property(lambda self: self._geometry()[1])
    point = property(lambda self: self._geometry()[2])


class View:
    """Fixed-view primary visibility of a scene (built once, reused by every relit frame).

    The camera rays go through the one fur marcher (:func:`furprt.method.march.march`) with
    per-crossing records; ``max_crossings`` is an optional cap (none by default; rays stopped by
    it are counted in ``march_stats['truncated']``).

    ``pixel_samples`` sub-pixel rays per pixel (box filter), stratified when a square number
    unless ``stratified=False``: i.i.d. positions, needed when the per-pixel variance of the
    renderer itself is estimated from its samples (``Baked.relight_stats``).

    Parameters
    ----------
    scene : Scene
    g : FurGeometry
    pixel_samples : int, optional
        Default the scene's ``prt.pixel_samples``.
    seed : int
    resolution : (int, int), optional
        (W, H); default the scene camera's.
    max_crossings : int, optional
    stratified : bool

    Examples
    --------
    >>> view = View(scene, build_geometry(scene))                       # doctest: +SKIP
    >>> frame = view.bake(td.layers(), alpha=scene.fur.alpha).relight(light)  # doctest: +SKIP
    """

    def __init__(self, scene, g: FurGeometry, *, pixel_samples: int | None = None, seed: int = 0,
                 resolution=None, max_crossings: int | None = None, stratified: bool = True):
        t0 = time.perf_counter()
        self.scene, self.g = scene, g
        W, H = resolution or scene.camera.resolution
        self.W, self.H = int(W), int(H)
        S = int(pixel_samples or scene.prt.pixel_samples)
        self.S = S
        P = self.W * self.H
        sensor = mi.load_dict(sensor_dict(scene, 1, (self.W, self.H)))
        lane = dr.arange(mi.UInt32, P * S)
        pix = lane // S
        sub = lane - pix * S
        side = int(round(np.sqrt(S)))
        hsh = seed_key_dr(lane, seed)
        r1 = unit_float_dr(hsh)
        r2 = unit_float_dr(mix32_dr(hsh + mi.UInt32(7)))
        self.stratified = stratified and side * side == S
        if self.stratified:            # stratified jitter (lower error; use i.i.d. jitter to measure variance)
            jx = (mi.Float(sub % side) + r1) / side
            jy = (mi.Float(sub // side) + r2) / side
        else:
            jx, jy = r1, r2
        px = mi.Float(pix % self.W) + jx
        py = mi.Float(pix // self.W) + jy
        ray, _ = sensor.sample_ray(0.0, 0.5, mi.Point2f(px / self.W, py / self.H), mi.Point2f(0.5, 0.5))
        o, w = mi.Point3f(ray.o), mi.Vector3f(ray.d)
        # skin hit
        pis = g.skin_scene().ray_intersect_preliminary(mi.Ray3f(o, w), coherent=True)
        skin_hit = pis.is_valid()
        tmax = dr.select(skin_hit, pis.t, dr.inf)
        recs = self._march(o, w, tmax, max_crossings)
        # skin records
        F = mi.UInt32(g.base.F.astype(np.uint32).ravel())
        Vb = mi.Float(g.base.V.astype(np.float32).ravel())
        Nb = mi.Float(g.base.N.astype(np.float32).ravel())
        ids = dr.compress(skin_hit)
        prim = dr.gather(mi.UInt32, pis.prim_index, ids)
        b1 = dr.gather(mi.Float, pis.prim_uv.x, ids); b2 = dr.gather(mi.Float, pis.prim_uv.y, ids)
        vs = [dr.gather(mi.UInt32, F, prim * 3 + c) for c in range(3)]
        b0 = 1.0 - b1 - b2
        sp = b0 * dr.gather(mi.Point3f, Vb, vs[0]) + b1 * dr.gather(mi.Point3f, Vb, vs[1]) + b2 * dr.gather(mi.Point3f, Vb, vs[2])
        sn = dr.normalize(b0 * dr.gather(mi.Vector3f, Nb, vs[0]) + b1 * dr.gather(mi.Vector3f, Nb, vs[1])
                          + b2 * dr.gather(mi.Vector3f, Nb, vs[2]))
        od_tot = dr.gather(mi.Float, self._od_total, ids)
        # the skin is Mitsuba's one-sided 'diffuse': black when the viewer is below the shading normal
        wv = mi.Vector3f(dr.gather(mi.Vector3f, w, ids))
        gate = np.asarray(dr.select(dr.dot(-wv, sn) > 0, 1.0, 0.0), np.float32)
        n_s = dr.width(ids)
        skin_part = {"lane": np.asarray(ids), "rows": np.stack([np.asarray(v) for v in vs], 1).astype(np.int64),
                     "bary": np.stack([np.asarray(b0), np.asarray(b1), np.asarray(b2)], 1), "od_before": np.asarray(od_tot),
                     "od_self": np.zeros(n_s, np.float32), "layer": -np.ones(n_s, np.int64), "gate": gate,
                     "height": np.zeros(n_s, np.float32),
                     "geometry": lambda: (np.asarray(sp).T, np.asarray(sn).T, np.asarray(sp).T)}
        self.records = Records([recs, skin_part])
        self._covered_cache = {}
        self.n_fur_records = len(recs["lane"])
        self.n_skin_records = n_s
        self.build_time_s = time.perf_counter() - t0

    def _march(self, o, w, tmax, max_crossings=None) -> dict:
        """Every fur crossing of the camera rays before the skin (the one fur marcher)."""
        g = self.g
        r = march(g, o, w, tmax, records=True, max_crossings=max_crossings)
        self.march_stats = r.stats
        self._od_total = r.tau
        c = r.records
        V = g.base.n_vertices
        b = c.bary.astype(np.float64)
        height = np.einsum("ri,ri->r", b, np.asarray(g.heights)[c.gv // V])

        def geometry():
            vb = c.gv % V
            skin = np.einsum("ri,rij->rj", b, np.asarray(g.base.V)[vb])
            nrm = np.einsum("ri,rij->rj", b, np.asarray(g.base.N)[vb])
            nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-20)
            on, wn = np.asarray(o).T, np.asarray(w).T
            return skin, nrm, on[c.lane] + wn[c.lane] * c.t[:, None]

        return {"lane": c.lane, "rows": c.gv, "bary": b, "od_before": c.od_before, "od_self": c.od,
                "layer": layer_index_np(height, g.d, g.K), "gate": np.ones(len(c.lane), np.float32),
                "height": height, "geometry": geometry}

    # ------------------------------------------------------------------------------
    def bake(self, layers: np.ndarray | None = None, *, alpha, transfer_at: str = "vertices",
             bands: int | None = None, samples: int | None = None, tau: str | None = None, seed: int = 0,
             layers_dr=None, per_sample: bool = False, record_transfer=None) -> "Baked":
        """Fold transfer and compositing weights into per-pixel matrices.

        Parameters
        ----------
        layers : np.ndarray, optional
            (K, V, n) transfer of every layer (vertex mode), or (K, V, 3, n) an RGB transfer
            (interreflected, :mod:`furprt.method.bounce`: channel c of the frame is relit from
            channel c's transfer).
        alpha : float or mi.Float
            Required: the attenuation coefficient of the compositing weights (and of the
            per-point transfer): a number (made opaque) or an mi.Float (opaque or with
            gradients). The view holds no alpha, so one view serves every alpha of a sweep.
        transfer_at : {'vertices', 'points'}
            Point mode computes the transfer at each record's point (``bands``, ``samples``,
            ``tau``, ``seed``), unless ``record_transfer`` gives it.
        bands, samples, tau, seed : optional
            Point mode's transfer settings.
        layers_dr : list of mi.Float, optional
            n arrays of size K*V instead of ``layers`` (differentiable).
        per_sample : bool
            Keep every sub-pixel sample apart (frames are then (H, W, S, 3)), so that the
            renderer's own Monte Carlo variance can be measured.
        record_transfer : np.ndarray or list of mi.Float, optional
            The transfer per record in ``self.records`` order: (R, n), or n arrays of size R;
            (R, 3, n) for an RGB transfer.

        Returns
        -------
        Baked
            The view's per-pixel transfer matrices (light-independent); ``Baked.relight`` makes a frame.

        Examples
        --------
        >>> frame = view.bake(td.layers(), alpha=25.0).relight(light)  # doctest: +SKIP
        """
        t0 = time.perf_counter()
        alpha = alpha_dr(alpha)
        covered, cpix = self._covered(per_sample)
        wt = self._weights(alpha, per_sample)
        names, beta, colours = colour_basis(self.scene)
        parts = _channels(layers, record_transfer)
        Gs = []
        for lay, rt in (parts or [(layers, record_transfer)]):
            Mflat, n = self._record_transfer(lay, alpha=alpha, transfer_at=transfer_at, bands=bands, samples=samples,
                                             tau=tau, seed=seed, layers_dr=layers_dr, record_transfer=rt)
            Gs.append(self._fold(wt, Mflat, n, mi.UInt32(cpix), len(covered), names=names, beta=beta))
        # an RGB transfer (interreflected, furprt.method.bounce): one matrix per basis and channel
        G = Gs[0] if parts is None else {k: tuple(g[k] for g in Gs) for k in Gs[0]}
        cols = {"skin": np.asarray(self.scene.materials.skin_albedo, np.float64)}
        cols.update({nm: colours[b] for b, nm in enumerate(names)})
        return Baked(self.W, self.H, n, G, cols, time.perf_counter() - t0, S=self.S if per_sample else 1,
                     pixels=mi.UInt32(covered.astype(np.uint32)))

    def _weights(self, alpha, per_sample: bool):
        """Each record's compositing weight: exp(-alpha od_before) (1 - exp(-alpha od_self))
        (1 for the skin's), times its gate (and 1 / S unless ``per_sample``)."""
        r = self.records
        wt = dr.exp(-alpha * mi.Float(r.od_before.astype(np.float32))) * \
            dr.select(mi.Int32(r.layer.astype(np.int32)) < 0, 1.0, 1.0 - dr.exp(-alpha * mi.Float(r.od_self.astype(np.float32))))
        wt = wt * mi.Float(r.gate.astype(np.float32))
        if not per_sample:
            wt = wt * (1.0 / self.S)
        return wt

    def _record_transfer(self, layers, *, alpha, transfer_at, bands, samples, tau, seed, layers_dr, record_transfer):
        """(Mflat, n): the records' transfer, coefficient-major (``Mflat[i * R + rec]``), from the
        source :meth:`bake` was given."""
        g, r = self.g, self.records
        R = len(r.lane)
        Mflat = None
        if record_transfer is not None and isinstance(record_transfer, np.ndarray):
            n = record_transfer.shape[1]
            Mflat = mi.Float(np.ascontiguousarray(record_transfer.T, np.float32).ravel())
        elif record_transfer is not None:
            Mrec = list(record_transfer)
            n = len(Mrec)
        elif transfer_at == "points":
            n = bands * bands
            Mrec = transfer_points(g, mi.Point3f(r.skin.astype(np.float32).T), mi.Float(r.height.astype(np.float32)),
                                   mi.Vector3f(r.normal.astype(np.float32).T), bands=bands, samples=samples, tau=tau,
                                   alpha=alpha, seed=seed, origin=mi.Point3f(r.point.astype(np.float32).T))
        elif layers_dr is None:
            # vertex transfer from a numpy table: one upload, one kernel interpolating every coefficient
            K, V, n = layers.shape
            Lflat = mi.Float(np.ascontiguousarray(layers.reshape(K * V, n), np.float32).ravel())
            j = dr.arange(mi.UInt32, n * R)
            ci = j // R
            rec = j - ci * R
            Mflat = dr.zeros(mi.Float, n * R)
            for t in range(3):
                row = dr.gather(mi.UInt32, mi.UInt32(r.rows[:, t].astype(np.uint32)), rec)
                bt = dr.gather(mi.Float, mi.Float(r.bary[:, t].astype(np.float32)), rec)
                Mflat = dr.fma(bt, dr.gather(mi.Float, Lflat, row * n + ci), Mflat)
        else:
            n = len(layers_dr)
            rows = [mi.UInt32(r.rows[:, t].astype(np.uint32)) for t in range(3)]
            bs = [mi.Float(r.bary[:, t].astype(np.float32)) for t in range(3)]
            Mrec = [sum(bs[t] * dr.gather(mi.Float, L, rows[t]) for t in range(3)) for L in layers_dr]
        if Mflat is None:       # a list of per-coefficient arrays (differentiable path): flatten it
            ar = dr.arange(mi.UInt32, R)
            Mflat = dr.zeros(mi.Float, n * R)
            for i in range(n):
                dr.scatter(Mflat, Mrec[i], ar + i * R)
        return Mflat, n

    def _fold(self, wt, Mflat, n: int, pix, P: int, *, names, beta) -> dict:
        """The per-pixel matrices G[basis] (n mi.Float of the P covered pixels each): the records'
        weighted transfer summed per pixel, one basis per colour (the skin's, each layer colour's)."""
        r = self.records
        R = len(r.lane)
        is_skin = r.layer < 0
        # each basis needs one scatter-reduce per chunk of coefficients (not one per coefficient)
        per = max(1, (1 << 25) // max(R, 1))          # coefficients per scatter (<= 32 M lanes)
        G = {}
        for bname, bw in [("skin", is_skin.astype(np.float32))] + \
                [(nm, np.where(is_skin, 0.0, beta[b][np.maximum(r.layer, 0)]).astype(np.float32)) for b, nm in enumerate(names)]:
            wb = wt * mi.Float(bw)
            G[bname] = []
            for c0 in range(0, n, per):
                m = min(per, n - c0)
                j = dr.arange(mi.UInt32, m * R)
                ci = j // R                              # coefficient (within the chunk) of each lane
                rec = j - ci * R                         # record of each lane
                val = dr.gather(mi.Float, wb, rec) * dr.gather(mi.Float, Mflat, rec + (ci + c0) * R)
                acc = dr.zeros(mi.Float, m * P)
                dr.scatter_reduce(dr.ReduceOp.Add, acc, val, ci * P + dr.gather(mi.UInt32, pix, rec))
                pp = dr.arange(mi.UInt32, P)
                G[bname].extend(dr.gather(mi.Float, acc, pp + k * P) for k in range(m))
        dr.eval(G)
        return G

    def _covered(self, per_sample: bool):
        """(pixels with at least one record, each record's index among them); per sub-pixel
        sample when ``per_sample``. Kept per view."""
        cache = self._covered_cache
        if per_sample not in cache:
            lane = self.records.lane
            pix = lane if per_sample else lane // self.S
            mask = np.zeros(self.W * self.H * (self.S if per_sample else 1), bool)
            mask[pix] = True
            remap = np.cumsum(mask) - 1
            cache[per_sample] = (np.flatnonzero(mask), remap[pix].astype(np.uint32))
        return cache[per_sample]


class Baked:
    """Per-pixel transfer matrices of one view; ``relight`` makes a frame.

    Parameters
    ----------
    W, H, n : int
        Frame size and number of SH coefficients.
    G : dict
        Per colour basis (``skin`` and each layer colour), n mi.Float over the covered pixels.
    colours : dict
        RGB of each basis.
    bake_time_s : float
    S : int
        Sub-pixel samples kept apart (1: averaged).
    pixels : mi.UInt32, optional
        The frame pixels (or samples) G holds; default all.

    Examples
    --------
    >>> img = view.bake(layers, alpha=25.0).relight(light)  # doctest: +SKIP
    """

    def __init__(self, W, H, n, G, colours, bake_time_s, *, S=1, pixels=None):
        self.W, self.H, self.n, self.G, self.colours, self.bake_time_s = W, H, n, G, colours, bake_time_s
        self.S = S
        #: the frame pixels (or sub-pixel samples) the matrices G hold; every other one is 0
        self.pixels = pixels if pixels is not None else dr.arange(mi.UInt32, W * H * S)
        self._light = [dr.opaque(mi.Float, 0.0, 1) for _ in range(3 * n)]
        self._col = {k: [dr.opaque(mi.Float, float(c), 1) for c in v] for k, v in colours.items()}

    def relight_dr(self, light, colours: dict | None = None):
        """The relit frame as a Dr.Jit tensor (one matrix product per colour basis).

        Parameters
        ----------
        light : np.ndarray or list of mi.Float
            (n, 3) SH coefficients of the lighting, or 3*n mi.Float (coefficient-major, RGB).
        colours : dict, optional
            RGB per basis replacing the baked ones (numbers, or 3 mi.Float for gradients).

        Returns
        -------
        mi.TensorXf
            (H, W, 3), or (H, W, S, 3) when baked per sample.

        Examples
        --------
        >>> img = baked.relight_dr(light)  # doctest: +SKIP
        """
        if isinstance(light, np.ndarray):
            for i in range(self.n):
                for c in range(3):
                    self._light[3 * i + c] = dr.opaque(mi.Float, float(light[i, c]), 1)
            light = self._light
        cols = {}
        for k, v in self._col.items():
            cv = (colours or {}).get(k)
            if cv is None:
                cols[k] = v
            elif isinstance(cv, (list, tuple)) and isinstance(cv[0], mi.Float):
                cols[k] = cv
            else:
                cols[k] = [dr.opaque(mi.Float, float(x), 1) for x in cv]
        out = [0.0, 0.0, 0.0]
        for k, Gk in self.G.items():
            for c in range(3):
                Gs = Gk[c] if isinstance(Gk, tuple) else Gk        # an RGB transfer: channel c's matrix
                s = Gs[0] * light[c]
                for i in range(1, self.n):
                    s = dr.fma(Gs[i], light[3 * i + c], s)
                out[c] = out[c] + cols[k][c] * s
        shape = (self.H, self.W, 3) if self.S == 1 else (self.H, self.W, self.S, 3)
        return mi.TensorXf(_interleave(out, self.pixels, self.W * self.H * self.S), shape)

    def relight(self, light: np.ndarray, colours: dict | None = None) -> np.ndarray:
        """The relit frame as numpy.

        Parameters
        ----------
        light : np.ndarray
            (n, 3) SH coefficients of the lighting.
        colours : dict, optional
            As :meth:`relight_dr`.

        Returns
        -------
        np.ndarray
            (H, W, 3), or (H, W, S, 3) when baked per sample.

        Examples
        --------
        >>> img = baked.relight(light)  # doctest: +SKIP
        """
        img = self.relight_dr(np.asarray(light, np.float64), colours)
        return np.asarray(img)

    def relight_stats(self, light: np.ndarray, colours: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(mean, variance of the mean) per pixel, from a per-sample bake.

        Parameters
        ----------
        light : np.ndarray
            (n, 3) SH coefficients, as :meth:`relight_dr`.
        colours : dict, optional
            RGB per colour basis (:meth:`relight_dr`).

        Raises
        ------
        ValueError
            The bake was not per sample.

        Returns
        -------
        mean, var : np.ndarray
            (H, W, 3): the mean over the S samples, and its variance (sample variance / S).

        Examples
        --------
        >>> mean, var = view.bake(layers, alpha=25.0, per_sample=True).relight_stats(light)  # doctest: +SKIP
        """
        if self.S == 1:
            raise ValueError("relight_stats needs a View.bake(..., per_sample=True)")
        x = self.relight(light, colours).astype(np.float64)
        return x.mean(2), x.var(2, ddof=1) / self.S


def _channels(layers, record_transfer):
    """[(layers_c, record_transfer_c)] for c = R, G, B when the transfer given is RGB (a 4-D
    layer table or a 3-D numpy record transfer), else None."""
    if isinstance(layers, np.ndarray) and layers.ndim == 4:
        return [(layers[:, :, c], None) for c in range(3)]
    if isinstance(record_transfer, np.ndarray) and record_transfer.ndim == 3:
        return [(layers, record_transfer[:, c]) for c in range(3)]
    return None


def _interleave(ch, pixels, n_all):
    """RGB of the pixels ``pixels`` into an interleaved frame of n_all pixels (0 elsewhere)."""
    out = dr.zeros(mi.Float, 3 * n_all)
    idx = pixels * 3
    for c in range(3):
        dr.scatter(out, ch[c], idx + c)
    return out
