"""``calibrate``: fit the method's parameters to a ground truth by gradient descent (issue 21 item 2).

The method's relit image (views, vertex or per-point transfer, compositing, SH relight: the
same Dr.Jit program as :mod:`furprt.method.derivative`) is compared with a target image (the
scene's own ground truth, ``direct`` or ``full``, or a given mean image with its variance) over
the object pixels, and the parameters named in ``fit`` are moved by Mitsuba's ``mi.ad.Adam``.

Gradients: reverse mode through the method's bake and relight (compositing weights
exp(-alpha od), the per-pixel fold, the SH product, the colours), from one scalar loss, so one
backward pass serves every parameter. The vertex transfer's dependence on alpha is the one
part not taped in reverse: it is computed at the current alpha with its alpha tangent by
forward mode (:func:`furprt.method.derivative`'s vertex transfer, whose layer reconstruction
is a numpy linear map), and enters the taped program as the first-order expansion
``M(alpha0) + (alpha - alpha0) dM/dalpha`` around the current iterate: exact in value and in
derivative at every step, since it is recomputed at each step's alpha. Per-point transfer
(``transfer_at = 'points'``) is taped in reverse directly (exp(-alpha tau) per direction).

The loss (noise-aware, over the object pixels P = method coverage > 0, all three channels):

    L = mean over (p, c) of [ (m - g)^2 - v_m - v_g ]

with v_g the variance of the target's pixel mean and v_m that of the method's (over its view
groups). Its expectation is the mean squared bias of the method against the target, so its
**noise floor is 0**; its standard error ``loss_se`` is the SD over pixels of the per-pixel
term / sqrt(P). The gradient is that of the first term (the variances are held constant).
Convergence: ``L <= Z_STOP * loss_se`` (the loss within its noise of the floor) at two
consecutive steps, else ``steps`` steps (the 'exponential' rate); with the 'cosine' rate every step
is run and ``converged`` says whether the last loss is within ``Z_STOP`` SE of 0. With
``solve_albedos`` the albedos are solved by linear least squares at every iterate (variable
projection) and Adam moves the other parameters (see :func:`calibrate`).

Constraints: each parameter is optimised in a space where every value is valid: log alpha
(alpha > 0), logit albedo (each channel in (0, 1)), log lighting scale (> 0); Adam's learning
rate is one number in that space.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["calibrate", "method_image", "Calibration", "FITTABLE", "Z_STOP", "SCHEDULES", "loss_terms",
           "write_calibration", "load_reference"]

#: The parameters ``calibrate`` fits (the differentiable names of :mod:`furprt.model.differentiable`
#: less the single SH coefficients).
FITTABLE = ("fur.alpha", "materials.skin_albedo", "materials.fur_albedo", "materials.fur_albedo_tip", "lighting.scale")
#: Convergence: the loss within Z_STOP standard errors of its floor (0).
Z_STOP = 1.0
#: The learning-rate schedules of :func:`calibrate`.
SCHEDULES = ("exponential", "cosine")
_EPS = 1e-4                     # albedos are kept in [EPS, 1 - EPS] at the start (logit finite)


@dataclass
class Calibration:
    """The result of :func:`calibrate`.

    Parameters
    ----------
    scene, fit, against : str, tuple of str, str
        The scene's name, the fitted parameters, the target ('direct', 'full' or 'reference').
    start, values : dict
        Parameter -> value (a float, or an RGB list) before and after.
    loss, loss_se : list of float
        The loss at each iterate (index 0 is the start) and its standard error (floor 0, see the
        module docstring).
    trajectory : list of dict
        The values at each iterate.
    converged : bool
        Whether the loss came within ``Z_STOP`` SE of 0 (else the steps ran out).
    before, before_variance, after, after_variance : numpy.ndarray (H, W, 3)
        The method's image and the variance of its pixel means at the start and at the fitted values.
    reference, reference_variance : numpy.ndarray (H, W, 3)
        The target.
    mask : numpy.ndarray (H, W) of bool
        The object pixels.
    meta : dict
        The inputs (settings, seeds, rate).

    Examples
    --------
    >>> c = Calibration("s", ("fur.alpha",), "direct", {"fur.alpha": 1.0}, {"fur.alpha": 2.0}, [1.0, 0.0],
    ...                 [0.1, 0.1], [], True, *[np.zeros((1, 1, 3))] * 6, np.ones((1, 1), bool))
    >>> c.values["fur.alpha"]
    2.0
    """
    scene: str
    fit: tuple
    against: str
    start: dict
    values: dict
    loss: list
    loss_se: list
    trajectory: list
    converged: bool
    before: np.ndarray
    before_variance: np.ndarray
    after: np.ndarray
    after_variance: np.ndarray
    reference: np.ndarray
    reference_variance: np.ndarray
    mask: np.ndarray
    meta: dict = field(default_factory=dict)

    def summary(self) -> dict:
        """The JSON-able figures (no images).

        Returns
        -------
        dict

        Examples
        --------
        >>> c = Calibration("s", ("fur.alpha",), "direct", {"fur.alpha": 1.0}, {"fur.alpha": 2.0}, [1.0, 0.0],
        ...                 [0.1, 0.1], [], True, *[np.zeros((1, 1, 3))] * 6, np.ones((1, 1), bool))
        >>> c.summary()["loss_final"]
        0.0
        """
        return {"scene": self.scene, "fit": list(self.fit), "against": self.against, "start": self.start,
                "values": self.values, "loss": self.loss, "loss_se": self.loss_se, "loss_floor": 0.0,
                "loss_start": self.loss[0], "loss_final": self.loss[-1], "loss_final_se": self.loss_se[-1],
                "converged": self.converged, "steps_run": len(self.loss) - 1, "trajectory": self.trajectory,
                "n_pixels": int(self.mask.sum()), "meta": self.meta,
                "loss_definition": "mean over object pixels (method coverage > 0) and channels of "
                                   "(m - g)^2 - var_m - var_g; floor 0"}


def loss_terms(m, vm, g, vg, mask) -> tuple[float, float]:
    """The noise-corrected loss over ``mask`` and its standard error (see the module docstring).

    Parameters
    ----------
    m, vm, g, vg : numpy.ndarray (H, W, 3)
        The method's image and the variance of its pixel means; the target's and its variance.
    mask : numpy.ndarray (H, W) of bool

    Returns
    -------
    (float, float)
        L = mean of (m - g)^2 - vm - vg, and the SD over pixels of the per-pixel mean / sqrt(P).

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> g = rng.normal(0.5, 0.01, (32, 32, 3)); v = np.full_like(g, 1e-4)
    >>> L, se = loss_terms(np.full_like(g, 0.5), v * 0, g, v, np.ones((32, 32), bool))
    >>> abs(L) < 3 * se
    True
    """
    sel = np.asarray(mask, bool)
    e = ((np.asarray(m, np.float64) - g) ** 2 - vm - vg)[sel].mean(axis=1)        # per pixel
    P = len(e)
    return float(e.mean()), float(e.std(ddof=1) / math.sqrt(P)) if P > 1 else float("nan")


# -- parameters -------------------------------------------------------------------------------

def _check_fit(scene, fit, st: dict):
    """The parsed parameters of ``fit`` (a list or a comma-separated string), or a ParameterError."""
    from furprt.errors import ParameterError
    from furprt.model.differentiable import fur_basis_weights, parse_param
    names = [s.strip() for s in fit.split(",")] if isinstance(fit, str) else [str(s).strip() for s in (fit or ())]
    names = [s for s in names if s]
    if not names:
        raise ParameterError(f"fit = {fit!r}: empty; expected one or more of {', '.join(FITTABLE)}")
    if len(set(names)) != len(names):
        raise ParameterError(f"fit = {', '.join(names)}: a parameter named twice")
    out = []
    for n in names:
        p = parse_param(scene, n)                   # not differentiable / not in the scene
        if p.key not in FITTABLE:
            raise ParameterError(f"parameter {p.key!r}: not fitted by calibrate (single SH coefficients are not); "
                                 f"expected one of {', '.join(FITTABLE)}")
        if p.kind == "albedo" and p.key != "materials.skin_albedo" and fur_basis_weights(scene, p)[0] == "layers":
            raise ParameterError(f"parameter {p.key!r}: scene {scene.name!r} has one fur albedo per layer; calibrate "
                                 f"fits one RGB fur albedo (or a root and a tip)")
        out.append(p)
    return out


def _value(scene, key: str):
    m, sec = scene.materials, key.split(".")[-1]
    if key == "fur.alpha":
        return float(scene.fur.alpha)
    if key == "lighting.scale":
        return float(scene.lighting.scale)
    return [float(x) for x in np.asarray(getattr(m, sec), np.float64)]


def _to_opt(key: str, v):
    """The optimiser's variable of a value (log or logit), as mi.Float (1) or mi.Color3f."""
    from furprt.jit import mi
    if key in ("fur.alpha", "lighting.scale"):
        return mi.Float(math.log(max(float(v), 1e-6)))
    a = np.clip(np.asarray(v, np.float64), _EPS, 1 - _EPS)
    return mi.Color3f(*[float(x) for x in np.log(a / (1 - a))])


def _from_opt(key: str, u):
    """The parameter's value (a Dr.Jit expression of the optimiser's variable ``u``)."""
    from furprt.jit import dr
    if key in ("fur.alpha", "lighting.scale"):
        return dr.exp(u)
    return 1.0 / (1.0 + dr.exp(-u))


def _number(key: str, x):
    a = np.asarray(x, np.float64).ravel()
    return float(a[0]) if key in ("fur.alpha", "lighting.scale") else [float(c) for c in a]


# -- the method's image as a taped Dr.Jit program of the fitted values ------------------------

class _Method:
    """The method's fixed parts (geometry, view groups, lighting, settings) and its relit image
    at given parameter values (Dr.Jit expressions, taped for the reverse pass)."""

    def __init__(self, scene, st: dict, *, groups: int, resolution, seed: int, params):
        from furprt.model.differentiable import fur_basis_weights
        from furprt.model.geometry import build_geometry
        from furprt.model.lighting import Lighting
        from furprt.method.estimate import ViewSet
        self.scene, self.st = scene, st
        self.g = build_geometry(scene)
        self.views = ViewSet(scene, self.g, groups=groups, pixel_samples=int(st["pixel_samples"]),
                             resolution=resolution, seed=seed)
        self.light = Lighting.from_scene(scene).sh(int(st["sh_bands"]), st["window"])
        self.points = st["transfer_at"] == "points"
        self.basis = {p.key: ("skin" if p.key == "materials.skin_albedo" else fur_basis_weights(scene, p)[0])
                      for p in params if p.kind == "albedo"}
        self._ray_cache = {}            # per-point transfer: each view's rays, traced once (:meth:`_rays`)

    def images(self, vals: dict) -> list:
        """One relit image per view group (TensorXf (H, W, 3)) at ``vals`` (key -> Dr.Jit value)."""
        from furprt.jit import dr, mi
        a = vals.get("fur.alpha")
        a = dr.opaque(mi.Float, float(self.scene.fur.alpha)) if a is None else a
        s0 = float(self.scene.lighting.scale)
        sf = vals["lighting.scale"] / s0 if "lighting.scale" in vals else None
        lt = [dr.opaque(mi.Float, float(self.light[i, c])) * (1.0 if sf is None else sf)
              for i in range(self.light.shape[0]) for c in range(3)]
        cols = {self.basis[k]: [v[0], v[1], v[2]] for k, v in vals.items() if k in self.basis}
        vt = None if self.points else self._vertex_transfer(float(dr.detach(a)[0]))
        out = []
        for view in self.views.views:
            out.append(self._bake(view, a, vt).relight_dr(lt, cols or None))
        return out

    def _rays(self, view):
        """The per-point transfer's rays of ``view``'s records (:func:`furprt.method.transfer.point_rays`),
        traced once and kept: they do not depend on alpha, so each step's per-point transfer is
        :func:`~furprt.method.transfer.transfer_points`' at that alpha (seed ``seed * 1000 + group``), bit for
        bit, without marching the fur again."""
        from furprt.jit import dr, mi
        from furprt.method.transfer import point_rays
        key = id(view)
        if key not in self._ray_cache:
            # each view group its own direction set (seed * 1000 + group, as the groups' own seeds), so the
            # groups' spread holds the transfer's noise too (one seed for all: records of the same index would
            # share their directions, and the loss's noise correction would miss that part)
            i = next(j for j, v in enumerate(self.views.views) if v is view)
            r = view.records
            f32 = lambda x: x.astype(np.float32).T
            rays = point_rays(self.g, mi.Point3f(f32(r.skin)), mi.Float(r.height.astype(np.float32)),
                              mi.Vector3f(f32(r.normal)), samples=int(self.st["samples"]), tau=self.st["tau"],
                              seed=int(self.st["seed"]) * 1000 + i, origin=mi.Point3f(f32(r.point)))
            dr.eval(rays.w, rays.tau, rays.visible)
            self._ray_cache[key] = rays
        return self._ray_cache[key]

    def _vertex_transfer(self, alpha: float):
        """The vertex transfer at ``alpha`` and its alpha tangent, numpy (n, K*V) pairs: the method
        derivative's own (:func:`furprt.method.derivative.vertex_transfer_tangent`, alpha opaque)."""
        from furprt.method.derivative import vertex_transfer_tangent
        return vertex_transfer_tangent(self.g, self.st, alpha)

    def _bake(self, view, a, vt):
        from furprt.jit import dr, mi
        st = self.st
        if vt is None:
            from furprt.method.transfer import project_rays
            M = project_rays(self._rays(view), a, int(st["sh_bands"]))
            return view.bake(record_transfer=M, alpha=a)
        val, tan = vt
        da = a - dr.detach(a)           # first order around the current alpha: exact value and derivative there
        layers = [mi.Float(val[i].astype(np.float32)) + da * mi.Float(tan[i].astype(np.float32))
                  for i in range(val.shape[0])]
        return view.bake(layers_dr=layers, alpha=a)


# -- the fit --------------------------------------------------------------------------------

def _check_inputs(scene, against, reference, steps, lr, resolution):
    """Every bad input of :func:`calibrate` that needs no rendering: a ParameterError or InputError."""
    from furprt.errors import InputError, ParameterError
    from furprt.model.params import MODES
    if against not in MODES:
        raise ParameterError(f"against = {against!r}: expected one of {', '.join(MODES)}")
    if isinstance(steps, bool) or not isinstance(steps, (int, np.integer)) or steps < 1:
        raise ParameterError(f"steps = {steps!r}: expected an integer >= 1")
    if not (isinstance(lr, (int, float)) and math.isfinite(lr) and lr > 0):
        raise ParameterError(f"lr = {lr!r}: expected a finite number > 0")
    if reference is None:
        return None
    W, H = resolution or scene.camera.resolution
    mean, var = reference
    mean = np.asarray(mean, np.float64)
    var = np.zeros_like(mean) if var is None else np.asarray(var, np.float64)
    for what, a in (("reference", mean), ("reference variance", var)):
        if a.shape != (int(H), int(W), 3):
            raise InputError(f"{what}: shape {a.shape}; expected ({H}, {W}, 3), the method's image size "
                             f"(camera.resolution {W}x{H})")
        if not np.all(np.isfinite(a)) or (what == "reference variance" and np.any(a < 0)):
            raise InputError(f"{what}: non-finite{' or negative' if what != 'reference' else ''} values; expected "
                             f"finite pixel values{' >= 0' if what != 'reference' else ''}")
    return mean, var


# long: the numpydoc docstring (every parameter and error) is 55 of its lines; the body is 20
def calibrate(scene, fit=("fur.alpha", "materials.fur_albedo"), *, against: str = "direct", reference=None,
              steps: int = 40, lr: float = 0.15, decay: float = 0.93, seed: int = 0, config=None, spp: int | None = None,
              groups: int = 4, resolution=None, progress: bool = False, targets=(), schedule: str = "exponential",
              solve_albedos: bool = False, betas=(0.9, 0.999), start=None) -> Calibration:
    """Fit the method's parameters ``fit`` to a target image by gradient descent (``mi.ad.Adam``).

    Parameters
    ----------
    scene : furprt.model.spec.Scene
        Its values are the starting point (unless ``start`` gives them) and its ground truth the target.
    fit : sequence of str or str
        Parameters among :data:`FITTABLE` (a comma-separated string works too).
    against : {'direct', 'full'}
        The scene's ground truth fitted to, when ``reference`` is None.
    reference : (mean, variance), optional
        A target image (H, W, 3) and the variance of its pixel means (None: no noise) instead of
        the scene's ground truth (e.g. a ground truth rendered at other parameters).
    steps : int
        The most Adam steps (>= 1); the fit stops earlier once converged (module docstring).
    lr : float
        Adam's learning rate in the transformed space (log alpha, logit albedo, log scale).
    decay : float
        The learning rate of step k is ``lr * decay**k`` (0 < decay <= 1): Adam moves each value by
        about the rate per step, and a constant rate overshoots and circles the minimum
        (measured on the plane: alpha 10 -> 55 -> 44 at lr 0.15); the decay damps it. The most
        any value can move in all is about ``lr / (1 - decay)`` (2.1 at the defaults: alpha by a
        factor of up to 8).
    seed : int
        Seed of the method's view groups and of the ground truth.
    config : mapping or Config, optional
        The method's settings (:func:`furprt.method.derivative.method_settings`).
    spp : int, optional
        The ground truth's samples per pixel (default the scene's ``groundtruth.spp``).
    groups : int
        The method's independent view groups (>= 2: its pixel variance).
    resolution : (int, int), optional
    progress : bool
        A progress bar over the steps.
    schedule : {'exponential', 'cosine'}
        The learning rate of step k of ``steps``: 'exponential', ``lr * decay**k``, the fit stopping
        once the loss is within ``Z_STOP`` SE of 0 at two steps (module docstring); 'cosine',
        ``lr * (1 + cos(pi k / steps)) / 2`` (``decay`` unused), every step run: where the loss is
        flat within its noise along a valley of the parameters (alpha against the fur albedo) it
        reaches its floor long before the values settle, so that stop would end the fit early
        (measured on the plane: at alpha 26 of 40), and the exponential rate's total motion,
        ``lr / (1 - decay)``, may run out before the far end of the valley; the cosine rate moves
        up to about ``lr * steps / 2`` in all and anneals to 0 at the last step. ``converged``
        then says whether the final loss is within ``Z_STOP`` SE of 0.
    solve_albedos : bool
        Variable projection (Golub and Pereyra): the fitted albedos are not moved by Adam but solved
        at every iterate, by linear least squares, for the current values of the other parameters
        (the image is affine in each albedo), and Adam moves the others (e.g. alpha) on the loss at
        the solved albedos (its gradient is the partial one there). Measured on the plane: alpha and
        the fur albedo form a narrow, curved valley of the loss along which Adam moving both crawls
        (alpha 10 -> about 27 of 40 in 60 steps, whatever the rate or schedule), while the solved fit
        follows the valley's floor. Iterate 0 is the start as given; the albedos are solved from
        iterate 1, and each iterate costs 1 + (fitted albedos) more relit images per target. Not with
        ``lighting.scale`` (its product with an albedo is not affine), and at least one parameter
        that is not an albedo must be fitted.
    betas : (float, float)
        Adam's ``beta_1`` (momentum) and ``beta_2`` (its gradient-size memory), each in [0, 1); default
        Adam's own (0.9, 0.999). With ``solve_albedos`` the fit is one-dimensional in alpha, and its
        gradient falls by orders of magnitude on the way in: with beta_2 = 0.999 the memory of the
        first gradients shrinks the later steps (measured: alpha 10 -> 26 in 24 cosine steps at lr
        0.15, beta_1 0.5), and beta_1 = 0.9 carries alpha past the minimum (10 -> 43 at lr 0.15,
        53 at lr 0.2, 30 steps; beta_2 0.9: 10 -> 31 in 24 steps); a short memory, (0.5, 0.5), makes
        each step about the rate, so the cosine rate sets the path (16x16: 10 -> 36 by step 10, then
        within 0.5 % of where it ends).
    targets : sequence of (Scene, (mean, variance) or None), optional
        More targets fitted at once (e.g. the same object seen from a second camera or under a
        second light): each a scene variant and its reference (None: that variant's own ground
        truth ``against``). The loss is the sum of every target's loss (each the mean over its
        own object pixels), its SE the root sum of squares; the fitted parameters' values in
        these scenes are ignored (``scene``'s are the start). The result's images are
        ``scene``'s.
    start : mapping, optional
        Start values of fitted parameters (key -> value, as ``--set`` writes them), in place of
        ``scene``'s: the method starts from ``scene`` with them, while the ground truth (when
        ``reference`` is None) is still ``scene``'s, so a fit can start away from the values its
        target was rendered at (the recovery test: ground truth at alpha 40, ``start={"fur.alpha": 10}``).

    Returns
    -------
    Calibration

    Raises
    ------
    furprt.errors.ParameterError
        An empty fit list, a parameter that is not differentiable, not in the scene or not
        fitted; ``against`` not a mode; ``steps`` < 1; ``lr`` not > 0; ``groups`` < 2; the
        settings' ``pixel_samples`` < 1; a ``start`` key that is not fitted.
    furprt.errors.SpecError
        A ``start`` value out of its range.
    furprt.errors.InputError
        A reference of the wrong size or with non-finite values.

    References
    ----------
    Kingma, Ba, "Adam: A Method for Stochastic Optimization", ICLR 2015 (as ``mi.ad.Adam``).
    Golub, Pereyra, "The Differentiation of Pseudo-Inverses and Nonlinear Least Squares Problems
    Whose Variables Separate", SIAM J. Numer. Anal. 10(2), 1973 (``solve_albedos``).

    Examples
    --------
    >>> from furprt.model.spec import load_scene
    >>> c = calibrate(load_scene("plane-121", {"camera.resolution": [8, 8]}), "fur.alpha", steps=2)  # doctest: +SKIP
    >>> sorted(c.values)                                                                          # doctest: +SKIP
    ['fur.alpha']
    """
    from furprt.errors import ParameterError
    from furprt.method.derivative import method_settings
    st = method_settings(scene, config)
    params = _check_fit(scene, fit, st)
    ref = _check_inputs(scene, against, reference, steps, lr, resolution)
    truth, scene = scene, _start_scene(scene, start, params)
    from furprt.model.spec.schema import SCHEMA
    hi = SCHEMA["prt"]["pixel_samples"].hi                   # (one range: the scene key's)
    if isinstance(st["pixel_samples"], bool) or not isinstance(st["pixel_samples"], (int, np.integer)) \
            or not 1 <= st["pixel_samples"] <= hi:
        raise ParameterError(f"pixel_samples = {st['pixel_samples']!r}: expected an integer 1..{hi} (the method's "
                             f"sub-pixel samples per view, prt.pixel_samples)")
    if groups < 2:
        raise ParameterError(f"groups = {groups}: expected >= 2 (the method's pixel variance needs two groups)")
    if not (isinstance(decay, (int, float)) and 0 < decay <= 1):
        raise ParameterError(f"decay = {decay!r}: expected a number in (0, 1]")
    if solve_albedos and not any(p.key.startswith("materials.") for p in params):
        raise ParameterError(f"solve_albedos with fit = {', '.join(p.key for p in params)}: no albedo is fitted, so "
                             f"there is nothing to solve; fit a materials.* albedo too, or leave solve_albedos off")
    if solve_albedos and ("lighting.scale" in [p.key for p in params]
                          or all(p.key.startswith("materials.") for p in params)):
        raise ParameterError(f"solve_albedos with fit = {', '.join(p.key for p in params)}: expected at least one "
                             f"parameter that is not an albedo (for Adam) and not lighting.scale (its product with "
                             f"an albedo is not affine)")
    if not (isinstance(betas, (list, tuple)) and len(betas) == 2
            and all(isinstance(b, (int, float)) and 0 <= b < 1 for b in betas)):
        raise ParameterError(f"betas = {betas!r}: expected two numbers in [0, 1)")
    if schedule not in SCHEDULES:
        raise ParameterError(f"schedule = {schedule!r}: expected one of {', '.join(SCHEDULES)}")
    if ref is None:
        from furprt.groundtruth.render import render_groundtruth
        gt = render_groundtruth(truth, against, spp, seed, resolution=resolution, progress=progress)
        ref = (np.asarray(gt.mean, np.float64), np.asarray(gt.variance, np.float64))
    methods, refs = [_Method(scene, st, groups=groups, resolution=resolution, seed=seed, params=params)], [ref]
    for s_i, r_i in targets:
        m_i, r_i = _more_target(s_i, r_i, fit, config=config, against=against, spp=spp, seed=seed, steps=steps, lr=lr,
                                resolution=resolution, groups=groups, progress=progress)
        methods.append(m_i); refs.append(r_i)
    c = _descend(methods, [p.key for p in params], refs, steps=int(steps), lr=float(lr), decay=float(decay),
                 progress=progress, schedule=schedule, solve_albedos=bool(solve_albedos),
                 betas=tuple(float(b) for b in betas))
    c.against = against if reference is None else "reference"
    c.meta.update(settings=st, groups=groups, seed=seed, lr=lr, decay=decay, schedule=schedule, max_steps=int(steps),
                  solve_albedos=bool(solve_albedos), betas=list(betas),
                  z_stop=Z_STOP,
                  reference="given" if reference is not None else f"ground truth {against}, spp {spp or 'scene'}",
                  gradients="reverse mode through bake and relight; vertex transfer to first order in alpha "
                            "by forward mode at each iterate", optimiser="mi.ad.Adam", resolution=resolution,
                  targets=1 + len(targets), start_given=dict(start) if start else None,
                  target_values=None if reference is not None else {p.key: _value(truth, p.key) for p in params},
                  target_overrides=[{}] + [_differences(truth, s_i, c.fit) for s_i, _ in targets])
    return c


def method_image(scene, config=None, *, groups: int = 4, resolution=None, seed: int = 0) -> tuple:
    """The method's relit image at the scene's values, as :func:`calibrate` computes it (the same
    views, transfer and relight), with the variance of its pixel means and the object pixels.

    Parameters
    ----------
    scene : furprt.model.spec.Scene
    config : mapping or Config, optional
        The method's settings (:func:`furprt.method.derivative.method_settings`).
    groups, resolution, seed : as :func:`calibrate`.

    Returns
    -------
    (numpy.ndarray, numpy.ndarray, numpy.ndarray)
        Mean (H, W, 3), variance of the mean over the view groups (H, W, 3), mask (H, W) of the
        pixels the method covers.

    Examples
    --------
    >>> m, v, mask = method_image(load_scene("plane-121", {"camera.resolution": [8, 8]}))  # doctest: +SKIP
    """
    from furprt.method.derivative import method_settings
    method = _Method(scene, method_settings(scene, config), groups=groups, resolution=resolution, seed=seed, params=[])
    stack = np.stack([np.asarray(i, np.float64) for i in method.images({})])
    return stack.mean(0), stack.var(0, ddof=1) / len(stack), method.views.coverage > 0


def _more_target(scene, ref, fit, *, config, against, spp, seed, steps, lr, resolution, groups, progress):
    """One of :func:`calibrate`'s ``targets``: its inputs checked, its method and reference (its ground truth
    ``against`` when ``ref`` is None)."""
    from furprt.method.derivative import method_settings
    st = method_settings(scene, config)
    params = _check_fit(scene, fit, st)
    ref = _check_inputs(scene, against, ref, steps, lr, resolution)
    if ref is None:
        from furprt.groundtruth.render import render_groundtruth
        gt = render_groundtruth(scene, against, spp, seed, resolution=resolution, progress=progress)
        ref = (np.asarray(gt.mean, np.float64), np.asarray(gt.variance, np.float64))
    return _Method(scene, st, groups=groups, resolution=resolution, seed=seed, params=params), ref


def _start_scene(scene, start, params):
    """``scene`` with the ``start`` values of fitted parameters (:func:`calibrate`'s ``start``), or ``scene``."""
    from furprt.errors import ParameterError
    if not start:
        return scene
    keys = [p.key for p in params]
    for k in start:
        if k not in keys:
            raise ParameterError(f"start {k!r}: not a fitted parameter; expected one of {', '.join(keys)}")
    from furprt.errors import SpecError
    try:
        return scene.with_overrides(dict(start))
    except SpecError as e:
        raise SpecError(f"start {dict(start)}: {e}") from None


def _differences(base, other, skip=()) -> dict:
    """The values (``'section.key'`` -> value) in which scene ``other`` differs from ``base``, ``skip`` left out:
    what a target of :func:`calibrate` changes (another camera, another light)."""
    a, b = base.to_dict(), other.to_dict()
    return {f"{sec}.{k}": v for sec in b for k, v in b[sec].items()
            if a.get(sec, {}).get(k) != v and f"{sec}.{k}" not in skip}


def _target(method, ref):
    """One target's fixed parts: its object pixels, loss weights (1 / (pixels x 3)) and image."""
    from furprt.jit import mi
    mask = method.views.coverage > 0
    n = max(int(mask.sum()) * 3, 1)
    w = mi.Float((np.repeat(mask[:, :, None], 3, 2) / n).astype(np.float32).ravel())
    return mask, w, mi.Float(ref[0].astype(np.float32).ravel())


def _rate(schedule: str, lr: float, decay: float, step: int, steps: int) -> float:
    """The learning rate of ``step`` (0-based) of ``steps`` (see :func:`calibrate`'s ``schedule``)."""
    if schedule == "cosine":
        return lr * 0.5 * (1.0 + math.cos(math.pi * step / steps))
    return lr * decay ** step


def _descend(method, keys: list, ref, *, steps: int, lr: float, decay: float, progress: bool,
             schedule: str = "exponential", solve_albedos: bool = False, betas=(0.9, 0.999)) -> Calibration:
    """The Adam loop: the loss and its noise at each iterate, one reverse pass and one step after it.
    ``method`` and ``ref`` may be lists (several targets): the loss is then the sum of the targets'
    losses, its SE the root sum of their squared SEs; the images kept are the first target's.
    ``solve_albedos``: the albedos in ``keys`` are solved at each iterate (:func:`_solve_albedos`) and
    Adam moves the others; iterate 0 is then the start as given (no step from it)."""
    from furprt.jit import dr, mi
    methods, refs = (list(method), list(ref)) if isinstance(method, (list, tuple)) else ([method], [ref])
    scene = methods[0].scene
    fixed = [_target(mt, r) for mt, r in zip(methods, refs)]
    lin = [k for k in keys if solve_albedos and k.startswith("materials.")]
    moved = [k for k in keys if k not in lin]
    opt = mi.ad.Adam(lr=lr, beta_1=betas[0], beta_2=betas[1])
    start = {k: _value(scene, k) for k in keys}
    for k in moved:
        opt[k] = _to_opt(k, start[k])
    losses, ses, traj, images = [], [], [], []
    converged, hits = False, 0
    bar = None
    if progress:
        from tqdm.auto import tqdm
        bar = tqdm(total=steps, desc=f"calibrate {scene.name}", unit="step", leave=False)
    for step in range(steps + 1):
        vals = {k: _from_opt(k, opt[k]) for k in moved}
        if lin and step == 0:
            vals.update({k: mi.Color3f(*start[k]) for k in lin})
        elif lin:
            x = _solve_albedos(methods, refs, fixed, lin, {k: dr.detach(v) for k, v in vals.items()})
            vals.update({k: mi.Color3f(*x[k]) for k in lin})
        L, se, obj, first = _evaluate(methods, refs, fixed, vals)
        losses.append(L); ses.append(se)
        traj.append({k: _number(k, dr.detach(vals[k])) for k in keys})
        images.append(first)
        hits = hits + 1 if L <= Z_STOP * se else 0
        if hits >= 2 and schedule == "exponential" and not (lin and step < 2):
            converged = True
            break
        if step == steps:
            converged = schedule == "cosine" and hits >= 1
            break
        if lin and step == 0:
            continue                    # the start as given: the albedos are solved from the next iterate on
        dr.backward(obj)
        opt.set_learning_rate(_rate(schedule, lr, decay, step, steps))
        opt.step()
        if bar is not None:
            bar.update(1)
            bar.set_postfix(loss=f"{L:.3g}", se=f"{se:.2g}")
    if bar is not None:
        bar.close()
    g, vg = refs[0]
    return Calibration(scene.name, tuple(keys), "", start, traj[-1], losses, ses, traj, converged,
                       images[0][0], images[0][1], images[-1][0], images[-1][1], g, vg, fixed[0][0], {})


def _evaluate(methods, refs, fixed, vals) -> tuple:
    """The loss (the sum over targets), its SE, the taped objective and the first target's (mean, variance)."""
    from furprt.jit import dr
    L, var, obj, first = 0.0, 0.0, 0.0, None
    for mt, (g, vg), (mask, w, gf) in zip(methods, refs, fixed):
        imgs = mt.images(vals)
        m_dr = sum(i.array for i in imgs) * (1.0 / len(imgs))
        stack = np.stack([np.asarray(i, np.float64) for i in imgs])
        m, vm = stack.mean(0), stack.var(0, ddof=1) / len(imgs)
        Li, sei = loss_terms(m, vm, g, vg, mask)
        L, var, obj = L + Li, var + sei ** 2, obj + dr.sum(w * dr.square(m_dr - gf))
        first = first or (m, vm)
    return L, math.sqrt(var), obj, first


def _solve_albedos(methods, refs, fixed, lin: list, vals: dict) -> dict:
    """The albedos ``lin`` that minimise the objective (the sum over targets of the mean squared
    difference over object pixels) at the other values ``vals``: the method's image is affine in
    each albedo, channel by channel (m_c = A_c + sum_j x_jc B_jc), so each channel is a small
    linear least-squares problem; A and B_j are the images at every solved albedo 0 and at albedo j
    = 1. Clipped to [EPS, 1 - EPS] (Golub and Pereyra's variable projection)."""
    from furprt.jit import mi
    J = len(lin)
    Mt, rt = np.zeros((3, J, J)), np.zeros((3, J))
    for mt, (g, _), (mask, _, _) in zip(methods, refs, fixed):
        img = lambda one: np.mean([np.asarray(i, np.float64) for i in mt.images(dict(vals, **{
            k: mi.Color3f(*([1.0] * 3 if k == one else [0.0] * 3)) for k in lin}))], axis=0)[mask]
        A = img(None)
        B = np.stack([img(k) - A for k in lin])                # (J, P, 3)
        wgt = 1.0 / max(int(mask.sum()) * 3, 1)
        Mt += wgt * np.einsum("jpc,kpc->cjk", B, B)
        rt += wgt * np.einsum("jpc,pc->cj", B, g[mask] - A)
    x = np.stack([np.linalg.lstsq(Mt[c], rt[c], rcond=None)[0] for c in range(3)], 1)   # (J, 3)
    x = np.clip(x, _EPS, 1 - _EPS)
    return {k: [float(v) for v in x[j]] for j, k in enumerate(lin)}


# -- files and the report ---------------------------------------------------------------------

def load_reference(mean_path, variance_path=None) -> tuple:
    """A reference image and its variance from EXR files (``--reference``, ``--reference-variance``).

    Parameters
    ----------
    mean_path : path
    variance_path : path, optional
        None: a noiseless reference (variance 0).

    Returns
    -------
    (numpy.ndarray, numpy.ndarray or None)

    Raises
    ------
    furprt.errors.InputError
        A missing or unreadable file (the size is checked by :func:`calibrate`).

    Examples
    --------
    >>> load_reference("/nonexistent.exr")
    Traceback (most recent call last):
    ...
    furprt.errors.InputError: reference /nonexistent.exr: no such file; expected an RGB EXR image (the target's mean)
    """
    from furprt.errors import InputError
    from furprt.io import read_exr
    out = []
    for what, p in (("reference", mean_path), ("reference variance", variance_path)):
        if p is None:
            out.append(None)
            continue
        if not Path(p).is_file():
            raise InputError(f"{what} {p}: no such file; expected an RGB EXR image "
                             f"({'the target' + chr(39) + 's mean' if what == 'reference' else 'its pixel variance'})")
        out.append(np.asarray(read_exr(p)[0], np.float64))
    return out[0], out[1]


def write_calibration(folder, c: Calibration) -> dict:
    """Write a results folder: ``calibration.json`` (values, loss curve, trajectory) and the EXRs
    (before, after, reference and their variances), all atomically.

    Parameters
    ----------
    folder : path
    c : Calibration

    Returns
    -------
    dict
        Name -> written path.

    Examples
    --------
    >>> write_calibration("/tmp/x", c)["json"]          # doctest: +SKIP
    '/tmp/x/calibration.json'
    """
    from furprt import __version__
    from furprt.io import atomic_write_json, write_exr
    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    meta = {"scene": c.scene, "fit": ",".join(c.fit), "against": c.against}
    written = {}
    for k, a, q in (("before", c.before, "method image at the start values"),
                    ("before-variance", c.before_variance, "variance of its pixel mean"),
                    ("after", c.after, "method image at the fitted values"),
                    ("after-variance", c.after_variance, "variance of its pixel mean"),
                    ("reference", c.reference, "the target"),
                    ("reference-variance", c.reference_variance, "variance of its pixel mean")):
        written[k] = str(write_exr(out / f"{k}.exr", np.asarray(a, np.float32), dict(meta, quantity=q)))
    doc = dict(c.summary(), kind="calibration", furprt=__version__, files=sorted(written))
    written["json"] = str(atomic_write_json(out / "calibration.json", _jsonable(doc)))
    return written


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x if isinstance(x, (str, int, float, bool, type(None))) else str(x)
