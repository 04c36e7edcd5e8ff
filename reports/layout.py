"""The layout of a study folder: the one module that spells its file names.

::

    STUDY/
      study.json              the sweep, the settings, provenance
      results.jsonl           one row per configuration (also results.csv, results.json)
      images/<key>.npz        the relit image of a row: mean, var, var_lum, coverage
      images/gt-<hash>-<mode>.npz   a ground truth: mean, var, var_lum, coverage (if any)
      speed.json              the path tracer's time-to-error curve(s)
      budget.json             the error budget
      fig3.json               the paper's Fig. 3 data
      stability/<case>/       the stability study, one study folder per case
      report/                 the HTML report

A check's output (``furprt check --out DIR``, :mod:`furprt.reports.check_results`) is a results folder
of its own, recognised by its ``check.json`` (:data:`CHECK_JSON`).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from furprt.errors import InputError
from furprt.io import atomic_write_npz, load_npz_checked

from .metrics import Image, object_mask


__all__ = ["STUDY_JSON", "RESULTS", "SPEED_JSON", "BUDGET_JSON", "FIG3_JSON", "STABILITY", "REPORT", "CHECK_JSON",
           "images_dir", "config_image", "gt_image", "save_image", "load_image", "load_images"]

STUDY_JSON = "study.json"
RESULTS = "results.jsonl"
SPEED_JSON = "speed.json"
BUDGET_JSON = "budget.json"
FIG3_JSON = "fig3.json"
STABILITY = "stability"
REPORT = "report"
#: The file that makes a folder a check's output.
CHECK_JSON = "check.json"


def images_dir(folder) -> Path:
    """The folder of a study's images (``FOLDER/images``).

    Parameters
    ----------
    folder : the study folder.

    Returns
    -------
    pathlib.Path

    Examples
    --------
    >>> images_dir("st").as_posix()
    'st/images'
    """
    return Path(folder) / "images"


def config_image(folder, key: str) -> Path:
    """The relit image of the row with ``key``.

    Parameters
    ----------
    folder : the study folder.
    key : the row's ``key``.

    Returns
    -------
    pathlib.Path ``FOLDER/images/KEY.npz``.

    Examples
    --------
    >>> config_image("st", "0123456789abcdef").as_posix()
    'st/images/0123456789abcdef.npz'
    """
    return images_dir(folder) / f"{key}.npz"


def gt_image(folder, gt_hash: str, mode: str) -> Path:
    """The ground truth of a scene (by the hash of what changes its image) and mode.

    Parameters
    ----------
    folder : the study folder.
    gt_hash : the rows' ``gt_hash``.
    mode : ``direct`` or ``full``.

    Returns
    -------
    pathlib.Path ``FOLDER/images/gt-HASH-MODE.npz``.

    Examples
    --------
    >>> gt_image("st", "ab", "full").name
    'gt-ab-full.npz'
    """
    return images_dir(folder) / f"gt-{gt_hash}-{mode}.npz"


def save_image(path, image) -> Path:
    """Store a :class:`furprt.reports.metrics.Image` (atomically, with a digest).

    Parameters
    ----------
    path : the .npz to write.
    image : the Image (mean as float32; var, var_lum, coverage where given).

    Returns
    -------
    pathlib.Path written.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from furprt.reports.metrics import Image
    >>> p = save_image(pathlib.Path(tempfile.mkdtemp()) / "x.npz", Image(np.ones((2, 2, 3))))
    >>> load_image(p).mean.shape
    (2, 2, 3)
    """
    arrays = {"mean": np.asarray(image.mean, np.float32)}
    for k in ("var", "var_lum", "coverage"):
        a = getattr(image, k)
        if a is not None:
            arrays[k] = np.asarray(a, np.float32)
    return atomic_write_npz(path, **arrays)


def load_image(path):
    """A stored image as a :class:`furprt.reports.metrics.Image`, or None when missing or corrupt.

    Parameters
    ----------
    path : the .npz (:func:`save_image`).

    Returns
    -------
    Image or None.

    Examples
    --------
    >>> load_image("/nonexistent/x.npz") is None
    True
    """
    d = load_npz_checked(path, ("mean",))
    if d is None:
        return None
    return Image(d["mean"], d.get("var"), d.get("var_lum"), d.get("coverage"))


def load_images(row: dict, folder=None, mode: str = "direct") -> dict:
    """The images behind a result row, as numpy arrays.

    Parameters
    ----------
    row : a result row (``Study.rows()`` / ``results.json``).
    folder : the study folder; default the folder the row was written in (``row["study_folder"]``).
    mode : which ground truth ("direct" or "full").

    Returns
    -------
    dict with ``test`` (H, W, 3), ``test_var`` (H, W, 3) and ``test_var_lum`` (H, W) of the relit
    image, ``reference``, ``ref_var``, ``ref_var_lum`` of the ground truth, and ``mask`` (H, W)
    the object pixels the row's metrics were computed over.

    Examples
    --------
    >>> import furprt
    >>> st = furprt.Study(["sphere"], out=__import__("tempfile").mkdtemp(), subsets="1,4,7,10,13,16", poly_orders=[1],
    ...                   sh_bands=[2], samples=[16], gt_spp=4, resolution=[8, 8], modes=["direct"], progress=False)
    >>> row = st.run()[0]
    >>> im = furprt.load_images(row)
    >>> im["test"].shape, im["reference"].shape, im["mask"].dtype
    ((8, 8, 3), (8, 8, 3), dtype('bool'))
    """
    folder = Path(folder or row.get("study_folder") or ".")
    t = load_image(config_image(folder, row["key"]))
    g = load_image(gt_image(folder, row["gt_hash"], mode))
    if t is None or g is None:
        raise InputError(f"{folder}: the images of row {row['key']} ({mode}) are missing or damaged")
    return {"test": t.mean, "test_var": t.var, "test_var_lum": t.var_lum, "reference": g.mean, "ref_var": g.var,
            "ref_var_lum": g.var_lum, "mask": object_mask(t, g)}
