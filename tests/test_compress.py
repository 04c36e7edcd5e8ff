"""Transfer compressions (furprt.method.codecs): round trips within their stated error, byte
counts equal to what the file stores, damaged files refused, bad specs exit 2.

Smallest change seen: the stated bounds are checked tight (measured within 2 % of the
Eckart-Young residual for pca-layers and cpca, and of the least-squares residual for poly), so
an encoder that kept one rank fewer, or a decoder off by one basis vector, fails.
"""
import json
import zipfile

import numpy as np
import pytest

from furprt.errors import FurprtError, InputError, ParameterError
from furprt.method.codecs import check_spec, encode, parse_compress
from furprt.method.compress import (NO_POLYNOMIAL, check_layers, fit_layers, interpolate_at, interpolate_layers,
                                    take_layers)
from furprt.method.derivative import layer_map

K = 16
SUB = (1, 4, 7, 10, 13, 16)        # 1-based layers, as the package holds them
ROWS = [k - 1 for k in SUB]        # their rows in a (K, ...) array


def _smooth(V=300, n=9, seed=0):
    """Random smooth transfer over the layers: each (vertex, coefficient) a random mix of smooth profiles."""
    rng = np.random.default_rng(seed)
    t = np.asarray(ROWS, float) / (K - 1)
    prof = np.stack([np.exp(-2 * t), t ** 2, np.sin(3 * t), np.cos(5 * t) * t])          # (4, L)
    w = rng.normal(size=(4, V, n)) * np.array([1.0, 0.3, 0.1, 0.03])[:, None, None]
    return np.einsum("pl,pvn->lvn", prof, w).astype(np.float32)


@pytest.mark.parametrize("spec", ["none", "poly:1", "poly:3", "poly:5", "pca-layers:1", "pca-layers:2",
                                  "pca-layers:4", "cpca:1x3", "cpca:8x2", "cpca:20x4", "f16", "u8"])
def test_round_trip_within_its_stated_error(spec):
    M = _smooth()
    e = encode(M, SUB, K, spec)
    got = e.decode(layers_only=True)
    err = float(np.sqrt(np.mean((got.astype(np.float64) - M) ** 2)))
    assert err == pytest.approx(e.info["error_rms"], rel=1e-6, abs=1e-9)
    b = e.info["bound_rms"]
    assert err <= b * 1.02 + 2e-7 * e.info["signal_rms"], (spec, err, b)
    if spec.split(":")[0] in ("poly", "pca-layers", "cpca") and b > 1e-4 * e.info["signal_rms"]:
        # the bound is the exact residual (least squares / Eckart-Young), not a loose ceiling
        assert err >= b * 0.98, (spec, err, b)
    full = e.decode()
    assert full.shape == (K,) + M.shape[1:] and full.dtype == np.float32
    np.testing.assert_allclose(full[ROWS], got, rtol=1e-5, atol=1e-6)


def test_exact_data_is_reproduced_and_a_lower_rank_is_not():
    """Negative controls: data of exactly rank / order r is reproduced at r and not at r - 1."""
    rng = np.random.default_rng(3)
    t = (np.asarray(ROWS, float) * 2 / (K - 1) - 1)
    cubic = np.einsum("pl,pvn->lvn", np.stack([t ** p for p in range(4)]), rng.normal(size=(4, 50, 4)))
    for spec, worse in (("poly:3", "poly:2"), ("pca-layers:4", "pca-layers:3")):
        assert encode(cubic, SUB, K, spec).info["error_rms"] < 1e-5
        assert encode(cubic, SUB, K, worse).info["error_rms"] > 1e-2
    # two clusters of vertices, each with its own rank-1 signal around its own mean
    X = np.concatenate([10 + rng.normal(size=(30, 1)) * rng.normal(size=(1, 24)),
                        -10 + rng.normal(size=(30, 1)) * rng.normal(size=(1, 24))])
    M2 = X.reshape(60, 6, 4).transpose(1, 0, 2)
    assert encode(M2, SUB, K, "cpca:2x1").info["error_rms"] < 1e-4
    assert encode(M2, SUB, K, "cpca:1x1").info["error_rms"] > 1e-1


def test_quantization_bounds_and_composition():
    M = _smooth(seed=1)
    h = encode(M, SUB, K, "f16")
    rel = np.abs(h.decode(layers_only=True) - M) / np.maximum(np.abs(M), 1e-30)
    assert rel.max() <= 2 ** -11 * 1.0001 and rel.max() > 2 ** -14          # float16, not float32
    u = encode(M, SUB, K, "u8")
    assert u.info["error_max"] <= u.info["bound_max_coeff"] * 1.0001 + 1e-7
    assert u.info["error_max"] > 0.5 * u.info["bound_max_coeff"]
    p, pq = encode(M, SUB, K, "poly:3"), encode(M, SUB, K, "poly:3+f16")
    assert pq.nbytes * 2 == p.nbytes
    # quantization adds its own error (measured) on top of the polynomial's, and the total stays near it
    assert abs(pq.info["error_rms"] - p.info["error_rms"]) < 0.01 * p.info["signal_rms"]
    c8 = encode(M, SUB, K, "cpca:8x2+u8")
    assert c8.arrays["weights"].dtype == np.uint8 and c8.arrays["bases"].dtype == np.float32


def test_byte_counts_are_the_stored_arrays():
    M = _smooth(V=100, n=4)
    L, V, n = M.shape
    assert encode(M, SUB, K, "none").nbytes == L * V * n * 4
    assert encode(M, SUB, K, "poly:3").nbytes == 4 * V * n * 4
    assert encode(M, SUB, K, "poly:3+f16").nbytes == 4 * V * n * 2
    assert encode(M, SUB, K, "poly:3+u8").nbytes == 4 * V * n + 2 * V * 4
    assert encode(M, SUB, K, "pca-layers:2").nbytes == (L + L * 2 + 2 * V * n) * 4
    assert encode(M, SUB, K, "cpca:8x2").nbytes == (8 * L * n * 3 + V * 2) * 4 + V


def test_interpolation_matches_numpy_interp():
    rng = np.random.default_rng(2)
    T = rng.normal(size=(len(SUB), 5, 3))
    got = interpolate_layers(T, SUB, K)
    want = np.stack([[np.interp(np.arange(1, K + 1), SUB, T[:, v, i]) for i in range(3)] for v in range(5)]).transpose(2, 0, 1)
    np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-6)


# ------------------------------------------------------------ layers: 1-based tuples inside
_LAYER_APIS = {
    "fit_layers": lambda L, K: fit_layers(np.ones((len(L), 2, 1), np.float32), L, K, 1),
    "PolyFit.evaluate": lambda L, K: fit_layers(np.ones((2, 2, 1), np.float32), (1, K), K, 1).evaluate(L),
    "interpolate_layers": lambda L, K: interpolate_layers(np.ones((len(L), 2, 1), np.float32), L, K),
    "interpolate_layers (2-D)": lambda L, K: interpolate_layers(np.ones((len(L), 2)), L, K),
    "encode": lambda L, K: encode(np.ones((len(L), 2, 1), np.float32), L, K, "poly:1"),
    "layer_map": lambda L, K: layer_map(L, K, NO_POLYNOMIAL),
    "take_layers": lambda L, K: take_layers(np.zeros(K), L),
    "check_layers": lambda L, K: check_layers(L, K),
}


@pytest.mark.parametrize("api", sorted(_LAYER_APIS))
def test_the_layer_apis_take_1_based_layers_and_refuse_0_and_past_k(api):
    """Negative control for the off-by-one: the 0-based form of the paper's subset (a 0) and a layer
    past K are refused with the value named; the 1-based subset at both ends (1 and K) passes."""
    call = _LAYER_APIS[api]
    call((1, 4, 7, 10, 13, 16), 16)                                       # the skin and the top shell
    with pytest.raises(FurprtError, match=r"layer 0 of layers \(0, 3, 6, 9, 12, 15\): expected 1\.\.16"):
        call((0, 3, 6, 9, 12, 15), 16)
    with pytest.raises(FurprtError, match=r"layer 17 of layers \(1, 4, 17\): expected 1\.\.16"):
        call((1, 4, 17), 16)


def test_interpolate_at_refuses_layer_0_and_unsorted_layers():
    T = np.ones((2, 3, 1), np.float32)
    assert interpolate_at(T, (1, 3), np.zeros(3)).shape == (3, 1)
    with pytest.raises(FurprtError, match=r"layer 0 of layers \(0, 2\): expected >= 1"):
        interpolate_at(T, (0, 2), np.zeros(3))
    with pytest.raises(FurprtError, match=r"layers \(3, 1\): expected increasing, distinct"):
        interpolate_at(T, (3, 1), np.zeros(3))


@pytest.mark.parametrize("kw", [dict(poly_order=NO_POLYNOMIAL), dict(poly_order=1), dict(compress="pca-layers:2")])
def test_a_1_based_tuple_round_trips_through_precompute_save_load(kw, tmp_path):
    from furprt.method.precompute import load_transfer, precompute
    from conftest import small
    td = precompute(small("sphere"), subset=(1, 8, 16), bands=1, samples=4, seed=1, tau="planar", **kw)
    back = load_transfer(td.save(tmp_path / "t.npz"))
    assert back.meta["subset"] == td.meta["subset"] == [1, 8, 16] and back.K == 16
    held = back.fit.layers if back.fit is not None else back.codec.layers if back.codec is not None else None
    assert held in (None, (1, 8, 16))
    assert back.layers().tobytes() == td.layers().tobytes()
    if kw.get("poly_order") == NO_POLYNOMIAL:
        # the computed rows are layers 1, 8, 16 (rows 0, 7, 15) of the K layers; one row off is not
        full = back.layers()
        assert full[[0, 7, 15]].tobytes() == back.transfer.tobytes()
        assert full[[1, 8, 15]].tobytes() != back.transfer.tobytes()


@pytest.mark.parametrize("spec, msg", [("zip:3", "unknown method 'zip'"), ("poly", "poly takes"),
                                       ("cpca:4", "cpca takes"), ("poly:3+f16+u8", "expected one of"),
                                       ("pca-layers:7", "rank must be 1..6"), ("cpca:301x2", "1..300"),
                                       ("cpca:4x55", "rank must be 1..54"), ("poly:6", "order must be 0..5")])
def test_bad_specs_name_the_value_and_the_limit(spec, msg):
    with pytest.raises(ParameterError, match=msg.replace("(", r"\(").replace(".", r"\.").replace("+", r"\+")):
        check_spec(spec, 6, 300, 9)
    assert parse_compress("cpca:32x4+u8") == ("cpca", (32, 4), "u8")


# ----------------------------------------------------------------------- transfer files
_PRE = ["--samples", "4", "--sh-bands", "2", "--tau", "planar", "--quiet"]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    from furprt.cli import main
    d = tmp_path_factory.mktemp("cmp")
    out = {}
    for spec in ("poly:3+f16", "cpca:8x2+u8", "pca-layers:3"):
        p = d / f"{spec.replace(':', '_').replace('+', '_')}.npz"
        assert main(["precompute", "sphere", "--compress", spec, "-o", str(p), *_PRE]) == 0
        out[spec] = p
    p = d / "plain.npz"
    assert main(["precompute", "sphere", "--poly-order", "-1", "-o", str(p), *_PRE]) == 0
    out["plain"] = p
    return out


def test_file_bytes_match_and_the_renderer_reads_it(files, tmp_path, capsys):
    from furprt.cli import main
    from furprt.method.precompute import load_transfer
    plain = load_transfer(files["plain"]).layers()
    for spec in ("poly:3+f16", "cpca:8x2+u8", "pca-layers:3"):
        p = files[spec]
        td = load_transfer(p)
        with np.load(p) as z:
            stored = sum(z[k].nbytes for k in z.files if k.startswith("c_"))
            meta_len = len(str(z["meta"]).encode())
        assert td.meta["compress"] == spec and td.meta["bytes"] == td.nbytes == stored
        # the rest of the file is the meta, the digest and the zip's headers
        assert 0 < p.stat().st_size - stored < 4 * meta_len + 4096
        lay = td.layers()
        assert lay.shape == plain.shape
        rel = np.sqrt(np.mean((lay - plain) ** 2)) / np.sqrt(np.mean(plain ** 2))
        assert rel < 0.5, (spec, rel)          # a decoded transfer of the same scene, not noise
        capsys.readouterr()
        assert main(["render", "sphere", "--transfer", str(p), "-o", str(tmp_path / "r.exr"), "--quiet", "--json",
                     "--set", "camera.resolution=[8,8]"]) == 0
        assert json.loads(capsys.readouterr().out)["transfer_settings"]["compress"] == spec


def test_bit_flipped_and_truncated_files_are_refused(files, tmp_path):
    from furprt.cli import main
    from furprt.method.precompute import load_transfer
    data = files["cpca:8x2+u8"].read_bytes()
    with zipfile.ZipFile(files["cpca:8x2+u8"]) as z:
        info = z.getinfo("c_weights.npy")
    flipped = bytearray(data)
    pos = info.header_offset + 30 + len(info.filename) + 200     # inside the stored weights' bytes
    flipped[pos] ^= 0x10
    for name, blob in (("flip.npz", bytes(flipped)), ("trunc.npz", data[: len(data) // 2])):
        p = tmp_path / name
        p.write_bytes(blob)
        with pytest.raises(InputError, match=name):
            load_transfer(p)
        assert main(["render", "sphere", "--transfer", str(p), "-o", str(tmp_path / "r.exr"), "--quiet"]) == 2
    # a file whose digest is right but whose arrays do not fit its codec (a writer's bug) is refused too
    from furprt.io import atomic_write_npz
    with np.load(files["cpca:8x2+u8"]) as z:
        arrays = {k: z[k] for k in z.files if k != "__digest__"}
    arrays["c_weights"] = arrays["c_weights"][:-1]
    atomic_write_npz(tmp_path / "shape.npz", **arrays)
    with pytest.raises(InputError, match="shape.npz: compressed transfer refused: .*weights"):
        load_transfer(tmp_path / "shape.npz")


@pytest.mark.parametrize("args", [["--compress", "nosuch:2"], ["--compress", "pca-layers:7"],
                                  ["--compress", "cpca:100000x2"], ["--compress", "poly:3", "--subset", "1,16"],
                                  ["--compress", "poly:3", "--poly-order", "3"]])
def test_precompute_bad_compress_exits_2(args, tmp_path, capsys):
    from furprt.cli import main
    capsys.readouterr()
    assert main(["precompute", "sphere", *args, "-o", str(tmp_path / "x.npz"), *_PRE, "--json"]) == 2
    err = json.loads(capsys.readouterr().out)
    assert err.get("error") or err.get("message"), err
    assert not (tmp_path / "x.npz").exists()


# ----------------------------------------------------------------------- study and tune
_SWEEP = dict(subsets="1,4,7,10,13,16", sh_bands=[2], samples=[8], taus=["planar"], gt_spp=4, resolution=[16, 16],
              progress=False, frames=1, metrics=["rmse"], seed_replicates=1)
_CODECS = "none,poly:3,poly:3+f16,pca-layers:2,cpca:1x1,cpca:900x2"


@pytest.fixture(scope="module")
def compress_study(tmp_path_factory):
    from furprt.reports.study import Study
    st = Study(["sphere"], out=tmp_path_factory.mktemp("cstudy"), modes=["direct"], poly_orders=[3],
               compress=_CODECS, **_SWEEP)
    return st, {r["compress"]: r for r in st.run()}


def test_study_rows_record_the_codecs(compress_study):
    from furprt.reports import columns as C
    st, rows = compress_study
    assert set(rows) == set(_CODECS.split(","))
    assert rows["cpca:900x2"]["status"].startswith("invalid: cpca:900x2: cluster count must be 1..482")
    ok = {k: r for k, r in rows.items() if r["status"] == "ok"}
    for r in ok.values():
        assert set(r) == C.row_names(r, refs=["direct"], metrics=["rmse"]), r["compress"]
        assert r["compress_ratio"] == pytest.approx(r["uncompressed_bytes"] / r["bytes"])
        assert r["compress_encode_s"] > 0 and r["compress_decode_ms"] > 0
    n, V = 4, ok["none"]["n_vertices"]
    assert ok["none"]["bytes"] == 6 * V * n * 4 and ok["poly:3"]["bytes"] == 4 * V * n * 4
    assert ok["poly:3+f16"]["bytes"] * 2 == ok["poly:3"]["bytes"]
    # against the uncompressed transfer: 'none' is it (paired: exactly 0), a rank-1 single cluster is far off,
    # and the cubic sits between (the column sees the codec, in both directions)
    assert ok["none"]["compress_vs_uncompressed_rmse"] == 0.0 and ok["none"]["compress_transfer_relrms"] == 0.0
    assert 0 < ok["poly:3"]["compress_vs_uncompressed_relrmse"] < ok["cpca:1x1"]["compress_vs_uncompressed_relrmse"]
    assert ok["poly:3"]["compress_transfer_relrms"] < ok["cpca:1x1"]["compress_transfer_relrms"]
    # the codec poly:3 is today's polynomial of order 3: the same image error against the ground truth
    from furprt.reports.study import Study
    st2 = Study(["sphere"], out=st.out / "plain", modes=["direct"], poly_orders=[3], **_SWEEP)
    plain = st2.run()[0]
    assert plain["compress"] == "" and "compress_ratio" not in plain
    assert plain["direct_rmse_raw"] == pytest.approx(ok["poly:3"]["direct_rmse_raw"], rel=1e-6)


def test_a_configuration_without_compress_keeps_its_key():
    from furprt.model.spec import load_scene
    from furprt.reports.config import Config
    cfg = Config.from_scene(load_scene("sphere"), poly_order=2)
    d = cfg.as_dict()
    d.pop("compress")
    d.pop("bounces")                                       # (a field added later still: prt.bounces)
    assert cfg.key("ctx") == Config.hash_of(d, ["ctx"])
    assert Config.from_row(d) == cfg                       # a row written before compress existed
    c2 = Config.from_scene(load_scene("sphere"), compress="POLY:2")
    assert c2.compress == "poly:2" and c2.poly_order == 2 and c2.key("ctx") != cfg.key("ctx")
    with pytest.raises(ParameterError, match="unknown method 'zip'"):
        Config.from_scene(load_scene("sphere"), compress="zip:2")
    with pytest.raises(ParameterError, match="rank must be 1..6"):
        Config.from_scene(load_scene("sphere"), compress="pca-layers:7")


_TUNE = ["tune", "sphere", "--compress", "poly:1,poly:3,pca-layers:2,cpca:8x2+u8", "--subsets", "1,4,7,10,13,16",
         "--sh-bands", "2", "--samples", "8", "--tau", "planar", "--gt-spp", "4", "--resolution", "16x16",
         "--seed-replicates", "1", "--metrics", "rmse", "--quiet", "--json"]


def _tune(capsys, out, *extra):
    from furprt.cli import main
    capsys.readouterr()
    rc = main([*_TUNE, "-o", str(out), *extra])
    return rc, json.loads(capsys.readouterr().out)


def test_tune_within_a_memory_budget(tmp_path_factory, capsys):
    out = tmp_path_factory.mktemp("tune")
    rc, s = _tune(capsys, out, "--max-bytes", "16000")
    assert rc == 0 and s["found"] and s["configuration"]["bytes"] <= 16000
    from furprt.reports.results import ResultsTable
    from furprt.reports.results import certified
    rows = [r for r in ResultsTable(out).rows() if r["status"] == "ok"]
    within = [r for r in rows if r["bytes"] <= 16000]
    assert len(within) == 3 and len(rows) == 4            # the budget excludes one candidate
    best = min(certified(r, "direct_rmse") for r in within)
    assert certified(next(r for r in rows if r["compress"] == s["configuration"]["compress"]), "direct_rmse") == best
    # judged by the compression alone: the least deviation from the uncompressed transfer's image within the budget
    rc, s = _tune(capsys, out, "--max-bytes", "16000", "--accuracy", "vs-uncompressed")
    dev = {r["compress"]: r["compress_vs_uncompressed_relrmse"] for r in within}
    assert rc == 0 and s["configuration"]["compress"] == min(dev, key=dev.get)
    # a budget no candidate meets: exit 1 with the closest, smallest first
    rc, s = _tune(capsys, out, "--max-bytes", "1000")
    assert rc == 1 and not s["found"] and s["closest"][0]["compress"] == "cpca:8x2+u8"
    assert [c["bytes"] for c in s["closest"]] == sorted(c["bytes"] for c in s["closest"])
    # an error bound: the smallest meeting it
    rc, s = _tune(capsys, out, "--max", "rmse=0.5")
    assert rc == 0 and s["configuration"]["bytes"] == min(r["bytes"] for r in rows)
    for bad in (["--max-bytes", "0"], ["--max-bytes", "16000", "--accuracy", "nosuch"]):
        assert _tune(capsys, out, *bad)[0] == 2


def test_pareto_front_and_the_report_chart(compress_study, tmp_path):
    from furprt.reports.html import write_report
    from furprt.reports.pareto import chart_compression, pareto_front
    pts = [(100, 0.3), (50, 0.5), (200, 0.3), (400, 0.05), (60, 0.9)]
    assert pareto_front(pts) == [(50, 0.5), (100, 0.3), (400, 0.05)]
    assert pareto_front([(1, float("nan")), (2, 1.0)]) == [(2, 1.0)]
    st, rows = compress_study
    svg = chart_compression(list(rows.values()))
    assert svg.startswith("<svg") and "Pareto" in svg
    for r in rows.values():                 # every codec point is named (tooltip) and opens its images (data-key)
        if r.get("status") == "ok" and r.get("compress"):
            assert svg.count(f'class="pt" data-key="{r["key"]}"') == 2, r["key"]       # both panels
            assert f"compress {r['compress']}, subset {r['subset']}" in svg
    assert chart_compression([dict(r, compress="") for r in rows.values()]) is None      # no codec rows: no chart
    page = write_report(st.out, tmp_path / "rep").read_text()
    assert "compression methods at equal bytes" in page and 'data-col="compress"' in page


@pytest.mark.parametrize("cmd", [["study", "sphere", "--compress", "zip:1"],
                                 ["study", "sphere", "--compress", "poly:-1"],
                                 ["tune", "sphere", "--max-bytes", "1000", "--compress", "cpca:4"]])
def test_study_and_tune_refuse_a_bad_compress_before_rendering(cmd, tmp_path, capsys):
    from furprt.cli import main
    capsys.readouterr()
    assert main([*cmd, "-o", str(tmp_path / "s"), "--quiet", "--json"]) == 2
    out = json.loads(capsys.readouterr().out)
    assert any(w in json.dumps(out) for w in ("unknown method", "order must be", "cpca takes")), out
    assert not (tmp_path / "s" / "results.jsonl").exists()


def test_the_compression_study_answers_from_its_rows(tmp_path):
    """studies/compression.py at a tiny size: the answer is read from the rows it measured."""
    import importlib.util
    from pathlib import Path
    spec = importlib.util.spec_from_file_location("compression_study", Path(__file__).parent.parent / "studies" /
                                                  "compression.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    mod.main(["sphere", "-o", str(tmp_path / "st"), "--resolution", "16x16", "--gt-spp", "4", "--seed-replicates", "1",
              "--codecs", "none,poly:3,poly:1,pca-layers:1+u8", "--results", str(tmp_path / "res")])
    doc = json.loads((tmp_path / "res" / "compression.json").read_text())
    (s,) = doc["scenes"]
    assert len(s["rows"]) == 8 and s["paper_bytes"] * 4 == s["uncompressed_bytes"]
    rows = {(t["compress"], t["subset"]): t for t in s["rows"]}
    # the reference itself is 0 away from the uncompressed image, the paper reaches its own error
    assert rows[("none", "all")]["vs_uncompressed_relrmse"] == 0.0
    assert rows[("poly:3", "1,4,7,10,13,16")]["reaches_paired"] and rows[("poly:3", "1,4,7,10,13,16")]["reaches_gt"]
    at = [t for t in s["rows"] if t["bytes"] <= s["paper_bytes"]]
    assert s["best_at_paper_bytes_paired"]["vs_uncompressed_relrmse"] == min(t["vs_uncompressed_relrmse"] for t in at)
    assert s["bytes_to_reach"]["poly"]["reaches_paired"]["bytes"] <= s["paper_bytes"]
    md = (tmp_path / "res" / "compression.md").read_text()
    assert "sphere" in md and "16x16" in md and "Target" in md


def test_study_command_sweeps_codecs(tmp_path, capsys):
    from furprt.cli import main
    from furprt.reports.results import ResultsTable
    capsys.readouterr()
    rc = main(["study", "sphere", "--compress", "poly:3,cpca:4x2+f16", "--subsets", "1,4,7,10,13,16", "--sh-bands", "2",
               "--samples", "8", "--tau", "planar", "--gt-spp", "4", "--resolution", "16x16", "--modes", "direct",
               "--metrics", "rmse", "--seed-replicates", "1", "--no-speed", "--no-budget", "-o", str(tmp_path / "s"),
               "--quiet", "--json"])
    assert rc == 0, capsys.readouterr()
    rows = {r["compress"]: r for r in ResultsTable(tmp_path / "s").rows()}
    assert set(rows) == {"poly:3", "cpca:4x2+f16"} and all(r["status"] == "ok" for r in rows.values())
    assert rows["cpca:4x2+f16"]["bytes"] < rows["poly:3"]["bytes"]
