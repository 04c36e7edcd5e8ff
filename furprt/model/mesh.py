"""Base meshes: procedural plane and sphere, and file meshes decimated by fast-simplification.

All meshes are triangle meshes as numpy arrays (``V``: float64 (n, 3), ``F``: int32 (m, 3)),
counter-clockwise seen from outside, with area-weighted unit vertex normals. The up axis is +y;
the plane lies in y = 0 facing +y.
"""
from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..cache import cache_root
from ..errors import InputError
from ..io import atomic_write_npz, file_digest, load_npz_checked

__all__ = ["Mesh", "plane", "sphere", "load_file_mesh", "mesh_from_scene", "vertex_normals", "unique_edges"]


@dataclass
class Mesh:
    """A triangle mesh with unit vertex normals (the skin the fur grows on).

    Parameters
    ----------
    V : numpy.ndarray, shape (n, 3)
        Vertex positions, float64, scene units.
    F : numpy.ndarray, shape (m, 3)
        Faces (vertex indices, counter-clockwise seen from outside).
    N : numpy.ndarray, shape (n, 3)
        Unit vertex normals (:func:`vertex_normals`).
    note : str
        What loading changed (dropped faces, decimation), shown by the commands.

    Examples
    --------
    >>> m = plane(2.0, 3)
    >>> m.n_vertices, m.n_faces
    (9, 8)
    """
    V: np.ndarray
    F: np.ndarray
    N: np.ndarray
    note: str = ""

    @property
    def n_vertices(self) -> int:
        """Number of vertices."""
        return len(self.V)

    @property
    def n_faces(self) -> int:
        """Number of faces."""
        return len(self.F)


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """Unit vertex normals: the area-weighted sum of the faces' normals around each vertex.

    Parameters
    ----------
    V : numpy.ndarray, shape (n, 3)
        Vertex positions.
    F : numpy.ndarray, shape (m, 3)
        Faces.

    Returns
    -------
    numpy.ndarray, shape (n, 3)

    Raises
    ------
    InputError
        A vertex whose normal sums to zero (on no face, or on faces that cancel).

    Examples
    --------
    >>> V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0.0]])
    >>> vertex_normals(V, np.array([[0, 1, 2]])).tolist()
    [[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]
    """
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # area-weighted
    N = np.zeros_like(V)
    for i in range(3):
        np.add.at(N, F[:, i], fn)
    ln = np.linalg.norm(N, axis=1)
    if np.any(ln == 0):
        raise InputError(f"mesh has {int(np.sum(ln == 0))} vertices with no defined normal (isolated or degenerate)")
    return N / ln[:, None]


def unique_edges(F: np.ndarray) -> np.ndarray:
    """The mesh's edges, each once, as sorted pairs (a < b) in lexicographic order (the fins' order).

    Parameters
    ----------
    F : numpy.ndarray, shape (m, 3)
        Faces.

    Returns
    -------
    numpy.ndarray, shape (nE, 2)

    Examples
    --------
    >>> unique_edges(np.array([[0, 1, 2], [2, 1, 3]])).tolist()
    [[0, 1], [0, 2], [1, 2], [1, 3], [2, 3]]
    """
    e = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    e = np.sort(e, axis=1)
    return np.unique(e, axis=0)


def _check(V, F, what: str) -> Mesh:
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    if V.ndim != 2 or V.shape[1] != 3 or len(V) < 3:
        raise InputError(f"{what}: expected at least 3 vertices of 3 coordinates, got shape {V.shape}")
    if F.ndim != 2 or F.shape[1] != 3 or len(F) < 1:
        raise InputError(f"{what}: expected triangle faces, got shape {F.shape}")
    if not np.all(np.isfinite(V)):
        raise InputError(f"{what}: {int(np.sum(~np.isfinite(V)))} non-finite vertex coordinates")
    if F.min() < 0 or F.max() >= len(V):
        raise InputError(f"{what}: face indices out of range 0..{len(V) - 1}")
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    scale = np.ptp(V, axis=0).max()
    if scale == 0:
        raise InputError(f"{what}: all vertices coincide (degenerate mesh)")
    good = area > 1e-12 * scale * scale
    dropped = int(np.sum(~good))
    if not np.any(good):
        raise InputError(f"{what}: every face has zero area (degenerate mesh)")
    F = F[good]
    used = np.unique(F)
    remap = -np.ones(len(V), np.int64)
    remap[used] = np.arange(len(used))
    V, F = V[used], remap[F]
    note = f"dropped {dropped} zero-area faces" if dropped else ""
    return Mesh(V, F.astype(np.int32), vertex_normals(V, F), note)


def _drop_undefined_normals(V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, dict]:
    """Faces of a decimated mesh without the ones that leave a vertex with no defined normal.

    Decimation can fold a thin part of the mesh into a face and its reverse (the same three
    vertices, opposite windings): their normals cancel, and a vertex on nothing else has no
    normal. Every such back-to-back group is dropped (it encloses nothing), a face repeated
    with one winding is kept once, and then, until none is left, every face on a vertex whose
    area-weighted normal still sums to zero is dropped (their vertices, unreferenced, go in
    :func:`_check`).

    Parameters
    ----------
    V : (n, 3) float64 vertex positions.
    F : (m, 3) int face indices.

    Returns
    -------
    (F, counts) : the kept faces and ``{"back_to_back": faces dropped as back-to-back or
    repeated, "around_vertices": faces dropped around vertices with no normal}``.

    Examples
    --------
    >>> V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]])
    >>> F, n = _drop_undefined_normals(V, np.array([[0, 1, 2], [0, 2, 1], [0, 1, 3]]))
    >>> F.tolist(), n
    ([[0, 1, 3]], {'back_to_back': 2, 'around_vertices': 0})
    """
    F = np.asarray(F, np.int64)
    counts = {"back_to_back": 0, "around_vertices": 0}
    if not len(F):
        return F, counts
    keep = _not_back_to_back(F)
    counts["back_to_back"] = int(len(F) - keep.sum())
    F = F[keep]
    for _ in range(100):
        fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
        N = np.zeros_like(V)
        for i in range(3):
            np.add.at(N, F[:, i], fn)
        used = np.zeros(len(V), bool)
        used[F.ravel()] = True
        bad = used & (np.linalg.norm(N, axis=1) == 0)
        if not bad.any():
            break
        drop = bad[F].any(1)
        counts["around_vertices"] += int(drop.sum())
        F = F[~drop]
        if not len(F):
            break
    return F, counts


def _not_back_to_back(F: np.ndarray) -> np.ndarray:
    """Mask of the faces kept: the first of each group of faces on the same three vertices,
    unless the group holds both windings (back to back: it encloses nothing)."""
    # canonical rotation (smallest index first) gives each face's winding as a parity
    r = np.argmin(F, axis=1)
    rot = np.stack([F[np.arange(len(F)), (r + i) % 3] for i in range(3)], 1)
    parity = rot[:, 1] < rot[:, 2]
    _, group = np.unique(np.sort(F, 1), axis=0, return_inverse=True)
    group = group.ravel()
    n_groups = group.max() + 1
    has_pos = np.zeros(n_groups, bool)
    has_neg = np.zeros(n_groups, bool)
    has_pos[group[parity]] = True
    has_neg[group[~parity]] = True
    first = np.zeros(len(F), bool)
    first[np.unique(group, return_index=True)[1]] = True
    return ~(has_pos & has_neg)[group] & first


def plane(size: float = 2.0, resolution: int = 11) -> Mesh:
    """Square in y = 0, side ``size``, ``resolution`` x ``resolution`` vertices, normal +y.

    Parameters
    ----------
    size : float
        Side length (scene units), centred on the origin.
    resolution : int
        Vertices per side.

    Returns
    -------
    Mesh
        2 (resolution - 1)^2 faces, counter-clockwise seen from +y.

    Examples
    --------
    >>> m = plane(2.0, 11)
    >>> m.n_vertices, m.n_faces, m.N[0].tolist()              # the paper's Fig. 4 plane
    (121, 200, [0.0, 1.0, 0.0])
    """
    t = np.linspace(-size / 2, size / 2, resolution)
    X, Z = np.meshgrid(t, t, indexing="xy")
    V = np.stack([X.ravel(), np.zeros(X.size), Z.ravel()], 1)
    F = []
    r = resolution
    for i in range(r - 1):
        for j in range(r - 1):
            a, b, c, d = i * r + j, i * r + j + 1, (i + 1) * r + j, (i + 1) * r + j + 1
            F += [[a, c, b], [b, c, d]]   # counter-clockwise seen from +y
    m = _check(V, np.array(F), "plane")
    m.N[:] = (0.0, 1.0, 0.0)
    return m


def sphere(radius: float = 1.0, resolution: int = 16) -> Mesh:
    """UV sphere: ``resolution`` rings of latitude, 2 * resolution segments, poles on +-y.

    Parameters
    ----------
    radius : float
    resolution : int
        Rings of latitude (>= 2).

    Returns
    -------
    Mesh
        Faces wound outward; normals radial.

    Examples
    --------
    >>> m = sphere(1.0, 4)
    >>> m.n_vertices, m.n_faces, bool(np.allclose(np.linalg.norm(m.V, axis=1), 1.0))
    (26, 48, True)
    """
    rings, segs = resolution, 2 * resolution
    V = [[0, radius, 0]]
    for i in range(1, rings):
        th = np.pi * i / rings
        for j in range(segs):
            ph = 2 * np.pi * j / segs
            V.append([radius * np.sin(th) * np.cos(ph), radius * np.cos(th), radius * np.sin(th) * np.sin(ph)])
    V.append([0, -radius, 0])
    V = np.array(V)
    F = []
    ring = lambda i, j: 1 + (i - 1) * segs + (j % segs)
    for j in range(segs):
        F.append([0, ring(1, j + 1), ring(1, j)])
    for i in range(1, rings - 1):
        for j in range(segs):
            a, b, c, d = ring(i, j), ring(i, j + 1), ring(i + 1, j), ring(i + 1, j + 1)
            F += [[a, b, c], [b, d, c]]
    last = len(V) - 1
    for j in range(segs):
        F.append([last, ring(rings - 1, j), ring(rings - 1, j + 1)])
    m = _check(V, np.array(F), "sphere")
    m.N[:] = m.V / np.linalg.norm(m.V, axis=1, keepdims=True)
    # make faces wind outward
    fn = np.cross(m.V[m.F[:, 1]] - m.V[m.F[:, 0]], m.V[m.F[:, 2]] - m.V[m.F[:, 0]])
    if np.mean(np.sum(fn * m.V[m.F[:, 0]], 1)) < 0:
        m.F = m.F[:, [0, 2, 1]].copy()
    return m


def load_file_mesh(path: str, target_faces: int | None = None, target_vertices: int | None = None,
                   normalize: bool = True) -> Mesh:
    """Load an OBJ/PLY with trimesh, decimate with fast-simplification (cached), normalise.

    Parameters
    ----------
    path : str
        The mesh file.
    target_faces, target_vertices : int, optional
        Decimate to about this many faces or vertices (``mesh.target_faces`` /
        ``mesh.target_vertices``).
    normalize : bool
        Centre and scale to unit bounding radius.

    Returns
    -------
    Mesh
        ``note`` says what was dropped or decimated. The result is cached under
        :func:`furprt.cache.cache_root` keyed by the file's digest and the settings.

    Raises
    ------
    InputError
        A missing or unreadable file, or a mesh with no usable faces.

    Examples
    --------
    >>> import os, tempfile
    >>> p = os.path.join(tempfile.mkdtemp(), "t.obj")
    >>> lines = ["v 0 0 0", "v 1 0 0", "v 0 1 0", "v 0 0 1", "f 1 3 2", "f 1 2 4", "f 1 4 3", "f 2 3 4"]
    >>> _ = open(p, "w").write(chr(10).join(lines))
    >>> m = load_file_mesh(p)
    >>> m.n_vertices, m.n_faces
    (4, 4)
    """
    if not os.path.isfile(path):
        raise InputError(f"{path}: mesh file not found")
    key = hashlib.sha256(json.dumps([file_digest(path), target_faces, target_vertices, normalize, 3]).encode()).hexdigest()[:16]
    cpath = cache_root() / "meshes" / f"{Path(path).stem}-{key}.npz"
    cached = load_npz_checked(cpath, ("V", "F"))
    if cached is not None:
        m = _check(cached["V"], cached["F"], f"{path} (cached {cpath})")
        if "note" in cached:
            m.note = str(cached["note"])
        return m
    m = _check(*_read_mesh_file(path), path)
    V, F = m.V, m.F
    notes = [m.note] if m.note else []
    if target_vertices and not target_faces:
        target_faces = max(4, 2 * target_vertices - 12)   # Euler: F ~ 2V for closed meshes
    if target_faces and target_faces < len(F):
        V, F, note = _decimate(V, F, target_faces, path)
        notes += [note] if note else []
    if normalize:
        V = _normalized(V, F)
    m = _check(V, F, path)
    m.note = "; ".join(notes + ([m.note] if m.note else []))
    atomic_write_npz(cpath, V=m.V, F=m.F, note=np.array(m.note))
    return m


def _read_mesh_file(path: str):
    """``(V, F)`` of an OBJ/PLY file through trimesh (unprocessed), or an InputError naming it."""
    import trimesh
    try:
        tm = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many kinds
        raise InputError(f"{path}: cannot read mesh: {e}") from None
    return np.asarray(tm.vertices, np.float64), np.asarray(tm.faces, np.int64)


def _normalized(V, F):
    """``V`` centred on the bounding box of the vertices the faces use and scaled to unit bounding radius."""
    used = V[np.unique(F)]              # the vertices the faces keep (all of them, unless some were dropped)
    c = 0.5 * (used.min(0) + used.max(0))
    V = V - c
    return V / np.linalg.norm(V[np.unique(F)], axis=1).max()


def _decimate(V, F, target_faces: int, path: str):
    """``(V, F, note or None)``: the mesh decimated to about ``target_faces`` faces with
    fast-simplification, without the faces that would leave a vertex with no normal."""
    import fast_simplification
    V2, F2 = fast_simplification.simplify(V.astype(np.float32), F.astype(np.int32),
                                          target_reduction=1.0 - target_faces / len(F))
    V, F = np.asarray(V2, np.float64), np.asarray(F2, np.int64)
    nv = len(np.unique(F))
    F, dropped = _drop_undefined_normals(V, F)
    if not len(F):
        raise InputError(f"{path}: decimating to {target_faces} faces left no face with a defined normal",
                         hint="raise mesh.target_faces / mesh.target_vertices")
    note = None
    if any(dropped.values()):
        lost = nv - len(np.unique(F))
        note = (f"decimation: dropped {dropped['back_to_back']} back-to-back faces and "
                f"{dropped['around_vertices']} faces around vertices with no normal ({lost} vertices)")
    return V, F, note


def mesh_from_scene(scene) -> Mesh:
    """The skin mesh a scene's ``[mesh]`` section describes (procedural, or a file decimated as asked).

    Parameters
    ----------
    scene : furprt.model.spec.Scene

    Returns
    -------
    Mesh

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> mesh_from_scene(load_scene("sphere", {"mesh.resolution": 4})).n_vertices > 0
    True
    """
    m = scene.mesh
    if m.kind == "plane":
        return plane(m.size, m.resolution)
    if m.kind == "sphere":
        return sphere(m.size, m.resolution)
    return load_file_mesh(scene.file("mesh.path"), m.target_faces, m.target_vertices, m.normalize)
