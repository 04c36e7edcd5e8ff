"""HTML accuracy report: one folder that opens from file:// with no network.

``write_report(study_folder, out_folder)`` reads a study (results, images, speed curve, error
budget, Fig. 3 data, stability summary; file names from :mod:`furprt.reports.layout`) and
writes ``index.html`` plus ``report.js`` and ``report.css`` (package data, no CDN). Charts are
inline SVG made with matplotlib; comparison images are float data drawn on canvases, so the
exposure slider is a true exposure change of the linear images. Every error figure says what
it is (object pixels, against which ground truth, both images' noise) and a value that noise
cannot resolve is shown as "at the noise floor (< X)". Every "± x" is the total standard error
(both images' pixel noise and the transfer's own sampling over the study's transfer seeds,
:mod:`furprt.reports.study`), and the noise floor marked is the total one, where the rows have
them (rows of one seed say "transfer seed not sampled"). Every user-provided string is escaped.

The package: :mod:`.charts` (SVG charts), :mod:`.sections` (markup, no files written), :mod:`.studies`
(the sections of the studies' JSONs: length x alpha, rotation, interreflection),
:mod:`.page` (load -> pick -> render -> write), :mod:`.common` (escaping, formats, assets); the
rows singled out come from :mod:`furprt.reports.picks`.
"""
from .common import asset as _asset, img_payload as _img_payload, png_uri as _png_uri  # noqa: F401 (compare.py)
from .page import build_report, write_report

__all__ = ["write_report", "build_report"]
