"""Lighting, defined once: the Mitsuba emitter (ground truth) and its SH projection (method).

Lat-long maps follow Mitsuba's ``envmap`` exactly (measured, see tests): texel (row i,
column j) of an H x W map holds the radiance towards theta_i = pi i / (H - 1) from +y and
phi_j = 2 pi (j + 0.5) / W, the direction d = (sin theta sin phi, cos theta, -sin theta cos phi),
bilinearly interpolated between texels. The projection integrates each texel over its own
cell (exact per-texel solid angle dphi * (cos theta_lo - cos theta_hi); they sum to 4 pi).
Rotation (degrees, right-handed about +y), then tilt (degrees, right-handed about +x), and scale
apply to both sides: the map's to_world is ``rotate(+x, tilt) rotate(+y, rotation)``
(:func:`lighting_to_world`), a texel's direction d is seen from the world direction to_world d.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import InputError, ParameterError
from ..io import read_radiance_image, write_exr
from .sh import rotation_matrix_x, rotation_matrix_y, sh_eval_np, window

__all__ = ["Lighting", "lighting_to_world", "latlong_directions", "project_latlong", "project_emitter", "load_envmap",
           "bandlimited_latlong", "write_bandlimited_envmap", "quadratic_light", "quadratic_light_sh",
           "write_quadratic_light", "QUADRATIC_LIGHT_FILE"]

#: The file name of :func:`write_quadratic_light`'s map in its default folder (the cache's ``studies``).
QUADRATIC_LIGHT_FILE = "bandlimited-order2.exr"


def load_envmap(path: str, clamp: bool = False) -> np.ndarray:
    """Read and check a lat-long map; clamp negative/non-finite texels to 0 only if asked.

    OpenEXR, Radiance ``.hdr`` (RGBE) and ``.pfm``, told apart by their first bytes
    (:func:`furprt.io.read_radiance_image`). The texels returned are the ones both sides use:
    :meth:`Lighting.sh` projects them and the ground truth's ``envmap`` emitter is built from
    this same array (:meth:`Lighting.emitter_dict`), never from the file again.

    Parameters
    ----------
    path : str
        The map's file.
    clamp : bool
        ``lighting.clamp``: set negative and non-finite texels to 0 instead of refusing them.

    Returns
    -------
    numpy.ndarray, shape (H, W, 3), float32
        Linear RGB, row 0 towards +y.

    Raises
    ------
    InputError
        Missing, damaged, smaller than 2 x 2, or (without ``clamp``) negative or non-finite.

    Examples
    --------
    >>> import os, tempfile
    >>> p = write_bandlimited_envmap(os.path.join(tempfile.mkdtemp(), "l.exr"), [[3.5, 3.5, 3.5]], 4, 8)
    >>> load_envmap(str(p)).shape
    (4, 8, 3)
    """
    rgb = read_radiance_image(path, allow_nonfinite=clamp, allow_negative=clamp)
    if clamp:
        rgb = np.where(np.isfinite(rgb), np.maximum(rgb, 0), 0).astype(np.float32)
    H, W = rgb.shape[:2]
    if H < 2 or W < 2:
        raise InputError(f"{path}: a lat-long map needs at least 2 x 2 texels, got {W} x {H}")
    return rgb


def latlong_directions(H: int, W: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit directions of a lat-long map's texel centres and their cells' solid angles.

    Rows span theta = 0 (+y) to pi (-y) inclusive; columns phi at cell centres (Mitsuba's
    ``envmap`` convention).

    Parameters
    ----------
    H, W : int
        Map size; ``H >= 2``.

    Returns
    -------
    tuple of numpy.ndarray
        Directions (H*W, 3) and solid angles (H*W,), which sum to 4 pi.

    Examples
    --------
    >>> d, w = latlong_directions(16, 32)
    >>> d.shape, round(float(w.sum() / np.pi), 12)
    ((512, 3), 4.0)
    """
    th = np.pi * np.arange(H) / (H - 1)
    ph = 2 * np.pi * (np.arange(W) + 0.5) / W
    dth = np.pi / (H - 1)
    lo, hi = np.clip(th - dth / 2, 0, np.pi), np.clip(th + dth / 2, 0, np.pi)
    w_row = (np.cos(lo) - np.cos(hi)) * (2 * np.pi / W)
    T, P = np.meshgrid(th, ph, indexing="ij")
    d = np.stack([np.sin(T) * np.sin(P), np.cos(T), -np.sin(T) * np.cos(P)], -1).reshape(-1, 3)
    w = np.repeat(w_row, W)
    return d, w


def bandlimited_latlong(coeffs: np.ndarray, height: int, width: int) -> np.ndarray:
    """A lat-long environment map (H, W, 3) float32 holding a band-limited radiance function.

    Texel (i, j) holds ``sum_k coeffs[k] Y_k(d_ij)`` at its direction ``d_ij`` of
    :func:`latlong_directions` (Mitsuba's ``envmap`` convention, +y up), so Mitsuba reads the
    function back exactly at every texel; between texels it interpolates bilinearly, which is
    not band-limited: its error falls as the square of the texel spacing (see Notes).

    Parameters
    ----------
    coeffs : array_like, shape (bands**2, 3)
        Linear RGB radiance coefficients in Dr.Jit's real orthonormal SH basis
        (:mod:`furprt.model.sh`: index l (l + 1) + m, Condon-Shortley phase folded in), the
        same basis :meth:`Lighting.sh` projects onto; radiance in the scene's units (W/(m^2 sr)
        per channel, linear).
    height, width : int
        Map size in texels; ``height >= 2``, ``width >= 2``.

    Returns
    -------
    numpy.ndarray, shape (height, width, 3), float32
        The radiance per texel, row 0 towards +y (theta = 0), row ``height - 1`` towards -y.

    Raises
    ------
    ParameterError
        If the shape is wrong, a coefficient is not finite, or the function is not positive
        at every texel (an environment map must be positive, and Mitsuba's importance
        sampling needs it; bilinear interpolation of positive texels stays positive, so the
        map as rendered is positive everywhere).

    Notes
    -----
    Measured (``tests/test_convergence.py``, an order-2 map of radiance 0.35 .. 1.9): read back
    through Mitsuba's ``envmap`` at 200,000 random directions, the map differs from the function
    by at most 1.8e-3 (32 x 64), 4.5e-4 (64 x 128), 1.1e-4 (128 x 256) or 2.8e-5 (256 x 512) of
    its maximum; :meth:`Lighting.sh` of the map (per-texel cell integration) differs from
    ``coeffs`` by 8.6e-4, 2.1e-4, 5.1e-5 and 1.3e-5 of the constant term, and finds 4.9e-4 ..
    7.3e-6 in band 3, which the function lacks. Both fall as the texel spacing squared; at
    128 x 256 they are far below a ground truth's per-pixel noise of ~1 %.

    Examples
    --------
    >>> import numpy as np
    >>> c = np.zeros((4, 3)); c[0] = 2 * np.sqrt(np.pi)       # radiance 1 everywhere
    >>> m = bandlimited_latlong(c, 8, 16)
    >>> m.shape, bool(np.allclose(m, 1.0, atol=1e-6))
    ((8, 16, 3), True)
    """
    c, bands = _check_bandlimited(coeffs, height, width)
    H, W = int(height), int(width)
    d, _ = latlong_directions(H, W)
    # radiance at every texel direction: Dr.Jit's SH basis (float32), summed in float64
    rgb = (sh_eval_np(d, bands) @ c).reshape(H, W, 3)
    lo = rgb.min()
    if not lo > 0:
        i, j, ch = np.unravel_index(np.argmin(rgb), rgb.shape)
        raise ParameterError(f"bandlimited_latlong: the function is not positive at every texel: {lo:.4g} at texel "
                             f"(row {i}, column {j}, channel {'RGB'[ch]}); raise coeffs[0] (the constant term)")
    return rgb.astype(np.float32)


def _check_bandlimited(coeffs, height, width) -> tuple[np.ndarray, int]:
    """``(coeffs as float64, bands)`` of :func:`bandlimited_latlong`, or its ParameterError."""
    c = np.asarray(coeffs, np.float64)
    bands = int(round(np.sqrt(c.shape[0]))) if c.ndim == 2 else 0
    if c.ndim != 2 or c.shape[1] != 3 or bands * bands != c.shape[0] or bands < 1:
        raise ParameterError(f"bandlimited_latlong: coeffs must have shape (bands**2, 3), got {c.shape}")
    if not np.all(np.isfinite(c)):
        raise ParameterError("bandlimited_latlong: coeffs must be finite")
    if int(height) < 2 or int(width) < 2:
        raise ParameterError(f"bandlimited_latlong: a lat-long map needs at least 2 x 2 texels, got {width} x {height}")
    return c, bands


def quadratic_light(d: np.ndarray) -> np.ndarray:
    """The validations' band-limited light: a positive quadratic radiance of unit directions, brighter
    above (+y) and towards +x, a saddle in x^2 - z^2 and an x y term, warmer towards +x (radiance
    0.35 .. 1.9). Degree-2 polynomials of a unit vector are exactly the SH bands 0..2, so 3 bands
    hold it exactly (:func:`quadratic_light_sh`): under it SH truncation is no approximation.

    Parameters
    ----------
    d : numpy.ndarray, shape (n, 3)
        Unit directions.

    Returns
    -------
    numpy.ndarray, shape (n, 3)
        RGB radiance.

    Examples
    --------
    >>> quadratic_light(np.array([[0.0, 1.0, 0.0]])).round(3).tolist()
    [[1.45, 1.45, 1.55]]
    """
    x, y, z = np.asarray(d, np.float64).T
    base = 1.0 + 0.45 * y + 0.25 * x - 0.15 * z + 0.3 * (x * x - z * z) + 0.2 * x * y
    return np.stack([base + 0.15 * x, base, base - 0.15 * x + 0.1 * y], 1)


def quadratic_light_sh() -> np.ndarray:
    """SH coefficients (9, 3) of :func:`quadratic_light`: least squares on 4000 random unit directions
    (seed 0), exact to rounding since the light lies in the span of 3 bands.

    Returns
    -------
    numpy.ndarray, shape (9, 3)

    Examples
    --------
    >>> c = quadratic_light_sh()
    >>> d = latlong_directions(8, 16)[0]
    >>> bool(np.abs(sh_eval_np(d, 3) @ c - quadratic_light(d)).max() < 1e-5)
    True
    """
    d = np.random.default_rng(0).normal(size=(4000, 3))
    d = d / np.linalg.norm(d, axis=1, keepdims=True)
    c, *_ = np.linalg.lstsq(sh_eval_np(d, 3), quadratic_light(d), rcond=None)
    return c


def write_bandlimited_envmap(path, coeffs: np.ndarray, height: int = 128, width: int = 256):
    """Write :func:`bandlimited_latlong` as a lat-long EXR (atomic) for a scene's ``lighting.path``.

    Parameters
    ----------
    path : str or pathlib.Path
        The EXR file to write.
    coeffs : array_like, shape (bands**2, 3)
        As for :func:`bandlimited_latlong`; they are recorded in the file's metadata.
    height, width : int
        Map size (default 128 x 256: interpolation error about 1e-4, see
        :func:`bandlimited_latlong`).

    Returns
    -------
    pathlib.Path
        The written file; a scene uses it with ``lighting.kind = "envmap"`` and
        ``lighting.path = <path>``.

    Examples
    --------
    >>> import os, tempfile
    >>> write_bandlimited_envmap(os.path.join(tempfile.mkdtemp(), "l.exr"), [[3.5, 3.5, 3.5]], 4, 8).name
    'l.exr'
    """
    rgb = bandlimited_latlong(coeffs, height, width)
    c = np.asarray(coeffs, np.float64)
    return write_exr(path, rgb, {"quantity": "band-limited lat-long radiance (linear RGB)",
                                 "sh_basis": "drjit real orthonormal, index l(l+1)+m", "sh_coeffs": c.tolist()})


def lighting_to_world(rotation_deg: float = 0.0, tilt_deg: float = 0.0) -> np.ndarray:
    """The lighting's orientation, defined once: to_world = R_x(tilt) R_y(rotation).

    A map is first turned about +y by ``lighting.rotation`` and then tilted about +x by
    ``lighting.tilt`` (both right-handed, degrees): Mitsuba's
    ``ScalarTransform4f().rotate([1, 0, 0], tilt).rotate([0, 1, 0], rotation)``, which
    :meth:`Lighting.emitter_dict` gives the ground truth's ``envmap`` as its ``to_world``, and
    the projection :func:`project_latlong` applies to every texel's direction.

    Parameters
    ----------
    rotation_deg : float
        ``lighting.rotation``: about +y, degrees.
    tilt_deg : float
        ``lighting.tilt``: about +x, degrees.

    Returns
    -------
    numpy.ndarray, shape (3, 3)
        Maps a direction of the map's own frame to world space.

    Examples
    --------
    >>> np.round(lighting_to_world(0.0, 90.0) @ [0.0, 1.0, 0.0], 12).tolist()   # the map's zenith tilted to +z
    [0.0, 0.0, 1.0]
    >>> bool(np.array_equal(lighting_to_world(30.0, 0.0), rotation_matrix_y(30.0)))
    True
    """
    R = rotation_matrix_y(rotation_deg)
    return R if tilt_deg == 0 else rotation_matrix_x(tilt_deg) @ R


def project_latlong(rgb: np.ndarray, bands: int, rotation_deg: float = 0.0, scale: float = 1.0,
                    chunk: int = 1 << 16, *, tilt_deg: float = 0.0) -> np.ndarray:
    """SH coefficients of a lat-long map, rotated about +y, tilted about +x and scaled (per-texel
    cell integration).

    Parameters
    ----------
    rgb : numpy.ndarray, shape (H, W, 3)
        Linear RGB texels.
    bands : int
    rotation_deg : float
        Rotation about +y (``lighting.rotation``).
    scale : float
        Radiance scale.
    chunk : int
        Texels projected at once (memory only).
    tilt_deg : float
        Tilt about +x after the rotation (``lighting.tilt``; :func:`lighting_to_world`).

    Returns
    -------
    numpy.ndarray, shape (bands**2, 3)

    Examples
    --------
    >>> c = project_latlong(np.ones((64, 128, 3)), 2)
    >>> round(float(c[0, 0] / (2 * np.sqrt(np.pi))), 3), bool(np.allclose(c[1:], 0, atol=1e-3))
    (1.0, True)
    """
    H, W = rgb.shape[:2]
    d, w = latlong_directions(H, W)
    d = d @ rotation_matrix_y(rotation_deg).T
    if tilt_deg != 0:                        # tilt 0 leaves the untilted projection bit for bit
        d = d @ rotation_matrix_x(tilt_deg).T
    L = rgb.reshape(-1, 3).astype(np.float64) * (w * scale)[:, None]
    out = np.zeros((bands * bands, 3))
    for s in range(0, len(d), chunk):
        out += sh_eval_np(d[s:s + chunk], bands).T @ L[s:s + chunk]
    return out


def project_emitter(emitter, bands: int, n: int = 1 << 20, seed: int = 0) -> np.ndarray:
    """SH coefficients (bands**2, 3) of any Mitsuba emitter, by importance-sampled quadrature.

    Uses the emitter's own ``sample_direction`` (weight = radiance / pdf), so the result
    follows exactly the emitter the ground truth renders (orientation, sun, scale).

    Parameters
    ----------
    emitter : mitsuba.Emitter
    bands : int
    n : int
        Directions sampled.
    seed : int
        Seed of the sampler.

    Returns
    -------
    numpy.ndarray, shape (bands**2, 3)
        The Monte Carlo estimate (deterministic for a seed).

    Examples
    --------
    >>> from furprt.jit import mi
    >>> e = mi.load_dict({"type": "sunsky"})
    >>> c = project_emitter(e, 2, n=1 << 14)
    >>> c.shape, bool(np.array_equal(c, project_emitter(e, 2, n=1 << 14)))
    ((4, 3), True)
    """
    from ..jit import dr, mi
    s = mi.load_dict({"type": "independent"})
    s.seed(seed, n)
    it = dr.zeros(mi.Interaction3f, n)
    ds, weight = emitter.sample_direction(it, s.next_2d())
    dr.eval(ds.d, weight)
    # an emitter whose weight is the same in every direction (``constant``) returns a width-1 array
    d = np.broadcast_to(np.asarray(ds.d, np.float64).T, (n, 3))
    w = np.array(np.broadcast_to(np.asarray(weight, np.float64).T, (n, 3)))
    w[~np.isfinite(w)] = 0.0
    out = np.zeros((bands * bands, 3))
    chunk = 1 << 16
    for i in range(0, n, chunk):
        out += sh_eval_np(d[i:i + chunk], bands).T @ w[i:i + chunk]
    return out / n


@dataclass
class Lighting:
    """The scene's lighting, defined once: the method projects it onto SH (:meth:`sh`), the
    ground truth renders its Mitsuba emitter (:meth:`emitter_dict`).

    Parameters
    ----------
    kind : {'envmap', 'constant', 'sunsky'}
        ``lighting.kind``.
    rgb : numpy.ndarray or None
        'envmap': the lat-long texels (H, W, 3), linear RGB, row 0 towards +y.
    radiance : numpy.ndarray
        'constant': the radiance (3,), linear RGB.
    rotation : float
        Rotation about +y, degrees.
    scale : float
        Radiance scale.
    sun_direction : list of float
        'sunsky': direction towards the sun (before the rotation).
    turbidity : float
        'sunsky': atmospheric turbidity.
    source : str
        The map's path or key, else the kind (what a report names).
    tilt : float
        Tilt about +x after the rotation, degrees ('envmap'; a constant is unchanged; not 'sunsky').

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> L = Lighting.from_scene(load_scene("sphere", {"lighting.kind": "constant", "lighting.radiance": [2, 2, 2],
    ...                                               "lighting.scale": 1.0}))
    >>> c = L.sh(2)
    >>> c.shape, round(float(c[0, 0]), 4)                     # 2 sqrt(pi) L for a constant L
    ((4, 3), 7.0898)
    """
    kind: str
    rgb: np.ndarray | None       # lat-long texels (H, W, 3) for 'envmap'
    radiance: np.ndarray         # constant RGB
    rotation: float
    scale: float
    sun_direction: list
    turbidity: float
    source: str = ""
    tilt: float = 0.0

    @classmethod
    def from_scene(cls, scene) -> "Lighting":
        """The lighting of a validated scene (an envmap's file fetched and read).

        Parameters
        ----------
        scene : furprt.model.spec.Scene

        Returns
        -------
        Lighting
        """
        l = scene.lighting
        path = scene.file("lighting.path") if l.kind == "envmap" else None
        rgb = load_envmap(path, l.clamp) if path else None
        return cls(l.kind, rgb, np.asarray(l.radiance, np.float64), l.rotation, l.scale,
                   list(l.sun_direction), l.turbidity, l.path or l.kind, l.tilt)

    def emitter_dict(self) -> dict:
        """The Mitsuba emitter of this lighting (used by the ground truth).

        Returns
        -------
        dict
            A Mitsuba plugin dict (``constant``, ``envmap`` or ``sunsky``) with this lighting's scale and
            rotation about +y.
        """
        from ..jit import mi
        rot = mi.ScalarTransform4f().rotate([0, 1, 0], self.rotation)
        if self.tilt != 0:                   # lighting_to_world: R_x(tilt) R_y(rotation); tilt 0 is the old transform
            if self.kind == "sunsky":
                raise ParameterError(f"lighting tilt {self.tilt}: a sunsky keeps its horizon; expected tilt 0")
            rot = mi.ScalarTransform4f().rotate([1, 0, 0], self.tilt).rotate([0, 1, 0], self.rotation)
        if self.kind == "constant":
            return {"type": "constant", "radiance": {"type": "rgb", "value": (self.radiance * self.scale).tolist()}}
        if self.kind == "envmap":
            return {"type": "envmap", "bitmap": mi.Bitmap(np.ascontiguousarray(self.rgb, np.float32)),
                    "scale": self.scale, "to_world": rot}
        sd = np.asarray(self.sun_direction, np.float64)
        sd = rotation_matrix_y(self.rotation) @ (sd / np.linalg.norm(sd))
        return {"type": "sunsky", "sun_direction": sd.tolist(), "turbidity": self.turbidity,
                "sun_scale": self.scale, "sky_scale": self.scale}

    def emitter(self):
        """The Mitsuba emitter object of :meth:`emitter_dict`.

        Returns
        -------
        mitsuba.Emitter
        """
        from ..jit import mi
        return mi.load_dict(self.emitter_dict())

    def sh(self, bands: int, window_kind: str = "none", n_quadrature: int = 1 << 21) -> np.ndarray:
        """SH coefficients of the lighting, windowed if asked.

        Parameters
        ----------
        bands : int
            SH bands (``bands**2`` coefficients).
        window_kind : {'none', 'hanning', 'lanczos'}
            The band window (:func:`furprt.model.sh.window`).
        n_quadrature : int
            'sunsky': directions of the Monte Carlo projection (:func:`project_emitter`).

        Returns
        -------
        numpy.ndarray, shape (bands**2, 3)
            Linear RGB coefficients in the basis of :mod:`furprt.model.sh`; a constant
            radiance L has only ``c[0] = 2 sqrt(pi) L`` (the integral of L Y_00).

        References
        ----------
        .. [1] P.-P. Sloan, J. Kautz, J. Snyder, "Precomputed Radiance Transfer for Real-Time
           Rendering in Dynamic, Low-Frequency Lighting Environments", SIGGRAPH 2002 (the
           lighting's projection l_i of eq. 3).
        """
        if self.kind == "constant":
            c = np.zeros((bands * bands, 3))
            c[0] = self.radiance * self.scale * 2.0 * np.sqrt(np.pi)   # integral of L Y_00
        elif self.kind == "envmap":
            c = project_latlong(self.rgb, bands, self.rotation, self.scale, tilt_deg=self.tilt)
        else:
            c = project_emitter(self.emitter(), bands, n_quadrature)
        return c * window(bands, window_kind)[:, None]


def write_quadratic_light(path=None, height: int = 128, width: int = 256):
    """Write the validations' band-limited light (:func:`quadratic_light`, its 3 SH bands
    :func:`quadratic_light_sh`) as a lat-long EXR (:func:`write_bandlimited_envmap`) for a scene's
    ``lighting.path``: the light under which 3 SH bands are no approximation (the well-posed
    calibration of ``studies/calibration.py``, ``furprt data bandlimited``).

    Parameters
    ----------
    path : str or pathlib.Path, optional
        The EXR file to write; default :data:`QUADRATIC_LIGHT_FILE` in the furprt cache's ``studies``
        folder (one path, so the ground truths cached under it, keyed by the path and the file's
        bytes, are found again).
    height, width : int
        Map size (default 128 x 256, as the studies').

    Returns
    -------
    pathlib.Path
        The written file.

    Examples
    --------
    >>> import os, tempfile
    >>> write_quadratic_light(os.path.join(tempfile.mkdtemp(), "q.exr"), 4, 8).name
    'q.exr'
    """
    from pathlib import Path
    if path is None:
        from ..cache import cache_root
        path = Path(cache_root()) / "studies" / QUADRATIC_LIGHT_FILE
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    return Path(write_bandlimited_envmap(path, quadratic_light_sh(), height, width))
