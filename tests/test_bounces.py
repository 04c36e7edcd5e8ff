"""Interreflected transfer (issue 21 item 1): ``precompute(bounces=N)`` / ``--bounces N``.

* N = 0 is today's transfer bit for bit, and leaves the scene's hash and its ``depends`` as they were.
* With every other approximation off (transfer at every shading point, all layers, no
  polynomial, a band-limited light that 3 SH bands hold exactly), the method converges to the
  `full` ground truth on the plane: the mean luminance difference D = mean lum(full - method)
  over the object pixels falls with N (0, 1, 3) and ends within 3 SE of 0; the bounced term scaled by
  0.9 or 1.1 (or left out) must fail the same test.
* Bad input: a bounce count below 0 or not an integer, with a codec, a stale transfer.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from furprt.errors import ParameterError, SpecError, StaleInputError

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "studies"))

#: The agreement threshold (standard errors) of the convergence test.
SIGMAS = 3.0
#: Known hashes of the shipped scenes before prt.bounces existed (main at f256fa1).
OLD_HASHES = {"plane-121": ("8c63fbefa62d227d", "3e0dcc06b46d45fb"), "sphere": ("0871095b37a40a2b", "6d72dc990d93339e")}


@pytest.mark.parametrize("name", sorted(OLD_HASHES))
def test_zero_bounces_keeps_the_scene_hash_and_depends(name):
    from furprt.method.precompute import transfer_depends
    from furprt.model.spec import load_scene
    s = load_scene(name)
    assert (s.hash(), s.hash(("mesh", "fur"))) == OLD_HASHES[name]
    d = transfer_depends(s)
    assert not any(k.startswith(("prt.", "materials.")) for k in d)
    # negative control: a bounce count changes the hash and the depends
    s1 = s.with_overrides({"prt.bounces": 1})
    assert s1.hash() != s.hash()
    d1 = transfer_depends(s1)
    assert d1["prt.bounces"] == 1 and d1["materials.skin_albedo"] == list(s.materials.skin_albedo)


def test_zero_bounces_is_todays_transfer_bit_for_bit():
    from furprt.method.precompute import precompute
    from furprt.model.spec import load_scene
    s = load_scene("sphere", {"mesh.resolution": 6, "fur.layers": 4, "prt.subset": "all"})
    a = precompute(s, samples=16, poly_order=-1)
    b = precompute(s, samples=16, poly_order=-1, bounces=0)
    assert np.array_equal(a.transfer, b.transfer) and a.transfer.ndim == 3
    assert "bounces" not in b.meta and a.meta["depends"] == b.meta["depends"]
    c = precompute(s, samples=16, poly_order=-1, bounces=1)
    assert c.rgb and c.layers().shape == (4,) + a.transfer.shape[1:2] + (3, a.transfer.shape[2])
    assert not np.array_equal(c.layers()[:, :, 0], a.layers())          # the control: bounces change it


@pytest.mark.parametrize("bad", [-1, 1.5, "2", True, 65])
def test_bad_bounce_count(bad):
    from furprt.method.precompute import precompute
    from furprt.model.spec import load_scene
    with pytest.raises(ParameterError, match="bounces"):
        precompute(load_scene("sphere", {"mesh.resolution": 4, "fur.layers": 2, "prt.subset": "all", "prt.poly_order": 1}), samples=4, bounces=bad)


def test_bad_bounce_count_cli_and_scene(tmp_path):
    from furprt.cli import main
    from furprt.model.spec import load_scene
    assert main(["precompute", "sphere", "--bounces", "-1", "--json", "-o", str(tmp_path / "t.npz")]) == 2
    assert main(["precompute", "sphere", "--bounces", "x", "--json", "-o", str(tmp_path / "t.npz")]) == 2
    assert not (tmp_path / "t.npz").exists()
    with pytest.raises(SpecError, match="prt.bounces"):
        load_scene("sphere", {"prt.bounces": -1})


def test_bounces_with_a_codec_refused():
    from furprt.method.precompute import precompute
    from furprt.model.spec import load_scene
    with pytest.raises(ParameterError, match="compress"):
        precompute(load_scene("sphere", {"mesh.resolution": 4, "fur.layers": 2, "prt.subset": "all", "prt.poly_order": 1}), samples=4, bounces=1, compress="f16")


def test_stale_bounced_transfer_refused():
    from furprt.method.precompute import check_current, precompute
    from furprt.model.spec import load_scene
    s = load_scene("sphere", {"mesh.resolution": 4, "fur.layers": 2, "prt.subset": "all", "prt.poly_order": 1})
    td = precompute(s, samples=4, bounces=1)
    assert check_current(td.meta, s.with_overrides({"prt.bounces": 1})) == {}
    with pytest.raises(StaleInputError, match="prt.bounces"):
        check_current(td.meta, s)
    with pytest.raises(StaleInputError, match="materials.fur_albedo"):
        check_current(td.meta, s.with_overrides({"prt.bounces": 1, "materials.fur_albedo": [0.2, 0.2, 0.2]}))


# ---------------------------------------------------------------- convergence to `full`
@pytest.fixture(scope="module")
def plane(tmp_path_factory):
    """The plane at 16x16 under a band-limited (order-2) map, 3 bands, per-point transfer; its
    `full` and `direct` ground truths; the per-point images at N = 0, 1, 3 and the controls."""
    import interreflection as I
    from rotation import light_coeffs
    from furprt.method.bounce import apply_operator, record_parts
    from furprt.method.precompute import precompute
    from furprt.model.geometry import build_geometry
    from furprt.model.lighting import write_bandlimited_envmap
    from furprt.model.optics import albedo_table
    env = write_bandlimited_envmap(tmp_path_factory.mktemp("env") / "bl.exr", light_coeffs(), 64, 128)
    s = I.make_scene("plane-121", 16, {"lighting.kind": "envmap", "lighting.path": str(env), "prt.sh_bands": 3,
                                       "materials.fur_albedo": [0.6, 0.5, 0.4], "materials.fur_albedo_tip": [0.9, 0.8, 0.7]})
    g = build_geometry(s)
    refs = {"full": I.gt_image(s, "full", 512)}
    vs = I._views(s, g, {"groups": 4, "pixel_samples": 4})
    p, S = s.prt, 32
    kw = dict(bands=3, samples=S, tau=p.tau, alpha=s.fur.alpha, albedo=albedo_table(s),
              skin_albedo=s.materials.skin_albedo, seed=p.seed)
    parts = {id(v): record_parts(v, **kw) for v in vs.views}             # (M0, W) once per view
    m0 = {i: np.repeat(M0[:, None], 3, 1) for i, (M0, _) in parts.items()}
    out = {0: I.error(I.method_image(vs, vs.bake(alpha=s.fur.alpha, record_transfer_fn=lambda v: m0[id(v)])),
                      refs["full"])}
    for nb in (1, 3):
        table = precompute(s, geometry=g, samples=S, bands=3, subset="all", poly_order=-1, bounces=nb - 1).layers()
        table = table if table.ndim == 4 else np.repeat(table[:, :, None], 3, axis=2)
        B = {i: apply_operator(W, table) for i, (_, W) in parts.items()}
        for k in ((0.9, 1.0, 1.1) if nb == 3 else (1.0,)):
            fn = (lambda v, k=k: (m0[id(v)] + k * B[id(v)]).astype(np.float32))
            out[(nb, k)] = I.error(I.method_image(vs, vs.bake(alpha=s.fur.alpha, record_transfer_fn=fn)), refs["full"])
    return out


def _z(e):
    return e["mean_diff"] / e["mean_diff_se"]


def test_error_falls_with_bounces_and_converges_to_full(plane):

    D = [plane[0]["mean_diff"]] + [plane[(nb, 1.0)]["mean_diff"] for nb in (1, 3)]
    assert _z(plane[0]) > 10                                           # N = 0 misses the interreflection
    assert D[0] > D[1] > D[2]                                          # falls with N
    assert abs(D[1]) < 0.5 * D[0]                                       # N = 1 removes at least half
    assert abs(_z(plane[(3, 1.0)])) <= SIGMAS, plane[(3, 1.0)]            # N = 3 agrees with `full`


@pytest.mark.parametrize("k", [0.9, 1.1])
def test_wrong_bounce_weight_fails_convergence(plane, k):
    # the negative controls: the bounced term x0.9 and x1.1 (opposite signs) must be seen
    assert abs(_z(plane[(3, k)])) > SIGMAS, plane[(3, k)]
    assert np.sign(plane[(3, k)]["mean_diff"] - plane[(3, 1.0)]["mean_diff"]) == (1 if k < 1 else -1)


def test_study_config_bounces_axis():
    from furprt.reports.config import Config
    from furprt.reports.study import _axes
    from furprt.model.spec import load_scene
    s = load_scene("sphere")
    c0, c1 = Config.from_scene(s), Config.from_scene(s, bounces=1)
    # a configuration without bounces keeps the key it had before the field existed (main at f256fa1)
    assert c0.key("ctx") == "9e8c4984c50bab6b" != c1.key("ctx")
    assert Config.from_row(c1.as_dict()) == c1 and Config.from_row({k: v for k, v in c0.as_dict().items()
                                                                    if k != "bounces"}) == c0
    assert c1.scene_for(s).prt.bounces == 1 and "1 bounces" in c1.label()
    assert _axes(**{k: None for k in ("subset", "poly_order", "sh_bands", "samples", "alpha", "tau", "transfer_at",
                                      "window", "pixel_samples", "compress")}, bounces="0,1,2")["bounces"] == [0, 1, 2]
    with pytest.raises(SpecError, match="bounces"):          # as every configuration field: the schema's range
        Config.from_scene(s, bounces=-1)


def test_precompute_cli_bounces_json(tmp_path, capsys):
    import json
    from furprt.cli import main
    from furprt.method.precompute import load_transfer
    out = tmp_path / "t.npz"
    assert main(["precompute", "sphere", "--bounces", "2", "--samples", "4", "--set", "mesh.resolution=4",
                 "--set", "fur.layers=2", "--set", "prt.subset=all", "--set", "prt.poly_order=1",
                 "--set", "materials.fur_albedo=[0.5,0.5,0.5]", "--json", "--quiet", "-o", str(out)]) == 0
    j = json.loads(capsys.readouterr().out)
    td = load_transfer(out)
    assert j["bounces"] == 2 and td.rgb and td.meta["depends"]["materials.fur_albedo"] == [0.5, 0.5, 0.5]
    assert td.layers().ndim == 4


@pytest.fixture(scope="module")
def budget_missing(tmp_path_factory):
    """The budget's missing-interreflection term on the plane (16x16) at N = 0, 1, and at N = 1 with the
    bounced term x0 (the negative control: it must read like N = 0)."""
    from conftest import needs_data
    needs_data("kerner-parking-lot")                            # plane-121's environment map
    import furprt.method.bounce as B
    from furprt.reports.budget import error_budget
    from furprt.reports.study import Study
    out = {}
    real = B.apply_operator
    for key, nb, scale in (("n0", 0, 1.0), ("n1", 1, 1.0), ("n1x0", 1, 0.0)):
        st = Study(["plane-121"], out=tmp_path_factory.mktemp(key), subsets="all", poly_orders=[-1], sh_bands=[3],
                   samples=[32], taus=["planar"], gt_spp=64, resolution=[16, 16], progress=False, frames=1,
                   bounces=[nb])
        B.apply_operator = lambda W, t, _s=scale: _s * real(W, t)
        try:
            b = error_budget(st, st.configs()[0], resolution=[16, 16], replicates=2, groups=2, pixel_samples=1,
                             sh_ladder=False, approximations=["vertex interpolation"])
        finally:
            B.apply_operator = real
        out[key] = b["missing_interreflection"]
    return out


def test_budget_missing_interreflection_falls_with_bounces(budget_missing):
    # D_N = mean lum((full - direct) - (x_N - x_0)): the ground truth's gap is the same at every N, so
    # the fall is judged against the method's (replicate) SE; the smallest fall it can see is 3 of them
    m0, m1, ctl = budget_missing["n0"], budget_missing["n1"], budget_missing["n1x0"]
    assert m0["bounces"] == 0 and m1["bounces"] == 1
    assert m0["mean_lum"] == pytest.approx(m0["direct_gap_mean_lum"], abs=1e-12)   # N = 0: full - direct itself
    assert m0["mean_lum"] > 3 * m0["mean_lum_se"]                                     # there is a gap to close
    fell = lambda a, b: abs(b["mean_lum"]) < abs(a["mean_lum"]) - 3 * max(b["mean_lum_se_method"], 1e-12)
    assert fell(m0, m1) and m1["share_removed"] > 0.3
    # negative control: N = 1 with the bounced term x0 reads like N = 0 and fails the same test
    assert not fell(m0, ctl) and ctl["mean_lum"] == pytest.approx(m0["mean_lum"], abs=1e-6)


@pytest.mark.parametrize("tau", ["traced", "planar"])
def test_traced_direct_part_from_the_bounce_march_is_the_direct_transfer(monkeypatch, tau):
    # with bounces the direct transfer comes from the bounce pass's own rays and tau (traced: its march;
    # planar: its layer loop): with the bounced term x0 every channel must be the direct pass's transfer
    # bit for bit (and x1 must differ: the control)
    import furprt.method.bounce as B
    from furprt.method.precompute import precompute
    from furprt.model.spec import load_scene
    s = load_scene("sphere", {"mesh.resolution": 6, "fur.layers": 4, "prt.subset": "all"})
    d = precompute(s, samples=16, poly_order=-1, tau=tau)
    b1 = precompute(s, samples=16, poly_order=-1, tau=tau, bounces=1)
    real = B.apply_operator
    monkeypatch.setattr(B, "apply_operator", lambda W, t: 0 * real(W, t))
    b0 = precompute(s, samples=16, poly_order=-1, tau=tau, bounces=1)
    assert b0.meta["direct_in_bounce_pass"] and "direct_time_s" not in b0.meta
    assert all(np.array_equal(b0.layers()[:, :, c], d.layers()) for c in range(3))
    assert not np.array_equal(b1.layers()[:, :, 0], d.layers())


# ----------------------------------------------------------------------------- the cheaper pass computes the same
def _first_version_add(out, p, rws, bary, wgt, colour):
    """The first version's triplets of the lanes with weight > 0 (``out``: rows, cols, vals lists)."""
    keep = np.flatnonzero(wgt > 0)
    col = np.asarray(colour, np.float64)
    col = col[keep] if col.ndim == 2 else col[None, :]
    for t in range(3):
        out[0].append(p[keep]); out[1].append(rws[t][keep])
        out[2].append((wgt[keep].astype(np.float64) * bary[t][keep])[:, None] * col)


def _first_version_operator(g, skin, h, n, *, samples, tau, alpha, albedo, skin_albedo, seed, origin=None):
    """The bounce operator (3 csr matrices) as the first version built it (main at 7fde438): one
    evaluation and skin ray per planar layer for every lane, the traced crossings' albedo from their
    float64 barycentric height, (entries, 3) float64 triplets. The reference of the cost work of
    issue 21 item 1 (one chunk: the small scenes here fit in one)."""
    from scipy.sparse import coo_matrix
    from furprt.jit import dr, mi
    import furprt.method.bounce as B
    from furprt.method.march import march
    from furprt.method.transfer import _grid_vertices, _sample_rays, alpha_dr, first_layer_above
    from furprt.model.hair import density_dr
    from furprt.model.optics import crossing_optical_depth, layer_index_np
    S, V, a = int(samples), g.base.n_vertices, alpha_dr(alpha)
    rows, cols, vals = [], [], []
    add = lambda *a: _first_version_add((rows, cols, vals), *a)
    pt, sp, hp, npt, w, o = _sample_rays(g, mi.Point3f(skin.T), mi.Float(h), mi.Vector3f(n.T), S, seed=seed,
                                         index_offset=0, origin=None if origin is None else mi.Point3f(origin.T))
    pis = g.skin_scene().ray_intersect_preliminary(mi.Ray3f(o, w), coherent=False)
    hit = pis.is_valid()
    pt_np = np.asarray(pt).astype(np.int64)
    if tau == "planar":
        cosn = dr.maximum(dr.dot(w, npt), 1e-4)
        wt = w - dr.dot(w, npt) * npt
        j0, od_all = first_layer_above(hp, g.d, g.K), mi.Float(0.0)
        for j in range(1, g.K):
            hj = float(g.heights[j])
            act = mi.Int32(j) >= j0
            q = sp + ((hj - hp) / cosn) * wt
            od = dr.select(act, crossing_optical_depth(density_dr(q, mi.Float(hj), g.hair), g.d, cosn, g.opacity), 0.0)
            wgt = dr.exp(-a * od_all) * (1.0 - dr.exp(-a * od))
            reach = 4.0 * float(g.H) + 1.0
            pj = g.skin_scene().ray_intersect_preliminary(mi.Ray3f(q + npt * reach, -npt), coherent=False,
                                                          active=act & (wgt > 0))
            on = act & pj.is_valid() & (wgt > 0)
            r_, b_, _ = B._skin_rows(g, pj.prim_index, pj.prim_uv, on)
            od_all += od
            wn, *rb = B._np(dr.select(on, wgt, 0.0), *r_, *b_, od_all)[:7]
            add(pt_np, [r.astype(np.int64) + j * V for r in rb[:3]], rb[3:6], wn, albedo[j])
    else:
        grid = _grid_vertices(g, skin, h, n) if origin is None else None
        vk = {} if grid is None else {"vertex": dr.gather(mi.UInt32, mi.UInt32(grid[0]), pt),
                                      "layer": dr.gather(mi.UInt32, mi.UInt32(grid[1]), pt)}
        r = march(g, o, w, dr.select(hit, pis.t, dr.inf), records=True, **vk)
        c, od_all = r.records, r.tau
        height = np.einsum("ri,ri->r", c.bary, np.asarray(g.heights)[c.gv // V])
        alb = np.asarray(albedo, np.float64)[layer_index_np(height, g.d, g.K)]
        wgt = np.exp(-alpha * c.od_before.astype(np.float64)) * (1.0 - np.exp(-alpha * c.od.astype(np.float64)))
        add(pt_np[c.lane], [c.gv[:, t] for t in range(3)], [c.bary[:, t] for t in range(3)], wgt, alb)
    sr, sb, snrm = B._skin_rows(g, pis.prim_index, pis.prim_uv, hit)
    sw, *rb = B._np(dr.select(hit & (dr.dot(w, snrm) < 0), dr.exp(-a * od_all), 0.0), *sr, *sb)
    add(pt_np, rb[:3], rb[3:], sw, skin_albedo)
    r_, c_, v_ = (np.concatenate(x) for x in (rows, cols, vals))
    v_ = v_ * (1.0 / S)
    return [coo_matrix((v_[:, ch].astype(np.float32), (r_.astype(np.int64), c_.astype(np.int64))),
                       shape=(len(h), g.K * V)).tocsr() for ch in range(3)]


#: Relative agreement (of the largest entry) asked of the cheaper bounce pass against the first version.
SAME_RTOL = 1e-5


def _agree(new, ref, rtol=SAME_RTOL) -> bool:
    """max |new - ref| <= rtol max |ref| (and the same shape)."""
    new, ref = np.asarray(new, np.float64), np.asarray(ref, np.float64)
    return new.shape == ref.shape and np.abs(new - ref).max() <= rtol * np.abs(ref).max()


#: Small versions of the three scenes of bench_bounce_cost.py, and the sphere with fins (crossings on
#: two layers: their albedo from the interpolated height).
SMALL = {"plane-121": ("plane-121", {"fur.layers": 4, "prt.subset": "all"}),
         "sphere": ("sphere", {"mesh.resolution": 6, "fur.layers": 4, "prt.subset": "all"}),
         "sphere+fins": ("sphere", {"mesh.resolution": 6, "fur.layers": 4, "prt.subset": "all", "fur.fins": True}),
         # (fin crossings of weight > 0 at 8 samples, traced: their colour their own, not their columns')
         "sphere+weighted-fins": ("sphere", {"mesh.resolution": 12, "fur.layers": 8, "prt.subset": "all",
                                             "fur.fins": True, "fur.alpha": 100.0}),
         "bunny-1000": ("bunny-1000", {"fur.layers": 4, "prt.subset": "all"})}


@pytest.mark.parametrize("name", sorted(SMALL))
@pytest.mark.parametrize("tau", ["planar", "traced"])
def test_cheaper_bounce_pass_computes_the_first_versions_transfer(name, tau, monkeypatch):
    # precompute(bounces=1) with the cheaper pass against the same call with the first version's operator and
    # today's direct transfer (transfer_points_np) patched in: the layers within SAME_RTOL of the largest (in
    # fact within one float32 rounding); controls: the reference scaled by 1 +- 3e-5 or given zero-mean +-3e-5 noise must fail
    import furprt.method.bounce as B
    from furprt.method.precompute import precompute
    from furprt.method.transfer import transfer_points_np
    from furprt.model.spec import load_scene
    if name == "bunny-1000":
        from conftest import needs_data
        needs_data("stanford-bunny")
    s = load_scene(*SMALL[name])
    monkeypatch.setattr(B, "_SLICE", 97)           # several slices of the marched crossings (traced), as full size has
    made, real_op = [], B._Triplets.operator
    monkeypatch.setattr(B._Triplets, "operator", lambda self, *a: made.append(real_op(self, *a)) or made[-1])
    new = precompute(s, samples=8, poly_order=-1, tau=tau, bounces=1, seed=3).layers()
    own = made[-1].rest is not None                 # entries of their own colour (fin crossings of weight > 0)
    assert own == (name == "sphere+weighted-fins" and tau == "traced"), (name, tau, own)

    def first(g, skin, h, n, *, chunk_lanes=1 << 20, progress=None, bands=None, **kw):
        skin, h, n = (np.asarray(x, np.float32) for x in (skin, h, n))
        W = _first_version_operator(g, skin, h, n, **kw)          # (its own colour in each channel's matrix)
        W = B.BounceOperator(W[0].shape, g.base.n_vertices, None, None, W)
        M0 = None if bands is None else transfer_points_np(g, skin, h, n, bands=int(bands), samples=kw["samples"],
                                                           tau=kw["tau"], alpha=kw["alpha"], seed=kw["seed"])
        return W, M0
    monkeypatch.setattr(B, "_operator_np", first)
    ref = precompute(s, samples=8, poly_order=-1, tau=tau, bounces=1, seed=3).layers()
    assert _agree(new, ref), f"{name} {tau}: max rel {np.abs(new - ref).max() / np.abs(ref).max():.2e}"
    noise = np.where(np.random.default_rng(0).random(ref.shape) < 0.5, -1.0, 1.0) * 3e-5 * np.abs(ref).max()
    assert not _agree(ref * (1 + 3e-5), ref) and not _agree(ref * (1 - 3e-5), ref) and not _agree(ref + noise, ref)


def test_crossing_layers_follow_the_barycentric_height_rule(monkeypatch):
    # the albedo layer of every marched crossing (the shell shortcut, the fins' interpolated height; in
    # slices) equals the first version's rint(bary . heights / d) on a sphere with fins; control: the
    # first vertex's layer alone (the shortcut applied to fins too) differs on the fin crossings
    import furprt.method.bounce as B
    from furprt.method.precompute import precompute
    from furprt.model.optics import layer_index_np
    from furprt.model.spec import load_scene
    # (on the pass's marched crossings: those of optical depth > 0, fins among them on this sphere)
    seen, real = [], B.march
    monkeypatch.setattr(B, "march", lambda g, *a, **k: seen.append((g, real(g, *a, **k))) or seen[-1][1])
    monkeypatch.setattr(B, "_SLICE", 101)
    precompute(load_scene(*SMALL["sphere+weighted-fins"]), samples=64, poly_order=-1, tau="traced", bounces=1, seed=3)
    g, c = seen[0][0], seen[0][1].records
    got = B._crossing_layers(g, c)
    V = g.base.n_vertices
    want = layer_index_np(np.einsum("ri,ri->r", c.bary, np.asarray(g.heights)[c.gv // V]), g.d, g.K)
    assert np.array_equal(got, want)
    first_vertex = layer_index_np(np.asarray(g.heights)[c.gv[:, 0] // V], g.d, g.K)
    assert c.fin.any() and not np.array_equal(first_vertex, want)


def test_operator_matrices_hold_every_entry_once_per_channel():
    # the three channels' coordinate matrices (_Triplets.matrices: duplicates kept, summed by a product) equal,
    # as operators, scipy's csr of each channel's triplets computed here (float64, rounded to float32; dense and
    # as a product with a random table, within 1e-6 of the largest: float32 sums in another order), on blocks with
    # many duplicate (row, column) entries, a per-lane colour table and a constant colour; every entry is kept
    # (nnz = entries) and the channels share the index arrays; controls: the largest entry changed by 1e-4 of
    # itself, another channel's values, or each duplicate counted once must fail
    from scipy.sparse import coo_matrix
    import furprt.method.bounce as B
    rng = np.random.default_rng(5)
    shape, t = (40, 60), B._Triplets()
    for n, tab in ((3000, rng.random((7, 3))), (2000, None)):
        pt = rng.integers(0, 40, n).astype(np.int32)
        rows = [rng.integers(0, 12, n).astype(np.int32) * 5 for _ in range(3)]
        bary = [rng.random(n).astype(np.float32) for _ in range(3)]
        if tab is None:
            t.add(pt, rows, bary, rng.random(n), [0.2, 0.5, 0.7])
        else:
            t.add(pt, rows, bary, rng.random(n), tab, index=rng.integers(0, 7, n).astype(np.int32))
    got = t.matrices(shape, 1.0 / 8)
    r = np.concatenate([b[0] for b, _, _ in t._pieces()])
    c = np.concatenate([b[1][k] for b, k, _ in t._pieces()])
    X = rng.random((shape[1], 5))

    def agree(m, v):
        ref = coo_matrix((v, (r, c)), shape=shape).tocsr()
        d, top = ref.toarray(), np.abs(ref.toarray()).max()
        return np.abs(m.toarray() - d).max() <= 1e-6 * top and np.abs(m @ X - ref @ X).max() <= 1e-6 * np.abs(ref @ X).max()
    vals = [np.concatenate([np.multiply(b[3], b[2][k], dtype=np.float64) * B._channel(b[4], ch) / 8
                            for b, k, _ in t._pieces()]).astype(np.float32) for ch in range(3)]
    for ch in range(3):
        assert agree(got[ch], vals[ch]), ch
        assert got[ch].nnz == len(r) and np.shares_memory(got[ch].row, got[0].row)
        v = vals[ch].copy()
        v[np.argmax(v)] *= 1 + 1e-4
        assert not agree(got[ch], v)
        assert not agree(got[ch], vals[(ch + 1) % 3])
    _, first = np.unique(r.astype(np.int64) * shape[1] + c, return_index=True)
    once = np.zeros_like(vals[0])
    once[first] = vals[0][first]
    assert len(first) < len(r) and not agree(got[0], once)


def test_bounce_operator_of_column_coloured_entries_equals_the_per_channel_matrices():
    # the operator's one colour-free matrix (entries whose colour is their column's layer's: blocks without a
    # colour and entries made elsewhere) plus its per-channel matrices of own-coloured blocks, applied to a random
    # RGB table, equals the three channels' matrices (_Triplets.matrices: each entry's own colour) applied channel by
    # channel (float64), within 1e-6 of the largest (the colour-free product sums in float32); BounceOperator.matrices
    # gives those matrices back; summed() the same product. Controls: the column colours' channels swapped, the skin's
    # (layer 0) colour changed by 1 %, or one own-coloured block's colour taken as its columns' must fail
    import furprt.method.bounce as B
    rng = np.random.default_rng(7)
    K, V, N, nc = 4, 5, 30, 6
    colour = rng.uniform(0.2, 0.9, (K, 3))

    def build(col, own_as_columns=False):
        t = B._Triplets(col, V)
        for lay in range(K):                                  # a block per layer, its columns on that layer
            n = 400
            rows = [rng.integers(0, V, n).astype(np.int32) + lay * V for _ in range(3)]
            t.add(rng.integers(0, N, n).astype(np.int32), rows, [rng.random(n).astype(np.float32) for _ in range(3)],
                  rng.random(n))
        m = 300                                               # entries made elsewhere (the planar kernel's)
        t.add_entries(rng.integers(0, N, m).astype(np.int32), rng.integers(0, K * V, m).astype(np.int32),
                      rng.random(m).astype(np.float32))
        n = 200                                               # own colour (a fin's: its interpolated height's)
        rows = [rng.integers(0, K * V, n).astype(np.int32) for _ in range(3)]
        idx = rng.integers(0, K, n).astype(np.int32)
        args = (rng.integers(0, N, n).astype(np.int32), rows, [rng.random(n).astype(np.float32) for _ in range(3)],
                rng.random(n))
        t.add(*args) if own_as_columns else t.add(*args, rng.uniform(0.1, 0.9, (K, 3)), index=idx)
        return t
    state = rng.bit_generator.state
    t = build(colour)
    W, ref_m = t.operator((N, K * V), 1.0 / 8), t.matrices((N, K * V), 1.0 / 8)
    table = rng.random((K, V, 3, nc)).astype(np.float32)
    flat = table.reshape(K * V, 3, nc).astype(np.float64)
    ref = np.stack([ref_m[c] @ flat[:, c] for c in range(3)], 1)

    def agree(got):
        return np.abs(got - ref).max() <= 1e-6 * np.abs(ref).max()
    assert W.base.nnz + W.rest[0].nnz == ref_m[0].nnz == 3 * (4 * 400 + 200) + 300 and W.rest[0].nnz == 3 * 200
    assert agree(W.apply(table)) and agree(B.apply_operator(B.summed(W), table))
    back = W.matrices()
    assert all(np.abs(back[c].toarray() - ref_m[c].toarray()).max() <= 1e-6 * np.abs(ref_m[c].toarray()).max()
               for c in range(3))
    for col in (colour[:, ::-1], np.vstack([colour[:1] * 1.01, colour[1:]])):
        rng.bit_generator.state = state
        assert not agree(build(col).operator((N, K * V), 1.0 / 8).apply(table))
    rng.bit_generator.state = state
    assert not agree(build(colour, own_as_columns=True).operator((N, K * V), 1.0 / 8).apply(table))


def test_summed_operator_gives_the_coordinate_forms_transfer(monkeypatch):
    # interreflect sums the operator's duplicates (csr) from SUM_FROM_PASSES passes on: the same layers as the
    # coordinate form within SAME_RTOL (float32 sums); control: the reference x(1 + 3e-5) must fail
    import furprt.method.bounce as B
    from furprt.method.precompute import precompute
    from furprt.model.spec import load_scene
    s = load_scene(*SMALL["plane-121"])
    monkeypatch.setattr(B, "SUM_FROM_PASSES", 99)
    coo = precompute(s, samples=8, poly_order=-1, tau="planar", bounces=2, seed=3).layers()
    calls, real = [], B.summed
    monkeypatch.setattr(B, "summed", lambda W: calls.append(W.nnz) or real(W))
    monkeypatch.setattr(B, "SUM_FROM_PASSES", 1)
    csr = precompute(s, samples=8, poly_order=-1, tau="planar", bounces=2, seed=3).layers()
    assert len(calls) == 1 and calls[0] > 0                # the summed form did run
    assert _agree(csr, coo) and not _agree(coo * (1 + 3e-5), coo)
    g, skin, h, n = _top_points(s)
    W = B.summed(B.bounce_operator_np(g, skin, np.full(len(h), g.heights[0]), n, samples=8, tau="planar", alpha=25.0,
                                      albedo=np.full((s.fur.layers, 3), 0.5), skin_albedo=[0.5] * 3, seed=0))
    assert W.base.format == "csr" and W.rest is None       # (planar: every entry takes its column's colour)


def _top_points(s):
    """(geometry, skin points, heights, normals) of every base vertex on the top layer."""
    from furprt.model.geometry import build_geometry
    g = build_geometry(s)
    return g, g.base.V, np.full(g.base.n_vertices, g.heights[-1]), g.base.N


@pytest.mark.parametrize("tau", ["planar", "traced"])
def test_points_whose_rays_meet_no_fur_give_an_empty_operator(tau):
    # points on the top layer: their directions (the hemisphere above the base normal) meet no crossing and no
    # skin, so the operator is empty (traced tau once crashed there: the marcher's records pass scattered into an
    # empty buffer); control: the same points on layer 1 give entries
    from furprt.method.bounce import bounce_operator_np
    from furprt.model.spec import load_scene
    s = load_scene(*SMALL["plane-121"])
    g, skin, h, n = _top_points(s)
    kw = dict(samples=8, tau=tau, alpha=25.0, albedo=np.full((g.K, 3), 0.5), skin_albedo=[0.5] * 3, seed=0)
    W = bounce_operator_np(g, skin, h, n, **kw).matrices()
    assert [w.shape for w in W] == [(g.base.n_vertices, g.K * g.base.n_vertices)] * 3
    assert all(w.nnz == 0 or not np.any(w.toarray()) for w in W)
    assert all(np.any(w.toarray()) for w in bounce_operator_np(g, skin, np.full(len(h), g.heights[0]), n, **kw).matrices())


@pytest.mark.parametrize("tau", ["planar", "traced"])
def test_operator_in_chunks_equals_the_operator_in_one(tau, monkeypatch):
    # bounce_operator_np in chunks of 7 points (each chunk's rows, directions and entries at its offset) gives the
    # same operator as one chunk: the same product with a random table within 1e-6 of the largest (in fact exactly:
    # each point's entries come from one chunk, in the same order); control: the chunks' rows all written at
    # offset 0 (the entries of every chunk on the first chunk's points) must differ by more than 10 %
    import furprt.method.bounce as B
    from furprt.model.geometry import build_geometry
    from furprt.model.optics import albedo_table
    from furprt.model.spec import load_scene
    s = load_scene(*SMALL["sphere"])
    g = build_geometry(s)
    V = g.base.n_vertices
    skin, n = np.tile(g.base.V, (2, 1)), np.tile(g.base.N, (2, 1))
    h = np.repeat([g.heights[0], g.heights[1]], V)
    kw = dict(samples=16, tau=tau, alpha=25.0, albedo=albedo_table(s), skin_albedo=[0.5, 0.4, 0.3], seed=2)
    table = np.random.default_rng(0).random((g.K, V, 3, 9)).astype(np.float32)
    one = B.bounce_operator_np(g, skin, h, n, **kw).apply(table)
    assert np.abs(one).max() > 0
    assert _agree(B.bounce_operator_np(g, skin, h, n, chunk_lanes=16 * 7, **kw).apply(table), one, 1e-6)
    real = B._operator_chunk
    monkeypatch.setattr(B, "_operator_chunk", lambda *a, **k: real(*a, **dict(k, row_offset=0)))
    assert not _agree(B.bounce_operator_np(g, skin, h, n, chunk_lanes=16 * 7, **kw).apply(table), one, 0.1)
