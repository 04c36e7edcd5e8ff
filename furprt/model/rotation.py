"""Rigid object rotation, defined once for both renderers (issue 21, item 4).

An object rotated by R (about the origin of object space) under fixed world lighting L and
a fixed camera is, in object space, the unrotated object under the lighting ``L o R`` seen
by the camera moved by ``R^-1``: the whole scene moved rigidly by ``R^-1``, which changes no
pixel. The method's transfer lives in object space, so it needs no recompute: its lighting
coefficients are rotated by ``R^-1`` in SH (:func:`object_lighting`, the existing
:func:`furprt.model.sh.sh_rotation`) and its view is built from the camera moved by
``R^-1`` (:func:`object_space_camera`). The ground truth rotates the mesh itself
(:func:`rotate_geometry`: positions and normals of the skin, shells and fins), keeping the
hair pattern's argument (``vertex_skin``, the skin point below a fur vertex) in object space,
so the fur pattern moves with the object; the emitter and the camera stay where they are.
The two are thus independent constructions of the same image.

Rotations are given as an axis (three components, any non-zero length) and an angle in
degrees, right-handed (Mitsuba's ``rotate(axis, deg)``).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..errors import ParameterError

__all__ = ["parse_axis_angle", "rotation_matrix", "object_lighting", "object_space_camera", "rotate_geometry",
           "rotation_record"]


def rotation_matrix(axis, degrees: float) -> np.ndarray:
    """The 3x3 right-handed rotation by ``degrees`` about ``axis`` (checked).

    Parameters
    ----------
    axis : sequence of 3 floats
        Rotation axis in object (= world) coordinates; any finite, non-zero length.
    degrees : float
        Angle, right-handed about ``axis``; finite.

    Returns
    -------
    numpy.ndarray, shape (3, 3), float64
        An orthonormal matrix with determinant +1 (through
        ``scipy.spatial.transform.Rotation.from_rotvec``).

    Raises
    ------
    ParameterError
        The axis does not have three finite components, has zero length, or the angle is not finite.

    Examples
    --------
    >>> import numpy as np
    >>> R = rotation_matrix([0, 0, 2], 90)
    >>> bool(np.allclose(R @ [1, 0, 0], [0, 1, 0]))
    True
    """
    from scipy.spatial.transform import Rotation
    try:
        a = np.asarray(axis, np.float64).reshape(-1)
        deg = float(degrees)
    except (TypeError, ValueError):
        raise ParameterError(f"object rotation axis {axis!r}, angle {degrees!r}: expected three numbers and "
                             "an angle in degrees") from None
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ParameterError(f"object rotation axis {list(np.atleast_1d(a))!r}: expected three finite components")
    n = float(np.linalg.norm(a))
    if not n > 0:
        raise ParameterError(f"object rotation axis {a.tolist()!r}: has zero length; expected a non-zero vector")
    if not math.isfinite(deg):
        raise ParameterError(f"object rotation angle {degrees!r}: expected a finite number of degrees")
    return Rotation.from_rotvec(a / n * math.radians(deg)).as_matrix()


def parse_axis_angle(text: str) -> tuple[list[float], float]:
    """Parse ``'AX,AY,AZ,DEG'`` (e.g. ``'1,1,0,30'``) into (axis, degrees), strictly.

    Parameters
    ----------
    text : str
        Four comma-separated finite numbers: the axis components, then the angle in degrees.

    Returns
    -------
    (list of 3 floats, float)
        The axis as given (not normalised) and the angle.

    Raises
    ------
    ParameterError
        Not four numbers, a non-finite value, or an axis of zero length (the message names the text).

    Examples
    --------
    >>> parse_axis_angle("1,1,0,30")
    ([1.0, 1.0, 0.0], 30.0)
    """
    parts = str(text).split(",")
    try:
        v = [float(p) for p in parts]
    except ValueError:
        v = None
    if v is None or len(v) != 4:
        raise ParameterError(f"object rotation {text!r}: expected AX,AY,AZ,DEG (four numbers, e.g. 1,1,0,30)")
    if not all(math.isfinite(x) for x in v):
        raise ParameterError(f"object rotation {text!r}: every value must be finite")
    if not any(v[:3]):
        raise ParameterError(f"object rotation {text!r}: the axis {v[:3]!r} has zero length; expected a non-zero "
                             "vector AX,AY,AZ")
    return v[:3], v[3]


def object_lighting(coeffs: np.ndarray, R: np.ndarray) -> np.ndarray:
    """World lighting coefficients (n, 3) as seen in the object space of an object rotated by R.

    The object-space lighting is ``L o R``, i.e. the world lighting rotated by ``R^-1``:
    ``sh_rotation(R^T) @ coeffs`` (exact per band).

    Parameters
    ----------
    coeffs : numpy.ndarray, shape (bands**2, 3)
    R : numpy.ndarray, shape (3, 3)
        The object's rotation (:func:`rotation_matrix`).

    Returns
    -------
    numpy.ndarray, shape (bands**2, 3)

    Examples
    --------
    >>> import numpy as np
    >>> c = np.zeros((4, 3)); c[0] = 1.0                 # constant lighting: rotation-invariant
    >>> bool(np.allclose(object_lighting(c, rotation_matrix([1, 1, 0], 30)), c, atol=1e-5))
    True
    """
    from .sh import sh_rotation
    c = np.asarray(coeffs, np.float64)
    bands = int(round(math.sqrt(c.shape[0])))
    return sh_rotation(np.asarray(R, np.float64).T, bands) @ c


def object_space_camera(scene, R: np.ndarray):
    """The scene with its camera moved by ``R^-1`` (origin, target, up): the method's view of
    the object rotated by R, in the object space where its transfer lives.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
    R : numpy.ndarray, shape (3, 3)

    Returns
    -------
    furprt.model.spec.Scene
        A new, validated scene; only ``camera.origin``, ``camera.target`` and ``camera.up`` differ.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> s = object_space_camera(load_scene("sphere"), rotation_matrix([0, 1, 0], 90))
    >>> (np.round(s.camera.origin, 6) + 0.0).tolist()          # (0, 1.2, 3.6) turned by -90 deg about +y
    [-3.6, 1.2, 0.0]
    """
    Rt = np.asarray(R, np.float64).T
    c = scene.camera
    return scene.with_overrides({f"camera.{k}": (Rt @ np.asarray(getattr(c, k), np.float64)).tolist()
                                 for k in ("origin", "target", "up")})


def rotate_geometry(g, R: np.ndarray):
    """The fur geometry ``g`` rotated rigidly by R (the ground truth's rotated mesh).

    Positions and normals of the base mesh and of the fur mesh (shells, fins) are rotated;
    ``skin`` (the hair pattern's argument, Mitsuba attribute ``vertex_skin``) and ``fur``
    (height, thickness, fin flag) stay as they are, so the fur pattern moves with the object.

    Parameters
    ----------
    g : furprt.model.geometry.FurGeometry
    R : numpy.ndarray, shape (3, 3)

    Returns
    -------
    furprt.model.geometry.FurGeometry
        A new geometry (``g`` is unchanged; its cached Mitsuba scenes are not carried over).

    Examples
    --------
    >>> from furprt.model.geometry import build_geometry
    >>> from furprt.model.spec import load_scene
    >>> g = build_geometry(load_scene("plane-121", {"lighting.kind": "constant"}))
    >>> g2 = rotate_geometry(g, rotation_matrix([1, 0, 0], 90))     # the plane's normal +y turns to +z
    >>> bool(np.allclose(g2.base.N, [0, 0, 1])), g2.skin is g.skin
    (True, True)
    """
    R = np.asarray(R, np.float64)
    base = dataclasses.replace(g.base, V=g.base.V @ R.T, N=g.base.N @ R.T)
    return dataclasses.replace(g, base=base, P=g.P @ R.T, N=g.N @ R.T)


def rotation_record(axis, degrees: float) -> dict | None:
    """The rotation as recorded in outputs' metadata (None for no rotation).

    Parameters
    ----------
    axis : sequence of 3 floats, or None
    degrees : float

    Returns
    -------
    dict or None
        ``{'axis': [...], 'degrees': ..., 'matrix': 3x3 list}``.

    Examples
    --------
    >>> rotation_record([0, 0, 1], 0)["degrees"]
    0.0
    """
    if axis is None:
        return None
    R = rotation_matrix(axis, degrees)
    return {"axis": [float(x) for x in axis], "degrees": float(degrees), "matrix": R.tolist()}
