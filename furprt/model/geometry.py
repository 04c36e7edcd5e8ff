"""Fur geometry, defined once: skin, shells and fins as arrays, and as Mitsuba meshes.

Layers k = 0..K-1 (paper's layer numbers 1..K) sit at heights h_k = k H / K along the vertex
normals; k = 0 is the opaque skin, k >= 1 are translucent shells. Fins stand on every mesh
edge, from the skin to the top shell, cut into K-1 strips whose corners are shell vertices,
so every vertex of the fur mesh is a (layer, base vertex) pair and carries that pair's
transfer. The fur mesh (shells + fins) is one Mitsuba mesh whose vertices carry:

* ``vertex_skin`` (3): the skin point below the vertex (the hair pattern's argument),
* ``vertex_fur`` (3): (height h, slab thickness d, 1 for fin vertices else 0),
* vertex normals = the base surface normal (the hemisphere that lights a hair texel).

Crossing a fur triangle, a ray passes with probability exp(-alpha rho d / |cos theta|) where
theta is measured from the triangle's geometric normal ('physical'), or exp(-alpha rho d)
('mask'). Both the ground truth's shell BSDF and the method's compositing and traced tau
read these same attributes. alpha is not part of the geometry: every consumer (the transfer,
the bake, the shell BSDF) takes it as an argument, so one geometry (and the camera views
built on it) serves every alpha of a sweep.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .hair import HairParams
from .mesh import Mesh, mesh_from_scene, unique_edges

__all__ = ["FurGeometry", "build_geometry", "FIN_TRIANGLES", "mi_mesh"]

#: The two triangles of the fin strip of edge (a, b), a < b, between layers k and k + 1, as
#: (edge end, layer offset) corners: (a_k, b_k, b_k+1) and (a_k, b_k+1, a_k+1). The marcher's
#: cells (furprt.method.march) read the same split.
FIN_TRIANGLES = (((0, 0), (1, 0), (1, 1)), ((0, 0), (1, 1), (0, 1)))


@dataclass
class FurGeometry:
    """The fur of a scene as arrays: skin, shells and fins, built once by :func:`build_geometry`
    and read by the method and the ground truth alike (see the module text for the attributes
    each fur vertex carries).

    Parameters
    ----------
    base : Mesh
        The skin mesh (its vertex normals are the shells' offset directions).
    K : int
        Layers including the skin (``fur.layers``).
    H : float
        Hair length (``fur.length``, scene units).
    d : float
        Shell spacing H / K: the slab thickness a shell stands for.
    d_fin : float
        Slab thickness a fin stands for (``fur.fin_thickness``, default ``d``).
    fins : bool
        Whether the fur mesh holds fins.
    heights : numpy.ndarray, shape (K,)
        Height of each layer, (k - 1) H / K for layer k = 1..K.
    hair : HairParams
        The hair pattern.
    opacity : {'physical', 'mask'}
        How a crossing's optical depth depends on the angle (:mod:`furprt.model.optics`).
    P, N, T, skin, fur, layer, vbase, n_shell_faces, edges
        The fur mesh: positions, base normals, faces, the skin point under each vertex, its
        (height, thickness, is-fin) attribute, its layer and base vertex, the number of shell
        faces (fins follow), and the base edges the fins stand on.

    References
    ----------
    .. [1] J. Lengyel, E. Praun, A. Finkelstein, H. Hoppe, "Real-time Fur over Arbitrary
       Surfaces", I3D 2001 (shells offset along the normals, fins on the mesh edges).

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> g = build_geometry(load_scene("sphere", {"fur.layers": 4, "mesh.resolution": 6}))
    >>> g.K, g.n_layers, g.heights.tolist() == [k * g.H / 4 for k in range(4)]
    (4, 4, True)
    """
    base: Mesh
    K: int
    H: float
    d: float                 # shell spacing = slab thickness of a shell
    d_fin: float
    fins: bool
    heights: np.ndarray      # (K,)
    hair: HairParams
    opacity: str
    # fur mesh arrays
    P: np.ndarray = field(repr=False, default=None)        # (n, 3) positions
    N: np.ndarray = field(repr=False, default=None)        # (n, 3) normals (base normal)
    T: np.ndarray = field(repr=False, default=None)        # (m, 3) faces
    skin: np.ndarray = field(repr=False, default=None)     # (n, 3)
    fur: np.ndarray = field(repr=False, default=None)      # (n, 3) (h, thickness, is_fin)
    layer: np.ndarray = field(repr=False, default=None)    # (n,) layer index k of each fur vertex
    vbase: np.ndarray = field(repr=False, default=None)    # (n,) base vertex of each fur vertex
    n_shell_faces: int = 0
    edges: np.ndarray = field(repr=False, default=None)    # (nE, 2) unique base edges (a < b), the fins' order

    @property
    def n_layers(self) -> int:
        """K, the layers including the skin."""
        return self.K

    def shell_positions(self, k: int) -> np.ndarray:
        """Vertex positions (n, 3) of layer ``k`` (0-based: 0 = skin): the base offset along its normals.

        Parameters
        ----------
        k : int
            0-based layer (0 the skin, K - 1 the top shell): the geometry's own index, as its ``heights``.

        Returns
        -------
        np.ndarray
            float (n_vertices, 3).
        """
        return self.base.V + self.heights[k] * self.base.N

    # ----------------------------------------------------------------- Mitsuba meshes
    def mitsuba_skin(self, bsdf=None):
        """The skin as a Mitsuba mesh (with ``bsdf``, a Mitsuba BSDF, if given).

        Parameters
        ----------
        bsdf : mitsuba.BSDF, optional
            The skin's material (none: Mitsuba's default).

        Returns
        -------
        mitsuba.Mesh
        """
        return mi_mesh("skin", self.base.V, self.base.N, self.base.F, bsdf=bsdf)

    def mitsuba_fur(self, bsdf=None):
        """The fur (shells and fins) as one Mitsuba mesh carrying ``vertex_skin`` and ``vertex_fur``.

        Parameters
        ----------
        bsdf : mitsuba.BSDF, optional
            The fur's material (the ground truth's :class:`furprt.groundtruth.bsdf.FurBSDF`).

        Returns
        -------
        mitsuba.Mesh
            With the per-vertex attributes ``vertex_skin`` (the skin point under the vertex) and
            ``vertex_fur`` (height, layer spacing, fin flag).
        """
        m = mi_mesh("fur", self.P, self.N, self.T, bsdf=bsdf)
        m.add_attribute("vertex_skin", 3, self.skin.astype(np.float32).ravel())
        m.add_attribute("vertex_fur", 3, self.fur.astype(np.float32).ravel())
        return m

    def skin_scene(self):
        """A Mitsuba scene holding only the skin (visibility V).

        Returns
        -------
        mitsuba.Scene
            Built once and kept on the geometry.
        """
        from ..jit import mi
        if getattr(self, "_skin_scene", None) is None:
            self._skin_scene = mi.load_dict({"type": "scene", "skin": self.mitsuba_skin()})
        return self._skin_scene

    def fur_scene(self):
        """A Mitsuba scene holding only the fur mesh (crossings for traced tau and compositing).

        Returns
        -------
        mitsuba.Scene
            Built once and kept on the geometry.
        """
        from ..jit import mi
        if getattr(self, "_fur_scene", None) is None:
            self._fur_scene = mi.load_dict({"type": "scene", "fur": self.mitsuba_fur()})
        return self._fur_scene


def mi_mesh(name, V, N, F, bsdf=None):
    """A Mitsuba triangle mesh of float32 vertices, vertex normals and faces.

    Parameters
    ----------
    name : str
        The shape's id.
    V, N : array_like
        (n, 3) vertex positions and normals.
    F : array_like
        (m, 3) vertex indices of the triangles.
    bsdf : mi.BSDF, optional

    Returns
    -------
    mi.Mesh

    Examples
    --------
    >>> m = mi_mesh("tri", [[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 1]] * 3, [[0, 1, 2]])  # doctest: +SKIP
    """
    from ..jit import mi
    props = mi.Properties()
    if bsdf is not None:
        props["bsdf"] = bsdf
    m = mi.Mesh(name, len(V), len(F), props=props, has_vertex_normals=True, has_vertex_texcoords=False)
    p = mi.traverse(m)
    p["vertex_positions"] = np.asarray(V, np.float32).ravel()
    p["vertex_normals"] = np.asarray(N, np.float32).ravel()
    p["faces"] = np.asarray(F, np.uint32).ravel()
    p.update()
    return m


def build_geometry(scene, mesh: Mesh | None = None) -> FurGeometry:
    """Build skin, shells and fins for a scene.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
        Its ``[mesh]`` and ``[fur]`` sections (alpha aside: the geometry carries none).
    mesh : Mesh, optional
        A base mesh instead of the scene's.

    Returns
    -------
    FurGeometry
        Shells and fins as in Lengyel et al. 2001 (References of :class:`FurGeometry`).

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> g = build_geometry(load_scene("plane-121", {"fur.layers": 4}))
    >>> g.base.n_vertices, len(g.P) == 3 * 121, g.fins             # shells 2..4 over 121 vertices
    (121, True, False)
    """
    base = mesh if mesh is not None else mesh_from_scene(scene)
    f = scene.fur
    K, H = f.layers, f.length
    d = H / K
    heights = np.arange(K) * d
    g = FurGeometry(base=base, K=K, H=H, d=d, d_fin=f.fin_thickness or d, fins=f.fins, heights=heights,
                    hair=HairParams.from_scene(scene), opacity=f.opacity)
    from .hair import jit_params
    jit_params(g.hair)          # the pattern's opaque numbers, made here, outside any symbolic loop
    nV = base.n_vertices
    P, N, S, A, L, B, T = [], [], [], [], [], [], []
    off = 0
    for k in range(1, K):
        P.append(base.V + heights[k] * base.N); N.append(base.N); S.append(base.V)
        A.append(np.stack([np.full(nV, heights[k]), np.full(nV, d), np.zeros(nV)], 1))
        L.append(np.full(nV, k)); B.append(np.arange(nV))
        T.append(base.F + off); off += nV
    g.n_shell_faces = int(sum(len(t) for t in T))
    E = unique_edges(base.F)
    g.edges = E
    if f.fins:
        a, b = E[:, 0], E[:, 1]
        nE = len(E)
        for k in range(K):                       # fin vertices: (edge end, layer k), layer 0 on the skin
            for end in (a, b):
                P.append(base.V[end] + heights[k] * base.N[end]); N.append(base.N[end]); S.append(base.V[end])
                A.append(np.stack([np.full(nE, heights[k]), np.full(nE, g.d_fin), np.ones(nE)], 1))
                L.append(np.full(nE, k)); B.append(end)
        def vid(k, end):  # index of fin vertex
            return off + (2 * k + end) * nE + np.arange(nE)
        for k in range(K - 1):
            for tri in FIN_TRIANGLES:
                T.append(np.stack([vid(k + dk, end) for end, dk in tri], 1))
    g.P = np.concatenate(P); g.N = np.concatenate(N); g.skin = np.concatenate(S)
    g.fur = np.concatenate(A); g.layer = np.concatenate(L).astype(np.int32); g.vbase = np.concatenate(B).astype(np.int32)
    g.T = np.concatenate(T).astype(np.int32)
    return g
