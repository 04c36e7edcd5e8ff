"""The data registry (furprt.data): lookup order, downloads through a local HTTP server, verification."""
import hashlib
import http.server
import os
import shutil
import stat
import threading
from pathlib import Path

import pytest

import furprt.data as D
from furprt.errors import DataUnavailableError, InputError

#: FURPRT_DATA as the session found it (conftest: the shared data folder, when beside the repository).
_DATA_AT_START = os.environ.get("FURPRT_DATA")


class _Server:
    """A static file server on 127.0.0.1 (a free port) that counts the requests per file."""

    def __init__(self, folder: Path):
        self.folder, self.hits = folder, {}
        outer = self

        class Handler(http.server.SimpleHTTPRequestHandler):
            def __init__(self, *a, **kw):
                super().__init__(*a, directory=str(folder), **kw)

            def do_GET(self):
                name = self.path.lstrip("/")
                outer.hits[name] = outer.hits.get(name, 0) + 1
                super().do_GET()

            def log_message(self, *a):
                pass

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}/"
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    def close(self):
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def served(tmp_path, monkeypatch):
    """A local server for tmp/served, an empty cache, an empty FURPRT_DATA, downloads allowed."""
    folder = tmp_path / "served"
    folder.mkdir()
    srv = _Server(folder)
    empty = tmp_path / "empty-data"
    empty.mkdir()
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("FURPRT_DATA", str(empty))
    monkeypatch.setenv("FURPRT_DATA_URL", srv.url)
    monkeypatch.setenv("NO_PROXY", "127.0.0.1,localhost")
    monkeypatch.setenv("no_proxy", "127.0.0.1,localhost")
    monkeypatch.delenv("FURPRT_OFFLINE", raising=False)
    yield srv
    srv.close()


def _synthetic(monkeypatch, folder: Path, key="test-blob", size=50_000):
    """A registry entry of a generated file (so the download tests need no shared data)."""
    data = bytes((i * 7919 + 13) % 251 for i in range(size))
    d = D.DataFile(key, f"{key}.bin", "blobs", f"https://example.invalid/{key}.bin",
                   hashlib.sha256(data).hexdigest(), "CC0", "generated test file")
    monkeypatch.setitem(D.REGISTRY, key, d)
    (folder / d.filename).write_bytes(data)
    return d, data


def test_fetch_through_local_server_verifies_and_caches(served, monkeypatch, tmp_path):
    d, data = _synthetic(monkeypatch, served.folder)
    assert D.locate(d.key) == (None, "missing")
    old = os.umask(0o022)
    try:
        p = D.fetch(d.key)
    finally:
        os.umask(old)
    assert p == tmp_path / "cache" / "data" / d.filename and p.read_bytes() == data
    assert stat.S_IMODE(p.stat().st_mode) == 0o644                     # the umask, not pooch's 0600
    assert served.hits == {d.filename: 1}
    assert D.fetch(d.key) == p and served.hits[d.filename] == 1        # cached: no second download
    row = [r for r in D.status() if r["key"] == d.key][0]
    assert row["where"] == "cache" and row["path"] == str(p) and row["download_url"] == served.url + d.filename
    # a damaged cached copy is deleted and fetched again, never used
    p.write_bytes(data[:-1] + b"x")
    assert D.locate(d.key) == (None, "missing") and not p.exists()
    assert D.fetch(d.key).read_bytes() == data and served.hits[d.filename] == 2


def test_served_file_with_one_byte_changed_is_refused_and_removed(served, monkeypatch, tmp_path):
    d, data = _synthetic(monkeypatch, served.folder)
    bad = bytearray(data)
    bad[len(bad) // 2] ^= 0x01
    (served.folder / d.filename).write_bytes(bytes(bad))
    with pytest.raises(InputError, match=rf"downloaded from {served.url}{d.filename} for data key 'test-blob' does "
                                         rf"not match the registry's SHA-256 {d.sha256}; it was deleted"):
        D.fetch(d.key)
    cache = tmp_path / "cache" / "data"
    assert not cache.exists() or list(cache.iterdir()) == []         # nothing kept, no temporary file
    assert D.locate(d.key) == (None, "missing")
    # the CLI: exit 2, one clear line, no traceback
    from furprt.cli import main
    assert main(["data", "fetch", d.key, "--quiet"]) == 2


def test_missing_file_offline_and_unreachable_names_key_url_and_furprt_data(served, monkeypatch, capsys):
    d, _ = _synthetic(monkeypatch, served.folder)
    monkeypatch.setenv("FURPRT_OFFLINE", "1")
    with pytest.raises(DataUnavailableError) as e:
        D.fetch(d.key)
    msg = str(e.value)
    assert "'test-blob'" in msg and served.url + d.filename in msg and os.environ["FURPRT_DATA"] in msg
    assert "FURPRT_OFFLINE" in msg and "furprt data fetch test-blob" in e.value.hint and served.hits == {}
    monkeypatch.delenv("FURPRT_OFFLINE")
    (served.folder / d.filename).unlink()                              # 404 from the server
    with pytest.raises(DataUnavailableError, match=r"the download from .*test-blob.bin failed \(HTTPError"):
        D.fetch(d.key)
    from furprt.cli import main
    assert main(["data", "fetch", d.key, "--json", "--quiet"]) == 3
    import json
    err = json.loads(capsys.readouterr().out)
    assert set(err) == {"error", "kind", "hint"} and err["kind"] == "data" and "test-blob" in err["error"]


def test_every_registry_file_fetched_from_local_server_into_empty_cache(served, tmp_path):
    """The real registry: its files (copied from the shared data folder) served on 127.0.0.1."""
    src = Path(_DATA_AT_START) if _DATA_AT_START else None
    if src is None or not src.is_dir():
        pytest.skip("no data folder to serve the registry's files from (FURPRT_DATA unset)")
    for d in D.REGISTRY.values():
        f = src / d.subdir / d.filename
        if not f.is_file():
            pytest.skip(f"{d.subdir}/{d.filename} is not in FURPRT_DATA={_DATA_AT_START} (a plain clone)")
        shutil.copyfile(f, served.folder / d.filename)
    from furprt.cli import main
    assert main(["data", "fetch", "--quiet"]) == 0
    rows = D.status()
    assert {r["where"] for r in rows} == {"cache"} and len(rows) == len(D.REGISTRY)
    for r in rows:
        assert Path(r["path"]).parent == tmp_path / "cache" / "data"
    assert served.hits == {d.filename: 1 for d in D.REGISTRY.values()}


def test_lookup_order_and_bad_furprt_data(tmp_path, monkeypatch):
    d, data = _synthetic(monkeypatch, tmp_path)
    monkeypatch.setenv("FURPRT_CACHE", str(tmp_path / "cache"))
    monkeypatch.setenv("FURPRT_OFFLINE", "1")
    root = tmp_path / "data"
    (root / "blobs").mkdir(parents=True)
    monkeypatch.setenv("FURPRT_DATA", str(root))
    cached = tmp_path / "cache" / "data" / d.filename
    cached.parent.mkdir(parents=True)
    cached.write_bytes(data)
    assert D.locate(d.key) == (cached, "cache")
    (root / d.filename).write_bytes(data)                               # flat layout
    assert D.locate(d.key) == (root / d.filename, "FURPRT_DATA")
    (root / "blobs" / d.filename).write_bytes(data)                     # <subdir>/<file> first
    assert D.fetch(d.key) == root / "blobs" / d.filename
    (root / "blobs" / d.filename).write_bytes(data + b"!")              # the user's file is named, never deleted
    with pytest.raises(InputError, match=rf"{root / 'blobs' / d.filename}: SHA-256 .* does not match"):
        D.locate(d.key)
    assert (root / "blobs" / d.filename).exists()
    assert [r for r in D.status() if r["key"] == d.key][0]["where"] == "invalid"
    f = tmp_path / "afile"
    f.write_text("x")
    monkeypatch.setenv("FURPRT_DATA", str(f))
    with pytest.raises(InputError, match=r"FURPRT_DATA='.*afile' is not a folder"):
        D.locate(d.key)
    st = [r for r in D.status() if r["key"] == d.key][0]         # a listing reports it instead
    assert st["where"] == "invalid" and "is not a folder" in st["error"]
    assert "is not a folder" in D.data_dir_problem()
    with pytest.raises(InputError, match="data key 'nope' is not in the registry; known keys: .*stanford-bunny"):
        D.fetch("nope")


def test_scene_file_path_still_works_for_own_data(tmp_path, monkeypatch):
    from furprt.model.spec import load_scene
    monkeypatch.setenv("FURPRT_DATA", str(tmp_path))                   # no registry files at all
    (tmp_path / "own").mkdir()
    (tmp_path / "own" / "tri.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    toml = tmp_path / "own" / "scene.toml"
    toml.write_text('[mesh]\nkind = "file"\npath = "tri.obj"\n[lighting]\nkind = "constant"\n')
    s = load_scene(str(toml))
    assert s.data_keys() == {} and s.file("mesh.path") == str(tmp_path / "own" / "tri.obj")
    s2 = load_scene("sphere", {"mesh.kind": "file", "mesh.path": str(tmp_path / "own" / "tri.obj")})
    assert s2.file("mesh.path") == str(tmp_path / "own" / "tri.obj") and s2.hash() != load_scene("sphere").hash()
