"""Every column a study row can have: its name, meaning, unit, and which pixels and reference it is over.

A study row (``results.jsonl``, ``results.csv``, ``results.json``, :meth:`Study.rows`,
:meth:`Study.dataframe`) is flat. Its metric columns follow one naming rule, for every metric
``M`` of :data:`furprt.reports.metrics.METRICS` against every reference ``R`` (``direct``,
``full``):

* ``R_M`` is the metric's **best** value: the noise-corrected one where the metric has one
  (rmse, relmse, psnr: :data:`~furprt.reports.metrics.CORRECTED`), else the value as measured;
* ``R_M_raw`` is the value as measured (noise included), only for metrics with a corrected value;
* a suffix belongs to the column it is appended to: ``R_M_se`` is the standard error of
  ``R_M``, ``R_M_raw_floor`` the noise floor of ``R_M_raw`` (what the raw value reads when the
  images differ only by noise), ``R_M_floor`` the noise floor of a metric without a corrected
  value, ``R_M_floor_se`` the standard error of that floor; the raw value has no standard
  error, so there is no ``R_M_raw_se``; for RMSE, ``R_rmse_mse`` is the noise-corrected MSE
  and ``R_rmse_mse_se`` its standard error;
* the transfer's own sampling (:mod:`furprt.reports.study`, ``seed_replicates`` N), for a metric
  with a corrected value (the others have no standard error and are measured at one seed): ``R_M_seed_sd``
  is the standard deviation of ``R_M`` over the N transfer seeds (same view), ``R_M_total_se``
  the total standard error of ``R_M``, sqrt(``R_M_se``^2 + ``R_M_seed_sd``^2); the ``_total_``
  columns ``R_M_total_significance``, ``R_M_total_at_floor``, ``R_M_total_upper`` and
  ``R_M_total_display`` are ``_significance`` ... ``_display`` judged against the total (the
  ones every table and claim uses); ``R_rmse_mse_seed_sd`` and ``R_rmse_mse_total_se`` belong
  to ``R_rmse_mse``. With N = 1 the seed SD and total SE are NaN (not estimated);
* ``R_M_frame...``: the same columns over the whole frame (background included) instead of the
  object's pixels (RMSE always; every metric with ``whole_frame=True``).

No column name ends in ``_corrected``: rows written before this rule (row format 2, where
``R_M`` was the raw value and ``R_M_corrected`` the corrected one) are translated on read by
:func:`upgrade_row` (same quantities, new names; nothing is measured again).

``furprt keys --columns`` prints :data:`COLUMNS` (``--markdown``, ``--json``).

>>> sorted(c for c in names(refs=["direct"], metrics=["rmse"]) if c.startswith("direct_rmse"))[:4]
['direct_rmse', 'direct_rmse_at_floor', 'direct_rmse_display', 'direct_rmse_frame']
>>> upgrade_row({"direct_rmse": 0.2, "direct_rmse_corrected": 0.1, "direct_rmse_floor": 0.05})
{'direct_rmse': 0.1, 'direct_rmse_raw': 0.2, 'direct_rmse_raw_floor': 0.05, 'row_format': 2}
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from furprt.errors import ParameterError
from furprt.model.params import MODES

from .metrics import CORRECTED, DETECT_SIGMAS, HIGHER_IS_BETTER, METRICS, MetricValue


__all__ = ["SLICE_KEYS", "Column", "COLUMNS", "ROW_FORMAT", "REFS", "WHEN", "OVER", "metric_fields", "seed_fields", "names",
           "row_names", "upgrade_row", "as_table"]

#: The parameters the report's slice selectors filter every chart by (a chart point carries them as
#: data attributes: the error charts, the Pareto fronts and the compression chart).
SLICE_KEYS = ("scene_name", "tau", "alpha", "sh_bands", "samples", "subset", "poly_order")

#: The naming of the row's columns (written into every row as ``row_format``).
ROW_FORMAT = 3
#: The references a metric column can be against (``{ref}`` in a column's name).
REFS = MODES
#: When a column is present.
WHEN = {
    "always": "every row (measured or invalid)",
    "ok": "every measured row (status ok)",
    "vertices": "measured rows with transfer_at = vertices",
    "points": "measured rows with transfer_at = points",
    "metric": "measured rows of a study computing the metric (all metrics by default, `--metrics`)",
    "whole_frame": "measured rows of a study with whole_frame (`--whole-frame`), for the metrics it computes",
    "compress": "measured rows with a compress setting (`--compress`, vertices transfer)",
}


@dataclass(frozen=True)
class Column:
    """One column of a study row.

    Parameters
    ----------
    name : the column's name; ``{ref}`` stands for each reference (direct, full).
    meaning : what it holds.
    unit : its unit ("1" for a pure number, "" for text).
    over : the pixels and the reference it is computed over ("" for a column that is no measurement).
    when : when it is present, a key of :data:`WHEN`.
    metric : the metric it belongs to (for ``when`` = "metric" or "whole_frame"), else None.
    """
    name: str
    meaning: str
    unit: str
    over: str
    when: str
    metric: str | None = None

    def expand(self, refs=REFS) -> list[str]:
        """The concrete names: one per reference where the name has ``{ref}``.

        Parameters
        ----------
        refs : sequence of str
            The references (default :data:`REFS`, the ground-truth modes).

        Returns
        -------
        list of str

        Examples
        --------
        >>> c, k = Column("{ref}_rmse", "RMSE", "radiance", "object pixels", "metric"), Column("key", "key", "", "", "always")
        >>> c.expand(("direct", "full")), k.expand()
        (['direct_rmse', 'full_rmse'], ['key'])
        """
        return [self.name.format(ref=r) for r in refs] if "{ref}" in self.name else [self.name]

    def as_dict(self) -> dict:
        """The column's description as ``furprt keys --columns --json`` lists it.

        Returns
        -------
        dict
            ``name``, ``meaning``, ``unit``, ``over``, ``when``, ``metric``.
        """
        return {"name": self.name, "meaning": self.meaning, "unit": self.unit, "over": self.over, "when": self.when,
                "metric": self.metric}


_OBJ = "object pixels, {ref} GT"
_FRAME = "whole frame, {ref} GT"
_RAD = "radiance"
#: What the ``over`` words mean.
OVER = {"object pixels": "the union of both images' coverage (some camera ray hits the skin or the fur)",
        "whole frame": "every pixel of the frame, background included",
        "{ref} GT": "against the direct (single scattering) or full (all bounces) ground truth",
        "radiance": "linear RGB radiance, as the images store it"}

#: metric -> (what its value is, unit, {info key: (column suffix, meaning, unit)})
_METRIC_DOC = {
    "rmse": ("RMSE of linear RGB over pixels and channels", _RAD,
             {"mse_corrected": ("mse", "noise-corrected MSE (mean squared error minus both images' mean variance; "
                                       "may be negative); <P> is its square root (0 where it is negative)",
                                "radiance^2"),
              "mse_se": ("mse_se", "standard error of <P>_mse", "radiance^2")}),
    "relmse": ("relative MSE: mean of w (x - r)^2 with w = 1 / (r^2 + 0.01 m^2), m the reference's object mean",
               "1", {}),
    "psnr": ("PSNR: 20 log10(peak / RMSE), peak = the reference's 99.9th percentile over the pixels", "dB",
             {"peak": ("peak", "the PSNR's peak: the reference's 99.9th percentile over the pixels", _RAD)}),
    "ssim": ("SSIM of the linear images (data range = the PSNR's peak), averaged over the pixels", "1", {}),
    "flip": ("HDR-FLIP error, mean of the error map over the pixels", "1",
             {"start_exposure": ("start_exposure", "FLIP's start exposure (from the reference's pixels compared)",
                                 "EV"),
              "stop_exposure": ("stop_exposure", "FLIP's stop exposure", "EV"),
              "num_exposures": ("num_exposures", "FLIP's number of exposures", "1")}),
    "delta_e_2000": ("CIE Delta E 2000 (CIELAB from linear sRGB, D65, after a common exposure)", "Delta E 2000", {}),
    "z_pass": ("fraction of pixels whose luminance z = (Y_x - Y_r) / sqrt(vY_x + vY_r) is below 3 in magnitude", "1",
               {"mean_z": ("mean_z", "mean of z over the pixels (0 without bias)", "1"),
                "mean_z_bound": ("mean_z_bound", "the bound of |mean z| noise alone keeps under: 4 / sqrt(pixels)",
                                 "1"),
                "z_std": ("z_std", "standard deviation of z (1 when the variances are right)", "1"),
                "floor_se": ("floor_se", "standard error of <P>_floor", "1"),
                "median_dof": ("median_dof", "median Welch-Satterthwaite degrees of freedom of z", "1")}),
}

_INFO_SUFFIX = {m: {k: v[0] for k, v in d[2].items()} for m, d in _METRIC_DOC.items()}


def _metric_columns(m: str, *, frame: bool, when: str) -> list[Column]:
    what, unit, info = _METRIC_DOC[m]
    p = f"{{ref}}_{m}_frame" if frame else f"{{ref}}_{m}"
    over = _FRAME if frame else _OBJ
    hib = m in ("psnr", "ssim", "z_pass")
    col = lambda suffix, meaning, u=unit: Column(p + suffix, meaning, u, over, when, m)
    if m in CORRECTED:
        at = ("at the noise floor, its lower limit (= _upper)" if m == "psnr" else
              "0 where the corrected MSE is negative" if m == "rmse" else "may be negative")
        cols = [col("", f"{what}, noise-corrected (both images' expected noise removed); {at}"),
                col("_se", f"standard error of {p}" + ("" if m == "relmse" else " (NaN at the noise floor)")),
                col("_raw", f"{what}, as measured (noise included)"),
                col("_raw_floor", f"noise floor of {p}_raw: what it reads when the images differ only by their noise"),
                col("_significance", "corrected squared error over its standard error", "sigma"),
                col("_at_floor", f"{p} is below 2 standard errors: it cannot be told apart from noise", "bool"),
                col("_upper", f"at the noise floor, the {'lower' if hib else 'upper'} limit of {p} (2 standard "
                              "errors); else null"),
                col("_display", f"{p} as text: 'value ± SE', or 'at the noise floor ({'>' if hib else '<'} limit)'",
                    "")]
    else:
        how = " (exact variances: 0.9973; estimated: Student-t)" if m == "z_pass" else " (mean of 2 noise draws)"
        cols = [col("", f"{what}, as measured (the metric has no noise-corrected value)"),
                col("_floor", f"noise floor of {p}: what it reads when the images differ only by their noise{how}"),
                col("_display", f"{p} as text: 'value (noise floor x)'", "")]
    cols.append(col("_pixels", "pixels compared", "pixels"))
    if m in CORRECTED:
        cols += [col("_seed_sd", f"standard deviation of {p} over the transfer seeds prt.seed + 0..N-1 (N = "
                                 "seed_replicates, same view); NaN for N = 1 (not estimated)"),
                 col("_total_se", f"total standard error of {p}: sqrt({p}_se^2 + {p}_seed_sd^2), the pixels' noise "
                                  f"and the transfer's sampling" + ("" if m == "relmse" else
                                                                    " (NaN at the total noise floor)")
                                  + "; NaN for N = 1"),
                 col("_total_significance", "corrected squared error over its total standard error", "sigma"),
                 col("_total_at_floor", f"{p} is below 2 total standard errors: it cannot be told apart from the "
                                        "pixels' noise and the transfer's sampling (N = 1: = _at_floor)", "bool"),
                 col("_total_upper", f"at the total noise floor, the {'lower' if hib else 'upper'} limit of {p} "
                                     "(2 total standard errors); else null"),
                 col("_total_display", f"{p} as text: 'value ± total SE', or 'at the noise floor "
                                       f"({'>' if hib else '<'} limit)' (N = 1: _display, 'transfer seed not "
                                       "sampled')", "")]
    if m == "rmse":
        cols += [col("_mse_seed_sd", f"standard deviation of {p}_mse over the transfer seeds", "radiance^2"),
                 col("_mse_total_se", f"total standard error of {p}_mse: sqrt({p}_mse_se^2 + {p}_mse_seed_sd^2)",
                     "radiance^2")]
    cols += [col("_" + suf, meaning.replace("<P>", p), u) for suf, meaning, u in info.values()]
    return cols


def _fixed(name, meaning, unit="", over="", when="always"):
    return Column(name, meaning, unit, over, when)


_CONFIG = [
    _fixed("scene", "the scene as the study names it (built-in name or TOML path)"),
    _fixed("subset", "the 1-based layers computed and fitted ('all' or e.g. '1,4,7,10,13,16')"),
    _fixed("poly_order", "order of the layer polynomial; -1 = no polynomial", "1"),
    _fixed("sh_bands", "SH bands (bands^2 coefficients)", "1"),
    _fixed("samples", "transfer directions per point", "1"),
    _fixed("alpha", "fur attenuation coefficient", "1 / length"),
    _fixed("tau", "transmittance to the light: traced or planar"),
    _fixed("transfer_at", "vertices (the method) or points (per shading point, approximation off)"),
    _fixed("window", "SH window (none, hanning, lanczos)"),
    _fixed("pixel_samples", "sub-pixel samples per pixel and per view group", "1"),
    _fixed("seed", "seed of the transfer's direction samples", "1"),
    _fixed("compress", "transfer compression of furprt.method.codecs (e.g. pca-layers:4, cpca:32x4+u8); '' = the "
                       "polynomial of poly_order (rows before compress existed have none)"),
    _fixed("bounces", "bounce passes of the interreflected transfer (furprt.method.bounce); 0 = the direct "
                      "transfer (rows before bounces existed have none: 0)", "1"),
]
_PROVENANCE = [
    _fixed("status", "ok, or 'invalid: <reason>' (then only the 'always' columns are present)"),
    _fixed("key", "content key of the configuration and the study's context (the row's identity)"),
    _fixed("row_format", f"the column naming the row was written with ({ROW_FORMAT}; 2 = written before the "
                         "naming rule, names translated on read)", "1"),
    _fixed("scene_name", "the scene's own name"),
    _fixed("scene_hash", "hash of the study's scene with this alpha"),
    _fixed("gt_hash", "hash of the ground truths (scene, spp, seed, integrator)"),
    _fixed("gt_spp", "ground-truth samples per pixel", "1"),
    _fixed("gt_seed", "ground-truth seed", "1"),
    _fixed("gt_integrator", "ground-truth integrator (furprt or volpath)"),
    _fixed("resolution", "image size WxH", "pixels"),
    _fixed("wall_s", "wall time of measuring the row", "s"),
    _fixed("study_folder", "the study folder the row was written in (absolute)"),
    _fixed("versions", "versions of the libraries (JSON text)"),
    _fixed("machine", "the CPU"),
    _fixed("commit", "the furprt git commit"),
    _fixed("timed_at", "when the row was measured (UTC)"),
]
_MEASURED = [
    _fixed("precompute_s", "precompute time: transfer (measured at precompute_bands) plus the layer fit; for "
                           "points, the per-point transfer of one view", "s", when="ok"),
    _fixed("precompute_bands", "the SH order the shared transfer was measured at", "1", when="ok"),
    _fixed("bytes", "bytes of the stored transfer (fitted coefficients or the subset's layers); NaN for points",
           "bytes", when="ok"),
    _fixed("uncompressed_bytes", "bytes of every layer's transfer uncompressed (float32); NaN for points", "bytes",
           when="ok"),
    _fixed("condition", "condition number of the polynomial fit (NaN without a polynomial)", "1", when="ok"),
    _fixed("transfer_rays", "rays traced by the precompute", "rays", when="vertices"),
    _fixed("compress_encode_s", "time to encode the computed layers with the row's compression", "s", when="compress"),
    _fixed("compress_decode_ms", "time to decode every layer's transfer from the codec's arrays (the per-frame cost "
                                 "of a renderer that keeps only them)", "ms", when="compress"),
    _fixed("compress_ratio", "uncompressed_bytes / bytes", "1", when="compress"),
    _fixed("compress_transfer_relrms", "RMS of the decoded minus the computed transfer over the subset's layers, "
                                       "vertices and SH coefficients, over the computed transfer's RMS", "1",
           "the computed layers, against the uncompressed transfer", "compress"),
    _fixed("compress_vs_uncompressed_rmse", "RMSE of linear RGB of the row's image against the image of the same "
                                            "transfer uncompressed (same views and transfer samples: a paired "
                                            "difference, no noise floor to subtract; its spread over transfer "
                                            "seeds is not estimated)", _RAD,
           "object pixels (of the first reference), against the uncompressed-transfer image", "compress"),
    _fixed("compress_vs_uncompressed_relrmse", "compress_vs_uncompressed_rmse over the uncompressed-transfer "
                                               "image's mean", "1",
           "object pixels (of the first reference), against the uncompressed-transfer image", "compress"),
    _fixed("precompute_note", "what precompute_s measures for points", when="points"),
    _fixed("view_march_s", "new view: camera-ray march (median over the view groups)", "s", when="ok"),
    _fixed("bake_s", "new view: bake (median over the view groups)", "s", when="ok"),
    _fixed("new_view_s", "new view: view_march_s + bake_s", "s", when="ok"),
    _fixed("relight_ms", "fixed-view relight of one frame (median)", "ms", when="ok"),
    _fixed("groups", "independent view groups of the relit image (its variance has groups - 1 dof)", "1", when="ok"),
    _fixed("pixel_samples_total", "sub-pixel samples per pixel over all groups", "1", when="ok"),
    _fixed("n_vertices", "vertices of the base mesh", "1", when="ok"),
    _fixed("K", "fur layers (shells)", "1", when="ok"),
    _fixed("seed_replicates", "transfer seeds the row was measured at: prt.seed + 0..N-1, same view (the values are "
                              "the first's; the _seed_sd and _total_ columns come from all)", "1", when="ok"),
    _fixed("negative_pixels", "pixels of the relit image with a negative channel", "pixels", "whole frame", "ok"),
    _fixed("nonfinite_pixels", "pixels of the relit image with a NaN or infinite channel", "pixels",
           "whole frame", "ok"),
    _fixed("min_value", "smallest finite channel value of the relit image", _RAD, "whole frame", "ok"),
    _fixed("frame_pixels", "pixels of the frame", "pixels", "whole frame", "ok"),
    _fixed("prt_var_lum", "mean variance of the relit image's pixel-mean luminance", "radiance^2",
           "object pixels (of the last reference)", "ok"),
    _fixed("{ref}_object_pixels", "object pixels compared (union of both images' coverage)", "pixels", _OBJ, "ok"),
    _fixed("{ref}_gt_var_lum", "mean variance of the ground truth's pixel-mean luminance", "radiance^2", _OBJ, "ok"),
    _fixed("{ref}_prt_to_gt_variance", "prt_var_lum / {ref}_gt_var_lum", "1", _OBJ, "ok"),
    _fixed("{ref}_ref_mean", "mean of the ground truth's linear RGB", _RAD, _OBJ, "ok"),
    Column("{ref}_rmse_frame", "RMSE of linear RGB, noise-corrected (0 where the corrected MSE is negative)", _RAD,
           _FRAME, "ok"),
    Column("{ref}_rmse_frame_se", "standard error of {ref}_rmse_frame (NaN at the noise floor)", _RAD, _FRAME, "ok"),
    Column("{ref}_rmse_frame_raw", "RMSE of linear RGB, as measured (noise included)", _RAD, _FRAME, "ok"),
    Column("{ref}_rmse_frame_seed_sd", "standard deviation of {ref}_rmse_frame over the transfer seeds (NaN for "
                                       "seed_replicates = 1)", _RAD, _FRAME, "ok"),
    Column("{ref}_rmse_frame_total_se", "total standard error of {ref}_rmse_frame: sqrt(_se^2 + _seed_sd^2) (NaN "
                                        "at the total noise floor and for seed_replicates = 1)", _RAD, _FRAME, "ok"),
]
_FRAME_ALWAYS = {"{ref}_rmse_frame", "{ref}_rmse_frame_se", "{ref}_rmse_frame_raw", "{ref}_rmse_frame_seed_sd",
                 "{ref}_rmse_frame_total_se"}

#: Every column a row can have, in the order of the documentation.
COLUMNS: list[Column] = (_CONFIG + _PROVENANCE + _MEASURED
                         + [c for m in METRICS for c in _metric_columns(m, frame=False, when="metric")]
                         + [c for m in METRICS for c in _metric_columns(m, frame=True, when="whole_frame")
                            if c.name not in _FRAME_ALWAYS])


def metric_fields(mv: MetricValue, prefix: str) -> dict:
    """The row fields of one metric under :data:`COLUMNS`' naming rule.

    Parameters
    ----------
    mv : a :class:`~furprt.reports.metrics.MetricValue`.
    prefix : ``REF_METRIC`` (e.g. ``direct_rmse``), or ``REF_METRIC_frame``.

    Returns
    -------
    dict: ``prefix`` (the corrected value where there is one, else the value), ``prefix_se``
    (the standard error of ``prefix``), ``prefix_raw`` and ``prefix_raw_floor`` (or
    ``prefix_floor`` for a metric without a corrected value), ...

    Examples
    --------
    >>> from furprt.reports.metrics import MetricValue
    >>> metric_fields(MetricValue("ssim", 0.9, 0.95), "direct_ssim")["direct_ssim_floor"]
    0.95
    """
    out = {}
    if mv.corrected is not None:
        out.update({prefix: mv.corrected, f"{prefix}_se": mv.se, f"{prefix}_raw": mv.value,
                    f"{prefix}_raw_floor": mv.noise_floor, f"{prefix}_significance": mv.significance,
                    f"{prefix}_at_floor": mv.at_floor, f"{prefix}_upper": mv.upper})
    else:
        out.update({prefix: mv.value, f"{prefix}_floor": mv.noise_floor})
    out.update({f"{prefix}_display": mv.display(), f"{prefix}_pixels": mv.pixels})
    suffix = _INFO_SUFFIX.get(mv.name, {})
    for k, v in mv.info.items():
        out[f"{prefix}_{suffix.get(k, k)}"] = v
    return out


def seed_fields(prefix: str, mvs, rmse_mvs=None, *, short: bool = False) -> dict:
    """The row fields of one metric's transfer sampling, from its values at N transfer seeds.

    Parameters
    ----------
    prefix : ``REF_METRIC`` (or ``REF_METRIC_frame``), as in :func:`metric_fields`.
    mvs : the metric's :class:`~furprt.reports.metrics.MetricValue` at each seed, the base seed
        (the row's value) first; all over the same pixels and reference, same view.
    rmse_mvs : for PSNR, the RMSE's values at the same seeds (PSNR's squared error is the MSE).
    short : only ``prefix_seed_sd`` and ``prefix_total_se`` (the whole-frame RMSE every row has).

    Returns
    -------
    dict: ``prefix_seed_sd`` (SD over the seeds of the row's value, ddof 1; NaN for one seed) and,
    for a metric with a corrected value, ``prefix_total_se`` = sqrt(se^2 + seed_sd^2) and the
    noise-floor decision against the total: the corrected squared error q (MSE, or relmse) of the
    base seed is at the total floor when q < 2 sqrt(se_q^2 + sd_q^2), sd_q its SD over the seeds;
    ``prefix_total_significance``, ``_total_at_floor``, ``_total_upper``, ``_total_display``;
    RMSE adds ``prefix_mse_seed_sd`` and ``prefix_mse_total_se``. One seed: the decision columns
    are the pixel ones and the display says the transfer seed was not sampled.

    Examples
    --------
    >>> from furprt.reports.metrics import MetricValue
    >>> mk = lambda q: MetricValue("relmse", q + 0.01, 0.01, corrected=q, se=0.001)
    >>> f = seed_fields("direct_relmse", [mk(0.05), mk(0.052), mk(0.048)])
    >>> round(f["direct_relmse_seed_sd"], 6), round(f["direct_relmse_total_se"], 6), f["direct_relmse_total_display"]
    (0.002, 0.002236, '0.05 ± 0.0022')
    >>> seed_fields("direct_relmse", [mk(0.05)])["direct_relmse_total_display"]
    '0.05 ± 0.001 (transfer seed not sampled)'
    """
    base, n = mvs[0], len(mvs)

    def sd(vals):
        return float(np.std(np.asarray(vals, np.float64), ddof=1)) if n > 1 else float("nan")
    seed_sd = sd([m.best for m in mvs])
    out = {f"{prefix}_seed_sd": seed_sd}
    if base.corrected is None:
        return out
    name = base.name
    q, se_q = _squared_error(name, mvs, rmse_mvs)
    sd_q = sd(q)
    tot_q = math.hypot(se_q, sd_q) if n > 1 else se_q
    if n > 1:
        at_floor = not q[0] > DETECT_SIGMAS * tot_q
        sig = q[0] / tot_q if tot_q > 0 else (float("inf") if q[0] > 0 else 0.0)
    else:
        at_floor, sig = bool(base.at_floor), base.significance
    total_se = math.hypot(base.se, seed_sd) if n > 1 and (name == "relmse" or not at_floor) else float("nan")
    out[f"{prefix}_total_se"] = total_se
    if name == "rmse" and not short:
        out.update({f"{prefix}_mse_seed_sd": sd_q, f"{prefix}_mse_total_se": tot_q if n > 1 else float("nan")})
    if short:
        return out
    upper, disp = _total_upper_display(base, n, at_floor, q[0], tot_q, total_se)
    out.update({f"{prefix}_total_significance": sig, f"{prefix}_total_at_floor": bool(at_floor),
                f"{prefix}_total_upper": upper, f"{prefix}_total_display": disp})
    return out


def _squared_error(name, mvs, rmse_mvs) -> tuple:
    """The corrected squared error at each seed (the MSE for rmse and psnr, relmse itself) and its SE."""
    if name in ("rmse", "psnr"):
        src = mvs if name == "rmse" else rmse_mvs
        return [m.info["mse_corrected"] for m in src], src[0].info["mse_se"]
    return [m.corrected for m in mvs], mvs[0].se


def _total_upper_display(base, n, at_floor, q0, tot_q, total_se) -> tuple:
    """The total's upper limit at the noise floor (in the metric's own space) and its display text."""
    name = base.name
    if n == 1:
        return base.upper, base.display() + " (transfer seed not sampled)"
    if not at_floor:
        return None, f"{base.corrected:.4g} ± {total_se:.2g}"
    lim = max(q0, 0.0) + DETECT_SIGMAS * tot_q
    upper = (math.sqrt(lim) if name == "rmse" else
             (20 * math.log10(base.info["peak"] / math.sqrt(lim)) if lim > 0 else float("inf")) if name == "psnr"
             else lim)
    return upper, f"at the noise floor ({'>' if name in HIGHER_IS_BETTER else '<'} {upper:.3g})"


def names(*, refs=REFS, metrics=None, whole_frame: bool = False, transfer_at=("vertices", "points"),
          ok: bool = True, compress: bool = False) -> set[str]:
    """The concrete column names rows of a study can have.

    Parameters
    ----------
    refs : the study's references (modes).
    metrics : the metrics it computes (None: all of METRICS).
    whole_frame : whether it records every metric over the whole frame too.
    transfer_at : the transfer modes of its rows.
    ok : measured rows (False: an invalid row's columns only).
    compress : rows with a ``compress`` setting (their ``compress_*`` columns).

    Returns
    -------
    set of column names.

    Examples
    --------
    >>> sorted(n for n in names(refs=["direct"], metrics=["flip"]) if n.startswith("direct_flip"))[:3]
    ['direct_flip', 'direct_flip_display', 'direct_flip_floor']
    """
    metrics = list(METRICS) if metrics is None else list(metrics)
    ta = {transfer_at} if isinstance(transfer_at, str) else set(transfer_at)
    out = set()
    for c in COLUMNS:
        if c.when == "always" or (ok and (c.when == "ok" or (c.when in ("vertices", "points") and c.when in ta)
                                          or (c.when == "metric" and c.metric in metrics)
                                          or (c.when == "compress" and compress and "vertices" in ta)
                                          or (c.when == "whole_frame" and whole_frame and c.metric in metrics))):
            out.update(c.expand(refs))
    return out


def row_names(row: dict, *, refs=REFS, metrics=None, whole_frame: bool = False) -> set[str]:
    """The columns :data:`COLUMNS` says ``row`` (of a study with these settings) has.

    Parameters
    ----------
    row : a result row (its ``status`` and ``transfer_at`` decide).
    refs, metrics, whole_frame : the study's settings, as in :func:`names`.

    Returns
    -------
    set of column names.

    Examples
    --------
    >>> sorted(row_names({"status": "invalid: poly_order = 5 ..."}))[:3]
    ['alpha', 'bounces', 'commit']
    """
    return names(refs=refs, metrics=metrics, whole_frame=whole_frame, transfer_at=row.get("transfer_at", "vertices"),
                 ok=row.get("status") == "ok", compress=bool(row.get("compress")))


def upgrade_row(row: dict) -> dict:
    """A row written before the naming rule (format 2: ``R_M`` raw, ``R_M_corrected`` corrected,
    ``R_M_floor`` the raw floor, ``R_rmse_mse_corrected``) under the current names; a current
    row is returned as it is. The quantities are the same: nothing is recomputed.

    Parameters
    ----------
    row : a result row.

    Returns
    -------
    dict: the row with the current names (``row_format`` 2 for a translated row).

    Examples
    --------
    >>> upgrade_row({"direct_rmse_frame": 0.3, "direct_rmse_frame_corrected": 0.2})
    {'direct_rmse_frame': 0.2, 'direct_rmse_frame_raw': 0.3, 'row_format': 2}
    """
    if "row_format" in row or not any(k.endswith("_corrected") for k in row):
        return row
    out = dict(row)
    for k in [k for k in row if k.endswith("_corrected")]:
        p = k[:-len("_corrected")]
        if p.endswith("_mse"):                         # {ref}_rmse[_frame]_mse_corrected -> ..._mse
            out[p] = out.pop(k)
            continue
        out.pop(k)
        if p in row:
            out[f"{p}_raw"] = row[p]
        out[p] = row[k]
        if f"{p}_floor" in row:
            out[f"{p}_raw_floor"] = out.pop(f"{p}_floor")
    out["row_format"] = 2
    return out


def as_table(fmt: str = "text") -> str:
    """:data:`COLUMNS` as a table (what ``furprt keys --columns`` prints).

    Parameters
    ----------
    fmt : "text" (aligned columns) or "markdown".

    Returns
    -------
    str.

    Examples
    --------
    >>> as_table("markdown").splitlines()[0]
    '| column | meaning | unit | over | present |'
    """
    if fmt not in ("text", "markdown"):
        raise ParameterError(f"table format {fmt!r}: expected text or markdown")
    if fmt == "markdown":
        esc = lambda s: s.replace("|", "\\|")
        lines = ["| column | meaning | unit | over | present |", "|---|---|---|---|---|"]
        lines += [f"| `{c.name}` | {esc(c.meaning)} | {esc(c.unit)} | {esc(c.over)} | {c.when} |" for c in COLUMNS]
        lines += ["", "`{ref}` is direct or full. Present: " + "; ".join(f"{k} = {v}" for k, v in WHEN.items())
                  + ". " + "; ".join(f"{k}: {v}" for k, v in OVER.items()) + "."]
        return "\n".join(lines)
    lines = [f"{c.name:32s} {c.unit:12s} {c.when:11s} {c.meaning}" + (f" [{c.over}]" if c.over else "")
             for c in COLUMNS]
    notes = [f"  {k}: {v}" for k, v in {**WHEN, **OVER}.items()]
    return "\n".join([f"{'column':32s} {'unit':12s} {'present':11s} meaning [pixels, reference]"] + lines
                      + ["", "{ref} = direct or full;"] + notes)
