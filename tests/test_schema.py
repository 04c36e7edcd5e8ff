"""Every scene key does what it says, or is refused.

The test enumerates ``SCHEMA``: for every key and every scene command, either the command
reads the key (``furprt.cli.scene_keys.readers``) and changing the key changes the command's
output (image, transfer, rows), or ``--set`` of the key is refused with exit 2, naming the key
and the commands that read it. A key added to the schema without a row in ``VARIANTS`` (the
value it is changed to, and the context in which it matters) fails ``test_every_key_is_covered``.
"""
import hashlib
import json

import numpy as np
import pytest

from furprt.cli.scene_keys import SCENE_COMMANDS, reads
from furprt.model.spec import SCHEMA

# Small, fast defaults (applied where the command reads them).
BASE = {"camera.resolution": [8, 8], "camera.origin": [0.0, 0.6, 3.0], "fur.layers": 4, "mesh.resolution": 6,
        "lighting.kind": "constant", "groundtruth.spp": 2, "groundtruth.passes": 1, "prt.subset": [1, 4],
        "prt.poly_order": 1, "prt.sh_bands": 2, "prt.samples": 4, "prt.pixel_samples": 1, "prt.tau": "planar"}
FILE_MESH = {"mesh.kind": "file", "mesh.path": "@obj1"}
ENVMAP = {"lighting.kind": "envmap", "lighting.path": "@exr1"}
SUNSKY = {"lighting.kind": "sunsky"}
#: key -> (context in which it matters, the value it is changed to)
VARIANTS = {
    "scene.name": ({}, "renamed"),
    "scene.description": ({}, "another description"),
    "mesh.kind": ({}, "plane"),
    "mesh.size": ({}, 0.8),
    "mesh.resolution": ({}, 7),
    "mesh.path": (FILE_MESH, "@obj2"),
    "mesh.target_vertices": (FILE_MESH, 30),
    "mesh.target_faces": (FILE_MESH, 40),
    "mesh.normalize": (FILE_MESH, False),
    "fur.layers": ({}, 5),
    "fur.length": ({}, 0.2),
    "fur.pattern": ({}, "uniform"),
    "fur.density": ({}, 600.0),
    "fur.radius": ({}, 0.009),
    "fur.taper": ({}, 0.3),
    "fur.length_jitter": ({}, 0.1),
    "fur.coverage": ({"fur.pattern": "uniform"}, 0.8),
    "fur.seed": ({}, 7),
    "fur.alpha": ({}, 5.0),
    "fur.opacity": ({}, "mask"),
    # a vertex's rays reach fins only with fur long against the edges, and traced tau (planar sees no fins)
    "fur.fins": ({"prt.tau": "traced", "mesh.resolution": 16, "fur.length": 0.3, "prt.samples": 16}, True),
    "fur.fin_thickness": ({"fur.fins": True, "prt.tau": "traced", "mesh.resolution": 16, "fur.length": 0.3,
                           "prt.samples": 16}, 0.05),
    "materials.skin_albedo": ({}, [0.1, 0.2, 0.3]),
    "materials.fur_albedo": ({}, [0.2, 0.2, 0.2]),
    "materials.fur_albedo_tip": ({}, [0.9, 0.1, 0.1]),
    "lighting.kind": ({}, "sunsky"),
    "lighting.path": (ENVMAP, "@exr2"),
    "lighting.radiance": ({}, [0.5, 1.0, 2.0]),
    "lighting.rotation": (ENVMAP, 90.0),
    "lighting.tilt": (ENVMAP, 30.0),
    "lighting.scale": ({}, 2.0),
    "lighting.clamp": ({"lighting.kind": "envmap", "lighting.path": "@exrneg", "lighting.clamp": True}, False),
    "lighting.sun_direction": (SUNSKY, [0.8, 0.3, 0.2]),
    "lighting.turbidity": (SUNSKY, 6.0),
    "camera.origin": ({}, [0.3, 0.8, 2.8]),
    "camera.target": ({}, [0.2, 0.0, 0.0]),
    "camera.up": ({}, [0.3, 1.0, 0.0]),
    "camera.fov": ({}, 50.0),
    "camera.resolution": ({}, [9, 8]),
    "groundtruth.spp": ({}, 3),
    "groundtruth.mode": ({}, "full"),
    "groundtruth.seed": ({}, 9),
    "groundtruth.max_depth": ({"groundtruth.mode": "full", "groundtruth.spp": 16}, 3),
    "groundtruth.passes": ({}, 2),
    "groundtruth.integrator": ({}, "volpath"),
    "groundtruth.estimator": ({}, "select-mix"),
    "prt.sh_bands": (SUNSKY, 3),                             # constant light has band 0 only
    "prt.samples": ({}, 8),
    "prt.subset": ({}, [1, 3, 4]),
    "prt.poly_order": ({}, 0),
    "prt.tau": ({}, "traced"),
    "prt.transfer_at": ({}, "points"),
    "prt.pixel_samples": ({}, 4),
    "prt.seed": ({}, 5),
    "prt.bounces": ({}, 1),
    "prt.window": (SUNSKY, "hanning"),
}
ALL_KEYS = [f"{s}.{k}" for s, fs in SCHEMA.items() for k in fs]
_AXIS_FLAG = {"prt.subset": ("--subsets", "1,4"), "prt.poly_order": ("--poly-orders", "1"),
              "prt.sh_bands": ("--sh-bands", "2"), "prt.samples": ("--samples", "4")}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    """The data files the contexts name: two small OBJ meshes and three lat-long EXR maps."""
    from furprt.io import write_exr
    from furprt.model.mesh import sphere
    d = tmp_path_factory.mktemp("schema-data")
    out = {}
    for name, (res, scale) in {"obj1": (8, 2.0), "obj2": (7, 1.5)}.items():
        m = sphere(1.0, res)
        V = m.V * scale + [0.3, 0.0, 0.0]
        p = d / f"{name}.obj"
        p.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in V) + "".join(f"f {a + 1} {b + 1} {c + 1}\n"
                                                                             for a, b, c in m.F))
        out[name] = str(p)
    yy, xx = np.mgrid[0:16, 0:32]
    for name, img in {"exr1": np.stack([1 + xx / 32, 1 + yy / 16, np.ones_like(xx, float)], -1),
                      "exr2": np.stack([np.ones_like(xx, float), 2 - yy / 16, 1 + xx / 32], -1)}.items():
        out[name] = str(write_exr(d / f"{name}.exr", img.astype(np.float32)))
    neg = np.ones((16, 32, 3), np.float32)
    neg[3, 4, 1] = -1.0
    out["exrneg"] = str(write_exr(d / "neg.exr", neg))
    return out


def _value(v, files):
    if isinstance(v, str) and v.startswith("@"):
        return files[v[1:]]
    return v


def _toml(v):
    return json.dumps(v) if not isinstance(v, str) else json.dumps(v)


_DONE = {}


def _run(cmd, overrides, tmp, files, capsys, variant_key=None):
    """Run ``furprt CMD sphere --set ...`` in-process; returns (exit code, fingerprint of its output)
    (memoised: the baseline of a context is shared by the keys that use it)."""
    k = json.dumps([cmd, overrides, variant_key if cmd == "tune" and variant_key in _AXIS_FLAG else None],
                   sort_keys=True, default=str)
    if k not in _DONE:
        _DONE[k] = _run_now(cmd, overrides, tmp, files, capsys, variant_key)
    return _DONE[k]


def _run_now(cmd, overrides, tmp, files, capsys, variant_key=None):
    from furprt.cli import main
    mode = overrides.get("prt.transfer_at", "vertices")
    full = overrides
    overrides = {k: v for k, v in overrides.items() if reads(cmd, k, transfer_at=mode)}
    ov = {k: _value(v, files) for k, v in overrides.items()}
    sets = [a for k, v in ov.items() for a in ("--set", f"{k}={_toml(v)}")]
    out = tmp / f"{cmd}-{hashlib.sha1(json.dumps(ov, sort_keys=True, default=str).encode()).hexdigest()[:10]}"
    if cmd == "tune" and variant_key in _AXIS_FLAG:       # another search space: another study folder
        out = out.with_name(out.name + "-" + variant_key)
    out.mkdir(parents=True, exist_ok=True)
    extra = []
    if cmd == "gt":
        extra = ["--out", str(out)]
    elif cmd == "precompute":
        extra = ["-o", str(out / "t.npz")]
    elif cmd == "render":
        extra = ["-o", str(out / "r.exr")]
        if mode == "vertices":
            pre = {k: v for k, v in full.items() if reads("precompute", k)}
            rc, fp = _run("precompute", pre, tmp, files, capsys)
            assert rc == 0, fp
            extra += ["--transfer", str(tmp / _pre_name(pre, files) / "t.npz")]
    elif cmd == "study":
        extra = ["-o", str(out / "st"), "--no-speed", "--no-budget", "--metrics", "rmse", "--groups", "2"]
    elif cmd == "tune":
        extra = ["-o", str(out / "tu"), "--max", "rmse=1.0", "--metrics", "rmse", "--groups", "2"]
        for k, (flag, val) in _AXIS_FLAG.items():
            if k != variant_key:
                extra += [flag, val]
    capsys.readouterr()
    rc = main([cmd, "sphere", *sets, *extra, "--json", "--quiet"])
    cap = capsys.readouterr()
    if rc != 0:
        return rc, ("error", cap.err)
    return rc, _fingerprint(cmd, json.loads(cap.out), out)


def _pre_name(pre, files):
    ov = {k: _value(v, files) for k, v in pre.items()}
    return f"precompute-{hashlib.sha1(json.dumps(ov, sort_keys=True, default=str).encode()).hexdigest()[:10]}"


def _digest(*arrays):
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _fingerprint(cmd, j, out):
    """What a command produced: its images / transfer / rows, and the metadata naming the scene."""
    from furprt.io import read_exr
    from furprt.method.precompute import load_transfer
    if cmd == "gt":
        m, h = read_exr(j["mean"])
        return _digest(m), h.get("furprt.scene"), j["spp"], out.name and j["mean"].rsplit("/", 1)[-1]
    if cmd == "precompute":
        td = load_transfer(j["transfer"])
        arr = td.fit.coeffs if td.fit is not None else td.transfer
        return _digest(arr), td.meta["scene"], td.meta["subset"], td.meta["poly_order"]
    if cmd == "render":
        m, h = read_exr(j["image"], allow_negative=True)      # SH ringing may make a relit pixel negative
        return _digest(m), h.get("furprt.scene")
    rows = json.loads(((out / ("st" if cmd == "study" else "tu")) / "results.json").read_text())
    keep = ("scene_name", "key", "direct_rmse", "full_rmse", "bytes", "subset", "poly_order", "sh_bands", "samples",
            "tau", "transfer_at", "pixel_samples", "window", "seed", "gt_spp", "gt_seed", "gt_hash")
    return json.dumps(sorted([{k: r.get(k) for k in keep} for r in rows], key=lambda r: r["key"]), sort_keys=True)


def test_every_key_is_covered():
    """A key added to the schema must say how it is tested (and which commands read it)."""
    assert set(VARIANTS) == set(ALL_KEYS), (set(ALL_KEYS) ^ set(VARIANTS))


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    """One folder for every command's outputs (memoised runs refer to each other's files)."""
    return tmp_path_factory.mktemp("schema-runs")


@pytest.mark.parametrize("key", ALL_KEYS)
def test_key_is_read_or_refused(key, files, work, capsys):
    ctx, value = VARIANTS[key]
    tmp = work
    for cmd in SCENE_COMMANDS:
        mode = "points" if key in ("prt.sh_bands", "prt.samples", "prt.tau", "prt.seed") else "vertices"
        base = {**BASE, **ctx}
        if cmd == "render" and mode == "points":
            base["prt.transfer_at"] = "points"
        if not reads(cmd, key, transfer_at=mode):
            base = {k: v for k, v in base.items() if reads(cmd, k, transfer_at=mode)}
            from furprt.cli import main
            sets = [a for k, v in {**base, key: _value(value, files)}.items() for a in ("--set", f"{k}={_toml(v)}")]
            capsys.readouterr()
            rc = main([cmd, "sphere", *sets, "--quiet"] + (["--transfer", "x.npz"] if cmd == "render" and
                                                            mode == "vertices" else []))
            err = capsys.readouterr().err
            assert rc == 2 and f"'{key}'" in err and f"`furprt {cmd}` does not read it" in err, (cmd, rc, err)
            continue
        rc0, before = _run(cmd, base, tmp, files, capsys, key)
        assert rc0 == 0, (cmd, before)
        rc1, after = _run(cmd, {**base, key: value}, tmp, files, capsys, key)
        assert before != after, f"`furprt {cmd}` claims to read {key} but its output did not change"
