"""The fur shell material: null (pass) with the crossing transmittance, else diffuse.

A ray crossing a fur triangle passes with probability T = exp(-alpha rho d / |cos theta|)
('physical'; theta from the triangle's geometric normal) or exp(-alpha rho d) ('mask'), with
rho the shared hair pattern at the crossing's skin point and height (``furprt.model.hair``;
the crossing optics is ``furprt.model.optics``, the same functions the method uses).
Otherwise it scatters diffusely with the layer's albedo, lit from the hemisphere of the base
surface normal (the shading normal), seen alike from either side: the hair texel model of the
paper, whose transfer integrates max(w.n, 0). f = (1 - T) a / pi [wo . n > 0].
"""
from __future__ import annotations

import numpy as np

from furprt.jit import dr, mi
from furprt.model.hair import density_dr
from furprt.model.optics import crossing_transmittance, layer_index

__all__ = ["FurBSDF"]


class FurBSDF(mi.BSDF):
    """The shell material of ``geometry`` with attenuation ``alpha`` (the scene's ``fur.alpha``:
    the geometry carries none) and per-layer ``albedo`` ((K, 3) table).

    Two components: 0 null (pass with the crossing transmittance T), 1 diffuse reflection
    f = (1 - T) a / pi about the base normal, seen alike from either side (module text).

    Parameters
    ----------
    props : mitsuba.Properties
        Mitsuba's plugin properties (none are read).
    geometry : furprt.model.geometry.FurGeometry
        The fur whose ``vertex_skin`` / ``vertex_fur`` attributes the material reads (its
        ``mesh`` is set once the fur mesh is built).
    albedo : array_like, shape (K, 3)
        Linear RGB albedo of each layer (:func:`furprt.model.optics.albedo_table`).
    alpha : float
        The attenuation coefficient: the validated scene's ``fur.alpha`` (no default: neither
        the material nor the geometry carries one).

    Examples
    --------
    >>> from furprt.model.geometry import build_geometry
    >>> from furprt.model.spec import load_scene
    >>> g = build_geometry(load_scene("sphere", {"fur.layers": 4, "mesh.resolution": 6}))
    >>> print(FurBSDF(mi.Properties(), geometry=g, albedo=[[0.5] * 3] * 4, alpha=25.0))
    FurBSDF[alpha=25.0, opacity=physical]
    """

    def __init__(self, props, *, geometry, albedo, alpha: float):
        super().__init__(props)
        self.g = geometry
        self.alpha_value = float(alpha)
        self.albedo = mi.Color3f(np.asarray(albedo, np.float32).T)
        self.K = geometry.K
        # changing numbers as opaque values: the material's kernels compile once for every scene
        self.alpha_dr = dr.opaque(mi.Float, self.alpha_value)
        self.d_dr = dr.opaque(mi.Float, geometry.d)
        self.mesh = None
        null = mi.BSDFFlags.Null | mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide
        diff = mi.BSDFFlags.DiffuseReflection | mi.BSDFFlags.FrontSide | mi.BSDFFlags.BackSide
        self.m_components = [null, diff]
        self.m_flags = null | diff

    # ---------------------------------------------------------------- helpers
    def _T(self, si, active=True):
        g = self.g
        skin = self.mesh.eval_attribute_3("vertex_skin", si, active)
        fur = self.mesh.eval_attribute_3("vertex_fur", si, active)
        rho = density_dr(mi.Point3f(skin), fur.x, g.hair)
        cos_abs = dr.abs(dr.dot(si.to_world(si.wi), si.n))
        return crossing_transmittance(self.alpha_dr, rho, fur.y, cos_abs, g.opacity), fur.x

    def _albedo(self, h):
        return dr.gather(mi.Color3f, self.albedo, layer_index(h, self.d_dr, self.K))

    # ---------------------------------------------------------------- interface
    def sample(self, ctx, si, sample1, sample2, active=True):
        """Mitsuba's ``BSDF.sample``: null with probability T (when both components are enabled),
        else a cosine-weighted diffuse direction; returns (BSDFSample3f, weight = f cos / pdf).

        Parameters
        ----------
        ctx : mitsuba.BSDFContext
            Which components are enabled (0 null, 1 diffuse).
        si : mitsuba.SurfaceInteraction3f
            The fur crossing (its ``vertex_fur`` attribute gives the height).
        sample1 : mitsuba.Float
            Chooses the component.
        sample2 : mitsuba.Point2f
            The diffuse direction's sample.
        active : mitsuba.Bool

        Returns
        -------
        (mitsuba.BSDFSample3f, mitsuba.Color3f)
        """
        T, h = self._T(si, active)
        want_null = ctx.is_enabled(mi.BSDFFlags.Null, 0)
        want_diff = ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 1)
        p_null = dr.select(want_null & want_diff, T, dr.select(want_null, 1.0, 0.0))
        is_null = sample1 < p_null
        bs = dr.zeros(mi.BSDFSample3f)
        wo_d = mi.warp.square_to_cosine_hemisphere(sample2)
        bs.wo = dr.select(is_null, -si.wi, wo_d)
        bs.eta = 1.0
        bs.sampled_component = dr.select(is_null, mi.UInt32(0), mi.UInt32(1))
        bs.sampled_type = dr.select(is_null, mi.UInt32(+mi.BSDFFlags.Null), mi.UInt32(+mi.BSDFFlags.DiffuseReflection))
        pd = mi.warp.square_to_cosine_hemisphere_pdf(wo_d)
        bs.pdf = dr.select(is_null, p_null, (1.0 - p_null) * pd)
        a = self._albedo(h)
        w_null = dr.select(want_diff, 1.0, T)                  # T / p_null
        w_diff = dr.select(want_null, 1.0, 1.0 - T)            # (1-T) a/pi cos / ((1-T) cos/pi)
        weight = dr.select(is_null, mi.Color3f(w_null), a * w_diff)
        ok = active & dr.select(is_null, want_null, want_diff & (wo_d.z > 0))
        bs.pdf = dr.select(ok, bs.pdf, 0.0)
        return bs, dr.select(ok, weight, mi.Color3f(0.0))

    def eval(self, ctx, si, wo, active=True):
        """Mitsuba's ``BSDF.eval``: (1 - T) a / pi max(wo.z, 0) (the diffuse component, cosine included).

        Parameters
        ----------
        ctx : mitsuba.BSDFContext
        si : mitsuba.SurfaceInteraction3f
        wo : mitsuba.Vector3f
            The outgoing direction in the local frame.
        active : mitsuba.Bool

        Returns
        -------
        mitsuba.Color3f
        """
        if not ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 1):
            return mi.Color3f(0.0)
        T, h = self._T(si, active)
        v = (1.0 - T) * dr.maximum(wo.z, 0.0) * dr.inv_pi
        return dr.select(active, self._albedo(h) * v, mi.Color3f(0.0))

    def pdf(self, ctx, si, wo, active=True):
        """Mitsuba's ``BSDF.pdf`` of the diffuse component, (1 - T) cos / pi when null is enabled too.

        Parameters
        ----------
        ctx, si, wo, active : as :meth:`eval` (the pdf is of ``wo``, the diffuse direction sampled).

        Returns
        -------
        mitsuba.Float
        """
        if not ctx.is_enabled(mi.BSDFFlags.DiffuseReflection, 1):
            return mi.Float(0.0)
        T, _ = self._T(si, active)
        p_diff = dr.select(ctx.is_enabled(mi.BSDFFlags.Null, 0), 1.0 - T, 1.0)
        return dr.select(active, p_diff * mi.warp.square_to_cosine_hemisphere_pdf(wo), 0.0)

    def eval_pdf(self, ctx, si, wo, active=True):
        """Mitsuba's ``BSDF.eval_pdf``: (:meth:`eval`, :meth:`pdf`).

        Parameters
        ----------
        ctx, si, wo, active : as :meth:`eval`.

        Returns
        -------
        (mitsuba.Color3f, mitsuba.Float)
        """
        return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

    def eval_null_transmission(self, si, active=True):
        """Mitsuba's ``BSDF.eval_null_transmission``: the crossing transmittance T (grey).

        Parameters
        ----------
        si : mitsuba.SurfaceInteraction3f
            The fur crossing.
        active : mitsuba.Bool

        Returns
        -------
        mitsuba.Color3f
        """
        T, _ = self._T(si, active)
        return dr.select(active, mi.Color3f(T), mi.Color3f(0.0))

    def traverse(self, callback):
        """No differentiable parameters are exposed.

        Parameters
        ----------
        callback : mitsuba.TraversalCallback
            Not called.
        """

    def parameters_changed(self, keys):
        """Nothing to update (no parameters are exposed).

        Parameters
        ----------
        keys : list of str
            Ignored.
        """

    def to_string(self):
        """``FurBSDF[alpha=..., opacity=...]``.

        Returns
        -------
        str
        """
        return f"FurBSDF[alpha={self.alpha_value}, opacity={self.g.opacity}]"
