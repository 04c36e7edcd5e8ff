"""The error budget: the squared error of a configuration attributed to each approximation.

Quantity: the noise-corrected mean squared error over the object's pixels,
v = mean over pixels and channels of ((x - r)^2 - var_x - var_r), against the ``direct``
ground truth (both images' noise removed, so v estimates the squared bias).

The approximations of the method, each switched off for real:

==================== ======================================= =========================================
approximation        on (the configuration)                   off
==================== ======================================= =========================================
SH truncation        ``sh_bands``                             the largest order used (``reduced``: not
                                                              removed, bands beyond it remain)
transfer sampling    ``samples`` directions                   removed: extrapolated to S -> inf in 1/S
                                                              from S/2 and S (v = 2 v_S - v_S/2)
layer subset         the subset's layers                      all K layers computed
polynomial order     the layer polynomial                     no polynomial (the computed layers, linear
                                                              between subset layers)
planar tau           planar (locally flat shells)             traced through the real fur mesh
vertex interpolation transfer interpolated from vertices       transfer at each shading point
==================== ======================================= =========================================

For the n applicable approximations the error v(A) is measured for every set A of them
switched on (2^n configurations, at a small image size), and the total v(all) - v(none) is
attributed by Shapley values, phi_i = sum over A not containing i of
|A|! (n - |A| - 1)! / n! (v(A + i) - v(A)), which add up to it exactly. Beside each: the
one-at-a-time difference v(all) - v(all - i) and the interaction (their difference). v(none),
the error with every approximation off, is the residual (a reduced approximation's remainder
and the convergence error, which should be at the noise floor).

Standard errors come from R replicates: every one of the 2^n sets is measured again at R
independent seeds (transfer directions ``cfg.seed + r``, view jitter ``seed + r``), and each
quantity's standard error is the SD of its R values / sqrt(R). That counts the method's noise as
it is, correlated over the pixels that share a cell's transfer (a bootstrap over pixels, which
takes pixels as independent, does not). The ground truth is one image shared by every set and
replicate, so its noise eps is invisible to the replicates; it is added from its variance. In
v(A) it enters as -2 (x_A - mu) eps + (eps^2 - var_r): the second term is the same for every
set and cancels in every share, dividend and difference (whose coefficients sum to 0), and
stays in the total and the residual; the first does not cancel (x_A differs between sets), and
its variance 4 sum D^2 var_r / n^2 (D = the quantity's combination of the sets' mean images, n
pixel values) is added in quadrature. The relit image's variance comes from ``groups`` view
groups of ``pixel_samples`` sub-pixel samples; ``method_to_gt_variance`` says how it compares
with the ground truth's (below 1 keeps the noise correction from dominating).

Power: the total is to be ``target_sigmas`` (5) standard errors above zero; ``power`` says
whether it is, and where not (``warnings``) what would reach it: the replicates needed (the
method's part of the SE falls as 1/sqrt(R)) with the time they take at the measured time per
replicate, or a ground truth of more spp where its noise alone is too large.
``noise_floor_mse`` is 2 SE of the total, the smallest error this budget can tell from zero.

SH truncation can only be reduced: "off" is more bands. Those are raised by 2 (up to
:data:`furprt.model.sh.MAX_BANDS`) until the share's sign is the same in every replicate and at
least 2 SE from zero (``sh_ladder`` lists each step); otherwise it is marked ``not resolved``.

``compare``: the difference between the configuration's error and another configuration's that
is the same with some approximations off (the demo's subset 1,16 at order 1 against all layers
without a polynomial), paired (same seeds), split into Harsanyi dividends (the part of the error
that appears only when every approximation of a set is on: pure interactions; a negative one is
errors that cancel), and into each switched-off approximation's effect alone plus their joint
interaction. The missing interreflection (``full`` against ``direct`` ground truth) is a
separate line: it is not an approximation of the method but of the comparison.
``missing_interreflection`` is what is left of it at the configuration's ``bounces`` N
(:mod:`furprt.method.bounce`): per pixel m = (full - direct) - (x_N - x_0), the ground truth's
interreflection less the light the method's N bounce passes add (x_N the configuration's relit
image, x_0 the same configuration at N = 0: one extra relit image per replicate, none at N = 0),
so that it does not mix in the method's own error against ``direct``; a budget at N = 0, 1, 2
shows it shrinking. Its D = mean lum(m) over the object pixels, with its SE (replicates' SD /
sqrt(R), and both ground truths' noise from their variances, taken as independent).
"""
from __future__ import annotations

import itertools
import math
import time

import numpy as np

from tqdm.auto import tqdm

from furprt.errors import ParameterError
from furprt.method.compress import NO_POLYNOMIAL, is_polynomial
from furprt.model.params import MODES
from furprt.model.sh import MAX_BANDS
from furprt.model.spec import load_scene

from . import metrics as M
from .evaluate import SceneState, Settings, relit

__all__ = ["APPROXIMATIONS", "error_budget", "shapley", "shapley_coefficients", "dividend_coefficients"]

APPROXIMATIONS = ("SH truncation", "transfer sampling", "layer subset", "polynomial order", "planar tau",
                  "vertex interpolation")


def shapley(v: dict, names: list[str]) -> dict:
    """Shapley values of the value function ``v``: phi_i = sum over A not holding i of
    |A|! (n - |A| - 1)! / n! (v(A + i) - v(A)); they add up to v(all) - v(none).

    Parameters
    ----------
    v : ``{frozenset of names switched on: value}`` for every subset of ``names``.
    names : the players (approximations).

    Returns
    -------
    dict ``{name: phi}``.

    References
    ----------
    L. S. Shapley, "A value for n-person games", in Contributions to the Theory of Games II,
    Annals of Mathematics Studies 28, Princeton University Press (1953) 307-317.

    Examples
    --------
    >>> v = {frozenset(): 0.0, frozenset("a"): 1.0, frozenset("b"): 2.0, frozenset("ab"): 5.0}
    >>> shapley(v, ["a", "b"])                        # the interaction 2 is split evenly
    {'a': 2.0, 'b': 3.0}
    """
    n = len(names)
    out = {}
    for i in names:
        others = [x for x in names if x != i]
        phi = 0.0
        for k in range(n):
            w = math.factorial(k) * math.factorial(n - k - 1) / math.factorial(n)
            for A in itertools.combinations(others, k):
                A = frozenset(A)
                phi += w * (v[A | {i}] - v[A])
        out[i] = phi
    return out


def _applicable(cfg) -> list[str]:
    out = ["SH truncation", "transfer sampling"]
    if cfg.subset != "all":
        out.append("layer subset")
    if is_polynomial(cfg.poly_order):
        out.append("polynomial order")
    if cfg.tau == "planar":
        out.append("planar tau")
    if cfg.transfer_at == "vertices":
        out.append("vertex interpolation")
    return out


def _config_for(cfg, on: frozenset, off_bands: int, samples: int, pixel_samples: int):
    c = cfg.with_(pixel_samples=pixel_samples)
    if "SH truncation" not in on:
        c = c.with_(sh_bands=off_bands)
    c = c.with_(samples=samples)
    if "layer subset" not in on:
        c = c.with_(subset="all")
    if "polynomial order" not in on:
        c = c.with_(poly_order=NO_POLYNOMIAL)
    if "planar tau" not in on and cfg.tau == "planar":
        c = c.with_(tau="traced")
    if "vertex interpolation" not in on:
        c = c.with_(transfer_at="points")
    return c


def _pixel_errors(img: M.Image, ref: M.Image, mask) -> np.ndarray:
    """Per object pixel: sum over channels of (x - r)^2 - var_x - var_r, / 3."""
    d2 = (img.mean - ref.mean) ** 2 - img.variance - ref.variance
    return d2[mask].mean(-1)


def shapley_coefficients(names: list[str]) -> dict:
    """The Shapley value of each name as a linear combination sum_A c(A) v(A) of the measured sets (its
    standard error then follows from the replicates' values of that combination).

    Parameters
    ----------
    names : the players.

    Returns
    -------
    dict ``{name: {frozenset A: c(A)}}``.

    References
    ----------
    L. S. Shapley (1953), see :func:`shapley`.

    Examples
    --------
    >>> c = shapley_coefficients(["a", "b"])["a"]
    >>> sorted((sorted(A), w) for A, w in c.items())
    [([], -0.5), (['a'], 0.5), (['a', 'b'], 0.5), (['b'], -0.5)]
    """
    n = len(names)
    out = {}
    for i in names:
        others = [x for x in names if x != i]
        c = {}
        for k in range(n):
            w = math.factorial(k) * math.factorial(n - k - 1) / math.factorial(n)
            for A in itertools.combinations(others, k):
                A = frozenset(A)
                c[A | {i}] = c.get(A | {i}, 0.0) + w
                c[A] = c.get(A, 0.0) - w
        out[i] = c
    return out


def dividend_coefficients(T) -> dict:
    """The Harsanyi dividend d(T) as a linear combination of the measured sets: the part of v that
    appears only when every approximation of T is on (d of one approximation is its own effect from
    all-off; of two, their pure interaction; ...). v(A) = sum of d(T) over T of A.

    Parameters
    ----------
    T : the approximations of the dividend.

    Returns
    -------
    dict ``{frozenset S: (-1)^(|T| - |S|)}`` over the subsets S of T.

    References
    ----------
    J. C. Harsanyi, "A simplified bargaining model for the n-person cooperative game",
    International Economic Review 4 (1963) 194-220.

    Examples
    --------
    >>> sorted((sorted(S), c) for S, c in dividend_coefficients(["a", "b"]).items())
    [([], 1.0), (['a'], -1.0), (['a', 'b'], 1.0), (['b'], -1.0)]
    """
    T = list(T)
    return {frozenset(S): (-1.0) ** (len(T) - k) for k in range(len(T) + 1) for S in itertools.combinations(T, k)}


class _Replicates:
    """The measured sets of every replicate, and the statistics of linear combinations of their values.

    ``vals[r][A]``: v(A) of replicate r; ``xeff[r][A]``: the masked (npx, 3) image whose error v(A) is
    (for a set with transfer sampling off, the 1/S extrapolation 2 x_S - x_S/2, which is what multiplies the
    ground truth's noise). The ground truth (``ref``, ``ref_var``) is shared by every replicate."""

    def __init__(self, ref, ref_var):
        self.ref, self.ref_var = ref, ref_var
        self.vals, self.xeff = [], []

    def stats(self, c: dict) -> dict:
        """Mean over replicates of sum_A c(A) v(A), with its standard error: replicate SD / sqrt(R) (the
        method's noise: transfer directions and view jitter, correlated over pixels as they are) and the
        shared ground truth's noise, which replicates cannot see, added from its variance (module docstring)."""
        q = np.array([sum(w * v[A] for A, w in c.items()) for v in self.vals])
        R = len(q)
        se_rep = float(np.std(q, ddof=1) / math.sqrt(R)) if R > 1 else float("nan")
        D = sum(w * (np.mean([x[A] for x in self.xeff], 0) - self.ref) for A, w in c.items())
        n = self.ref.size
        csum = sum(c.values())
        var_gt = 4.0 * float(np.sum(D * D * self.ref_var)) / n ** 2
        var_gt += csum * csum * 2.0 * float(np.sum(self.ref_var ** 2)) / n ** 2
        se_gt = math.sqrt(max(var_gt, 0.0))
        return {"value": float(np.mean(q)), "se": math.sqrt(se_rep ** 2 + se_gt ** 2) if R > 1 else se_gt,
                "se_method": se_rep, "se_gt": se_gt, "replicates": [float(x) for x in q]}


class _Run:
    """The measured sets of a budget's replicates: per replicate its scene state, configuration and cache
    of relit images; the object mask (taken from the first image measured) and the sets' errors."""

    def __init__(self, states, cfgs, ref, pixel_samples, bar, held=frozenset()):
        self.states, self.cfgs, self.ref, self.ps, self.bar = states, cfgs, ref, pixel_samples, bar
        self.held = frozenset(held)           # approximations on in every set (not switched in this budget)
        R = len(states)
        self.mask, self.caches = None, [{} for _ in range(R)]
        self.errs, self.xeff = [dict() for _ in range(R)], [dict() for _ in range(R)]
        self.how, self.vxs = {}, []

    def _one(self, r, c, off_bands):
        """(per-pixel errors, masked image, mean variance) of configuration ``c`` in replicate ``r`` (cached)."""
        cache = self.caches[r]
        k = (c.key(), off_bands)
        if k not in cache:
            img, _ = relit(self.states[r], c, max(off_bands, c.sh_bands))
            if not np.all(np.isfinite(img.mean)):
                raise ParameterError(f"error budget: configuration {c.as_dict()} gave "
                                     f"{int(np.sum(~np.isfinite(img.mean)))} non-finite pixel values")
            if self.mask is None:
                self.mask = M.object_mask(img, self.ref)
            m = self.mask
            cache[k] = (_pixel_errors(img, self.ref, m), img.mean[m], float(np.mean(img.variance[m])))
        return cache[k]

    def measure(self, r, A, off_bands):
        """(per-pixel errors, effective masked image, variance, sampling note) of the set ``A`` switched on."""
        cfg = self.cfgs[r]
        S = cfg.samples
        full = _config_for(cfg, A, off_bands, pixel_samples=self.ps, samples=S)
        if "transfer sampling" in A:
            e, x, vx = self._one(r, full, off_bands)
            return e, x, vx, f"{S} samples"
        # E[v(S)] = B + c / S: B = 2 v(S) - v(S/2)
        half = _config_for(cfg, A, off_bands, pixel_samples=self.ps, samples=max(1, S // 2))
        e_h, x_h, _ = self._one(r, half, off_bands)
        e_f, x_f, vx = self._one(r, full, off_bands)
        return 2 * e_f - e_h, 2 * x_f - x_h, vx, f"extrapolated in 1/S from {max(1, S // 2)} and {S} samples"

    def run_sets(self, sets, bands, full) -> _Replicates:
        """Measure ``sets`` in every replicate at ``bands`` for SH truncation off; the replicates' statistics."""
        for r in range(len(self.states)):
            for A in sets:
                e, x, vx, h = self.measure(r, A | self.held, bands)
                self.errs[r][A], self.xeff[r][A], self.how[A] = e, x, h
                if A == full:
                    self.vxs.append(vx)
                if self.bar:
                    self.bar.update(1)
        reps = _Replicates(self.ref.mean[self.mask], self.ref.variance[self.mask])
        reps.vals = [{A: float(np.mean(e)) for A, e in er.items()} for er in self.errs]
        reps.xeff = self.xeff
        return reps


def _find_set(cfg, other, names, off_bands, pixel_samples, held=frozenset()):
    """The set B of ``cfg``'s approximations that, switched on (the others off, ``held`` always on), is the
    configuration ``other``."""
    fields = ("scene", "alpha", "sh_bands", "samples", "subset", "poly_order", "tau", "transfer_at", "window")
    want = {k: getattr(other, k) for k in fields}
    rest = [x for x in names if x not in ("SH truncation", "transfer sampling")]
    for k in range(len(rest) + 1):
        for B in itertools.combinations(rest, k):
            B = frozenset(B) | ({"SH truncation", "transfer sampling"} & set(names))
            c = _config_for(cfg, B | held, off_bands, pixel_samples=pixel_samples, samples=cfg.samples)
            if {f: getattr(c, f) for f in fields} == want:
                return B
    raise ParameterError(
        f"error budget comparison: {other.as_dict()} is not {cfg.as_dict()} with some of its approximations "
        f"switched off", hint="compare configurations of the same scene, alpha, SH bands, samples and window that "
                              "differ in layer subset, polynomial order, tau (planar -> traced) or transfer_at "
                              "(vertices -> points) only")


def error_budget(study, cfg, *, resolution=None, progress: bool = False, max_bands: int | None = None,
                 groups: int = 4, pixel_samples: int | None = None, replicates: int = 4, seed: int = 0,
                 target_sigmas: float = 5.0, sh_ladder: bool = True, sh_max_bands: int | None = None,
                 sh_max_steps: int = 2, compare=None, approximations=None) -> dict:
    """The Shapley error budget of ``cfg`` (see the module docstring); a JSON-able dict.

    Parameters
    ----------
    study : the :class:`~furprt.reports.study.Study` (its scene, overrides, ground-truth spp).
    cfg : the :class:`~furprt.reports.config.Config` whose error is split.
    resolution : (W, H) of the budget's images (default: at most 24x24).
    max_bands : SH bands of "SH truncation off" (default: the sweep's largest, at least ``sh_bands + 2``).
    groups, pixel_samples : view groups and sub-pixel samples of the relit images (default
        ``pixel_samples``: the configuration's); the method's variance should stay below the ground
        truth's (``method_to_gt_variance`` < 1; ``warnings`` says so otherwise).
    replicates : independent repetitions R (transfer seed ``cfg.seed + r``, view seed ``seed + r``):
        standard errors are the replicates' SD / sqrt(R), with the shared ground truth's noise added.
    target_sigmas : the total must be this many standard errors above zero (``power``), else a
        warning says what would reach it.
    sh_ladder : raise the bands of "SH truncation off" (by 2, up to ``sh_max_bands``, default
        :data:`furprt.model.sh.MAX_BANDS`) until the SH share's sign is stable over the replicates
        (all of one sign, at least 2 SE from zero); else the share is marked ``not resolved``. It
        stops (``sh_ladder[-1]["stop"]``, :func:`_ladder_stop`) after ``sh_max_steps`` raises, or when
        a raise no longer changes the share (paired, within 2 SE): each raise re-renders half the sets.
    compare : a Config that is ``cfg`` with some approximations switched off (e.g. all layers without
        polynomial): ``comparison`` then splits the difference of the two errors into the dividends
        (pure interactions) that make it.
    approximations : the approximations to switch (default: every applicable one); the others stay on in
        every set ("held on"): 2^n sets of the n given ones (4 instead of 32 for subset and polynomial).

    Returns
    -------
    dict: ``approximations`` (per approximation: ``shapley`` ± ``shapley_se``, ``one_at_a_time``, ``interaction``),
    ``total_mse`` ± ``total_mse_se``, ``power``, ``warnings``, ``sh_ladder``, ``comparison``, ``combinations`` ...
    """
    t0 = time.perf_counter()
    R, res, ps = _check_budget(study, cfg, replicates, resolution, pixel_samples)
    off_bands, top_bands = _off_bands(study, cfg, max_bands, sh_max_bands)
    names, held = _switched(cfg, approximations)
    full = frozenset(names)
    combos = [frozenset(c) for k in range(len(names) + 1) for c in itertools.combinations(names, k)]
    if compare is not None:
        _find_set(cfg, compare, names, off_bands, ps, held)    # refused before anything is rendered
    states, cfgs = _replicate_states(study, cfg, R, res, groups, seed)
    bar = tqdm(total=len(combos) * R, desc="error budget", unit="set", leave=False) if progress else None
    run = _Run(states, cfgs, states[0].gt_images["direct"], ps, bar, held)
    t_sets = time.perf_counter()                 # time per replicate: the first pass over every set
    reps = run.run_sets(combos, off_bands, full)
    t_rep = (time.perf_counter() - t_sets) / R
    reps, ladder, off_bands = _sh_ladder(run, reps, combos, off_bands, names,
                                         dict(on=sh_ladder, top=top_bands, max_steps=sh_max_steps))
    bar and bar.close()
    values = {A: float(np.mean([v[A] for v in reps.vals])) for A in combos}
    out = _budget_doc(run, reps, values, cfg, names, ladder, off_bands, dict(
        res=res, groups=groups, seed=seed, R=R, t_rep=t_rep, target_sigmas=target_sigmas,
        gt_spp=study.gt_spp or states[0].gt["direct"].spp))
    if compare is not None:
        out["comparison"] = _comparison(reps, cfg, compare, names, off_bands, ps, held)
    out["time_s"] = time.perf_counter() - t0
    return out


def _switched(cfg, approximations) -> tuple[list, frozenset]:
    """The approximations a budget switches (``approximations``, default every applicable one) and those
    it holds on in every set."""
    names = _applicable(cfg)
    if approximations is not None:
        bad = [x for x in approximations if x not in APPROXIMATIONS]
        if bad or not approximations:
            raise ParameterError(f"error budget approximations = {list(approximations)!r}: expected some of "
                                 f"{', '.join(APPROXIMATIONS)}")
        names = [x for x in names if x in set(approximations)]
        if not names:
            raise ParameterError(f"error budget approximations = {list(approximations)!r}: none applies to "
                                 f"{cfg.as_dict()} (applicable: {', '.join(_applicable(cfg))})")
    return names, frozenset(_applicable(cfg)) - frozenset(names)


def _off_bands(study, cfg, max_bands, sh_max_bands) -> tuple[int, int]:
    """The SH bands of "SH truncation off" (default: the sweep's largest, at least ``sh_bands + 2``) and the
    most the ladder may raise them to."""
    sweep_bands = max([cfg.sh_bands] + list(study.axes.get("sh_bands") or []))
    top_bands = int(min(MAX_BANDS, sh_max_bands or MAX_BANDS))
    return int(max_bands or min(MAX_BANDS, max(sweep_bands, cfg.sh_bands + 2))), top_bands


def _check_budget(study, cfg, replicates, resolution, pixel_samples) -> tuple:
    """Refuse a budget that cannot be measured; (replicates, resolution, pixel samples)."""
    if cfg.samples < 2:
        raise ParameterError(f"error budget of {cfg.samples} sample: the 1/S extrapolation needs at least 2")
    if int(replicates) < 2:
        raise ParameterError(f"error budget replicates = {replicates}: expected at least 2 (standard errors come "
                             f"from the spread over replicates)")
    W, H = study.base_scene(cfg.scene).camera.resolution
    res = list(resolution) if resolution else [min(W, 24), min(H, 24)]
    return int(replicates), res, int(pixel_samples or cfg.pixel_samples)


def _replicate_states(study, cfg, R, res, groups, seed) -> tuple:
    """The scene state and configuration of each replicate r (transfer seed ``cfg.seed + r``, view seed
    ``seed + r``), at the budget's resolution, with the study's overrides and ground-truth spp."""
    ov = dict(study.overrides, **{"camera.resolution": list(res)})
    base = load_scene(cfg.scene, ov)
    states, cfgs = [], []
    for r in range(R):
        settings = Settings(gt_spp=study.gt_spp, resolution=list(res), groups=int(groups), modes=MODES,
                            view_seed=seed + r, frames=1, progress=False)
        cfgs.append(cfg.with_(seed=cfg.seed + r))
        states.append(SceneState(settings, cfgs[-1], base))
    return states, cfgs


def _sh_ladder(run, reps, combos, off_bands, names, rules) -> tuple:
    """Raise the bands of "SH truncation off" by 2 until the SH share's sign is stable over the replicates,
    or a stop rule holds (:func:`_ladder_stop`; ``rules``: ``on``, ``top``, ``max_steps``); (replicates'
    statistics, the ladder's steps, the bands reached). No ladder where SH truncation is not switched."""
    ladder = []
    if "SH truncation" not in names:
        return reps, ladder, off_bands
    coeffs = shapley_coefficients(names)["SH truncation"]
    full = frozenset(names)
    while True:
        s = reps.stats(coeffs)
        stable = bool(all(x > 0 for x in s["replicates"]) or all(x < 0 for x in s["replicates"])) and \
            abs(s["value"]) >= M.DETECT_SIGMAS * s["se"]
        ladder.append({"bands": off_bands, "shapley": s["value"], "shapley_se": s["se"], "sign_stable": stable,
                       "replicates": s["replicates"]})
        stop = _ladder_stop(ladder, stable, rules["on"], off_bands, rules["top"], rules["max_steps"])
        if stop:
            ladder[-1]["stop"] = stop
            return reps, ladder, off_bands
        off_bands = min(rules["top"], off_bands + 2)
        for st in run.states:
            st.transfers.clear()              # vertex transfers are computed at the largest order in use
        if run.bar:
            run.bar.total += len(run.states) * sum("SH truncation" not in A for A in combos)
        reps = run.run_sets([A for A in combos if "SH truncation" not in A], off_bands, full)


def _ladder_stop(ladder, stable, on, bands, top, max_steps) -> str:
    """Why the SH ladder stops after its last rung ('' = raise the bands again); see ``sh_max_steps``."""
    if stable:
        return "sign stable"
    if not on:
        return "ladder off"
    if bands >= top:
        return f"largest order ({top} bands)"
    if len(ladder) > max_steps:
        return f"{max_steps} raises (sh_max_steps)"
    if len(ladder) >= 2:
        a, b = np.asarray(ladder[-1]["replicates"]), np.asarray(ladder[-2]["replicates"])
        d = a - b
        se = float(np.std(d, ddof=1) / math.sqrt(len(d))) if len(d) > 1 else float("inf")
        if abs(float(np.mean(d))) < M.DETECT_SIGMAS * se:
            ladder[-1]["change_from_previous"] = float(np.mean(d))
            ladder[-1]["change_se"] = se
            return (f"converged: {ladder[-2]['bands']} -> {bands} bands changed the share by {np.mean(d):.2g} "
                    f"± {se:.2g} (paired over the replicates), within {M.DETECT_SIGMAS:g} SE")
    return ""


def _approximation_rows(reps, values, cfg, names, ladder, off_bands, held=frozenset()) -> list[dict]:
    """One row per approximation: its Shapley share ± SE, one-at-a-time difference and interaction."""
    full = frozenset(names)
    phi = shapley(values, names)
    coeffs = shapley_coefficients(names)
    resolved = ladder[-1]["sign_stable"] if ladder else True
    off = {"SH truncation": "" if not ladder else f"{off_bands} bands (reduced, not removed)" + (
               "" if resolved else f"; sign not stable over the replicates up to {off_bands} bands: not resolved"),
           "transfer sampling": f"S -> infinity (extrapolated in 1/S from {max(1, cfg.samples // 2)} and "
                                f"{cfg.samples})",
           "layer subset": "all layers", "polynomial order": "no polynomial",
           "planar tau": "traced tau", "vertex interpolation": "transfer per shading point"}
    rows = []
    for i in APPROXIMATIONS:
        if i in held:
            rows.append({"approximation": i, "status": "held on", "shapley": 0.0, "shapley_se": 0.0,
                         "one_at_a_time": 0.0, "interaction": 0.0,
                         "why": "on in every set: not switched off in this budget (approximations)"})
            continue
        if i not in names:
            rows.append({"approximation": i, "status": "not applicable", "shapley": 0.0, "shapley_se": 0.0,
                         "one_at_a_time": 0.0, "interaction": 0.0, "why": _why_not(i, cfg)})
            continue
        st_i = reps.stats(coeffs[i])
        oat = reps.stats({full: 1.0, full - {i}: -1.0})
        sign_stable = bool(all(x > 0 for x in st_i["replicates"]) or all(x < 0 for x in st_i["replicates"]))
        status = ("reduced" if resolved else "not resolved") if i == "SH truncation" else "removed"
        rows.append({"approximation": i, "status": status, "off": off[i], "shapley": phi[i], "shapley_se": st_i["se"],
                     "shapley_se_method": st_i["se_method"], "shapley_se_gt": st_i["se_gt"],
                     "shapley_replicates": st_i["replicates"], "sign_stable": sign_stable,
                     "at_floor": bool(abs(phi[i]) < M.DETECT_SIGMAS * st_i["se"]),
                     "one_at_a_time": oat["value"], "one_at_a_time_se": oat["se"], "interaction": phi[i] - oat["value"]})
    return rows


def _budget_doc(run, reps, values, cfg, names, ladder, off_bands, k) -> dict:
    """The budget's JSON-able document (``k``: resolution, groups, seed, R, t_rep, target_sigmas, gt_spp)."""
    full, none = frozenset(names), frozenset()
    mask, ref, R, ps = run.mask, run.ref, k["R"], run.ps
    npx = int(mask.sum())
    tot, resid = reps.stats({full: 1.0}), reps.stats({none: 1.0})
    total = values[full]
    power = _power(tot, R, k["t_rep"], k["target_sigmas"], k["res"], npx, k["gt_spp"])
    var_ratio = float(np.mean(run.vxs) / max(float(np.mean(ref.variance[mask])), 1e-300))
    warnings = list(power["warnings"])
    if var_ratio >= 1:
        warnings.append(f"the method's variance is {var_ratio:.2g}x the ground truth's ({k['groups']} groups x {ps} "
                        f"pixel samples): raise groups or pixel_samples by {math.ceil(var_ratio * 1.25):d}x")
    if ladder and not ladder[-1]["sign_stable"]:
        warnings.append(f"SH truncation: the share's sign is not stable over the {R} replicates up to {off_bands} "
                        f"bands (not resolved; the ladder stopped: {ladder[-1].get('stop', '?')})")
    detail = [{"on": sorted(A), "mse": values[A], "mse_se": reps.stats({A: 1.0})["se"],
               "rmse": math.sqrt(max(values[A], 0.0)), "sampling": run.how[A],
               "config": _config_for(cfg, A | run.held, off_bands, pixel_samples=ps, samples=cfg.samples).as_dict()}
              for A in values]
    gt0 = run.states[0].gt["direct"]
    return {"quantity": "noise-corrected MSE over object pixels against the direct ground truth (linear radiance)",
            "config": cfg.as_dict(), "resolution": k["res"], "object_pixels": npx,
            "gt_spp": gt0.spp, "replicates": R, "groups": int(k["groups"]), "pixel_samples": ps,
            "seeds": {"transfer": [c.seed for c in run.cfgs], "view": [k["seed"] + r for r in range(R)]},
            "se_method": "SD over the replicates / sqrt(R) (transfer and view seeds), with the shared ground truth's "
                         "noise added in quadrature from its variance",
            "method_to_gt_variance": var_ratio,
            "approximations": _approximation_rows(reps, values, cfg, names, ladder, off_bands, run.held),
            "held_on": sorted(run.held), "total_mse": total, "total_mse_se": tot["se"],
            "total_mse_se_method": tot["se_method"], "total_mse_se_gt": tot["se_gt"],
            "total_rmse": math.sqrt(max(total, 0.0)), "residual_mse": values[none], "residual_mse_se": resid["se"],
            "residual_note": "every approximation off: the reduced SH remainder plus convergence error"
            if not run.held else f"every switched approximation off, {', '.join(sorted(run.held))} held on",
            "noise_floor_mse": M.DETECT_SIGMAS * tot["se"], "power": power, "warnings": warnings,
            "sh_ladder": ladder,
            "sum_check": float(sum(shapley(values, names).values()) + values[none] - total),
            "evaluations": sum(len(c) for c in run.caches), "combinations": detail,
            "interreflection": _interreflection(run.states[0], cfg, mask),
            "missing_interreflection": _missing_interreflection(run, cfg, full, off_bands),
            "time_per_replicate_s": k["t_rep"]}


def _power(tot, R, t_rep, target, res, npx, gt_spp) -> dict:
    """Is the total ``target`` SE above zero? If not, what would be: replicates (the method's part of the SE
    falls as 1/sqrt(R)) or ground-truth spp (its part falls as 1/sqrt(spp)), with the time it would take."""
    total, se, se_m, se_g = tot["value"], tot["se"], tot["se_method"], tot["se_gt"]
    sig = total / se if se > 0 else float("inf")
    out = {"total_sigmas": sig, "target_sigmas": target, "reached": bool(sig >= target), "warnings": []}
    if out["reached"]:
        return out
    allowed = total / target
    msg = (f"the total {total:.3g} ± {se:.2g} is {sig:.1f} SE from zero, below {target:g} SE at {res[0]}x{res[1]} "
           f"({npx} object pixels, {R} replicates)")
    if total <= 0:
        out["what_would"] = (f"nothing at this size: the total is not above zero (the configuration's error is "
                             f"below this budget's noise, {M.DETECT_SIGMAS:g} SE = {M.DETECT_SIGMAS * se:.2g})")
    elif allowed ** 2 > se_g ** 2:
        need = math.ceil(R * se_m ** 2 / (allowed ** 2 - se_g ** 2))
        out.update(replicates_needed=need, time_needed_s=need * t_rep)
        out["what_would"] = (f"{need} replicates (about {need * t_rep / 60:.0g} min at this size), the ground "
                             f"truth's share of the SE staying {se_g:.2g}")
    else:
        spp = math.ceil(gt_spp * se_g ** 2 / (0.5 * allowed ** 2))
        out.update(gt_spp_needed=spp)
        out["what_would"] = (f"the ground truth's noise alone ({se_g:.2g}) is above total / {target:g}: a ground "
                             f"truth of about {spp} spp (from {gt_spp}) and more replicates")
    out["warnings"].append(msg + ": " + out["what_would"])
    return out


def _comparison(reps, cfg, other, names, off_bands, ps, held=frozenset()) -> dict:
    """The difference of ``cfg``'s error and ``other``'s (``cfg`` with the approximations of F - B off),
    split into the Harsanyi dividends of the sets that hold one of the approximations switched off."""
    full = frozenset(names)
    B = _find_set(cfg, other, names, off_bands, ps, held)
    off = sorted(full - B)
    diff = reps.stats({full: 1.0, B: -1.0})
    a, b = reps.stats({full: 1.0}), reps.stats({B: 1.0})
    terms = []
    for k in range(1, len(names) + 1):
        for T in itertools.combinations(sorted(names), k):
            T = frozenset(T)
            if T <= B:
                continue
            d = reps.stats(dividend_coefficients(T))
            terms.append({"set": sorted(T), "dividend": d["value"], "se": d["se"],
                          "sigmas": d["value"] / d["se"] if d["se"] > 0 else float("inf")})
    terms.sort(key=lambda t: -abs(t["dividend"]))
    # each switched-off approximation alone (on top of B), and what they do together beyond that
    alone = {i: reps.stats({B | {i}: 1.0, B: -1.0}) for i in off}
    joint = {full: 1.0, B: -1.0}
    for i in off:
        joint[B | {i}] = joint.get(B | {i}, 0.0) - 1.0
        joint[B] = joint.get(B, 0.0) + 1.0
    inter = reps.stats(joint)
    noise = abs(diff["value"]) < M.DETECT_SIGMAS * diff["se"]
    big = [t for t in terms if abs(t["sigmas"]) >= M.DETECT_SIGMAS][:3]
    if noise:
        why = (f"the difference {diff['value']:.3g} ± {diff['se']:.2g} cannot be told from zero at this size: noise")
    else:
        why = (f"the difference {diff['value']:.3g} ± {diff['se']:.2g} ({diff['value'] / diff['se']:.1f} SE); "
               + ", ".join(f"{' x '.join(t['set'])}: {t['dividend']:.2g} ± {t['se']:.2g}"
                           for t in big)
               + ("; the approximations' joint interaction " + f"{inter['value']:.2g} ± {inter['se']:.2g}"
                  + (" (their errors cancel)" if inter["value"] * sum(x["value"] for x in alone.values()) < 0
                     and abs(inter["value"]) >= M.DETECT_SIGMAS * inter["se"] else "")))
    return {"config": cfg.as_dict(), "other": other.as_dict(), "other_is": sorted(B), "switched_off": off,
            "mse": a["value"], "mse_se": a["se"], "other_mse": b["value"], "other_mse_se": b["se"],
            "difference": diff["value"], "difference_se": diff["se"], "difference_replicates": diff["replicates"],
            "is_noise": bool(noise),
            "alone": {i: {"value": s["value"], "se": s["se"]} for i, s in alone.items()},
            "joint_interaction": inter["value"], "joint_interaction_se": inter["se"],
            "dividends": terms, "sum_check": float(sum(t["dividend"] for t in terms) - diff["value"]),
            "explanation": why,
            "note": "difference = mse(config) - mse(other), paired (same seeds); = the sum of the dividends d(T) of "
                    "every set T that holds a switched-off approximation (sum_check), = the approximations' effects "
                    "alone on top of the other configuration + their joint interaction"}


def _why_not(i, cfg) -> str:
    return {"layer subset": "the configuration computes all layers", "polynomial order": "no polynomial",
            "planar tau": f"tau is {cfg.tau}", "vertex interpolation": "transfer is already per point"}.get(i, "")


def _interreflection(state, cfg, mask) -> dict:
    """The missing interreflection: the full (multiple scattering) ground truth against the direct one."""
    if "full" not in state.gt_images:
        return {}
    f, d = state.gt_images["full"], state.gt_images["direct"]
    e = _pixel_errors(f, d, mask)
    mv = M.compute(f, d, ["rmse"], mask=mask)["rmse"]
    return {"mse": float(np.mean(e)), "rmse": mv.best, "display": mv.display(),
            "mean_full_over_direct": float(f.mean[mask].mean() / max(d.mean[mask].mean(), 1e-30)),
            "note": "multiple scattering of the same shell model (full) minus single scattering (direct); the method "
                    "models single scattering only"}


def _missing_interreflection(run, cfg, full: frozenset, off_bands: int) -> dict:
    """What is left of the missing interreflection at ``cfg.bounces`` N (module docstring): D = mean
    lum((full - direct) - (x_N - x_0)) over the object pixels, ± its SE, and D_0 = mean lum(full - direct)."""
    st0 = run.states[0]
    if "full" not in st0.gt_images:
        return {}
    from furprt.imaging import LUMINANCE
    wl = np.asarray(LUMINANCE, np.float64)
    m = run.mask
    f, d = st0.gt_images["full"], st0.gt_images["direct"]
    gap = (f.mean[m] - d.mean[m]).astype(np.float64)                       # (npx, 3): full - direct
    var_gt = float(np.sum(f.variance_lum[m] + d.variance_lum[m])) / m.sum() ** 2
    q = []
    for r in range(len(run.states)):
        x_n = run.xeff[r][full]                                    # the configuration's image, as measured
        c = _config_for(run.cfgs[r], full | run.held, off_bands, pixel_samples=run.ps, samples=run.cfgs[r].samples)
        x_0 = run._one(r, c.with_(bounces=0), off_bands)[1] if cfg.bounces else x_n
        q.append(float(np.mean((gap - (x_n - x_0)) @ wl)))
    R = len(q)
    se = math.sqrt(float(np.var(q, ddof=1)) / R + var_gt)
    d0 = float(np.mean(gap @ wl))
    return {"bounces": int(cfg.bounces), "mean_lum": float(np.mean(q)), "mean_lum_se": se,
            "mean_lum_se_method": float(np.std(q, ddof=1)) / math.sqrt(R),
            "direct_gap_mean_lum": d0, "share_removed": 1.0 - abs(float(np.mean(q))) / max(abs(d0), 1e-30),
            "replicates": q,
            "note": f"mean lum((full - direct) - (x_N - x_0)) over the {int(m.sum())} object pixels, N = "
                    f"{int(cfg.bounces)}: the ground truth's interreflection less what the method's bounce passes "
                    f"add (x_0: the same configuration at N = 0); SE: replicates' SD / sqrt(R) with both ground "
                    f"truths' noise"}
