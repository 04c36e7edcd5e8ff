"""Compare any two images with the study's masked, noise-aware metrics (``furprt compare``).

``compare_images(a, b, var_a=None, var_b=None, mask=None)`` measures image ``b`` against
image ``a`` (the reference) with :func:`furprt.reports.metrics.compute` (the very functions a
study uses: every metric, the noise floor, the noise-corrected value with its standard error,
"at the noise floor") and :func:`furprt.reports.metrics.z_map`, plus the mean ratio B/A of the
two images' luminance over the compared pixels with its confidence interval. The result
(:class:`Comparison`) prints as text, as JSON, and writes a one-page HTML view with the EXR of
the signed difference and of the z map (:func:`write_comparison`).

Noise: ``var_a`` and ``var_b`` are the variances of the pixel means (squared standard
errors, as ``furprt gt`` and ``furprt render --groups`` write them). Without either, the noise
is unknown: every metric is reported raw only (no floor, no correction, no z). With one of
them, the other image is taken as noise-free, and the result says so.

The pixels compared: ``mask`` where given (non-zero = compared), else the images' coverage
where they carry one (:class:`furprt.reports.metrics.Image`), else the pixels where either
image is non-zero (:func:`furprt.reports.metrics.object_mask`).
"""
from __future__ import annotations

import html as _h
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from furprt.errors import InputError, ParameterError
from furprt.imaging import luminance
from furprt.io import atomic_write_bytes, atomic_write_json, atomic_write_text, read_radiance_image, write_exr

from . import ci
from .html import _asset, _img_payload, _png_uri
from .metrics import HIGHER_IS_BETTER, METRICS, Image, MetricValue, compute, object_mask, z_map


__all__ = ["Comparison", "compare_images", "write_comparison", "read_compare_inputs", "RATIO_LEVEL"]

#: Two-sided confidence level of the mean ratio's interval (normal approximation).
RATIO_LEVEL = 0.95
_Z95 = 1.959963984540054
#: Metrics whose value needs the images' noise to mean anything beyond "raw": z_pass (its z)
#: and the corrected ones; the others (SSIM, FLIP, Delta E) are reported raw without a floor.
_NEEDS_NOISE = {"z_pass"}


@dataclass
class Comparison:
    """The comparison of image B against image A (the reference).

    Attributes
    ----------
    metrics : dict of name -> MetricValue (:func:`furprt.reports.metrics.compute` of B against A).
    mask : (H, W) bool, the pixels compared.
    mask_source : how the mask was chosen (``"given"``, ``"coverage"``, ``"non-zero pixels"``).
    noise : ``"known"`` (both variances), ``"A only"`` / ``"B only"`` (the other taken as
        noise-free), or ``"unknown"`` (neither: raw values only, no z map).
    ratio : the mean luminance ratio B/A over the mask: ``value``, ``se``, ``ci`` (low, high) at
        :data:`RATIO_LEVEL` (None without noise), ``channels`` (the per-channel ratios).
    difference : (H, W, 3) B - A (linear, signed).
    z : (H, W) z of B's luminance against A's (0 outside the mask), or None when the noise is unknown.
    a, b : the two images (:class:`~furprt.reports.metrics.Image`).
    names : labels of A and B (file names on the command line).

    Examples
    --------
    >>> import numpy as np
    >>> a = np.full((4, 4, 3), 0.5)
    >>> c = compare_images(a, a * 1.1, var_a=np.full_like(a, 1e-4), var_b=np.full_like(a, 1e-4))
    >>> c.noise, c.pixels, round(c.ratio["value"], 3)
    ('known', 16, 1.1)
    """
    metrics: dict
    mask: np.ndarray
    mask_source: str
    noise: str
    ratio: dict
    difference: np.ndarray
    z: np.ndarray | None
    a: Image = field(repr=False)
    b: Image = field(repr=False)
    names: tuple = ("A", "B")

    @property
    def pixels(self) -> int:
        """Number of pixels compared."""
        return int(self.mask.sum())

    @property
    def noise_known(self) -> bool:
        """Whether both images' variances are known (the corrected metrics and z need them)."""
        return self.noise != "unknown"

    def metric_entry(self, mv: MetricValue) -> dict:
        """One metric as plain data; without noise only the raw value (the rest None).

        Parameters
        ----------
        mv : MetricValue
            One of this comparison's metrics.

        Returns
        -------
        dict
            ``value``, ``noise_floor``, ``corrected``, ``se``, ``at_floor``, ``upper``, ``significance``,
            ``display``, ``higher_is_better`` and the metric's ``info_*`` figures.
        """
        d = {"value": mv.value, "noise_floor": None, "corrected": None, "se": None, "at_floor": None,
             "upper": None, "significance": None, "display": None, "higher_is_better": mv.name in HIGHER_IS_BETTER}
        if not self.noise_known:
            d["display"] = f"{mv.value:.4g} (raw; noise unknown)"
            return d
        d["noise_floor"] = mv.noise_floor
        if mv.corrected is not None:
            d.update(corrected=mv.corrected, se=None if mv.se is None or not math.isfinite(mv.se) else mv.se,
                     at_floor=bool(mv.at_floor), upper=mv.upper, significance=mv.significance)
        d["display"] = mv.display()
        d.update({f"info_{k}": v for k, v in mv.info.items()})
        return d

    def summary(self) -> dict:
        """Everything the text shows, as JSON-ready data (``furprt compare --json``).

        Returns
        -------
        dict
            The images' names and shape, the pixels compared and their mask, the noise and its note, each
            metric (:meth:`metric_entry`), the mean ratio B/A and the mean ``|z|``.
        """
        H, W = self.mask.shape
        return {"a": str(self.names[0]), "b": str(self.names[1]), "shape": [H, W, 3], "pixels": self.pixels,
                "frame_pixels": H * W, "mask": self.mask_source, "noise": self.noise,
                "noise_note": self._noise_note(), "metrics": {k: self.metric_entry(v) for k, v in self.metrics.items()},
                "mean_ratio_b_over_a": self.ratio, "mean_abs_z": (float(np.mean(np.abs(self.z[self.mask])))
                                                                  if self.z is not None else None)}

    def _noise_note(self) -> str:
        return {"known": "both images' variances given: noise floors and corrected values count both",
                "A only": "no variance of B given: B taken as noise-free",
                "B only": "no variance of A given: A taken as noise-free",
                "unknown": "noise unknown (no variance images): raw values only, no noise floor, no correction, "
                           "no z map; pass --var-a / --var-b"}[self.noise]

    def text(self) -> str:
        """The human summary: each metric, its value, corrected value ± SE or "at the noise floor",
        the mean ratio B/A with its interval, the pixels used and where they come from.

        Returns
        -------
        str
            Several lines.
        """
        H, W = self.mask.shape
        lines = [f"B = {self.names[1]}", f"  against A = {self.names[0]}",
                 f"pixels compared: {self.pixels} of {H * W} ({self.mask_source}); {self._noise_note()}",
                 f"{'metric':14s} {'value':>11s} {'noise floor':>12s}  corrected"]
        for name, mv in self.metrics.items():
            e = self.metric_entry(mv)
            floor = "-" if e["noise_floor"] is None else f"{e['noise_floor']:.4g}"
            if not self.noise_known:
                corr = "(noise unknown)"
            elif mv.corrected is None:
                corr = "(no correction for this metric)"
            else:
                corr = mv.display()
            lines.append(f"{name:14s} {mv.value:11.4g} {floor:>12s}  {corr}")
        r = self.ratio
        if r["ci"] is not None:
            lo, hi = r["ci"]
            lines.append(f"mean ratio B/A (luminance): {r['value']:.5g}, {RATIO_LEVEL:.0%} CI [{lo:.5g}, {hi:.5g}] "
                         f"(± {r['se']:.2g} SE)")
        else:
            lines.append(f"mean ratio B/A (luminance): {r['value']:.5g} (no interval: noise unknown)")
        return "\n".join(lines)


def _image(x, var, what: str) -> Image:
    if isinstance(x, Image):
        if var is not None:
            raise ParameterError(f"{what}: give its variance in the Image or as var_{what[-1].lower()}, not both")
        return x
    return Image(np.asarray(x, np.float64), None if var is None else np.asarray(var, np.float64))


def _ratio(a: Image, b: Image, mask: np.ndarray, noise: bool) -> dict:
    """Mean luminance ratio B/A over ``mask``, its standard error and interval (delta method, the
    two images independent): var(R) = R^2 (var S_B / S_B^2 + var S_A / S_A^2), S = sum of Y."""
    ya, yb = luminance(a.mean)[mask], luminance(b.mean)[mask]
    sa, sb = float(ya.sum()), float(yb.sum())
    chans = [float(b.mean[mask][:, c].sum() / a.mean[mask][:, c].sum()) if a.mean[mask][:, c].sum() != 0
             else float("nan") for c in range(3)]
    if sa == 0:
        return {"value": float("nan"), "se": None, "ci": None, "level": RATIO_LEVEL, "channels": chans,
                "note": "A's luminance sums to 0 over the compared pixels"}
    r = sb / sa
    out = {"value": r, "se": None, "ci": None, "level": RATIO_LEVEL, "channels": chans}
    if noise:
        va, vb = float(a.variance_lum[mask].sum()), float(b.variance_lum[mask].sum())
        rel = vb / sb ** 2 if sb != 0 else 0.0
        se = abs(r) * math.sqrt(rel + va / sa ** 2) if sb != 0 else math.sqrt(vb) / abs(sa)
        out.update(se=se, ci=[r - _Z95 * se, r + _Z95 * se])
    return out


def _check_pair(A, B, names) -> None:
    """Refuse images of different sizes, negative or non-finite variances and non-finite values."""
    if A.mean.shape != B.mean.shape:
        raise InputError(f"image shapes differ: A {names[0]} is {A.mean.shape[1]} x {A.mean.shape[0]} "
                         f"{tuple(A.mean.shape)}, B {names[1]} is {B.mean.shape[1]} x {B.mean.shape[0]} "
                         f"{tuple(B.mean.shape)}; expected the same size")
    for lab, im, nm in (("A", A, names[0]), ("B", B, names[1])):
        if im.var is not None and (not np.all(np.isfinite(im.var)) or np.any(im.var < 0)):
            raise InputError(f"variance of {lab} ({nm}): expected finite, non-negative values")
        if not np.all(np.isfinite(im.mean)):
            raise InputError(f"image {lab} ({nm}): {int(np.sum(~np.isfinite(im.mean)))} non-finite values")


def _compare_mask(A, B, mask) -> tuple:
    """The pixels compared (the given ``mask``, else the images' coverage or non-zero pixels) and where
    they came from; an empty one is refused."""
    H, W = A.mean.shape[:2]
    if mask is not None:
        m = np.asarray(mask)
        if m.ndim == 3:
            m = np.any(m != 0, axis=-1)
        if m.shape != (H, W):
            raise InputError(f"mask shape {m.shape[:2]} differs from the images' {(H, W)}")
        m, source = m != 0, "given"
    else:
        m = object_mask(A, B)
        source = "coverage" if (A.coverage is not None or B.coverage is not None) else "non-zero pixels of either image"
    if not m.any():
        raise ParameterError(f"no pixels to compare: the mask ({source}) is empty",
                             hint="give --mask, or images with non-zero pixels")
    return m, source


def compare_images(a, b, var_a=None, var_b=None, mask=None, *, names=("A", "B"), seed: int = 0) -> Comparison:
    """Compare image ``b`` against image ``a`` (the reference) as a study does.

    Parameters
    ----------
    a, b : (H, W, 3) linear RGB arrays, or :class:`~furprt.reports.metrics.Image` (which may
        carry its variance, luminance variance and coverage).
    var_a, var_b : (H, W, 3) variances of the pixel means, optional (see the module docstring
        for what is reported without them).
    mask : (H, W), optional; its non-zero pixels are compared. Default: coverage where an
        image carries one, else the pixels where either image is non-zero.
    names : labels of A and B for the text and the HTML page.
    seed : seed of the noise draws behind the SSIM, FLIP and Delta E floors.

    Returns
    -------
    Comparison

    Raises
    ------
    InputError
        Shapes that differ (both named), non-finite values, negative variances.
    ParameterError
        An empty mask.

    Examples
    --------
    >>> import numpy as np
    >>> a = np.full((8, 8, 3), 0.5)
    >>> c = compare_images(a, 1.02 * a, np.full_like(a, 1e-4), np.full_like(a, 1e-4))
    >>> round(c.ratio["value"], 4), c.pixels, c.mask_source
    (1.02, 64, 'non-zero pixels of either image')
    >>> round(c.metrics["rmse"].value, 4)
    0.01
    """
    A, B = _image(a, var_a, "image A"), _image(b, var_b, "image B")
    _check_pair(A, B, names)
    m, source = _compare_mask(A, B, mask)
    has_a, has_b = A.var is not None or A.var_lum is not None, B.var is not None or B.var_lum is not None
    noise = {(True, True): "known", (True, False): "A only", (False, True): "B only", (False, False): "unknown"}[
        (has_a, has_b)]
    names_ = [n for n in METRICS if noise != "unknown" or n not in _NEEDS_NOISE]
    with np.errstate(invalid="ignore"):     # a pixel with no variance and a difference has z = +-inf (z_std nan)
        metrics = compute(B, A, names_, mask=m, seed=seed)
    z = np.where(m, z_map(B, A), 0.0) if noise != "unknown" else None
    return Comparison(metrics, m, source, noise, _ratio(A, B, m, noise != "unknown"), B.mean - A.mean, z, A, B,
                      tuple(str(n) for n in names))


# ---------------------------------------------------------------------------- files

def _read(path, what: str) -> np.ndarray:
    """An EXR (or .hdr / .pfm) image through the project's checked reader; negative values allowed,
    non-finite ones refused (naming the file)."""
    x = read_radiance_image(path, allow_nonfinite=True, allow_negative=True)
    bad = ~np.isfinite(x)
    if bad.any():
        raise InputError(f"{path}: {int(bad.sum())} non-finite values (NaN or Inf) in {what}; expected finite values")
    return x


def read_compare_inputs(a, b, var_a=None, var_b=None, mask=None) -> dict:
    """The arrays of ``furprt compare``'s files (each read and checked, damaged files named).

    Parameters
    ----------
    a, b : paths of the reference and the image compared (EXR, PFM, NPY, NPZ, PNG).
    var_a, var_b : paths of their per-pixel variances (optional).
    mask : path of a mask image (optional; non-zero = compared).

    Returns
    -------
    dict with ``a``, ``b``, ``var_a``, ``var_b``, ``mask`` (None where no file was given).
    """
    out = {"a": _read(a, "image A"), "b": _read(b, "image B")}
    for k, p, what in (("var_a", var_a, "the variance of A"), ("var_b", var_b, "the variance of B"),
                       ("mask", mask, "the mask")):
        out[k] = None if p is None else _read(p, what)
    for k, p in (("var_a", var_a), ("var_b", var_b), ("mask", mask)):
        if out[k] is not None and out[k].shape[:2] != out["a"].shape[:2]:
            raise InputError(f"{p}: {k.replace('_', ' ')} is {out[k].shape[1]} x {out[k].shape[0]}; "
                             f"the images are {out['a'].shape[1]} x {out['a'].shape[0]}")
    return out


def _signed_colour(x: np.ndarray, vmax: float) -> np.ndarray:
    from matplotlib import colormaps
    t = np.clip(np.nan_to_num(x / vmax, posinf=1.0, neginf=-1.0), -1, 1)
    return colormaps["RdBu_r"](0.5 + 0.5 * t)[..., :3]


def _colour_bar(vmax: float, label: str) -> str:
    bar = _signed_colour(np.tile(np.linspace(-vmax, vmax, 256), (12, 1)), vmax)
    return (f'<div class="cbar"><img alt="colour bar" src="{_png_uri(bar)}" style="width:210px;height:12px">'
            f'<div class="cap">{-vmax:.3g} &nbsp; 0 &nbsp; +{vmax:.3g}: {_h.escape(label)}</div></div>')


def _summary_rows(c: Comparison, s: dict) -> list[str]:
    """The summary table's rows: each metric's raw value, noise floor and corrected value ± SE."""
    E = _h.escape
    rows = []
    for name, e in s["metrics"].items():
        floor = "" if e["noise_floor"] is None else f"{e['noise_floor']:.4g}"
        if not c.noise_known:
            corr = "noise unknown"
        elif e["corrected"] is None:
            corr = "no correction for this metric"
        else:
            corr = e["display"]
        rows.append(f"<tr><td>{E(name)}</td><td>{e['value']:.4g}</td><td>{floor}</td><td>{E(corr)}</td></tr>")
    return rows


def _comparison_page(c: Comparison, s: dict) -> str:
    """The comparison's page (``index.html``): summary, ratio, the A/B toggle, difference and z maps."""
    E = _h.escape
    a, b, m = c.a.mean, c.b.mean, c.mask
    norm = 1.0 / max(float(np.percentile(luminance(a)[m], 99)), 1e-6)
    yd = luminance(c.difference)
    dmax = float(np.percentile(np.abs(yd[m]), 99)) or float(np.abs(yd[m]).max()) or 1.0
    data = {"cmp": {"gt": _img_payload(a, norm), "prt": _img_payload(b, norm)}}
    zbox = (f'<div><div class="viewport"><div class="zoomable"><img alt="z map" src="{_png_uri(ci._z_colour(c.z))}">'
            f'</div></div><div class="cap">z of luminance, B against A</div>'
            f'{_colour_bar(ci.Z_DISPLAY_RANGE, "z (3 = 3 sigma)")}</div>' if c.z is not None else
            '<div><p class="cap">no z map: the noise is unknown (no variance images)</p></div>')
    rows = _summary_rows(c, s)
    r = c.ratio
    ratio = (f"{r['value']:.5g}, {RATIO_LEVEL:.0%} CI [{r['ci'][0]:.5g}, {r['ci'][1]:.5g}]" if r["ci"] is not None
             else f"{r['value']:.5g} (no interval: noise unknown)")
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>furprt compare: {E(c.names[1])} against {E(c.names[0])}</title>
<link rel="stylesheet" href="report.css"><style>.cbar {{ margin-top: 4px; }}</style></head><body>
<h1>furprt compare</h1>
<p>A = <code>{E(c.names[0])}</code> (the reference), B = <code>{E(c.names[1])}</code>.
Pixels compared: {c.pixels} of {m.size} ({E(c.mask_source)}). {E(s['noise_note'])}.</p>
<table class="summary"><tr><th>metric</th><th>value (raw)</th><th>noise floor</th><th>corrected ± SE</th></tr>
{''.join(rows)}</table>
<p>Mean ratio B/A of luminance over the compared pixels: {E(ratio)}.</p>
<p>Exposure <input type="range" id="exposure" min="-6" max="6" step="0.5" value="0"> <span id="exposure-value">0.0</span> EV.
Key <b>T</b> toggles A/B; wheel or +/- zooms, drag pans (all images together); 0 resets.</p>
<div class="compare" data-key="cmp" data-showing="gt" data-label-a="A: {E(c.names[0])}" data-label-b="B: {E(c.names[1])}">
<div class="imgs">
<div><div class="viewport"><div class="zoomable"><canvas data-img="ab"></canvas></div></div><div class="cap ab-label">A</div>
<button class="ab-button">toggle A/B (key T)</button></div>
<div><div class="viewport"><div class="zoomable"><canvas data-img="gt"></canvas></div></div><div class="cap">A</div></div>
<div><div class="viewport"><div class="zoomable"><canvas data-img="prt"></canvas></div></div><div class="cap">B</div></div>
<div><div class="viewport"><div class="zoomable"><img alt="difference" src="{_png_uri(_signed_colour(yd, dmax))}"></div></div>
<div class="cap">B - A, luminance (signed)</div>{_colour_bar(dmax, "B - A (99th percentile of |B - A|)")}</div>
{zbox}
</div></div>
<script type="application/json" id="image-data">{json.dumps(data)}</script>
<script src="report.js"></script>
</body></html>
"""


def write_comparison(c: Comparison, out_dir) -> dict:
    """Write the comparison: ``index.html`` (one page, offline: A/B toggle, exposure, synced zoom,
    with the study report's ``report.js`` and ``report.css``), ``compare.json``,
    ``difference.exr`` (B - A, linear RGB) and, where the noise is known, ``z.exr`` (channel Y:
    z, channel mask). Every file is written atomically.

    Parameters
    ----------
    c : Comparison
    out_dir : folder (created).

    Returns
    -------
    dict of kind -> path written.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder; expected an output folder")
    m, s = c.mask, c.summary()
    page = _comparison_page(c, s)
    assets = {n: _asset(n) for n in ("report.js", "report.css")}
    out.mkdir(parents=True, exist_ok=True)
    files = {}
    meta = {"a": c.names[0], "b": c.names[1], "mask": c.mask_source, "noise": c.noise}
    files["difference"] = write_exr(out / "difference.exr", c.difference.astype(np.float32),
                                    dict(meta, quantity="B - A (linear RGB, signed)"))
    if c.z is not None:
        files["z"] = write_exr(out / "z.exr", {"Y": c.z.astype(np.float32), "mask": m.astype(np.float32)},
                               dict(meta, quantity="z = (Y_B - Y_A) / sqrt(var Y_A + var Y_B); 0 outside the mask"))
    files["json"] = atomic_write_json(out / "compare.json", s)
    for n, blob in assets.items():
        files[n] = atomic_write_bytes(out / n, blob)
    files["html"] = atomic_write_text(out / "index.html", page)
    return {k: str(v) for k, v in files.items()}
