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
    V: np.ndarray
    F: np.ndarray
    N: np.ndarray
    note: str = ""

    @property
    def n_vertices(self) -> int:
        return len(self.V)

    @property
    def n_faces(self) -> int:
        return len(self.F)


def vertex_normals(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    fn = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])  # area-weighted
    N = np.zeros_like(V)
    for i in range(3):
        np.add.at(N, F[:, i], fn)
    ln = np.linalg.norm(N, axis=1)
    if np.any(ln == 0):
        raise InputError(f"mesh has {int(np.sum(ln == 0))} vertices with no defined normal (isolated or degenerate)")
    return N / ln[:, None]


def unique_edges(F: np.ndarray) -> np.ndarray:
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


def plane(size: float = 2.0, resolution: int = 11) -> Mesh:
    """Square in y = 0, side ``size``, ``resolution`` x ``resolution`` vertices, normal +y."""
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
    """UV sphere: ``resolution`` rings of latitude, 2 * resolution segments, poles on +-y."""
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
    """Load an OBJ/PLY with trimesh, decimate with fast-simplification (cached), normalise."""
    if not os.path.isfile(path):
        raise InputError(f"{path}: mesh file not found")
    key = hashlib.sha256(json.dumps([file_digest(path), target_faces, target_vertices, normalize, 2]).encode()).hexdigest()[:16]
    cpath = cache_root() / "meshes" / f"{Path(path).stem}-{key}.npz"
    cached = load_npz_checked(cpath, ("V", "F"))
    if cached is not None:
        return _check(cached["V"], cached["F"], f"{path} (cached {cpath})")
    import trimesh
    try:
        tm = trimesh.load(path, force="mesh", process=False)
    except Exception as e:  # trimesh raises many kinds
        raise InputError(f"{path}: cannot read mesh: {e}") from None
    V, F = np.asarray(tm.vertices, np.float64), np.asarray(tm.faces, np.int64)
    m = _check(V, F, path)
    V, F = m.V, m.F
    if target_vertices and not target_faces:
        target_faces = max(4, 2 * target_vertices - 12)   # Euler: F ~ 2V for closed meshes
    if target_faces and target_faces < len(F):
        import fast_simplification
        V2, F2 = fast_simplification.simplify(V.astype(np.float32), F.astype(np.int32),
                                              target_reduction=1.0 - target_faces / len(F))
        V, F = np.asarray(V2, np.float64), np.asarray(F2, np.int64)
    if normalize:
        c = 0.5 * (V.min(0) + V.max(0))
        V = V - c
        V = V / np.linalg.norm(V, axis=1).max()
    m = _check(V, F, path)
    atomic_write_npz(cpath, V=m.V, F=m.F)
    return m


def mesh_from_scene(scene) -> Mesh:
    m = scene.mesh
    if m.kind == "plane":
        return plane(m.size, m.resolution)
    if m.kind == "sphere":
        return sphere(m.size, m.resolution)
    return load_file_mesh(scene.file("mesh.path"), m.target_faces, m.target_vertices, m.normalize)
