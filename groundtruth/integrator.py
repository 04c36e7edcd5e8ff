"""``momentrgb``: wraps an integrator and records each sample's RGB, squared RGB and squared
luminance as AOVs, followed by the nested integrator's own AOVs (e.g. ``furprt``'s coverage).

With a box reconstruction filter every sample lands in exactly one pixel, so the film holds
the per-pixel mean m1 and second moment m2, and the variance of the pixel mean is
(m2 - m1^2) / (spp - 1) (ddof = 1); the luminance's own second moment gives the variance of the pixel's
luminance with the channels' covariance included (Y = ``furprt.imaging.LUMINANCE`` . RGB).
(Mitsuba's own ``moment`` integrator records XYZ, not RGB.)
"""
from __future__ import annotations

from furprt.imaging import LUMINANCE
from furprt.jit import mi

__all__ = ["MomentRGB", "MOMENT_AOVS"]

#: The moment AOVs, in order (the nested integrator's AOVs follow them).
MOMENT_AOVS = ["m1.R", "m1.G", "m1.B", "m2.R", "m2.G", "m2.B", "m2.Y"]


class MomentRGB(mi.SamplingIntegrator):
    """The ``momentrgb`` integrator: the nested integrator's radiance, with the moment AOVs
    :data:`MOMENT_AOVS` (RGB, squared RGB, squared luminance) before the nested AOVs.

    Parameters
    ----------
    props : mitsuba.Properties
        ``nested``: the integrator whose samples are recorded.

    Examples
    --------
    >>> i = mi.load_dict({"type": "momentrgb", "nested": {"type": "path"}})
    >>> i.aov_names()[:4]
    ['m1.R', 'm1.G', 'm1.B', 'm2.R']
    """

    def __init__(self, props):
        super().__init__(props)
        self.nested = props["nested"]

    def sample(self, scene, sampler, ray, medium=None, active=True):
        """Mitsuba's ``SamplingIntegrator.sample``: the nested sample, its moments as AOVs.

        Parameters
        ----------
        scene, sampler, ray, medium, active
            Passed to the nested integrator's ``sample``.

        Returns
        -------
        (mitsuba.Color3f, mitsuba.Bool, list of mitsuba.Float)
            The nested radiance and validity; the AOVs R, G, B, R^2, G^2, B^2, Y^2 (Y the luminance),
            then the nested integrator's.
        """
        L, valid, aovs = self.nested.sample(scene, sampler, ray, medium, active)
        Y = L.x * LUMINANCE[0] + L.y * LUMINANCE[1] + L.z * LUMINANCE[2]
        return L, valid, [L.x, L.y, L.z, L.x * L.x, L.y * L.y, L.z * L.z, Y * Y] + list(aovs)

    def aov_names(self):
        """:data:`MOMENT_AOVS`, then the nested integrator's AOV names.

        Returns
        -------
        list of str
        """
        return MOMENT_AOVS + list(self.nested.aov_names())

    def to_string(self):
        """``MomentRGB[nested]``.

        Returns
        -------
        str
        """
        return f"MomentRGB[{self.nested}]"


mi.register_integrator("momentrgb", lambda props: MomentRGB(props))
