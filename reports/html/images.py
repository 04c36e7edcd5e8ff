"""Every configuration's images for the report's viewer, stored beside ``index.html``.

For each ok row and each ground truth the report stores two files under ``img/``:

- ``<name>.exr``: half-float R, G, B and ``Y.se`` (the standard error of the pixel mean's
  luminance), for download (tev, any HDR viewer);
- ``<name>.js``: the same half floats for the browser (which cannot read a file next to a page
  opened from ``file://``, but can run a script): planar channels, the high bytes of every half
  then the low bytes (so that deflate finds the runs), zlib-compressed, base64, handed to
  ``furprtImage(name, payload)``. A test image's payload also holds the FLIP map (8-bit, 0..1)
  and the object mask the row's metrics used (8-bit).

The viewer decodes a payload only when its configuration is shown, so the page stays small.
The colour scales of the error maps are shared by every configuration of the report
(:func:`shared_scales`), so two configurations can be compared by eye.
"""
from __future__ import annotations

import base64
import json
import zlib

import numpy as np

from furprt.imaging import luminance
from furprt.io import write_exr

from .. import layout

__all__ = ["IMG_DIR", "encode_payload", "image_files", "baseline_files", "shared_scales", "colour_maps", "Z_RANGE"]

#: The folder (beside ``index.html``) of the viewer's images.
IMG_DIR = "img"
#: The z maps' colour range, +-Z_RANGE (sigma), the same in every report.
Z_RANGE = 4.0


def encode_payload(name: str, halves: dict, bytes8: dict | None = None) -> str:
    """The browser's form of an image: a script that hands its channels to ``furprtImage``.

    Parameters
    ----------
    name : the image's name (what the viewer asks for).
    halves : channel name -> (H, W) array, stored as IEEE half floats.
    bytes8 : channel name -> (H, W) uint8 array (a mask, a map in 1/255 steps), or None.

    Returns
    -------
    str (JavaScript).

    Examples
    --------
    >>> js = encode_payload("x", {"R": np.ones((2, 2))})
    >>> js.startswith('furprtImage("x", {') and '"channels": ["R"]' in js
    True
    """
    first = next(iter(halves.values()))
    h, w = first.shape
    planes = np.stack([np.asarray(halves[c], np.float16) for c in halves]).reshape(-1).view(np.uint16)
    split = np.concatenate([(planes >> 8).astype(np.uint8), (planes & 0xFF).astype(np.uint8)])
    doc = {"w": int(w), "h": int(h), "channels": list(halves),
           "half": base64.b64encode(zlib.compress(split.tobytes(), 9)).decode()}
    if bytes8:
        u8 = np.stack([np.asarray(bytes8[c], np.uint8) for c in bytes8]).reshape(-1)
        doc["bytes_channels"] = list(bytes8)
        doc["bytes"] = base64.b64encode(zlib.compress(u8.tobytes(), 9)).decode()
    return f"furprtImage({json.dumps(name)}, {json.dumps(doc)});\n"


def _se_lum(im) -> np.ndarray:
    v = im.variance_lum if hasattr(im, "variance_lum") else im.var_lum
    return np.sqrt(np.maximum(np.nan_to_num(np.asarray(v, np.float64)), 0.0))


def _exr_writer(channels: dict, meta: dict):
    def write(path):
        write_exr(path, {k: np.asarray(v, np.float32) for k, v in channels.items()}, meta, half=True)
    return write


def _image_entry(name, im, meta, extra8=None):
    """(files, channels) of one image: its EXR writer and its browser payload."""
    mean = np.nan_to_num(np.asarray(im.mean, np.float64))
    ch = {"R": mean[..., 0], "G": mean[..., 1], "B": mean[..., 2], "Y.se": _se_lum(im)}
    files = {f"{IMG_DIR}/{name}.exr": _exr_writer(ch, meta),
             f"{IMG_DIR}/{name}.js": encode_payload(name, ch, extra8).encode()}
    return files


def image_files(folder, rows) -> tuple[dict, dict, list]:
    """The viewer's files of every ok row and of their ground truths (direct).

    Parameters
    ----------
    folder : the study folder.
    rows : ok result rows.

    Returns
    -------
    (files: relative path -> bytes or a writer taking the path, index: row key -> {"test", "ref",
    "norm"} image names and the display scale, missing: text of each image that could not be read).
    """
    from ..metrics import flip_exposure, flip_map, object_mask
    files, index, missing, gts, norms = {}, {}, [], {}, {}
    top = folder
    for r in rows:
        folder = r.get("_folder", top)                   # a stability study's row: its case's folder
        gname = f"gt-{r['gt_hash']}-direct"
        if gname not in gts:
            gts[gname] = layout.load_image(layout.gt_image(folder, r["gt_hash"], "direct"))
            if gts[gname] is None:
                missing.append(f"ground truth {r['gt_hash']} (direct): {layout.gt_image(folder, r['gt_hash'], 'direct')}")
            else:
                files.update(_image_entry(gname, gts[gname], {"quantity": "ground truth (direct), linear RGB; "
                                                              "Y.se = standard error of the pixel's luminance",
                                                              "gt_hash": r["gt_hash"]}))
        g = gts[gname]
        t = layout.load_image(layout.config_image(folder, r["key"]))
        if t is None:
            missing.append(f"configuration {r['key']}: {layout.config_image(folder, r['key'])}")
            continue
        if g is None:
            continue
        mask = object_mask(t, g)
        if gname not in norms:
            y = luminance(g.mean)[mask]
            norms[gname] = 1.0 / max(float(np.percentile(y, 99)) if y.size else 0.0, 1e-6)
        fm = flip_map(t.mean, g.mean, flip_exposure(g.mean[mask]))
        extra = {"flip": np.clip(np.rint(np.nan_to_num(fm) * 255), 0, 255), "mask": mask.astype(np.uint8)}
        files.update(_image_entry(r["key"], t, {"quantity": "relit image (PRT), linear RGB; Y.se = standard error "
                                                "of the pixel's luminance", "key": r["key"]}, extra))
        index[r["key"]] = {"test": r["key"], "ref": gname, "norm": norms[gname]}
    return files, index, missing


def shared_scales(folder, rows, index) -> dict:
    """The error maps' colour ranges, one for every configuration of the report.

    The signed map spans +-(the 99th percentile of |Y_test - Y_ref| over the object pixels of
    every configuration pooled), the relative map the same of |Y_test - Y_ref| / Y_ref, the z map
    +-:data:`Z_RANGE`, FLIP 0..1.

    Parameters
    ----------
    folder : the study folder.
    rows : ok rows.
    index : :func:`image_files`' index.

    Returns
    -------
    dict with ``signed``, ``relative``, ``z``, ``flip`` (positive floats).
    """
    from ..metrics import object_mask
    d, rel, refs = [], [], {}
    for r in rows:
        if r["key"] not in index:
            continue
        f = r.get("_folder", folder)
        t = layout.load_image(layout.config_image(f, r["key"]))
        if r["gt_hash"] not in refs:
            refs[r["gt_hash"]] = layout.load_image(layout.gt_image(f, r["gt_hash"], "direct"))
        g = refs[r["gt_hash"]]
        m = object_mask(t, g)
        yt, yr = luminance(t.mean)[m], luminance(g.mean)[m]
        d.append(np.abs(yt - yr))
        ok = yr > 0
        rel.append(np.abs(yt[ok] - yr[ok]) / yr[ok])

    def p99(xs):
        a = np.concatenate(xs) if xs else np.zeros(0)
        a = a[np.isfinite(a)]
        v = float(np.percentile(a, 99)) if a.size else 0.0
        return v if v > 0 else 1.0
    return {"signed": p99(d), "relative": p99(rel), "z": Z_RANGE, "flip": 1.0}


def colour_maps() -> dict:
    """The viewer's colour maps as 256-entry sRGB tables (hex), from matplotlib: ``signed``
    (RdBu_r), ``sequential`` (magma), ``false`` (viridis, the false colour of luminance).

    Returns
    -------
    dict of name -> 1536-character hex string.

    Examples
    --------
    >>> len(colour_maps()["signed"])
    1536
    """
    from matplotlib import colormaps
    out = {}
    for name, cmap in (("signed", "RdBu_r"), ("sequential", "magma"), ("false", "viridis")):
        lut = np.rint(colormaps[cmap](np.linspace(0, 1, 256))[:, :3] * 255).astype(np.uint8)
        out[name] = lut.tobytes().hex()
    return out


def baseline_files(base_folder, pairs, index) -> tuple[dict, list]:
    """The baseline's relit image of each compared configuration, named ``base-<key>``.

    Parameters
    ----------
    base_folder : the baseline results folder.
    pairs : :func:`furprt.reports.html.baseline.regressions`' pairs.
    index : :func:`image_files`' index; each compared entry gains ``base`` (the image's name).

    Returns
    -------
    (files, missing) as in :func:`image_files`.
    """
    files, missing = {}, []
    for p in pairs:
        new, old = p["new"]["key"], p["old"]["key"]
        if new not in index:
            continue
        im = layout.load_image(layout.config_image(base_folder, old))
        if im is None:
            missing.append(f"configuration {old}: {layout.config_image(base_folder, old)}")
            continue
        name = f"base-{old}"
        files.update(_image_entry(name, im, {"quantity": "the baseline's relit image (PRT), linear RGB", "key": old,
                                             "folder": str(base_folder)}))
        index[new]["base"] = name
    return files, missing
