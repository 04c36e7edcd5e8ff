"""``gradcheck``: the method's derivative image against the ground truth's, noise-aware.

Both derivative images come with the variance of their pixel means (the method's over view
groups, :mod:`furprt.method.derivative`; the ground truth's over samples,
:mod:`furprt.groundtruth.derivative`); each pixel's three channels are compared where the
method's camera rays hit skin or fur (coverage > 0: the object pixels). With d = m - g and
s^2 = v_m + v_g per value:

* ``z_mean`` = sum d / sqrt(sum s^2): a bias of the mean derivative (both signs);
* ``z_l2`` = (sum d^2 - sum s^2) / sqrt(2 sum s^4): excess squared error beyond the noise
  (a zero-mean error, e.g. a sign flip of some pixels, shows here); the agreement verdict is
  |z_mean| < 3 and z_l2 < 3, and the smallest relative L2 error the check can see is
  sqrt(3 sqrt(2 sum s^4) / sum g^2);
* ``sign_agreement``: the fraction of values where the ground truth's derivative is significant
  (|g| > 3 sqrt(v_g)) whose method sign agrees (binomial SE);
* ``rel_l2``: sqrt(max(sum d^2 - sum s^2, 0) / max(sum g^2 - sum v_g, tiny)) (noise-corrected
  relative L2 error) and ``cosine``: sum m g / sqrt((sum m^2 - sum v_m)(sum g^2 - sum v_g))
  (noise-corrected cosine similarity), each with a bootstrap SE over the object pixels
  (200 resamples, seeded).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["compare_derivatives", "gradcheck", "write_gradcheck", "gradcheck_section", "derivative_pngs", "report_sections",
           "study_table", "Z_PASS"]

#: |z| bound of the agreement verdict.
Z_PASS = 3.0


def _stats(m, vm, g, vg):
    d = m - g
    s2 = vm + vg
    gg = max(float(np.sum(g * g) - np.sum(vg)), 1e-30)
    mm = max(float(np.sum(m * m) - np.sum(vm)), 1e-30)
    rel = float(np.sqrt(max(float(np.sum(d * d) - np.sum(s2)), 0.0) / gg))
    cos = float(np.sum(m * g) / np.sqrt(mm * gg))
    return rel, cos


def compare_derivatives(m, vm, g, vg, mask, *, seed: int = 0, boot: int = 200, cm=None, cg=None) -> dict:
    """Noise-aware agreement of two derivative images over the pixels of ``mask``.

    Parameters
    ----------
    m, vm : numpy.ndarray (H, W, 3)
        The method's derivative and the variance of its pixel means.
    g, vg : numpy.ndarray (H, W, 3)
        The ground truth's derivative and its variance.
    mask : numpy.ndarray (H, W) of bool
        The object pixels.
    seed, boot : int
        Seed and count of the bootstrap resamples behind the SEs of rel_l2 and cosine.
    cm, cg : numpy.ndarray (H, W, 3, 3), optional
        The channel covariances of the two pixel means (``MethodDerivative.covariance``,
        ``GTDerivative.covariance``). The channels of one sample share its path and are strongly
        correlated: without them the noise of z_mean (a sum over channels) and of z_l2 is that of
        independent channels, too small (by 1.65x in SD for the fur albedo (0.6, 0.45, 0.3),
        measured: tests/test_gradients.py::test_channel_covariance_matters).

    Returns
    -------
    dict
        n_values, z_mean, z_l2, agree, sign_agreement (+ _se, n_significant), rel_l2 (+ _se),
        cosine (+ _se), detectable_rel_l2, detectable_mean_rel, mean_method, mean_gt.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> g = rng.normal(1, .3, (8, 8, 3)); v = np.full_like(g, 1e-4)
    >>> r = compare_derivatives(g + rng.normal(0, 1e-2, g.shape), v, g, v * 0, np.ones((8, 8), bool))
    >>> r["agree"]
    True
    """
    sel = np.asarray(mask, bool)
    M, VM, Gt, VG = (np.asarray(x, np.float64)[sel] for x in (m, vm, g, vg))       # (P, 3)
    d, s2 = M - Gt, VM + VG
    n = d.size
    C = _pixel_cov(cm, VM, sel) + _pixel_cov(cg, VG, sel)                           # (P, 3, 3)
    z_mean = float(d.sum() / np.sqrt(max(C.sum(), 1e-300)))
    q = np.sqrt(2.0 * np.sum(C * C))                  # SD of sum d^2 - tr C (Gaussian: 2 tr C^2 per pixel)
    z_l2 = float((np.sum(d * d) - s2.sum()) / max(q, 1e-300))
    sig = np.abs(Gt) > Z_PASS * np.sqrt(VG)
    ns = int(sig.sum())
    f = float(np.mean(np.sign(M[sig]) == np.sign(Gt[sig]))) if ns else float("nan")
    rel, cos, bs, gg = _rel_cos(M, VM, Gt, VG, seed, boot)
    P = len(M)
    return {"n_pixels": int(P), "n_values": int(n), "z_mean": z_mean, "z_l2": z_l2,
            "agree": bool(abs(z_mean) < Z_PASS and z_l2 < Z_PASS),
            "sign_agreement": f, "sign_agreement_se": float(np.sqrt(f * (1 - f) / ns)) if ns else float("nan"),
            "n_significant": ns, "rel_l2": rel, "rel_l2_se": float(np.std(bs[:, 0], ddof=1)) if len(bs) > 1 else float("nan"),
            "cosine": cos, "cosine_se": float(np.std(bs[:, 1], ddof=1)) if len(bs) > 1 else float("nan"),
            "detectable_rel_l2": float(np.sqrt(Z_PASS * q / gg)) if gg > 0 else float("nan"),
            "detectable_mean_rel": float(Z_PASS * np.sqrt(max(C.sum(), 0.0)) / abs(Gt.sum())) if Gt.sum() else float("nan"),
            "mean_method": float(M.mean()), "mean_gt": float(Gt.mean())}


def _rel_cos(M, VM, Gt, VG, seed, boot) -> tuple:
    """Relative L2 error and cosine, their bootstrap resamples ((B, 2)) and |G|^2; NaN where the ground
    truth's derivative cannot be told from 0."""
    rel, cos = _stats(M, VM, Gt, VG)
    rng = np.random.default_rng(seed)
    P = len(M)
    bs = [_stats(M[i], VM[i], Gt[i], VG[i]) for i in (rng.integers(0, P, P) for _ in range(boot))] if P > 1 else []
    bs = np.asarray(bs) if bs else np.full((1, 2), np.nan)
    gg = float(np.sum(Gt * Gt))
    if not gg - VG.sum() > Z_PASS * np.sqrt(2.0 * np.sum(VG * VG)):
        return float("nan"), float("nan"), np.full((1, 2), np.nan), gg
    return rel, cos, bs, gg


def _pixel_cov(c, v, sel):
    """(P, 3, 3) channel covariances of the selected pixels: ``c`` (H, W, 3, 3), or the diagonal of
    the variances ``v`` (P, 3) when ``c`` is None."""
    if c is None:
        return np.einsum("pi,ij->pij", v, np.eye(v.shape[1]))
    return np.asarray(c, np.float64)[sel]


def gradcheck(scene, param: str, config=None, *, mode: str = "direct", spp: int = 64, groups: int = 8,
              pixel_samples: int | None = None, seed: int = 0, estimator: str = "ad", step=None, resolution=None,
              progress: bool = False, alpha_factor: float = 1.0, transform=None):
    """Method against ground-truth derivative of ``scene`` by ``param``.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
    param : str
        See :mod:`furprt.model.differentiable`.
    config : mapping or Config, optional
        The method's settings (:func:`furprt.method.derivative.method_settings`).
    mode : {'direct', 'full'}
        The ground truth's image.
    spp, estimator, step : ground truth (:func:`furprt.groundtruth.derivative.gt_derivative`).
    groups, pixel_samples, seed : the method's view groups.
    resolution : (int, int), optional
    progress : bool
    alpha_factor : float
        Test hook of the method (alpha scaled inside its transfer only).
    transform : callable, optional
        Test hook: applied to the method's derivative image (a deliberately wrong derivative).

    Returns
    -------
    (dict, MethodDerivative, GTDerivative)
        The figures of :func:`compare_derivatives` plus the inputs' metadata.

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> r, md, gd = gradcheck(load_scene("plane-121", {"camera.resolution": [8, 8]}), "fur.alpha")  # doctest: +SKIP
    """
    from furprt.groundtruth.derivative import gt_derivative
    from furprt.method.derivative import derivative
    from furprt.model.differentiable import check_step, parse_param
    from furprt.groundtruth.derivative import ESTIMATORS
    from furprt.groundtruth.scene import MODES, check_choice
    p = parse_param(scene, param)
    check_choice("mode", mode, MODES)                 # every bad input before any rendering
    check_choice("estimator", estimator, ESTIMATORS)
    if step is not None:
        check_step(step, p)
    md = derivative(scene, p.key, config, groups=groups, pixel_samples=pixel_samples, resolution=resolution,
                    seed=seed, progress=progress, alpha_factor=alpha_factor)
    gd = gt_derivative(scene, p.key, mode=mode, spp=spp, seed=seed, estimator=estimator, step=step,
                       resolution=resolution, progress=progress)
    mm = md.mean if transform is None else transform(md.mean)
    mask = md.coverage > 0
    r = compare_derivatives(mm, md.variance, gd.mean, gd.variance, mask, seed=seed, cm=md.covariance, cg=gd.covariance)
    r.update(param=p.key, scene=scene.name, mode=mode, method=md.meta, groundtruth=gd.meta,
             pixels="object pixels: method coverage > 0, all three channels")
    md.mean = mm
    return r, md, gd


def write_gradcheck(folder, r: dict, md, gd) -> dict:
    """Write the EXRs (both derivatives, their variances, the difference) and gradcheck.json.

    Parameters
    ----------
    folder : path
    r, md, gd : the returns of :func:`gradcheck`.

    Returns
    -------
    dict
        Name -> written path.
    """
    import json
    from furprt.io import atomic_write_text, write_exr
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"param": r["param"], "scene": r["scene"], "mode": r["mode"]}
    files = {"method": (md.mean, "method derivative"), "method-variance": (md.variance, "variance of its pixel mean"),
             "gt": (gd.mean, "ground-truth derivative"), "gt-variance": (gd.variance, "variance of its pixel mean"),
             "difference": (md.mean - gd.mean, "method minus ground truth")}
    written = {}
    for k, (a, q) in files.items():
        written[k] = str(write_exr(out / f"derivative-{k}.exr", a.astype(np.float32), dict(meta, quantity=q)))
    written["json"] = str(atomic_write_text(out / "gradcheck.json", json.dumps(r, indent=2, sort_keys=True,
                                                                                default=str)))
    return written


def gradcheck_section(r: dict, images: dict | None = None) -> str:
    """HTML markup of a report section: the figures and (``images``: name -> PNG data URI) the maps.

    Parameters
    ----------
    r : dict
        The figures of :func:`gradcheck`.
    images : dict, optional

    Returns
    -------
    str

    Examples
    --------
    >>> "<section" in gradcheck_section({"param": "fur.alpha", "agree": True})
    True
    """
    from html import escape

    def row(k, se=None):
        v = r.get(k, float("nan"))
        s = f"{v:.4g}" if isinstance(v, float) else escape(str(v))
        if se and se in r:
            s += f" &plusmn; {r[se]:.2g}"
        return f"<tr><th>{escape(k)}</th><td>{s}</td></tr>"

    rows = "".join(row(k, se) for k, se in [("agree", None), ("z_mean", None), ("z_l2", None),
                                            ("sign_agreement", "sign_agreement_se"), ("rel_l2", "rel_l2_se"),
                                            ("cosine", "cosine_se"), ("detectable_rel_l2", None),
                                            ("n_pixels", None)])
    figs = "".join(f'<figure><img alt="{escape(k)}" src="{u}"><figcaption>{escape(k)}</figcaption></figure>'
                   for k, u in (images or {}).items())
    return (f'<section id="gradcheck"><h2>Gradient check: d image / d {escape(str(r.get("param")))}</h2>'
            f"<p>{escape(str(r.get('pixels', '')))}; method vs the ground truth's {escape(str(r.get('mode', '')))} "
            f"derivative, noise-aware (see reports/gradcheck.py).</p><table>{rows}</table>{figs}</section>")


def derivative_pngs(md, gd) -> dict:
    """PNG data URIs of the method's and the ground truth's derivative (luminance, one symmetric
    colour scale: red positive, blue negative) and their difference, for :func:`gradcheck_section`.

    Parameters
    ----------
    md, gd : MethodDerivative, GTDerivative

    Returns
    -------
    dict
        Name -> ``data:image/png;base64,...``.
    """
    import base64
    import io
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from furprt.imaging import luminance
    ims = {"method": luminance(md.mean), "ground truth": luminance(gd.mean), "difference": luminance(md.mean - gd.mean)}
    lim = max(float(np.max(np.abs(ims["ground truth"]))), 1e-30)
    out = {}
    for k, a in ims.items():
        b = io.BytesIO()
        big = np.kron(a, np.ones((8, 8)))
        plt.imsave(b, big, cmap="RdBu_r", vmin=-lim, vmax=lim, format="png")
        out[k] = "data:image/png;base64," + base64.b64encode(b.getvalue()).decode()
    return out


def report_sections(folder) -> str:
    """Markup for a study report: each ``gradcheck.json`` under ``folder/gradcheck/`` (with its maps,
    from the EXRs written beside it) and the gradient study's ``folder/gradients.json``; '' if none.

    Parameters
    ----------
    folder : path
        A study's results folder (``furprt gradcheck -o FOLDER/gradcheck``, ``furprt study --gradients
        -o FOLDER``).

    Returns
    -------
    str

    Examples
    --------
    >>> report_sections("/nonexistent")
    ''
    """
    import json
    from html import escape
    from types import SimpleNamespace
    from furprt.io import read_exr
    folder = Path(folder)
    parts = []
    for p in sorted((folder / "gradcheck").glob("*/gradcheck.json")):
        r = json.loads(p.read_text())
        try:
            ex = {k: read_exr(p.parent / f"derivative-{k}.exr", allow_negative=True)[0] for k in ("method", "gt")}
            imgs = derivative_pngs(SimpleNamespace(mean=ex["method"]), SimpleNamespace(mean=ex["gt"]))
        except Exception:               # noqa: BLE001 - the figures are shown without maps
            imgs = None
        parts.append(gradcheck_section(r, imgs))
    g = folder / "gradients.json"
    if g.is_file():
        doc = json.loads(g.read_text())
        rows = "".join("<tr>" + "".join(f"<td>{escape(c.strip())}</td>" for c in line.strip("|").split("|")) + "</tr>"
                       for line in study_table(doc).splitlines()[2:])
        parts.append(f'<section id="gradient-study"><h2>Gradient study</h2><p>{escape(doc.get("command", ""))}, '
                     f'commit {escape(str(doc.get("commit")))}</p><table><tr><th>alpha</th><th>parameter</th>'
                     f'<th>configuration</th><th>agrees</th><th>z mean</th><th>z L2</th><th>sign agreement</th>'
                     f'<th>rel. L2</th><th>cosine</th><th>smallest visible</th></tr>{rows}</table></section>')
    return "".join(parts)


def study_table(doc: dict) -> str:
    """Markdown table of the rows (one line per alpha, parameter, configuration).

    Parameters
    ----------
    doc : dict
        As :func:`run` returns it.

    Returns
    -------
    str

    Examples
    --------
    >>> study_table({"rows": []}).startswith("| alpha")
    True
    """
    out = ["| alpha | parameter | configuration | agrees | z mean | z L2 | sign agreement | rel. L2 error "
           "| cosine | smallest visible rel. L2 |", "|---|---|---|---|---|---|---|---|---|---|"]
    f = lambda x, nd=3: "-" if x is None or x != x else f"{x:.{nd}g}"
    for r in doc["rows"]:
        if "skipped" in r:
            out.append(f"| {r['alpha']:g} | `{r['param']}` | {r['config']} | n/a (method does not depend) "
                       f"| | | | | | |")
            continue
        out.append(f"| {r['alpha']:g} | `{r['param']}` | {r['config']} | {'yes' if r['agree'] else '**no**'} "
                   f"| {r['z_mean']:+.1f} | {r['z_l2']:+.1f} | {f(r['sign_agreement'])} ± {f(r['sign_agreement_se'], 1)} "
                   f"| {f(r['rel_l2'])} ± {f(r['rel_l2_se'], 1)} | {f(r['cosine'], 4)} ± {f(r['cosine_se'], 1)} "
                   f"| {f(r['detectable_rel_l2'])} |")
    return "\n".join(out)
