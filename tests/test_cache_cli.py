"""corridor-nmpc cache info|clear, and the cache directory's safety check."""

from __future__ import annotations

import pytest

from controllers.cache import CACHE_ENV, UnsafeCacheError, check_cache_dir, write_manifest
from corridor_nmpc.cli import main


def test_info_and_clear(tmp_path, monkeypatch, capsys):
    cache = tmp_path / "cache"
    monkeypatch.setenv(CACHE_ENV, str(cache))
    assert main(["cache", "info"]) == 0
    assert "not created yet" in capsys.readouterr().out
    check_cache_dir()
    (cache / "nmpc_improved_sqp_0123.casadi").write_bytes(b"x" * 2000)
    (cache / "nmpc_improved_sqp_0123.d").mkdir()
    (cache / "nmpc_improved_sqp_0123.d" / "lib.so").write_bytes(b"y" * 3000)
    (cache / "nmpc_improved_sqp_0123.casadi.lock").write_bytes(b"")
    (cache / "nmpc_sqp_gen_4567.so").write_bytes(b"z" * 1000)  # a generated solver and its note
    (cache / "nmpc_sqp_gen_4567.so.json").write_text(
        '{"built_for": "soft_fixed", "solver": "sqp", "shooting": "single", "horizon": 20, '
        '"casadi": "3.8.2", "compile_s": 20.9}')
    (cache / "unrelated.txt").write_text("kept")
    # the saved function with its manifest (as a build writes it); the solver without one
    write_manifest(cache / "nmpc_improved_sqp_0123.casadi", [cache / "nmpc_improved_sqp_0123.d" / "lib.so"],
                   pinned=True)
    assert main(["cache", "info"]) == 0
    out = capsys.readouterr().out
    assert "nmpc_improved_sqp_0123.casadi  5.0 kB  ok" in out and "2 artifact(s)" in out
    note = "(soft_fixed sqp, single shooting, N = 20, compiled in 20.9 s)"
    assert "nmpc_sqp_gen_4567.so  1.0 kB  DAMAGED: no manifest" in out and note in out
    assert "1 damaged" in out
    assert "yours only" in out
    size = sum(f.stat().st_size for f in cache.rglob("*") if f.is_file() and f.name != "unrelated.txt")
    assert main(["cache", "clear"]) == 0
    assert f"removed {size / 1e3:.1f} kB" in capsys.readouterr().out
    assert sorted(p.name for p in cache.iterdir()) == ["unrelated.txt"]


def test_a_directory_writable_by_others_is_refused(tmp_path, monkeypatch, capsys):
    cache = tmp_path / "shared"
    cache.mkdir()
    cache.chmod(0o775)
    monkeypatch.setenv(CACHE_ENV, str(cache))
    with pytest.raises(UnsafeCacheError, match="writable by other users"):
        check_cache_dir()
    assert main(["cache", "info"]) == 0
    assert "REFUSED" in capsys.readouterr().out
    cache.chmod(0o755)
    assert check_cache_dir() == cache


def test_bad_action_is_a_usage_error(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["cache", "bogus"])
    assert exc.value.code == 2
