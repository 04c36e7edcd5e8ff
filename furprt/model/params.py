"""The choices of the method's and the ground truth's parameters that several layers name, defined once.

The scene schema (:mod:`furprt.model.spec`), the CLI, the ground truth, the method and the
reports import these instead of spelling them.

Examples
--------
>>> MODES, TAUS
(('direct', 'full'), ('traced', 'planar'))
>>> PAPER_CONFIG
{'subset': '1,4,7,10,13,16', 'poly_order': 3}
"""
from __future__ import annotations

__all__ = ["MODES", "TAUS", "PAPER_SUBSET", "PAPER_LAYERS", "PAPER_POLY_ORDER", "PAPER_CONFIG"]

#: The ground truths: single scattering (``direct``) and every bounce (``full``).
MODES = ("direct", "full")
#: The fur attenuation modes of the transfer: ``traced`` through the shells, or ``planar``.
TAUS = ("traced", "planar")
#: The paper's configuration: the 1-based layers computed and fitted, and the polynomial order.
PAPER_LAYERS = (1, 4, 7, 10, 13, 16)
PAPER_SUBSET = ",".join(map(str, PAPER_LAYERS))
PAPER_POLY_ORDER = 3
#: The paper's configuration as a result row names it (``subset`` text, ``poly_order``).
PAPER_CONFIG = {"subset": PAPER_SUBSET, "poly_order": PAPER_POLY_ORDER}
