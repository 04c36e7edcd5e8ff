import pytest

from furprt import _llvm


def test_user_path_wins_and_bad_path_is_explained(monkeypatch, tmp_path):
    f = tmp_path / "libLLVM.so.20"
    f.write_bytes(b"")
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", str(f))
    assert _llvm.configure_libllvm() == str(f)
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", str(tmp_path / "missing.so"))
    with pytest.raises(_llvm.LLVMNotFoundError, match="apt-get install libllvm19"):
        _llvm.configure_libllvm()


def test_debian_14_and_15_are_never_chosen(monkeypatch, tmp_path):
    libs = [tmp_path / n for n in ("libLLVM-14.so.1", "libLLVM-15.so", "libLLVM.so.19.1", "libLLVM-19.so")]
    for p in libs:
        p.write_bytes(b"")
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    monkeypatch.setattr(_llvm.glob, "glob", lambda pat: [str(p) for p in libs] if "x86_64" in pat else [])
    assert _llvm.find_libllvm().endswith("19.1") or _llvm.find_libllvm().endswith("19.so")
    monkeypatch.setattr(_llvm.glob, "glob", lambda pat: [str(p) for p in libs[:2]] if "x86_64" in pat else [])
    assert _llvm.find_libllvm() is None
    with pytest.raises(_llvm.LLVMNotFoundError, match="libllvm19"):
        _llvm.configure_libllvm()
