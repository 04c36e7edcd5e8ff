"""Error study of the paper's Fig. 5 bunny (986 vertices, 800 samples): the paper's layer subset
against all layers, polynomial orders 0-6 and uncompressed, planar and traced tau, against both
ground truths, with the path tracer's time-to-error curve, the error budget and the report.

    python studies/paper_bunny.py [-o out/paper-bunny]

Interrupt it at any time: a rerun resumes where it stopped.
"""
from _paper import run

if __name__ == "__main__":
    run("bunny-1000", 800, "out/paper-bunny", __doc__)
