"""The one fur marcher (furprt.method.march) against the old wavefront loop, and tau's corner cases."""
import numpy as np
import pytest

from conftest import needs_data, small
from furprt.jit import dr, mi
from furprt.model.geometry import build_geometry
from furprt.model.hair import density_dr
from furprt.model.optics import crossing_optical_depth


# ----------------------------------------------------------------- the old loop, as the reference
def _old_march(g, o, w, tmax, active, max_crossings=100000):
    """The wavefront loop that traced tau and View._march used before the marcher (copied, records
    kept): closest hit over the whole fur mesh, then on from t + eps. Returns (tau, list of
    (lane, t, od) per crossing)."""
    from furprt.method.transfer import fur_hit_attributes
    from furprt.method.march import RAY_EPS
    fur_scene = g.fur_scene()
    eps = RAY_EPS * g.d
    n_all = dr.width(o)
    tau = dr.zeros(mi.Float, n_all)
    ids = dr.compress(mi.Bool(active) | dr.zeros(mi.Bool, n_all))
    origin = mi.Point3f(dr.gather(type(o), o, ids))
    wd = mi.Vector3f(dr.gather(type(w), w, ids))
    remaining = dr.gather(mi.Float, tmax, ids)
    t_along = dr.zeros(mi.Float, dr.width(ids))
    acc = dr.zeros(mi.Float, dr.width(ids))
    recs = []
    for it in range(max_crossings):
        if dr.width(ids) == 0:
            break
        ray = mi.Ray3f(origin, wd)
        ray.maxt = remaining
        pi = fur_scene.ray_intersect_preliminary(ray, coherent=False)
        hit = pi.is_valid()
        skin, fur, ng, vs = fur_hit_attributes(g, pi.prim_index, pi.prim_uv.x, pi.prim_uv.y, hit)
        rho = density_dr(skin, fur.x, g.hair)
        od = dr.select(hit, crossing_optical_depth(rho, fur.y, dr.abs(dr.dot(wd, ng)), g.opacity), 0.0)
        th = t_along + pi.t
        sel = dr.compress(hit)
        recs.append(np.stack([np.asarray(dr.gather(mi.UInt32, ids, sel)).astype(np.float64),
                              np.asarray(dr.gather(mi.Float, th, sel)), np.asarray(dr.gather(mi.Float, od, sel)),
                              np.asarray(dr.gather(mi.UInt32, pi.prim_index, sel)).astype(np.float64)], 1))
        acc += od
        origin = mi.Point3f(origin + wd * (pi.t + eps))
        t_along = t_along + pi.t + eps
        remaining = remaining - pi.t - eps
        dr.eval(acc, origin, remaining, hit, t_along)
        done = ~hit | (it == max_crossings - 1)
        if dr.any(done):
            dr.scatter(tau, acc, ids, done)
            keep = dr.compress(~done)
            ids, origin, wd, remaining, acc, t_along = (dr.gather(type(x), x, keep) for x in
                                                        (ids, origin, wd, remaining, acc, t_along))
            origin, wd = mi.Point3f(origin), mi.Vector3f(wd)
            dr.eval(tau, ids, origin, wd, remaining, acc, t_along)
    return np.asarray(tau), (np.concatenate(recs) if recs else np.zeros((0, 4)))


@pytest.fixture(scope="module")
def bunny():
    needs_data("stanford-bunny")
    s = small("bunny-1000", **{"fur.fins": True})
    return s, build_geometry(s)


def _vertex_rays(g, n_vert=160, layers=(0, 3, 8, 12, 15), S=8, seed=1):
    """Transfer rays from fur-grid vertices, exactly as transfer_points builds them."""
    from furprt.method.transfer import RAY_EPS, sample_directions
    rng = np.random.default_rng(seed)
    vid = np.sort(rng.choice(g.base.n_vertices, n_vert, replace=False))
    vv = np.tile(vid, len(layers)); kk = np.repeat(layers, len(vid))
    P = len(vv)
    lane = dr.arange(mi.UInt32, P * S)
    pt = lane // S
    vx = dr.gather(mi.UInt32, mi.UInt32(vv.astype(np.uint32)), pt)
    ly = dr.gather(mi.UInt32, mi.UInt32(kk.astype(np.uint32)), pt)
    sp = dr.gather(mi.Point3f, mi.Point3f(g.base.V[vv].T.astype(np.float32)), pt)
    nn = dr.gather(mi.Vector3f, mi.Vector3f(g.base.N[vv].T.astype(np.float32)), pt)
    h = dr.gather(mi.Float, mi.Float(g.heights[kk].astype(np.float32)), pt)
    w = sample_directions(pt, lane - pt * S, S, 0, nn)
    o = sp + h * nn + w * (RAY_EPS * g.d)
    si = g.skin_scene().ray_intersect_preliminary(mi.Ray3f(o, w), coherent=False)
    vis = ~si.is_valid()
    dr.eval(o, w, vis, vx, ly)
    return o, w, dr.select(vis, dr.inf, si.t), vis, vx, ly


def _by_lane(rec_lane, n):
    cnt = np.bincount(rec_lane.astype(np.int64), minlength=n)
    return cnt


def test_marcher_matches_old_loop_on_the_bunny(bunny):
    """Same crossings (count, distance) and optical depth as the old loop, rays from the bunny's
    vertices (the transfer's rays, concave places and folded shells included) and from the camera."""
    from furprt.method.march import march
    _, g = bunny
    o, w, tmax, vis, vx, ly = _vertex_rays(g)
    n = dr.width(o)
    r = march(g, o, w, tmax, vis, vertex=vx, layer=ly, records=True)
    assert r.stats["truncated"] == 0
    assert r.stats["unsafe_walked"] > 0         # folded cells are walked with their entering triangles
    tau_old, rec_old = _old_march(g, o, w, tmax, vis)
    tau_new = np.asarray(r.tau)
    c_new = np.asarray(r.count)
    assert np.array_equal(_by_lane(r.records.lane, n), c_new)
    # the cap the old traced tau had (2K + 4 + 2K with fins) is exceeded on this concave mesh
    assert c_new.max() > 4 * g.K + 4
    # the old loop also 'crosses' triangles through the ray's own start vertex (a grazing ray
    # re-hitting, in float, a plane it starts on: impossible for a planar triangle at t > 0); the
    # marcher never tests those. Take them out of the reference.
    gvf = (g.layer * g.base.n_vertices + g.vbase)[g.T]
    start = (np.asarray(ly).astype(np.int64) * g.base.n_vertices + np.asarray(vx))
    lo = rec_old[:, 0].astype(np.int64)
    self_hit = np.any(gvf[rec_old[:, 3].astype(np.int64)] == start[lo, None], 1)
    ref = rec_old[~self_hit]
    lr = ref[:, 0].astype(np.int64)
    tau_ref = np.bincount(lr, weights=ref[:, 2], minlength=n)
    c_ref = _by_lane(lr, n)
    same = np.abs(tau_new - tau_ref) <= 1e-4 * (1 + tau_ref)
    same_count = c_new == c_ref
    print("rays", n, "crossings", int(c_new.sum()), "self-hits", int(self_hit.sum()), "in lanes",
          len(np.unique(lo[self_hit])), "tau differing", int((~same).sum()), "count differing",
          int((~same_count).sum()), r.stats)
    # at most a few rays differ: a crossing exactly on an edge shared by two triangles of different
    # normals (od jumps), or a near-tangent graze counted by one side only
    assert np.sum(~same) <= 1e-3 * n + 2
    assert np.sum(~same_count) <= 5e-4 * n + 2
    # per crossing (lanes that agree in count): same distance along the ray, same optical depth
    ok = np.nonzero(same_count)[0]
    ro = ref[np.isin(lr, ok)]
    ro = ro[np.lexsort((ro[:, 1], ro[:, 0]))]
    rn = np.isin(r.records.lane, ok)
    assert np.allclose(r.records.t[rn], ro[:, 1], rtol=1e-4, atol=1e-5)
    assert np.mean(np.isclose(r.records.od[rn], ro[:, 2], rtol=1e-3, atol=1e-6)) > 0.9995


def test_dense_only_records_are_the_crossings_of_optical_depth_above_zero(bunny):
    """march(dense_only=True), as the bounce pass asks for it: tau bit for bit the full march's, and
    the records (and counts) exactly the full records of od > 0, in the same order, every field
    equal; a tenth or so of all crossings. Controls: the full records themselves (od = 0 ones kept),
    or those of od > 0 without the last of one lane, differ; dense_only with a cap is refused."""
    import dataclasses
    from furprt.method.march import march
    _, g = bunny
    o, w, tmax, vis, vx, ly = _vertex_rays(g)
    full = march(g, o, w, tmax, vis, vertex=vx, layer=ly, records=True, index_dtype=np.uint32)
    dense = march(g, o, w, tmax, vis, vertex=vx, layer=ly, records=True, index_dtype=np.uint32, dense_only=True)
    assert np.array_equal(np.asarray(dense.tau), np.asarray(full.tau))
    k = full.records.od > 0
    assert 0 < k.sum() < 0.5 * len(k) and np.array_equal(np.asarray(dense.count), _by_lane(full.records.lane[k],
                                                                                          dr.width(o)))

    def same(a, b):
        return all(np.array_equal(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))

    def take(c, m):
        return type(c)(**{f.name: getattr(c, f.name)[m] for f in dataclasses.fields(c)})
    assert same(dense.records, take(full.records, k))
    drop = k.copy()
    drop[np.flatnonzero(k)[-1]] = False
    assert not same(dense.records, take(full.records, drop)) and not same(dense.records, full.records)
    with pytest.raises(ValueError, match="dense_only"):
        march(g, o, w, tmax, vis, records=True, dense_only=True, max_crossings=8)


def test_intruder_lists_hold_every_triangle_entering_a_walked_cell(bunny):
    """Brute force (every fur triangle whose box meets the cell's, the same separating-axis test)
    on a sample of the unsafe cells that are walked: the lists miss at most 1 pair in 1000."""
    from furprt.method.march import MAX_INTRUDERS, fur_cells
    from furprt.method.march.analysis import sat_overlap
    from furprt.method.march.table import cell_table
    _, g = bunny
    c = fur_cells(g)
    off = np.asarray(c.int_off).astype(np.int64)
    prims = np.asarray(c.int_prim).astype(np.int64)[:off[-1]]
    walked = np.nonzero(np.asarray(c.walk_ok) & ~np.asarray(c.safe))[0]
    assert len(walked) > 100 and np.all(np.diff(off)[walked] <= MAX_INTRUDERS)
    cells = np.random.default_rng(0).choice(walked, 200, replace=False)
    nV, nf = c.nV, c.nf
    P = c.grid_np.reshape(-1, 3).astype(np.float64)
    Tgv = (g.layer.astype(np.int64) * nV + g.vbase)[g.T]
    TP = P[Tgv]
    tri, tets = cell_table().faces, cell_table().tets
    missing = total = 0
    for cell in cells:
        s_, f = divmod(int(cell), nf)
        cv = np.concatenate([s_ * nV + c.Fs[f], (s_ + 1) * nV + c.Fs[f]])
        X = P[cv]
        box = np.all((TP.min(1) <= X.max(0)) & (TP.max(1) >= X.min(0)), 1)
        own = {tuple(sorted(cv[list(t)])) for t in tri}
        cand = [p for p in np.nonzero(box)[0] if tuple(sorted(Tgv[p])) not in own]
        scale = float(np.max(P.max(0) - P.min(0)))
        hit = np.zeros(len(cand), bool)
        for tt in tets:
            hit |= sat_overlap(np.repeat(X[list(tt)][None], len(cand), 0), TP[cand], 1e-9 * scale)
        brute = set(np.asarray(cand)[hit].tolist())
        mine = set(prims[off[cell]:off[cell + 1]].tolist())
        assert mine <= set(cand)
        missing += len(brute - mine)
        total += len(brute)
    assert total > 200 and missing <= 1e-3 * total


def test_marcher_matches_old_loop_for_camera_rays(bunny):
    """Camera rays (no start vertex: Embree finds the first crossing) with the skin as tmax, fins on."""
    from furprt.method.march import march
    s, g = bunny
    rng = np.random.default_rng(3)
    tgt = g.base.V[rng.integers(0, g.base.n_vertices, 3000)] + rng.normal(scale=0.05, size=(3000, 3))
    cam = np.array(s.camera.origin, np.float64)
    d = tgt - cam; d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = mi.Point3f(np.broadcast_to(cam, d.shape).T.astype(np.float32)); w = mi.Vector3f(d.T.astype(np.float32))
    si = g.skin_scene().ray_intersect_preliminary(mi.Ray3f(o, w))
    tmax = dr.select(si.is_valid(), si.t, dr.inf)
    act = dr.full(mi.Bool, True, len(d))
    r = march(g, o, w, tmax, act, records=True)
    tau_old, rec_old = _old_march(g, o, w, tmax, act)
    same = np.abs(np.asarray(r.tau) - tau_old) <= 1e-4 * (1 + np.abs(tau_old))
    assert r.stats["truncated"] == 0 and int(dr.sum(r.count)[0]) == len(r.records.lane) > 0
    assert np.mean(same) >= 0.999, np.mean(same)
    assert abs(len(rec_old) - len(r.records.lane)) <= 1e-3 * len(rec_old)


def test_no_truncation_and_a_cap_is_counted(bunny):
    """Traced tau marches to the end on the bunny (0 truncated rays); a cap, when asked for, is counted."""
    from furprt.method import transfer as T
    s, g = bunny
    idx = np.arange(0, g.base.n_vertices, 7)
    for k in (0, 8):
        T.STATS.update(truncated=0)
        T.transfer_points_np(g, g.base.V[idx], g.heights[k], g.base.N[idx], bands=1, samples=64, tau="traced",
                             alpha=s.fur.alpha)
        assert T.STATS["truncated"] == 0
    from furprt.method.march import march
    o, w, tmax, vis, vx, ly = _vertex_rays(g, n_vert=40, S=4)
    full = march(g, o, w, tmax, vis, vertex=vx, layer=ly)
    capped = march(g, o, w, tmax, vis, vertex=vx, layer=ly, max_crossings=3)
    assert full.stats["truncated"] == 0
    # every ray the cap stopped had more than 3 crossings without it; the count is reported
    assert 0 < capped.stats["truncated"] <= int(dr.count(vis & (full.count > 3))[0])


def test_traced_tau_on_concave_mesh_needs_no_cap(bunny):
    """On the concave bunny rays cross more than the old cap (2K + 4 crossings, 2K more with fins):
    the cap cut them short (tau too low, transfer too bright wherever hair lies past the cap). The
    marcher's tau equals the old loop run without a cap."""
    from furprt.method.march import march
    _, g = bunny
    cap = 4 * g.K + 4
    o, w, tmax, vis, vx, ly = _vertex_rays(g, n_vert=120, layers=(0, 1, 3), S=16, seed=2)
    r = march(g, o, w, tmax, vis, vertex=vx, layer=ly)
    tau_full, _ = _old_march(g, o, w, tmax, vis)
    tau_cap, _ = _old_march(g, o, w, tmax, vis, max_crossings=cap)
    long = np.asarray(r.count) > cap
    assert long.sum() > 0
    assert np.all(tau_cap[long] <= tau_full[long])
    new = np.asarray(r.tau)
    assert np.mean(np.abs(new[long] - tau_full[long]) <= 1e-4 * (1 + tau_full[long])) > 0.9


# ----------------------------------------------------------------- planar tau
def test_first_layer_above():
    from furprt.method.transfer import first_layer_above
    s = small("plane-121")
    g = build_geometry(s)
    hk = g.heights.astype(np.float32)
    d = g.d
    h = np.concatenate([hk, (np.arange(g.K) + 0.3) * d, (np.arange(g.K) + 0.5) * d, (np.arange(g.K) + 0.7) * d,
                        (np.arange(g.K) + 0.999) * d]).astype(np.float32)
    j = np.asarray(first_layer_above(mi.Float(h), d, g.K))
    ref = np.concatenate([np.arange(g.K) + 1] * 5)
    assert np.array_equal(j, ref), (j, ref)
    # float rounding of an on-layer height either way still starts at k + 1
    hu = np.nextafter(hk, np.float32(1)); hd = np.nextafter(hk, np.float32(-1))
    assert np.array_equal(np.asarray(first_layer_above(mi.Float(hu), d, g.K)), np.arange(g.K) + 1)
    assert np.array_equal(np.asarray(first_layer_above(mi.Float(hd[1:]), d, g.K)), np.arange(1, g.K) + 1)


@pytest.mark.parametrize("frac", [0.0, 0.3, 0.7])
def test_planar_tau_equals_traced_between_layers_on_a_plane(frac):
    """On a plane planar tau is exact: for points on a layer and between layers (lower and upper
    half), it equals the marcher's traced tau of the same rays (rays kept away from the edges)."""
    from furprt.method.march import march
    from furprt.method.transfer import RAY_EPS, _tau_planar, sample_directions
    s = small("plane-121", **{"fur.alpha": 30.0})
    g = build_geometry(s)
    centre = np.argsort(np.linalg.norm(g.base.V[:, [0, 2]], axis=1))[:9]
    S = 256
    res = []
    for k in (0, 4, 9, 14):
        h = (k + frac) * g.d
        P = len(centre)
        lane = dr.arange(mi.UInt32, P * S)
        pt = lane // S
        sp = dr.gather(mi.Point3f, mi.Point3f(g.base.V[centre].T.astype(np.float32)), pt)
        nn = dr.gather(mi.Vector3f, mi.Vector3f(g.base.N[centre].T.astype(np.float32)), pt)
        hh = dr.full(mi.Float, np.float32(h), P * S)
        w = sample_directions(pt, lane - pt * S, S, 0, nn)
        o = sp + hh * nn + w * (RAY_EPS * g.d)
        tp = np.asarray(_tau_planar(g, sp, hh, nn, w))
        r = march(g, o, w)
        tt = np.asarray(r.tau)
        # keep rays that stay over the plane up to the top layer (|horizontal run| < 0.5)
        wn = np.asarray(w)
        run = (g.H - h) * np.hypot(wn[0], wn[2]) / np.maximum(wn[1], 1e-6)
        keep = run < 0.5
        assert keep.sum() > 0.5 * len(keep)
        res.append(np.max(np.abs(tp[keep] - tt[keep]) / (1 + tt[keep])))
        assert np.allclose(tp[keep], tt[keep], rtol=2e-3, atol=2e-4), (k, frac)
        # the crossings counted: exactly the layers strictly above h
        cnt = np.asarray(r.count)[keep]
        assert np.all(cnt == g.K - 1 - k), (k, frac, np.unique(cnt))


def test_cell_analysis_is_kept_in_the_disk_cache_and_a_bad_entry_is_rebuilt(tmp_path, monkeypatch):
    """The slow part of the cell complex (safe cells, intruder lists) comes back from the disk
    cache bit for bit; a corrupt file, or a valid file with the wrong arrays, is rebuilt."""
    import json
    from furprt.io import sha256_file
    from furprt.method.march import fur_cells
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path))
    sc = small("sphere", **{"fur.fins": True})

    def arrays(cache=True):
        c = fur_cells(build_geometry(sc), cache=cache)
        return c, (c.safe_np.copy(), np.asarray(c.walk_ok), np.asarray(c.int_off), np.asarray(c.int_prim))

    c0, ref = arrays(cache=False)
    assert not c0.analysis["cached"] and not (tmp_path / "cells").exists()
    c1, a1 = arrays()
    c2, a2 = arrays()
    assert (c1.analysis["cached"], c2.analysis["cached"]) == (False, True) and c1.analysis["key"] == c0.analysis["key"]
    for a in (a1, a2):
        assert all(np.array_equal(x, y) for x, y in zip(ref, a))
    entry = tmp_path / "cells" / c0.analysis["key"]
    (entry / "analysis.npz").write_bytes(b"not an npz")                          # corrupt: digest mismatch
    c3, a3 = arrays()
    assert not c3.analysis["cached"] and all(np.array_equal(x, y) for x, y in zip(ref, a3))
    with open(entry / "analysis.npz", "wb") as fh:                                # right digest, wrong arrays
        np.savez(fh, safe=np.ones((2, 2), bool), walked=np.zeros(4, bool), off=np.zeros(5, np.int64),
                 prims=np.zeros(0, np.int64))
    man = json.loads((entry / "manifest.json").read_text())
    man["files"]["analysis.npz"] = sha256_file(entry / "analysis.npz")
    (entry / "manifest.json").write_text(json.dumps(man))
    c4, a4 = arrays()
    assert not c4.analysis["cached"] and all(np.array_equal(x, y) for x, y in zip(ref, a4))
    # another geometry or list cap is another entry
    keys = {c0.analysis["key"]}
    for ov in ({"fur.fins": False}, {"fur.fins": True, "fur.length": 0.9 * sc.fur.length}):
        keys.add(fur_cells(build_geometry(small("sphere", **ov))).analysis["key"])
    from furprt.method.march import analysis as A
    monkeypatch.setattr(A, "MAX_INTRUDERS", 0)
    keys.add(arrays()[0].analysis["key"])
    assert len(keys) == 4


def test_cell_cache_holds_the_bunnys_unsafe_cells_and_intruder_lists(bunny, tmp_path, monkeypatch):
    """On a geometry with folds (the sphere has none): the cached analysis is the computed one."""
    from furprt.method.march import cell_analysis, fur_cells
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path))
    _, g = bunny
    c = fur_cells(g)
    arrays = lambda a: (a.safe, a.walked, a.offsets, a.prims)
    ref = cell_analysis(c.arrays, cache=False)
    made, back = cell_analysis(c.arrays, cache=True), cell_analysis(c.arrays, cache=True)
    assert (made.info["cached"], back.info["cached"]) == (False, True)
    assert np.sum(~ref.safe) > 1000 and np.sum(ref.walked) > 1000 and len(ref.prims) > 10000
    for got in (made, back):
        assert all(np.array_equal(x, y) for x, y in zip(arrays(ref), arrays(got)))
    assert np.array_equal(c.safe_np, ref.safe) and np.array_equal(np.asarray(c.walk_ok), c.safe_np.ravel() | ref.walked)


def test_a_complex_with_another_list_cap_is_built_apart_and_swapped_in_on_request(bunny):
    """build_cells leaves the geometry's complex alone; use_cells swaps one in and gives the old back
    (the benchmark's 'previous marcher': max_intruders = 0 walks no unsafe cell)."""
    from furprt.method.march import build_cells, fur_cells, kept_cells, march, use_cells
    _, g = bunny
    cur = fur_cells(g)
    prev = build_cells(g, cache=False, max_intruders=0)
    assert kept_cells(g) is cur and prev is not cur
    assert cur.n_walk_unsafe > 0 and prev.n_walk_unsafe == 0 and prev.n_unsafe == cur.n_unsafe
    assert prev.analysis["key"] != cur.analysis["key"]
    o, w, tmax, vis, vx, ly = _vertex_rays(g, n_vert=200, layers=(0, 3), S=8)
    r_cur = march(g, o, w, tmax, vis, vertex=vx, layer=ly)
    assert use_cells(g, prev) is cur and kept_cells(g) is prev
    try:
        r_prev = march(g, o, w, tmax, vis, vertex=vx, layer=ly)
    finally:
        assert use_cells(g, cur) is prev
    assert kept_cells(g) is cur
    # the previous marcher asks Embree where the current one walks: more queries
    q = lambda r: r.stats["envelope_queries"] + r.stats["fur_queries"]
    assert q(r_prev) > q(r_cur) and r_prev.stats["unsafe_walked"] == 0
