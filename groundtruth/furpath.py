"""``furprt``: the ground-truth integrator of the layered fur shells, registered with Mitsuba.

It renders the same model as Mitsuba's ``volpath`` reads from the scene: at a surface a ray
passes with the material's null transmission T (``eval_null_transmission``: the fur shells'
crossing transmittance, 0 for the opaque skin) or scatters with the material's ``eval`` /
``sample`` (restricted to its non-null components). It differs from ``volpath`` in two ways:

* **Continuation along the ray.** A ray goes on past a crossing from the hit point moved
  ``ray_eps`` along its own direction (``furprt.model.optics.RAY_EPS`` times the shell spacing,
  as the method's marchers do), never along the surface normal, so fully transparent shells
  change nothing at any angle (Mitsuba's ``spawn_ray`` offsets along the normal, which moves a
  grazing ray's next hit: the silhouette bias of ``volpath``). A hit of the primitive a walk
  has just crossed (or started from) is skipped: a line crosses a triangle's plane once, so
  such a hit is round-off.
* **Estimators.** Every ray segment (camera ray, shadow ray, bounce) is one symbolic loop over
  the surfaces along it (a *walk*). Shadow rays multiply the null transmissions up to the
  emitter (0 at the skin), so light reaches a fur point through the shells in expectation,
  never by chance. Emitter sampling (next-event estimation, NEE) and material sampling are
  combined by multiple importance sampling (power heuristic), so both the near-delta sun of
  ``sunsky`` and a smooth map converge. Where a segment scatters is the ``estimator``:

  - ``'select-mix'`` (the default in 'full' mode): the segment walks to its end (skin or
    escape) and picks *one*
    scattering vertex among its crossings with probability proportional to its expected
    reflectance c_k = Y(prod_{j<k} T_j * pi f_k(wi, n)) (weighted reservoir sampling in one
    pass; f_k(wi, n) = (1 - T_k) a_k / pi for a shell, a / pi on the lit side of the skin);
    the vertex carries the weight sum_k c_k / c_chosen. There, one direction is drawn from
    the mixture q = (p_emitter + p_material) / 2 and walked once: it brings the environment
    light through the shells with weight f / q (one-sample MIS, balance heuristic) and, in
    'full' mode, the next vertex. An emitter-sampled direction takes p_emitter and the
    radiance from the emitter's sample itself (``pdf_direction``/``eval`` disagree with it on
    the rim of ``sunsky``'s sun disc). One walk per vertex: O(K) material calls per sample.
  - ``'select-nee'`` (the default in 'direct' mode): the same vertex; NEE (a shadow walk)
    and a material sample (a second walk) combined with the power heuristic. Two walks per
    vertex: 1.4x the cost of 'select-mix' and half its variance in direct mode (the better
    trade there), the reverse in full mode (benchmarks/results/groundtruth.md).
  - ``'all'``: the camera (and every bounce) segment does NEE at *every* crossing that can
    scatter (weight prod_{j<k} T_j), the placement ``volpath`` uses; the material sample
    continues from one selected vertex as in 'select-nee'. O(K^2) material calls per sample.
  - ``'analog'``: the segment stops at a crossing with probability 1 - Y(T_k) (how
    ``volpath`` moves along its paths); NEE and a material sample there, as 'select-nee'.

Modes: ``'direct'`` (one scattering vertex: environment light through the shells and blocked
by the skin, reflected once towards the camera; the PRT integrand, eq. 2 with
exp(-alpha tau)) and ``'full'`` (paths up to ``max_depth`` segments, Russian roulette from
``rr_depth`` vertices on). Emitters seen directly by the camera (also through the fur) are
not counted: the background is black, as in the method.

AOVs (per sample; the film averages them per pixel): ``coverage`` (1 if the camera ray hits
the skin or the fur), ``rays`` (intersection queries of the sample) and ``capped`` (walks of
the sample that reached ``max_crossings`` crossings; a safety bound that must never be
reached, counted so that tests can assert it is not).
"""
from __future__ import annotations

from dataclasses import dataclass

from furprt.errors import ParameterError
from furprt.imaging import LUMINANCE
from furprt.jit import dr, mi
from furprt.model.params import MODES

__all__ = ["FurPathIntegrator", "MODES", "ESTIMATORS", "VERSION"]

ESTIMATORS = ("select-mix", "select-nee", "all", "analog")
#: The estimator in each mode: the most efficient measured on the three scenes
#: (benchmarks/results/groundtruth.md).
DEFAULT_ESTIMATOR = {"direct": "select-nee", "full": "select-mix"}
#: Crossings a walk may make before it is counted as capped (never reached in the tests).
MAX_CROSSINGS = 4096
#: Changes whenever the integrator's numbers change (part of the ground-truth cache key).
#: 2: select-mix's emitter lanes use the emitter sample's own pdf and radiance.
VERSION = 2


def _lum(c):
    """Luminance of a Dr.Jit colour (``furprt.imaging.LUMINANCE``)."""
    return c.x * LUMINANCE[0] + c.y * LUMINANCE[1] + c.z * LUMINANCE[2]


def _mis(pdf_a, pdf_b):
    """Power heuristic weight of strategy a."""
    a2 = dr.square(pdf_a)
    w = a2 / (a2 + dr.square(pdf_b))
    return dr.select(dr.isfinite(w), w, 0.0)


@dataclass
class _Walk:
    """Loop state of one walk along a ray segment."""
    o: mi.Point3f                         # origin of the next intersection query
    maxt: mi.Float                        # distance left to the segment's end
    tr: mi.Color3f                        # product of the null transmissions crossed so far
    pp: mi.Float                          # 'analog': probability of having passed them
    last_shape: mi.ShapePtr               # primitive crossed last (skipped if hit again)
    last_prim: mi.UInt32
    n: mi.UInt32                          # crossings
    rays: mi.UInt32                       # intersection queries
    capped: mi.Bool                       # stopped by the safety bound
    hit: mi.Bool                          # some query hit a surface (camera: coverage)
    active: mi.Bool
    c_sum: mi.Float                       # sum of the selection weights (analog: 1 once stopped)
    v_pi: mi.PreliminaryIntersection3f    # the selected vertex ...
    v_o: mi.Point3f                       # ... the origin of the query that found it
    v_beta: mi.Color3f                    # ... prod_{j<k} T_j / c_k (analog: / probability)
    L: mi.Color3f                         # 'all': NEE of every crossing, weighted


class FurPathIntegrator(mi.SamplingIntegrator):
    """Path tracer of null-scattering fur shells over an opaque skin (see the module text).

    Parameters
    ----------
    props : mitsuba.Properties
        ``mode`` ('direct' or 'full'), ``estimator`` (one of :data:`ESTIMATORS`, default the
        mode's :data:`DEFAULT_ESTIMATOR`), ``max_depth`` ('full': segments of a path, >= 2),
        ``rr_depth`` (Russian roulette from this vertex on), ``ray_eps`` (the continuation
        offset along the ray) and ``max_crossings`` (the walks' safety cap).

    Raises
    ------
    ParameterError
        An unknown mode or estimator, or a bound out of range.

    References
    ----------
    .. [1] E. Veach, L. Guibas, "Optimally Combining Sampling Techniques for Monte Carlo
       Rendering", SIGGRAPH 1995 (the power and balance heuristics; one-sample MIS).
    .. [2] M.-T. Chao, "A general purpose unequal probability sampling plan", Biometrika 69(3),
       1982 (weighted reservoir sampling of the scattering vertex).
    .. [3] J. Novak, A. Selle, W. Jarosz, "Residual Ratio Tracking for Estimating Attenuation in
       Participating Media", SIGGRAPH Asia 2014, and B. Miller, I. Georgiev, W. Jarosz, "A
       null-scattering path integral formulation of light transport", SIGGRAPH 2019 (null
       crossings passed with their transmission, in expectation).

    Examples
    --------
    >>> i = mi.load_dict({"type": "furprt", "mode": "full", "max_depth": 8})
    >>> print(i)
    FurPathIntegrator[mode=full, estimator=select-mix, max_depth=8]
    >>> i.aov_names()
    ['coverage', 'rays', 'capped']
    """

    def __init__(self, props):
        super().__init__(props)
        self.mode = props.get("mode", "direct")
        self.estimator = props.get("estimator", DEFAULT_ESTIMATOR.get(self.mode, "select-mix"))
        if self.mode not in MODES:
            raise ParameterError(f"integrator 'furprt': mode {self.mode!r}: expected one of {', '.join(MODES)}")
        if self.estimator not in ESTIMATORS:
            raise ParameterError(f"integrator 'furprt': estimator {self.estimator!r}: expected one of "
                                 f"{', '.join(ESTIMATORS)}")
        depth = int(props.get("max_depth", 64))
        self.max_depth = 2 if self.mode == "direct" else depth
        self.rr_depth = int(props.get("rr_depth", 5))
        self.ray_eps = float(props.get("ray_eps", 1e-5))
        self.max_crossings = int(props.get("max_crossings", MAX_CROSSINGS))
        if self.max_depth < 2 or self.rr_depth < 1 or not self.ray_eps > 0 or self.max_crossings < 1:
            raise ParameterError(f"integrator 'furprt': max_depth {self.max_depth} (>= 2), rr_depth {self.rr_depth} "
                                 f"(>= 1), ray_eps {self.ray_eps} (> 0), max_crossings {self.max_crossings} (>= 1)")
        #: where segments scatter ('select', 'all', 'analog') and whether a vertex draws one mixture direction
        self.placement = "select" if self.estimator.startswith("select") else self.estimator
        self.mix = self.estimator == "select-mix"
        # scattering only: a walk has already decided that the ray stops at this vertex
        self.ctx = mi.BSDFContext()
        self.ctx.type_mask = int(mi.BSDFFlags.All) & ~int(mi.BSDFFlags.Null)

    # ------------------------------------------------------------------------- walks
    # long: one Dr.Jit symbolic loop, whose body must be one closure; its steps are the commented blocks
    def _walk(self, scene, sampler, o, d, maxt, skip_shape, skip_prim, active, *, select: str | None,
              nee=None, coherent: bool = False) -> _Walk:
        """March the segment (o, d, maxt) through every surface, in one symbolic loop.

        ``select``: None (transmittance only: a shadow ray), or an estimator name: pick the
        scattering vertex of the segment. ``nee``: ('all') a mask of the lanes that add NEE at
        every crossing that can scatter into ``L``. ``rays`` counts every intersection query,
        those of nested NEE walks included. ``coherent``: the rays of a SIMD packet are
        coherent (camera rays; Embree's packet traversal, measured 2x faster for them and
        2x slower for incoherent rays).
        """
        n = dr.width(o)
        w = _Walk(o=mi.Point3f(o), maxt=mi.Float(maxt), tr=dr.full(mi.Color3f, 1.0, n), pp=dr.full(mi.Float, 1.0, n),
                  last_shape=mi.ShapePtr(skip_shape), last_prim=mi.UInt32(skip_prim), n=dr.zeros(mi.UInt32, n),
                  rays=dr.zeros(mi.UInt32, n), capped=dr.zeros(mi.Bool, n), hit=dr.zeros(mi.Bool, n),
                  active=mi.Bool(active), c_sum=dr.zeros(mi.Float, n),
                  v_pi=dr.zeros(mi.PreliminaryIntersection3f, n), v_o=dr.zeros(mi.Point3f, n),
                  v_beta=dr.zeros(mi.Color3f, n), L=dr.zeros(mi.Color3f, n))
        d = mi.Vector3f(d)
        eps, cap = self.ray_eps, self.max_crossings
        flags = mi.RayFlags.All if select is not None else mi.RayFlags.Minimal

        def body(w, sampler):
            ray = mi.Ray3f(w.o, d)
            ray.maxt = w.maxt
            # Nearest surface along the rest of the segment
            pi = scene.ray_intersect_preliminary(ray, coherent=coherent, active=w.active)
            hit = w.active & pi.is_valid()
            w.rays += dr.select(w.active, 1, 0)
            w.hit |= hit
            # A new crossing unless it is the primitive crossed last (round-off)
            cross = hit & ~((pi.shape == w.last_shape) & (pi.prim_index == w.last_prim))
            si = pi.compute_surface_interaction(ray, flags, cross)
            bsdf = si.bsdf()
            # The material's own null transmission (shell: crossing transmittance; skin: 0)
            T = bsdf.eval_null_transmission(si, cross)
            stop = dr.zeros(mi.Bool, dr.width(cross))
            if select in ("select", "all"):
                # Expected reflectance of the crossing towards its normal, seen through the
                # crossings before it: the selection weight
                f0 = bsdf.eval(self.ctx, si, mi.Vector3f(0, 0, 1), cross)
                # detached: the choice's probability never carries a parameter's derivative, so a
                # derivative of the weights w.tr / c is unbiased (groundtruth.derivative)
                c = dr.detach(dr.select(cross, _lum(w.tr * f0), 0.0))
                if nee is not None:
                    # NEE at every crossing that can scatter, weighted by the transmission to it
                    lit = cross & (c > 0) & nee
                    Le, r, cp = self._nee(scene, sampler, si, lit)
                    w.L += dr.select(lit, w.tr * Le, 0.0)
                    w.rays += r
                    w.capped |= cp
                w.c_sum += c
                # Weighted reservoir sampling of one vertex, proportional to c
                # (a random number only where a crossing can scatter: transparent shells draw none)
                can = cross & (c > 0)
                take = can & (sampler.next_1d(can) * w.c_sum < c)
                w.v_beta = dr.select(take, w.tr / dr.maximum(c, 1e-30), w.v_beta)
            elif select == "analog":
                # Scatter here with probability 1 - Y(T) (the skin: always)
                p = dr.detach(1.0 - _lum(T))          # detached, as c above
                can = cross & (p > 0)
                take = can & (sampler.next_1d(can) < p)
                w.v_beta = dr.select(take, w.tr / (w.pp * p), w.v_beta)
                w.c_sum = dr.select(take, 1.0, w.c_sum)
                w.pp = dr.select(cross & ~take, w.pp * (1.0 - p), w.pp)
                stop = take
            if select is not None:
                w.v_pi = dr.select(take, pi, w.v_pi)
                w.v_o = dr.select(take, w.o, w.v_o)
            # Pass the crossing: multiply its transmission, continue along the ray
            w.tr = dr.select(cross, w.tr * T, w.tr)
            step = pi.t + eps
            w.o = dr.select(hit, dr.fma(d, step, w.o), w.o)
            w.maxt = dr.select(hit, w.maxt - step, w.maxt)
            w.last_shape = dr.select(cross, pi.shape, w.last_shape)
            w.last_prim = dr.select(cross, pi.prim_index, w.last_prim)
            w.n += dr.select(cross, 1, 0)
            go = hit & ~stop & (dr.max(w.tr) > 0) & (w.maxt > 0)
            w.capped |= go & (w.n >= cap)
            w.active = go & (w.n < cap)
            return w, sampler

        w, sampler = dr.while_loop((w, sampler), lambda w, sampler: w.active, body, label="furprt walk")
        return w

    def _nee(self, scene, sampler, si, active):
        """Emitter sample at the vertex ``si``, shadowed by the shells (the product of their
        null transmissions up to the emitter, 0 if the skin is in the way), MIS-weighted;
        with the shadow walk's query count and cap flag."""
        bsdf = si.bsdf()
        ds, em_w = scene.sample_emitter_direction(si, sampler.next_2d(active), False, active)
        active = active & (ds.pdf != 0)
        w = self._walk(scene, sampler, si.p + ds.d * self.ray_eps, ds.d, ds.dist - self.ray_eps, si.shape,
                       si.prim_index, active, select=None)
        f, pdf_b = bsdf.eval_pdf(self.ctx, si, si.to_local(ds.d), active)
        mis = dr.select(ds.delta, 1.0, _mis(ds.pdf, pdf_b))
        return dr.select(active, f * em_w * w.tr * mis, 0.0), w.rays, w.capped

    def _escape(self, scene, si, d, active):
        """Environment radiance along ``d`` from the vertex ``si`` and the pdf with which NEE
        would have sampled it."""
        esc = dr.zeros(mi.SurfaceInteraction3f, dr.width(active))
        esc.t = dr.inf
        esc.wi = -d
        ds = mi.DirectionSample3f(scene, si=esc, ref=si)
        Le = ds.emitter.eval(esc, active)
        pdf = scene.pdf_emitter_direction(si, ds, active)
        return dr.select(active, Le, 0.0), pdf

    def _vertex(self, scene, sampler, si, active, nee: bool, select: str | None, nee_next=None):
        """At a scattering vertex: NEE (unless the walk that found it did), then a material
        sample whose segment brings the MIS-weighted environment light; if ``select``, that
        segment also picks the next vertex. Returns (L of this vertex, the sample's weight,
        its world direction, the segment's walk, active, queries, capped)."""
        bsdf = si.bsdf()
        n = dr.width(active)
        L, rays, capped = dr.zeros(mi.Color3f, n), dr.zeros(mi.UInt32, n), dr.zeros(mi.Bool, n)
        if nee:
            L, rays, capped = self._nee(scene, sampler, si, active)
        bs, bw = bsdf.sample(self.ctx, si, sampler.next_1d(active), sampler.next_2d(active), active)
        active = active & (bs.pdf > 0)
        wd = si.to_world(bs.wo)
        w = self._walk(scene, sampler, si.p + wd * self.ray_eps, wd, dr.inf, si.shape, si.prim_index, active,
                       select=select, nee=nee_next)
        # Escape: the environment through the segment's shells ('analog': by chance)
        esc = w.tr if select != "analog" else dr.select(w.c_sum > 0, 0.0, w.tr / dr.maximum(w.pp, 1e-30))
        Le, pdf_e = self._escape(scene, si, wd, active & (dr.max(esc) > 0))
        L += dr.select(active, bw * esc * Le * _mis(bs.pdf, pdf_e), 0.0)
        return L, bw, wd, w, active, rays + w.rays, capped | w.capped

    def _vertex_mix(self, scene, sampler, si, active, select: str | None):
        """At a scattering vertex: one direction from the mixture of the emitter's and the
        material's sampling densities, walked once; it brings the environment light (one-sample
        MIS, balance heuristic) and, if ``select``, the next vertex. Same returns as
        :meth:`_vertex`."""
        bsdf = si.bsdf()
        use_e = sampler.next_1d(active) < 0.5
        ds, em_w = scene.sample_emitter_direction(si, sampler.next_2d(active), False, active & use_e)
        bs, _ = bsdf.sample(self.ctx, si, sampler.next_1d(active), sampler.next_2d(active), active & ~use_e)
        wd = dr.select(use_e, ds.d, si.to_world(bs.wo))
        f, pdf_b = bsdf.eval_pdf(self.ctx, si, si.to_local(wd), active)
        # The emitter's density and radiance along wd: on the emitter's lanes those its sample
        # returned (radiance = weight * pdf), not pdf_direction / eval again (they disagree on
        # the rim of sunsky's sun disc, about 0.2 % of its samples: the sun read 0.2 % too
        # dark); on the material's lanes the emitter evaluated along the sampled direction
        Le_b, pdf_eb = self._escape(scene, si, wd, active & ~use_e)
        Le = dr.select(use_e, em_w * ds.pdf, Le_b)
        pdf_e = dr.select(use_e, ds.pdf, pdf_eb)
        # Weight of the direction: f cos / q with q the mixture density
        q = 0.5 * (pdf_e + pdf_b)
        active = active & (q > 0) & (dr.max(f) > 0)
        weight = dr.select(active, f / q, 0.0)
        w = self._walk(scene, sampler, si.p + wd * self.ray_eps, wd, dr.inf, si.shape, si.prim_index, active,
                       select=select)
        # The environment through the segment's shells ('analog': by chance)
        esc = w.tr if select != "analog" else dr.select(w.c_sum > 0, 0.0, w.tr / dr.maximum(w.pp, 1e-30))
        return weight * esc * Le, weight, wd, w, active, w.rays, w.capped

    def _vertex_si(self, w: _Walk, d, active):
        """Surface interaction of the vertex a walk selected."""
        return w.v_pi.compute_surface_interaction(mi.Ray3f(w.v_o, d), mi.RayFlags.All, active)

    # ------------------------------------------------------------------------- sample
    def _check_emitters(self, scene):
        for e in scene.emitters():
            if not mi.has_flag(e.flags(), mi.EmitterFlags.Infinite) or mi.has_flag(e.flags(), mi.EmitterFlags.Delta):
                raise ParameterError(f"integrator 'furprt': emitter {str(e).split('[')[0]!r} is not an environment "
                                     f"emitter without a delta component (expected 'constant', 'envmap' or 'sunsky')")

    def sample(self, scene, sampler, ray, medium=None, active=True):
        """Mitsuba's ``SamplingIntegrator.sample``: (radiance, valid, [coverage, rays, capped])
        of one camera ray (the camera walk, then one vertex in 'direct' or the path in 'full').

        Parameters
        ----------
        scene : mitsuba.Scene
            The ground truth's scene (skin, fur mesh, one environment emitter).
        sampler : mitsuba.Sampler
        ray : mitsuba.RayDifferential3f
            The camera rays.
        medium : mitsuba.Medium, optional
            Unused (no media).
        active : mitsuba.Bool

        Returns
        -------
        (mitsuba.Color3f, mitsuba.Bool, list of mitsuba.Float)
        """
        self._check_emitters(scene)
        est = self.placement
        all_nee = est == "all"
        d0 = mi.Vector3f(ray.d)
        n = dr.width(d0)
        active = mi.Bool(active) | dr.zeros(mi.Bool, n)
        # Camera segment: coverage, and the first scattering vertex ('all': NEE at each crossing)
        cam = self._walk(scene, sampler, ray.o, d0, dr.inf, dr.zeros(mi.ShapePtr, n), dr.zeros(mi.UInt32, n), active,
                         select=est, nee=active if all_nee else None, coherent=True)
        L = mi.Color3f(cam.L)
        rays = mi.UInt32(cam.rays)
        capped = mi.UInt32(dr.select(cam.capped, 1, 0))
        ok = active & (cam.c_sum > 0)
        beta = cam.v_beta * cam.c_sum
        si = self._vertex_si(cam, d0, ok)
        if self.mode == "direct":
            # One vertex: its light (NEE unless done along the camera ray, and a material sample)
            if self.mix:
                Lv, _, _, _, _, r, cp = self._vertex_mix(scene, sampler, si, ok, None)
            else:
                Lv, _, _, _, _, r, cp = self._vertex(scene, sampler, si, ok, not all_nee, None)
            L += beta * Lv
            rays += r
            capped += dr.select(cp, 1, 0)
        else:
            L, rays, capped = self._full(scene, sampler, si, beta, ok, L=L, rays=rays, capped=capped)
        return L, active, [dr.select(cam.hit, 1.0, 0.0), mi.Float(rays), mi.Float(capped)]

    def _full(self, scene, sampler, si, beta, active, *, L, rays, capped):
        """Multiple scattering: one symbolic loop over the path's vertices (each with its walks)."""
        est = self.placement
        all_nee = est == "all"
        depth = dr.full(mi.UInt32, 1, dr.width(active))     # index of the current vertex (1 = first)

        def body(si, beta, active, L, rays, capped, depth, sampler):
            # May the path have one more vertex (max_depth counts segments)?
            cont = active & (depth + 1 < self.max_depth)
            if self.mix:
                Lv, bw, wd, w, ok, r, cp = self._vertex_mix(scene, sampler, si, active, est)
            else:
                Lv, bw, wd, w, ok, r, cp = self._vertex(scene, sampler, si, active, not all_nee, est,
                                                        cont if all_nee else None)
            # This vertex's light, and ('all') the next segment's NEE, through the path so far
            L += dr.select(active, beta * (Lv + bw * w.L), 0.0)
            rays += dr.select(active, r, 0)
            capped += dr.select(active & cp, 1, 0)
            # The next vertex of the path, and its weight
            beta = beta * bw * w.v_beta * w.c_sum
            nxt = cont & ok & (w.c_sum > 0)
            si = dr.select(nxt, self._vertex_si(w, wd, nxt), si)
            # Russian roulette from rr_depth vertices on
            q = dr.detach(dr.minimum(dr.max(beta), 0.95))      # detached, as c in _walk
            rr = depth >= self.rr_depth
            nxt &= ~rr | (sampler.next_1d(nxt) < q)
            beta = dr.select(rr, beta / dr.maximum(q, 1e-30), beta)
            depth += 1
            return si, beta, nxt, L, rays, capped, depth, sampler

        state = dr.while_loop((si, beta, active, L, rays, capped, depth, sampler),
                              lambda si, beta, active, *rest: active, body, label="furprt path")
        return state[3], state[4], state[5]

    def aov_names(self):
        """``['coverage', 'rays', 'capped']`` (module text).

        Returns
        -------
        list of str
        """
        return ["coverage", "rays", "capped"]

    def to_string(self):
        """``FurPathIntegrator[mode=..., estimator=..., max_depth=...]``.

        Returns
        -------
        str
        """
        return f"FurPathIntegrator[mode={self.mode}, estimator={self.estimator}, max_depth={self.max_depth}]"


mi.register_integrator("furprt", lambda props: FurPathIntegrator(props))
