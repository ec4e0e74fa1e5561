"""A damaged cache heals itself: every kind of cached artifact (a generated solver, the DAQP
library it links, a saved function and the libraries it links), truncated, corrupted, emptied or
replaced by a file for another machine, is never loaded (a damaged shared library can kill the
process that maps it): a fresh process warns in one line, builds it again and solves as before;
``corridor-nmpc cache info`` names what is damaged."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from controllers.cache import (
    cache_entries,
    cache_libraries,
    load_or_build,
    manifest_path,
    verify_artifact,
    write_manifest,
)

ROOT = Path(__file__).resolve().parents[1]
needs_cc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")

#: One solve of each compiled form in a fresh process (horizon 4: builds in about a second):
#: prints a JSON line with what was built and the solution's first torques.
SOLVE = """
import json, sys
import gymnasium as gym, numpy as np
import corridor_env
from controllers.nlp import NLPProblem
from controllers.nmpc_settings import settings_from_env
env = gym.make("CorridorTracking-v0", scenario="recovery_line")
env.reset(seed=0)
base = env.unwrapped
out = {}
for generate in ("solver", "functions"):
    prob = NLPProblem(settings_from_env(env, "improved", prediction_horizon=4, compiled=True,
                                        generate=generate))
    assert prob.compiled, "not compiled"
    states, torques = base.reference_window()
    P = np.concatenate([base.state, np.concatenate([states[:5], torques[:5]], axis=1).ravel()])
    w = prob.step(prob.initial_guess(P), P, np.zeros(prob.n_w), np.zeros(prob.n_g)).full().ravel()
    out[generate] = {"built": prob.built, "file": str(prob.cache_file), "tau": w[:2].tolist()}
print(json.dumps(out))
"""


def solve_in_fresh_process(cache: Path) -> tuple[dict, str]:
    env = {**os.environ, "CORRIDOR_NMPC_CACHE": str(cache), "PYTHONPATH": str(ROOT),
           "CORRIDOR_NMPC_COMPILE": "1"}
    proc = subprocess.run([sys.executable, "-c", SOLVE], env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, f"exit {proc.returncode}: {proc.stderr[-2000:]}"
    return json.loads(proc.stdout.strip().splitlines()[-1]), proc.stderr


def _elf_for_another_machine(path: Path) -> None:
    """Rewrite the ELF header's e_machine (bytes 18-19) as AArch64's, or x86-64's on AArch64."""
    data = bytearray(path.read_bytes())
    assert data[:4] == b"\x7fELF"
    data[18:20] = (183).to_bytes(2, "little") if data[18:20] != (183).to_bytes(2, "little") else \
        (62).to_bytes(2, "little")
    path.write_bytes(bytes(data))


def _damage(path: Path, how: str) -> None:
    size = path.stat().st_size
    if how == "truncated":  # a full disk, a killed copy
        with open(path, "r+b") as f:
            f.truncate(size // 2)
    elif how == "corrupted":  # 1000 random bytes in the middle
        with open(path, "r+b") as f:
            f.seek(size // 3)
            f.write(os.urandom(1000))
    elif how == "empty":
        path.write_bytes(b"")
    elif how == "foreign":  # a library for another machine, with a manifest that matches it
        _elf_for_another_machine(path)
    else:
        raise AssertionError(how)


@pytest.fixture(scope="module")
def built_cache(tmp_path_factory):
    """A cache with both compiled forms of ``improved`` (N = 4) and the DAQP library, and the
    torques they give."""
    cache = tmp_path_factory.mktemp("cache")
    out, _ = solve_in_fresh_process(cache)
    assert out["solver"]["built"] and out["functions"]["built"]
    return cache, out


def _files_of_each_kind(cache: Path) -> dict[str, tuple[Path, Path]]:
    """kind -> (the file to damage, the artifact whose manifest covers it)."""
    solver = next(p for p, _ in cache_entries(cache) if p.suffix == ".so")
    saved = next(p for p, _ in cache_entries(cache) if p.suffix == ".casadi")
    linked = sorted(saved.with_suffix(".d").glob("*.so"))[0]
    daqp = cache_libraries(cache)[0][0]
    return {"solver": (solver, solver), "daqp": (daqp, daqp), "saved_function": (saved, saved),
            "saved_function_library": (linked, saved)}


def _rebuild_saved_function(cache: Path) -> None:
    """Build the saved-function form of the fixture's NLP in ``cache`` (in this process)."""
    import gymnasium as gym

    import corridor_env  # noqa: F401
    from controllers.nlp import NLPProblem
    from controllers.nmpc_settings import settings_from_env

    for p, _ in cache_entries(cache):
        if p.suffix == ".casadi":
            for q in (p, manifest_path(p)):
                q.unlink()
            shutil.rmtree(p.with_suffix(".d"))
    env = gym.make("CorridorTracking-v0", scenario="recovery_line")
    old = os.environ.get("CORRIDOR_NMPC_CACHE")
    os.environ["CORRIDOR_NMPC_CACHE"] = str(cache)
    try:
        prob = NLPProblem(settings_from_env(env, "improved", prediction_horizon=4, compiled=True,
                                            generate="functions"))
    finally:
        if old is None:
            del os.environ["CORRIDOR_NMPC_CACHE"]
        else:
            os.environ["CORRIDOR_NMPC_CACHE"] = old
    assert prob.built and prob.cache_file.parent == cache


KINDS = ("solver", "daqp", "saved_function", "saved_function_library")
DAMAGES = ("truncated", "corrupted", "empty", "foreign")


@needs_cc
def test_every_damaged_artifact_is_built_again_in_a_fresh_process(built_cache, tmp_path):
    cache, reference = built_cache
    cases = []
    for kind in KINDS:
        for how in DAMAGES:
            if how == "foreign" and kind == "saved_function":
                continue  # not an ELF file: "corrupted" covers it
            case = tmp_path / f"{kind}-{how}"
            shutil.copytree(cache, case)
            _rebuild_saved_function(case)  # it links its libraries by absolute path: built here
            target, artifact = _files_of_each_kind(case)[kind]
            _damage(target, how)
            if how == "foreign":
                saved = artifact.suffix == ".casadi"
                companions = sorted(artifact.with_suffix(".d").glob("*.so")) if saved else []
                write_manifest(artifact, companions, pinned=saved)  # it matches: the loader must refuse it
                assert verify_artifact(artifact) is None
            else:
                assert verify_artifact(artifact) is not None
            cases.append((kind, how, case, artifact))

    with ThreadPoolExecutor(2) as pool:  # fresh processes, two at a time
        results = list(pool.map(lambda c: solve_in_fresh_process(c[2]), cases))
    for (kind, how, _case, artifact), (out, err) in zip(cases, results, strict=True):
        label = f"{kind} {how}"
        warnings = [line for line in err.splitlines() if "is damaged" in line]
        assert len(warnings) == 1 and artifact.name in warnings[0], (label, err)
        assert verify_artifact(artifact) is None, label  # built again, with its manifest
        for generate in ("solver", "functions"):
            # the same numbers as the build it replaces
            assert out[generate]["tau"] == reference[generate]["tau"], (label, generate)
        rebuilt = {"solver": "solver", "saved_function": "functions",
                   "saved_function_library": "functions"}.get(kind)
        for generate in ("solver", "functions"):
            assert out[generate]["built"] == (generate == rebuilt), (label, generate)


@needs_cc
def test_cache_info_names_the_damaged_artifacts(built_cache, tmp_path, monkeypatch, capsys):
    from corridor_nmpc.cache_cli import main

    cache, _ = built_cache
    case = tmp_path / "info"
    shutil.copytree(cache, case)
    monkeypatch.setenv("CORRIDOR_NMPC_CACHE", str(case))
    assert main(["info"]) == 0
    # a copied saved function links the libraries of the cache it was built in: not valid here
    assert "moved from" in capsys.readouterr().out
    _rebuild_saved_function(case)
    assert main(["info"]) == 0
    text = capsys.readouterr().out
    assert "DAMAGED" not in text and text.count("  ok") == 3
    files = _files_of_each_kind(case)
    _damage(files["daqp"][0], "truncated")
    _damage(files["saved_function_library"][0], "corrupted")
    assert main(["info"]) == 0
    lines = capsys.readouterr().out.splitlines()
    damaged = [line for line in lines if "DAMAGED" in line]
    assert len(damaged) == 2
    assert any(files["daqp"][1].name in line and "truncated" in line for line in damaged)
    assert any(files["saved_function"][1].name in line and files["saved_function_library"][0].name in line
               for line in damaged)
    assert any("2 damaged" in line for line in lines)


def test_load_or_build_checks_the_manifest_before_loading(tmp_path, caplog):
    """Unit: a file without manifest, or that no longer matches it, is never handed to the loader."""
    art = tmp_path / "a.bin"
    loaded: list[bytes] = []

    def build(target: Path) -> list[Path]:
        tmp = target.with_suffix(".tmp")
        tmp.write_bytes(b"good")
        os.replace(tmp, target)
        return []

    def load(target: Path) -> bytes:
        data = target.read_bytes()
        assert data == b"good", "a damaged file reached the loader"
        loaded.append(data)
        return data

    assert load_or_build(art, build, load) == (b"good", True)
    assert load_or_build(art, build, load) == (b"good", False)
    assert json.loads(manifest_path(art).read_text())["files"]["a.bin"][0] == 4
    for bad in (b"bad!", b"go", b""):  # same size, shorter, empty
        art.write_bytes(bad)
        with caplog.at_level("WARNING", logger="controllers.cache"):
            assert load_or_build(art, build, load) == (b"good", True)
        assert "a.bin is damaged" in caplog.text
        caplog.clear()
    manifest_path(art).unlink()  # no manifest: not loaded either
    assert load_or_build(art, build, load) == (b"good", True)

    def failing(target: Path) -> bytes:  # matches its manifest but cannot be loaded
        raise OSError("wrong ELF class")

    calls = []

    def build_once(target: Path) -> list[Path]:
        calls.append(1)
        return build(target)

    with pytest.raises(OSError):
        load_or_build(art, build_once, failing)  # built again once, then the error stands
    assert calls == [1]
