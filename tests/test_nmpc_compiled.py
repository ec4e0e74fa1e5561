"""Compiled NLP functions: compiled once, cached on disk, the same numbers as the uncompiled ones;
without a C compiler the uncompiled functions are used."""

from __future__ import annotations

import logging
import shutil

import gymnasium as gym
import numpy as np
import pytest

import corridor_env  # noqa: F401
from controllers.cache import cache_entries
from controllers.nlp import CACHE_ENV, NLPProblem
from controllers.nmpc_settings import settings_from_env
from controllers.solvers import SolverOptions

HORIZON = 4  # a small NLP: compiles in seconds


def setup():
    env = gym.make("CorridorTracking-v0", scenario="recovery_line")
    obs, _ = env.reset()
    base = env.unwrapped
    return env, base


def params_vector(prob: NLPProblem, base) -> np.ndarray:
    states, torques = base.reference_window()
    P = np.empty(prob.n_p)
    P[:5] = base.state
    rows = P[5:].reshape(prob.N + 1, 7)
    rows[:, :5] = states[:prob.N + 1]
    rows[:, 5:] = torques[:prob.N + 1]
    return P


def solve(prob: NLPProblem, P: np.ndarray) -> np.ndarray:
    return prob.step(prob.initial_guess(P), P, np.zeros(prob.n_w), np.zeros(prob.n_g)).full().ravel()


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")
@pytest.mark.parametrize("generate", ["solver", "functions"])
def test_compiled_once_then_loaded_from_the_cache_for_every_parameter_set(tmp_path, monkeypatch, caplog,
                                                                        generate):
    """Both compiled forms: the generated whole solver (default) and the compiled NLP functions."""
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    env, base = setup()
    settings = settings_from_env(env, "improved", prediction_horizon=HORIZON, compiled=True,
                                 generate=generate)
    with caplog.at_level(logging.WARNING, logger="controllers.nlp"):
        first = NLPProblem(settings)
    assert "compiling the improved sqp solver" in caplog.text  # said on the console (a warning)
    assert first.compiled and first.built  # compiled now
    assert first.cache_file is not None and first.cache_file.parent == tmp_path
    assert first.cache_file.is_file()
    second = NLPProblem(settings)
    assert second.compiled and not second.built  # loaded, not compiled again
    assert second.cache_file == first.cache_file
    plain = NLPProblem(settings_from_env(env, "improved", prediction_horizon=HORIZON, compiled=False))
    assert not plain.compiled and plain.cache_file is None
    P = params_vector(plain, base)
    ref = solve(plain, P)
    for prob in (first, second):
        np.testing.assert_allclose(solve(prob, P), ref, rtol=1e-9, atol=1e-9)
        assert prob.step.stats()["return_status"] == plain.step.stats()["return_status"]
    # other weights, penalty constants and torque limits are runtime parameters: the same file
    hw_env = gym.make("CorridorTracking-v0", scenario="hardware_line")
    hw_env.reset()
    compiled = {"prediction_horizon": HORIZON, "compiled": True, "generate": generate}
    for other_settings in (settings_from_env(env, "improved", rho_base=1e4, Q=(1, 2, 3, 4, 5), **compiled),
                           settings_from_env(hw_env, "improved", **compiled)):
        other = NLPProblem(other_settings)
        assert other.cache_file == first.cache_file and not other.built
        other_plain = NLPProblem(other_settings.replace(solver=SolverOptions(compiled=False)))
        np.testing.assert_allclose(solve(other, P), solve(other_plain, P), rtol=1e-9, atol=1e-9)
    # the soft variants differ only in their penalty constants: the same artifact too
    soft = NLPProblem(settings_from_env(env, "soft_fixed", **compiled))
    assert soft.cache_file == first.cache_file and not soft.built
    assert len(cache_entries(tmp_path)) == 1
    # no temporaries: no build directories, no partial files, no object files
    leftovers = [p.name for p in tmp_path.rglob("*") if p.name.startswith("build")
                 or p.suffix in (".tmp", ".o")]
    assert leftovers == []


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")
def test_per_call_torque_bounds_use_the_same_artifact(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    env, base = setup()
    prob = NLPProblem(settings_from_env(env, "improved", prediction_horizon=HORIZON, compiled=True))
    P = params_vector(prob, base)
    nominal, before = prob.torque_bounds(), solve(prob, P)
    prob.set_torque_bounds([-3.0, -4.0], [2.0, 5.0])
    tau = solve(prob, P)[:2 * HORIZON].reshape(HORIZON, 2)
    assert np.all(tau[:, 0] >= -3.0 - 1e-9) and np.all(tau[:, 0] <= 2.0 + 1e-9)
    assert np.all(tau[:, 1] >= -4.0 - 1e-9) and np.all(tau[:, 1] <= 5.0 + 1e-9)
    assert np.isclose(np.abs(tau).max(), 5.0) or np.any(np.isclose(tau, 2.0)) or np.any(np.isclose(tau, -3.0))
    plain = NLPProblem(settings_from_env(env, "improved", prediction_horizon=HORIZON, compiled=False))
    plain.set_torque_bounds([-3.0, -4.0], [2.0, 5.0])
    np.testing.assert_allclose(solve(prob, P), solve(plain, P), rtol=1e-9, atol=1e-9)
    with pytest.raises(ValueError, match="torque bounds"):
        prob.set_torque_bounds([1.0, 1.0], [0.0, 2.0])
    # the bounds are written into the solver's parameters when set, not per call: back to the
    # nominal ones, the same solution as before
    prob.set_torque_bounds(*nominal)
    np.testing.assert_array_equal(solve(prob, P), before)
    # theta is replaced, never written in place (a write would not reach the compiled buffer)
    for theta in (prob.theta, prob.step.theta):
        with pytest.raises(ValueError, match="read-only"):
            theta[0] = 1.0


BUILD = """
import sys, logging
import gymnasium as gym, numpy as np
import corridor_env
from controllers.nlp import NLPProblem
from controllers.nmpc_settings import settings_from_env
from controllers.solvers import SolverOptions
env = gym.make("CorridorTracking-v0", scenario="recovery_line")
prob = NLPProblem(settings_from_env(env, "improved", prediction_horizon=4, compiled=True))
assert prob.compiled, "not compiled"
print("built" if prob.built else "loaded")
"""


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")
def test_two_processes_building_into_one_empty_cache(tmp_path):
    """One compiles, the other waits on the lock and loads its result."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, CACHE_ENV: str(tmp_path / "cache"), "PYTHONPATH": str(root)}
    procs = [subprocess.Popen([sys.executable, "-c", BUILD], env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=600) for p in procs]
    assert all(p.returncode == 0 for p in procs), outs
    assert sorted(o[0].strip() for o in outs) == ["built", "loaded"], outs
    assert sum("compiling the improved sqp solver" in o[1] for o in outs) == 1  # on stderr
    assert len(cache_entries(tmp_path / "cache")) == 1


def test_a_cache_writable_by_others_is_refused(tmp_path, monkeypatch, caplog):
    cache = tmp_path / "shared"
    cache.mkdir()
    cache.chmod(0o777)
    monkeypatch.setenv(CACHE_ENV, str(cache))
    env, base = setup()
    with caplog.at_level(logging.WARNING, logger="controllers.nlp"):
        prob = NLPProblem(settings_from_env(env, "improved", prediction_horizon=HORIZON, compiled=True))
    assert not prob.compiled and prob.cache_file is None
    assert "writable by other users" in caplog.text
    assert list(cache.iterdir()) == []


def test_missing_compiler_falls_back_to_uncompiled(tmp_path, monkeypatch, caplog):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    env, base = setup()
    settings = settings_from_env(env, "improved", prediction_horizon=HORIZON, compiled=True,
                                 compiler=str(tmp_path / "no-such-cc"))
    with caplog.at_level(logging.WARNING, logger="controllers.nlp"):
        prob = NLPProblem(settings)
    assert not prob.compiled and prob.solver is not None and prob.cache_file is None
    assert "not found" in caplog.text
    assert not cache_entries(tmp_path)
    plain = NLPProblem(settings_from_env(env, "improved", prediction_horizon=HORIZON, compiled=False))
    P = params_vector(plain, base)
    np.testing.assert_allclose(solve(prob, P), solve(plain, P), rtol=0, atol=0)


def test_compile_switch_from_the_environment(monkeypatch):
    from controllers.solvers import COMPILE_ENV
    monkeypatch.setenv(COMPILE_ENV, "0")
    assert SolverOptions().compiled is False
    monkeypatch.setenv(COMPILE_ENV, "1")
    assert SolverOptions().compiled is True
    assert SolverOptions(compiled=False).compiled is False


def test_a_solver_too_large_to_compile_quickly_runs_uncompiled(tmp_path, monkeypatch, caplog):
    """The body-row variant's single-shooting solver at N = 20 would take minutes and more than
    1 GB to compile: it is not compiled (and nothing is written to the cache). With multiple
    shooting, its default, each body row depends on its own state only and the same variant is
    within the limit."""
    from controllers.nlp import JIT_MAX_INSTRUCTIONS

    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    env, base = setup()
    with caplog.at_level(logging.INFO, logger="controllers.nlp"):
        prob = NLPProblem(settings_from_env(env, "improved_footprint", compiled=True, shooting="single"))
    assert not prob.compiled and prob.cache_file is None
    assert f"> {JIT_MAX_INSTRUCTIONS}" in caplog.text
    assert not cache_entries(tmp_path)
    sizes = {}
    for shooting in ("single", "multiple"):
        p = NLPProblem(settings_from_env(env, "improved_footprint", compiled=False, shooting=shooting))
        w = p.formulation.w
        sizes[shooting] = p.code_size(p._cost_full(w, p._Pfull), p._g, w)
    assert sizes["multiple"] <= JIT_MAX_INSTRUCTIONS < sizes["single"]
    assert settings_from_env(env, "improved_footprint").shooting == "multiple"
