"""Crossing optics and materials of the fur, defined once for the method and the ground truth.

* A ray crossing a fur triangle (shell or fin) of slab thickness d where the hair density is
  rho passes with probability T = exp(-alpha * od), the crossing's optical depth being
  od = rho d / |cos theta| ('physical': theta from the triangle's geometric normal, the path
  length through a slab) or od = rho d ('mask': the real-time renderer's alpha texture).
* Layers are numbered k = 0..K-1 here (the paper's 1..K); a fur point at height h belongs to
  layer round(h / d), clipped to 0..K-1.
* The albedo of layer k ramps linearly from ``fur_albedo`` (root, k = 0) to
  ``fur_albedo_tip`` (k = K - 1), or is given per layer. The method keeps the ramp as a colour
  basis (root and tip weights per layer) so colours can change after the bake.
"""
from __future__ import annotations

import numpy as np

__all__ = ["EPS_COS", "RAY_EPS", "crossing_optical_depth", "crossing_transmittance", "layer_index", "layer_index_np",
           "colour_basis", "albedo_table"]

#: Smallest |cos theta| of a crossing (a grazing crossing's path length is capped at d / EPS_COS).
EPS_COS = 1e-4
#: A ray continues past a fur crossing (or leaves a scattering point) from the crossing point
#: moved RAY_EPS * shell spacing along the ray's own direction, never along the surface normal,
#: so transparent shells change nothing at any angle (the method and the ground truth alike).
RAY_EPS = 1e-3


def crossing_optical_depth(rho, thickness, cos_abs, opacity: str):
    """Optical depth (without alpha) of one fur crossing; Dr.Jit or numpy arrays.

    Parameters
    ----------
    rho : array
        Hair density at the crossing (:mod:`furprt.model.hair`).
    thickness : array
        Slab thickness d the crossed shell or fin stands for.
    cos_abs : array
        |cos theta| between the ray and the triangle's geometric normal.
    opacity : {'physical', 'mask'}
        'physical': rho d / max(|cos theta|, :data:`EPS_COS`) (the path length through the
        slab); 'mask': rho d (the real-time renderer's alpha texture).

    Returns
    -------
    array
        Same kind as the inputs.

    Examples
    --------
    >>> float(crossing_optical_depth(0.5, 0.01, 0.5, "physical")), crossing_optical_depth(0.5, 0.01, 0.5, "mask")
    (0.01, 0.005)
    """
    if opacity == "mask":
        return rho * thickness
    if isinstance(cos_abs, np.ndarray) or np.isscalar(cos_abs):
        return rho * thickness / np.maximum(cos_abs, EPS_COS)
    from ..jit import dr
    return rho * thickness / dr.maximum(cos_abs, EPS_COS)


def crossing_transmittance(alpha, rho, thickness, cos_abs, opacity: str):
    """Probability that a ray passes one fur crossing: exp(-alpha * optical depth) (Dr.Jit).

    Parameters
    ----------
    alpha : mi.Float or float
        The attenuation coefficient (``fur.alpha``).
    rho, thickness, cos_abs, opacity
        As for :func:`crossing_optical_depth`.

    Returns
    -------
    mi.Float

    Examples
    --------
    >>> from furprt.jit import mi
    >>> T = crossing_transmittance(20.0, mi.Float(0.5), 0.01, mi.Float(1.0), "physical")
    >>> round(float(T[0]), 6)                                  # exp(-20 * 0.005)
    0.904837
    """
    from ..jit import dr
    return dr.exp(-alpha * crossing_optical_depth(rho, thickness, cos_abs, opacity))


def layer_index(h, d: float, K: int):
    """The layer of a fur point: round(h / d) clipped to 0..K-1 (0-based: 0 = skin).

    Parameters
    ----------
    h : mi.Float
        Height above the skin.
    d : float or mi.Float
        Shell spacing.
    K : int
        Layers.

    Returns
    -------
    mi.UInt32

    Examples
    --------
    >>> from furprt.jit import mi
    >>> layer_index(mi.Float([0.0, 0.026, 0.2]), 0.025, 4).numpy().tolist()
    [0, 1, 3]
    """
    from ..jit import dr, mi
    return mi.UInt32(dr.clip(dr.round(h / d), 0, K - 1))


def layer_index_np(h, d: float, K: int) -> np.ndarray:
    """numpy twin of :func:`layer_index`.

    Parameters
    ----------
    h : array_like
    d : float
    K : int

    Returns
    -------
    numpy.ndarray of int64

    Examples
    --------
    >>> layer_index_np([0.0, 0.026, 0.2], 0.025, 4).tolist()
    [0, 1, 3]
    """
    return np.clip(np.rint(np.asarray(h) / d), 0, K - 1).astype(np.int64)


def colour_basis(scene):
    """Colour basis of the fur albedo: (names, per-layer weights (B, K), colours (B, 3)).

    The albedo of layer k is ``sum_b weights[b, k] * colours[b]``: one basis 'fur' for a
    constant albedo, 'fur_root' and 'fur_tip' for the linear ramp, or one per layer.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
        Its ``materials.fur_albedo``, ``materials.fur_albedo_tip`` and ``fur.layers``.

    Returns
    -------
    tuple
        ``(names, weights, colours)``: list of str, (B, K) and (B, 3) float64.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> names, w, c = colour_basis(load_scene("sphere", {"fur.layers": 3, "materials.fur_albedo_tip": [1, 1, 1]}))
    >>> names, w.tolist()
    (['fur_root', 'fur_tip'], [[1.0, 0.5, 0.0], [0.0, 0.5, 1.0]])
    """
    m = scene.materials
    K = scene.fur.layers
    fa = np.asarray(m.fur_albedo, np.float64)
    if fa.ndim == 2:
        return [f"layer{k + 1}" for k in range(K)], np.eye(K), fa
    if m.fur_albedo_tip is None:
        return ["fur"], np.ones((1, K)), fa[None]
    t = np.arange(K) / max(K - 1, 1)
    return ["fur_root", "fur_tip"], np.stack([1 - t, t]), np.stack([fa, np.asarray(m.fur_albedo_tip, np.float64)])


def albedo_table(scene) -> np.ndarray:
    """The albedo of every layer k = 0..K-1 (from :func:`colour_basis`).

    Parameters
    ----------
    scene : furprt.model.spec.Scene

    Returns
    -------
    numpy.ndarray, shape (K, 3)
        Linear RGB.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> s = load_scene("sphere", {"fur.layers": 2, "materials.fur_albedo": [0.5, 0.5, 0.5]})
    >>> s.materials.fur_albedo_tip, albedo_table(s).tolist()     # root to tip, linear in the layer
    ([0.85, 0.7, 0.5], [[0.5, 0.5, 0.5], [0.85, 0.7, 0.5]])
    """
    _, w, c = colour_basis(scene)
    return w.T @ c
