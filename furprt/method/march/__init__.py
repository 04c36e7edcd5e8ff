"""The one fur marcher: every crossing of the fur mesh (shells and fins) along a batch of rays.

Traced tau (``transfer``) and the relighting renderer's primary visibility (``relight.View``)
both call :func:`march`. It finds the same crossings as the ground truth's shadow rays and the
old wavefront loop (closest hit, then continue from ``t + eps`` along the ray, with
``eps = RAY_EPS * d``), without a cap: a ray is marched until it leaves the fur for good, and
the count of rays that could not be finished is reported (``stats['truncated']``, always 0
unless a budget is given).

How (measured on the bunny, see ``benchmarks/results/prt.md``): one Embree BVH over all
stacked shells is a worst case (the boxes of layers a few thousandths apart all overlap, and
every crossing query re-traverses from the root: about 6 M queries/s against 30 M/s on the
skin). The marcher therefore walks the fur's own cell complex analytically:

* cell (f, s): the slab between layers s and s + 1 over base face f, bounded by the two layer
  triangles and three wall quads, each split into the fin triangles of
  ``geometry.FIN_TRIANGLES``; three tetrahedra per cell, so that the cells tile the fur volume
  (``table.py``: the cell table).
* a ray inside a cell leaves it through the face of smallest t among its 8 triangles (ray /
  triangle tests, no BVH); a layer triangle is a shell crossing, a wall triangle a fin crossing
  when the scene has fins (else a virtual wall), and the ray moves to the cell beyond
  (``kernels.py``).
* a ray from a mesh vertex (precompute) finds its first cell among the cells around the vertex;
  any other ray, a ray that left the fur through the top shell or an open boundary, and a ray
  in a cell flagged unsafe ask Embree for the next crossing: the envelope (top shell and
  boundary walls) when outside the fur (a camera ray from outside the box around every cell
  starts so), the whole fur mesh otherwise (``cells.py``: the cell complex).
* a cell is safe when no other triangle can lie inside it (``analysis.py``: the safety analysis
  and its disk cache); an unsafe cell whose tetrahedra are still positive is walked with the
  fur triangles that enter it tested at every step, the others fall back to Embree queries.
* ``driver.py`` runs the kernels in rounds and writes the per-crossing records;
  ``embree.py`` is the Embree-only comparison path.

The modules, in import order: ``table`` <- ``analysis`` <- ``cells`` <- ``state`` <- ``kernels``
<- ``driver``; ``embree`` stands alone.
"""
from __future__ import annotations

from ...model.optics import RAY_EPS
from .analysis import MAX_INTRUDERS, cell_analysis      # (the default cap: build_cells(max_intruders=) for another)
from .cells import CellComplex, build_cells, fur_cells, kept_cells, use_cells
from .driver import Crossings, MarchResult, march
from .embree import fur_hit_attributes, march_embree

__all__ = ["march", "march_embree", "fur_hit_attributes", "Crossings", "MarchResult", "RAY_EPS", "fur_cells",
           "build_cells", "kept_cells", "use_cells", "CellComplex", "cell_analysis", "MAX_INTRUDERS"]
