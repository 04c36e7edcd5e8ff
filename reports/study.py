"""Error studies: the cartesian sweep over layer subset, polynomial order, SH bands, samples,
alpha and tau, each configuration measured against the ``direct`` and ``full`` ground truths.

Python API::

    from furprt.reports.study import Study
    st = Study(["plane-121"], out="out/study", subsets=["1,4,7,10,13,16", "all"], poly_orders=range(7))
    st.run()                 # resumable: rows already in out/study/results.jsonl are skipped

Per configuration one row: every metric (value, noise floor, corrected) against both ground
truths, precompute time, relight time per frame, bytes, and provenance (scene hash, seeds,
spp, versions, machine, commit). The transfer of a (scene, alpha, tau, samples, subset) is
computed once at the largest SH order of the sweep and shared by the polynomial orders and
lower orders (a prefix of the coefficients); its measured time is reported for each of them.
"""
from __future__ import annotations

import hashlib
import itertools
import json
import statistics
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from furprt.errors import FurprtError, ParameterError
from furprt.io import atomic_write_json, atomic_write_npz, load_npz_checked
from furprt.provenance import git_commit, machine, versions

from . import metrics as M
from .results import ResultsTable

__all__ = ["Config", "Study", "run_study", "parse_range", "parse_subsets", "evaluate_config"]


@dataclass(frozen=True)
class Config:
    scene: str
    subset: str          # "all" or "1,4,7"
    poly_order: int      # -1: no compression
    sh_bands: int
    samples: int
    alpha: float
    tau: str
    transfer_at: str = "vertices"
    window: str = "none"

    def key(self) -> str:
        return hashlib.sha256(json.dumps(asdict(self), sort_keys=True).encode()).hexdigest()[:16]

    @property
    def n_subset(self) -> int | None:
        return None if self.subset == "all" else len(self.subset.split(","))


def parse_range(text, kind=int) -> list:
    """'0-6' -> [0..6]; '50,200,800' -> [50, 200, 800]; a list passes through."""
    if isinstance(text, (list, tuple, range)):
        return [kind(x) for x in text]
    out = []
    for part in str(text).split(","):
        part = part.strip()
        if not part:
            continue
        if "-" in part[1:]:
            a, b = part.split("-", 1) if not part.startswith("-") else ("-" + part[1:].split("-", 1)[0], part[1:].split("-", 1)[1])
            out.extend(range(int(a), int(b) + 1))
        else:
            out.append(kind(part))
    if not out:
        raise ParameterError(f"empty list {text!r}")
    return out


def parse_subsets(text) -> list[str]:
    """'1,4,7,10,13,16;1,6,11,16;all' -> ['1,4,7,10,13,16', '1,6,11,16', 'all']."""
    if isinstance(text, (list, tuple)):
        items = list(text)
    else:
        items = [s.strip() for s in str(text).split(";") if s.strip()]
    out = []
    for s in items:
        if isinstance(s, (list, tuple)):
            s = ",".join(str(int(x)) for x in s)
        s = str(s).replace(" ", "")
        if s.lower() != "all":
            try:
                s = ",".join(str(x) for x in sorted(int(v) for v in s.split(",")))
            except ValueError:
                raise ParameterError(f"subset {s!r}: expected layer numbers like 1,4,7 or 'all'") from None
        out.append(s.lower() if s.lower() == "all" else s)
    return out


class _SceneState:
    """Everything a scene needs once: ground truths, geometry, view, lighting, transfer cache."""

    def __init__(self, study, name, alpha):
        from furprt.model.geometry import build_geometry
        from furprt.model.lighting import Lighting
        from furprt.method.relight import View
        from furprt.model.spec import load_scene
        from furprt.groundtruth import render_groundtruth
        ov = dict(study.overrides)
        ov["fur.alpha"] = float(alpha)
        if study.resolution:
            ov["camera.resolution"] = list(study.resolution)
        self.scene = load_scene(name, ov)
        self.g = build_geometry(self.scene)
        self.gt = {m: render_groundtruth(self.scene, m, study.gt_spp, progress=study.progress) for m in study.modes}
        self.view = View(self.scene, self.g, pixel_samples=study.pixel_samples)
        self.lighting = Lighting.from_scene(self.scene)
        self._light = {}
        self.transfers = {}

    def light(self, bands, window):
        k = (bands, window)
        if k not in self._light:
            self._light[k] = self.lighting.sh(bands, window)
        return self._light[k]


def evaluate_config(state: _SceneState, cfg: Config, max_bands: int, modes, frames: int = 5) -> tuple[dict, np.ndarray]:
    """Measure one configuration; returns (row, PRT image)."""
    from furprt.method.compress import fit_layers, parse_subset
    from furprt.method.precompute import precompute
    g, scene = state.g, state.scene
    sub0 = parse_subset(None if cfg.subset == "all" else cfg.subset, g.K)
    if cfg.poly_order >= 0 and len(sub0) < cfg.poly_order + 1:
        raise ParameterError(f"poly_order = {cfg.poly_order} needs at least {cfg.poly_order + 1} layers, "
                             f"subset {cfg.subset} has {len(sub0)}")
    row = asdict(cfg)
    if cfg.transfer_at == "points":
        t0 = time.perf_counter()
        baked = state.view.bake(transfer_at="points", bands=cfg.sh_bands, samples=cfg.samples, tau=cfg.tau)
        t_pre = time.perf_counter() - t0
        nbytes = ubytes = float("nan")
        cond = float("nan")
    else:
        tk = (cfg.tau, cfg.samples, cfg.subset)
        if tk not in state.transfers:
            td = precompute(scene, geometry=g, subset=[s + 1 for s in sub0], poly_order=-1,
                            bands=max_bands, samples=cfg.samples, tau=cfg.tau)
            state.transfers[tk] = td
        td = state.transfers[tk]
        n = cfg.sh_bands ** 2
        Msub = td.transfer[:, :, :n]
        t0 = time.perf_counter()
        if cfg.poly_order >= 0:
            fit = fit_layers(Msub, sub0, g.K, cfg.poly_order)
            layers = fit.evaluate()
            cond = fit.condition
            nbytes = int(fit.coeffs.nbytes)
        else:
            from furprt.method.precompute import TransferData
            layers = TransferData(dict(td.meta, subset=[s + 1 for s in sub0]), Msub, None).layers()
            cond = float("nan")
            nbytes = int(Msub.nbytes)
        t_fit = time.perf_counter() - t0
        t_pre = td.meta["transfer_time_s"] + t_fit     # transfer measured at the sweep's largest SH order
        ubytes = int(g.K * g.base.n_vertices * n * 4)
        baked = state.view.bake(layers)
    light = state.light(cfg.sh_bands, cfg.window)
    img = baked.relight(light)
    ts = []
    for _ in range(frames):
        t = time.perf_counter(); baked.relight(light); ts.append(time.perf_counter() - t)
    row.update(precompute_s=t_pre, relight_ms=statistics.median(ts) * 1e3, bytes=nbytes, uncompressed_bytes=ubytes,
               condition=cond, n_vertices=g.base.n_vertices, K=g.K)
    row["negative_pixels"] = int(np.sum(img < 0))
    row["nonfinite_pixels"] = int(np.sum(~np.isfinite(img)))
    row["min_value"] = float(np.nanmin(img)) if np.isfinite(img).any() else float("nan")
    safe = np.nan_to_num(img, nan=0.0, posinf=0.0, neginf=0.0)
    for mode in modes:
        gt = state.gt[mode]
        res = M.compute(safe, gt.mean, gt.variance)
        for mname, r in res.items():
            row[f"{mode}_{mname}"] = r["value"]
            row[f"{mode}_{mname}_floor"] = r["noise_floor"]
            if "corrected" in r:
                row[f"{mode}_{mname}_corrected"] = r["corrected"]
    return row, img


class Study:
    def __init__(self, scenes, *, out, subsets=("1,4,7,10,13,16", "all"), poly_orders=(3,), sh_bands=None,
                 samples=None, alphas=None, taus=None, transfer_at=("vertices",), windows=("none",),
                 gt_spp=None, resolution=None, pixel_samples=4, modes=("direct", "full"), overrides=None,
                 progress=True, frames=5):
        self.scenes = list(scenes)
        self.out = Path(out)
        self.subsets = parse_subsets(subsets)
        self.poly_orders = parse_range(poly_orders)
        self.sh_bands = None if sh_bands is None else parse_range(sh_bands)
        self.samples = None if samples is None else parse_range(samples)
        self.alphas = None if alphas is None else parse_range(alphas, float)
        self.taus = None if taus is None else ([taus] if isinstance(taus, str) else list(taus))
        if isinstance(self.taus, list) and len(self.taus) == 1 and "," in self.taus[0]:
            self.taus = self.taus[0].split(",")
        self.transfer_at = list(transfer_at)
        self.windows = list(windows)
        self.gt_spp = gt_spp
        self.resolution = resolution
        self.pixel_samples = pixel_samples
        self.modes = tuple(modes)
        self.overrides = dict(overrides or {})
        self.progress = progress
        self.frames = frames
        for t in self.taus or []:
            if t not in ("traced", "planar"):
                raise ParameterError(f"tau {t!r}: expected traced or planar")

    def configs(self) -> list[Config]:
        from furprt.model.spec import load_scene
        out = []
        for name in self.scenes:
            sc = load_scene(name, self.overrides)
            p = sc.prt
            for sub, order, bands, samples, alpha, tau, at, win in itertools.product(
                    self.subsets, self.poly_orders, self.sh_bands or [p.sh_bands], self.samples or [p.samples],
                    self.alphas or [sc.fur.alpha], self.taus or [p.tau], self.transfer_at, self.windows):
                out.append(Config(name, sub, int(order), int(bands), int(samples),
                                  float(alpha), tau, at, win))
        return out

    def run(self, callback=None) -> list[dict]:
        table = ResultsTable(self.out)
        done = table.done_keys()
        cfgs = self.configs()
        todo = [c for c in cfgs if c.key() not in done]
        max_bands = {}
        for c in cfgs:
            max_bands[c.scene] = max(max_bands.get(c.scene, 0), c.sh_bands)
        atomic_write_json(self.out / "study.json", {
            "scenes": self.scenes, "subsets": self.subsets, "poly_orders": self.poly_orders,
            "sh_bands": self.sh_bands, "samples": self.samples, "alphas": self.alphas, "taus": self.taus,
            "transfer_at": self.transfer_at, "windows": self.windows, "gt_spp": self.gt_spp,
            "resolution": self.resolution, "pixel_samples": self.pixel_samples, "modes": self.modes,
            "overrides": self.overrides, "n_configs": len(cfgs), "versions": versions(), "machine": machine(),
            "commit": git_commit()})
        bar = None
        if self.progress:
            from tqdm.auto import tqdm
            bar = tqdm(total=len(cfgs), initial=len(cfgs) - len(todo), desc="study", unit="cfg")
        states = {}
        imgdir = self.out / "images"
        for cfg in sorted(todo, key=lambda c: (c.scene, c.alpha, c.tau, c.samples, c.subset, c.poly_order)):
            sk = (cfg.scene, cfg.alpha)
            if sk not in states:
                states.clear()
                states[sk] = _SceneState(self, cfg.scene, cfg.alpha)
                st = states[sk]
                for m, gt in st.gt.items():
                    p = imgdir / f"gt-{cfg.scene}-a{cfg.alpha:g}-{m}.npz"
                    if load_npz_checked(p) is None:
                        atomic_write_npz(p, mean=gt.mean.astype(np.float32), variance=gt.variance.astype(np.float32))
            st = states[sk]
            t0 = time.perf_counter()
            try:
                row, img = evaluate_config(st, cfg, max_bands[cfg.scene], self.modes, self.frames)
                row["status"] = "ok"
                atomic_write_npz(imgdir / f"{cfg.key()}.npz", prt=img.astype(np.float32))
            except FurprtError as e:
                row = dict(asdict(cfg), status=f"invalid: {e}")
            row.update(key=cfg.key(), scene_name=st.scene.name, scene_hash=st.scene.hash(), gt_spp=st.gt[self.modes[0]].spp,
                       gt_seed=st.scene.groundtruth.seed, prt_seed=st.scene.prt.seed,
                       pixel_samples=self.pixel_samples, resolution=f"{st.view.W}x{st.view.H}",
                       wall_s=time.perf_counter() - t0, versions=json.dumps(versions(), sort_keys=True),
                       machine=machine()["cpu"], commit=git_commit())
            table.append(row)
            if callback:
                callback(row)
            if bar:
                bar.update(1)
        if bar:
            bar.close()
        table.export()
        return table.rows()


def _fig3(scene, folder):
    """Paper Fig. 3: transfer of the vertex whose M_0 varies most over the layers, with fits."""
    from furprt.method.compress import fit_layers
    from furprt.model.geometry import build_geometry
    from furprt.io import atomic_write_json
    from furprt.method.precompute import precompute
    g = build_geometry(scene)
    td = precompute(scene, geometry=g, subset="all", poly_order=-1, bands=1, samples=scene.prt.samples)
    M = td.transfer[:, :, 0]
    v = int(np.argmax(M.max(0) - M.min(0)))
    sub = [0, 3, 6, 9, 12, 15] if g.K == 16 else list(range(0, g.K, max(1, g.K // 6)))
    fits = {}
    for order in (1, 3, 5):
        if len(sub) >= order + 1:
            fits[str(order)] = fit_layers(td.transfer[sub][:, v:v + 1, :1], sub, g.K, order).evaluate()[:, 0, 0].tolist()
    atomic_write_json(Path(folder) / "fig3.json", {"vertex": v, "coeff": 0, "layers": M[:, v].tolist(),
                                                   "subset": [s + 1 for s in sub], "fits": fits})


def run_study(study, *, speed=True, budget=True, fig3=True, progress=True, pt_max_spp=1024) -> dict:
    """A study plus, in the same run, the path tracer's time-to-error curve, the error budget of
    the paper's configuration (or the first row) and the Fig. 3 data."""
    from furprt.io import atomic_write_json
    from .analysis import error_budget, path_tracer_curve
    t0 = time.perf_counter()
    rows = study.run()
    ok = [r for r in rows if r.get("status") == "ok"]
    out = {"rows": len(rows), "ok": len(ok)}
    if not ok:
        return out
    first = study.scenes[0]
    state = _SceneState(study, first, ok[0]["alpha"])
    if speed:
        curves = {}
        for name in study.scenes:
            st = state if name == first else _SceneState(study, name, [r for r in ok if r["scene"] == name][0]["alpha"])
            spps = [2 ** i for i in range(0, 21) if 2 ** i <= pt_max_spp]
            curves[name] = path_tracer_curve(st.scene, st.gt["direct"], spps, progress=progress)
        atomic_write_json(study.out / "speed.json", curves)
    if budget:
        rs = [r for r in ok if r["scene"] == first]
        pick = [r for r in rs if r["subset"] == "1,4,7,10,13,16" and r["poly_order"] == 3] or rs
        r = pick[0]
        cfg = Config(r["scene"], r["subset"], r["poly_order"], r["sh_bands"], r["samples"], r["alpha"], r["tau"],
                     r.get("transfer_at", "vertices"), r.get("window", "none"))
        b = error_budget(state, cfg, study.modes)
        atomic_write_json(study.out / "budget.json", {"config": cfg.__dict__, "rows": b})
    if fig3:
        _fig3(state.scene, study.out)
    out["time_s"] = time.perf_counter() - t0
    return out
