"""The cell table: the faces and tetrahedra of one fur cell, as indices of its six vertices.

A cell (f, s) is the slab between layers s and s + 1 over base face f. Its vertices are numbered
``i = 3 * (layer offset) + (0: A, 1: B, 2: C)`` with the base vertices of f sorted (A < B < C).
Its 8 faces are the bottom and top layer triangles, then the walls AB, BC, AC with two fin
triangles each (as ``geometry.FIN_TRIANGLES`` orders them). The cell is the three tetrahedra
[A0 B0 C0 C1], [A0 B0 B1 C1], [A0 A1 B1 C1], so neighbouring cells share faces exactly and the
cells tile the fur volume.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import cache

import numpy as np

from ...model.geometry import FIN_TRIANGLES

__all__ = ["NONE", "CellTable", "cell_table"]

#: The "no index" value of the marcher's UInt32 buffers (no face, no neighbour, no prim).
NONE = 0xFFFFFFFF

#: The three tetrahedra of a cell (cell-vertex indices).
_TETS = ((0, 1, 2, 5), (0, 1, 4, 5), (0, 3, 4, 5))
#: A unit prism: the six cell vertices of a cell over a counter-clockwise sorted face.
_PRISM = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [0, 1, 1]], float)


@dataclass(frozen=True)
class CellTable:
    """The faces of a cell and the signs that orient them.

    Attributes
    ----------
    faces : tuple of (int, int, int)
        The 8 faces as cell-vertex triples (bottom, top, walls AB, BC, AC: two triangles each).
    ref : tuple of int
        For each face, the vertex of its tetrahedron that is not on it (the inner side).
    sign : tuple of float
        For each face, the sign of (ref - face[0]) . normal(face) in a cell whose sorted base
        face is counter-clockwise (+1: the face's normal points into the cell).
    tets : tuple of (int, int, int, int)
        The three tetrahedra.
    tet_sign : tuple of float
        The orientation sign of each tetrahedron in that cell.

    Examples
    --------
    >>> t = cell_table()
    >>> len(t.faces), t.faces[0], t.faces[1]
    (8, (0, 1, 2), (3, 4, 5))
    """
    faces: tuple
    ref: tuple
    sign: tuple
    tets: tuple
    tet_sign: tuple


def _faces() -> list:
    """The 8 faces of a cell as cell-vertex triples (bottom, top, then the walls' fin triangles)."""
    tri = [(0, 1, 2), (3, 4, 5)]
    for a, b in ((0, 1), (1, 2), (0, 2)):             # walls AB, BC, AC (a < b)
        for t in FIN_TRIANGLES:
            tri.append(tuple(3 * dk + (a if end == 0 else b) for end, dk in t))
    return tri


def _inner_vertex(face) -> int:
    """The vertex of the one tetrahedron holding ``face`` that is not on it."""
    opp = [tt for tt in _TETS if set(face) <= set(tt)]
    assert len(opp) == 1, (face, opp)      # every face belongs to exactly one tetrahedron
    return next(i for i in opp[0] if i not in face)


@cache
def cell_table() -> CellTable:
    """The cell table (computed once).

    Returns
    -------
    CellTable
        Faces, inner vertices, face signs, tetrahedra and their signs of one cell.

    Examples
    --------
    >>> cell_table().tets[0]
    (0, 1, 2, 5)
    """
    tri = _faces()
    ref = [_inner_vertex(t) for t in tri]
    X = _PRISM
    sign = []
    for t, r in zip(tri, ref):
        n = np.cross(X[t[1]] - X[t[0]], X[t[2]] - X[t[0]])
        sign.append(float(np.sign(np.dot(X[r] - X[t[0]], n))))
    tsign = [float(np.sign(np.linalg.det(X[list(tt[1:])] - X[tt[0]]))) for tt in _TETS]
    return CellTable(tuple(tri), tuple(ref), tuple(sign), _TETS, tuple(tsign))
