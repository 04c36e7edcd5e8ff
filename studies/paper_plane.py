"""Error study of the paper's Fig. 4 plane (121 vertices, 200 samples): the paper's layer subset
against all layers, polynomial orders 0-6 and uncompressed, planar and traced tau, against both
ground truths, with the path tracer's time-to-error curve, the error budget and the report.

    python studies/paper_plane.py [-o out/paper-plane]

Interrupt it at any time: a rerun resumes where it stopped.
"""
from _paper import run

if __name__ == "__main__":
    run("plane-121", 200, "out/paper-plane", __doc__)
