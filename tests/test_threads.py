"""NMPC policies in several threads: each thread's episodes give bitwise the actions of the same
episodes run one after the other, for the generated SQP and RTI solvers, the body-safe variant,
episodes with IPOPT retries and the uncompiled path; no step fails for lack of solver memory. The
generated code keeps its working memory per thread (``controllers.codegen.thread_local_memory``)."""

from __future__ import annotations

import shutil
import threading

import gymnasium as gym
import numpy as np
import pytest

import corridor_env  # noqa: F401
from controllers import codegen
from controllers.nmpc import NMPCPolicy

HORIZON = 4  # small NLPs: generated and compiled in about a second
THREADS = 4
SAMPLES = 150
SCENARIOS = ("recovery_line", "recovery_circle")
needs_cc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


def _episode(policy: NMPCPolicy, index: int) -> tuple[np.ndarray, list[str]]:
    env = gym.make("CorridorTracking-v0", scenario=SCENARIOS[index % 2], n_samples=SAMPLES)
    # different starts per thread: the episodes differ, so a mix-up between threads shows
    obs, _ = env.reset(seed=index, options={"initial_lateral_error": 0.1 - 0.025 * index})
    actions, statuses, start = [], [], True
    while True:
        action, _ = policy.predict(obs, episode_start=np.array([start]))
        start = False
        actions.append(action.copy())
        statuses.append(policy.last_info["detail"])
        obs, _, terminated, truncated, _ = env.step(action)
        if terminated or truncated:
            return np.array(actions), statuses


def _policies(**overrides) -> list[NMPCPolicy]:
    return [NMPCPolicy.from_env(gym.make("CorridorTracking-v0", scenario=SCENARIOS[i % 2]),
                                prediction_horizon=HORIZON, **overrides) for i in range(THREADS)]


def _in_threads(policies: list[NMPCPolicy], repeats: int = 3) -> list[list[tuple[np.ndarray, list[str]]]]:
    """Every policy's episode in its own thread (all started together), ``repeats`` times."""
    runs = []
    for _ in range(repeats):
        results: list = [None] * len(policies)
        barrier = threading.Barrier(len(policies))

        def run(i: int, barrier: threading.Barrier = barrier, results: list = results) -> None:
            barrier.wait()
            results[i] = _episode(policies[i], i)

        threads = [threading.Thread(target=run, args=(i,)) for i in range(len(policies))]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        runs.append(results)
    return runs


CONFIGS = {
    "sqp": dict(variant="improved"),
    "rti": dict(variant="improved", solver="rti"),
    "body_safe": dict(variant="improved_footprint"),
    # one SQP iteration, judged by sqpmethod's own test: most steps go to the IPOPT retry
    "ipopt_retries": dict(variant="improved", max_iter=1, termination="sqpmethod"),
}


@needs_cc
@pytest.mark.parametrize("config", list(CONFIGS))
def test_policies_in_threads_act_as_one_after_the_other(cache, monkeypatch, config):
    monkeypatch.setenv("CORRIDOR_NMPC_CACHE", str(cache))
    policies = _policies(compiled=True, **CONFIGS[config])
    if config == "rti":  # the preparation/feedback split: caller-owned C states, re-entrant
        assert all(p.problem.rti.compiled for p in policies)
    else:
        assert all(isinstance(p.problem.step._fn, codegen.GeneratedFunction) for p in policies)
        assert all(p.problem.step._fn.thread_safe for p in policies)
    sequential = [_episode(p, i) for i, p in enumerate(policies)]
    assert not np.array_equal(sequential[0][0], sequential[2][0])  # different episodes
    for run in _in_threads(policies):
        for (a_seq, s_seq), (a_thr, s_thr) in zip(sequential, run, strict=True):
            np.testing.assert_array_equal(a_thr, a_seq)
            assert s_thr == s_seq
            assert not any("Solver_Error" in s for s in s_thr)
    if config == "ipopt_retries":
        assert sum("ipopt:" in s for _, statuses in sequential for s in statuses) >= 10


def test_uncompiled_policies_in_threads_act_as_one_after_the_other():
    policies = _policies(compiled=False, variant="improved")
    sequential = [_episode(p, i) for i, p in enumerate(policies)]
    for run in _in_threads(policies, repeats=1):
        for (a_seq, _), (a_thr, _) in zip(sequential, run, strict=True):
            np.testing.assert_array_equal(a_thr, a_seq)


def test_one_policy_called_from_several_threads_serialises_its_calls():
    """Calls on one policy from several threads run one at a time (its warm starts and buffers
    are its own): no call enters the solve while another is inside it."""
    policy = NMPCPolicy.from_env(gym.make("CorridorTracking-v0"), prediction_horizon=HORIZON, compiled=False)
    inside, overlaps = [0], []
    solve = policy._solve_params

    def watched(P, index):
        inside[0] += 1
        overlaps.append(inside[0])
        try:
            return solve(P, index)  # the solver call releases the GIL
        finally:
            inside[0] -= 1

    policy._solve_params = watched
    threads = [threading.Thread(target=_episode, args=(policy, i)) for i in range(THREADS)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(overlaps) == THREADS * (SAMPLES - 1) and max(overlaps) == 1


@needs_cc
def test_thread_local_patch_marks_the_memory_and_refuses_unknown_code(cache, monkeypatch):
    monkeypatch.setenv("CORRIDOR_NMPC_CACHE", str(cache))
    policy = _policies(compiled=True, variant="improved")[0]
    fn = policy.problem.step._fn
    assert fn.thread_safe and fn._lock is None
    src = "\n".join([
        "#ifndef CASADI_MAX_NUM_THREADS", "#define CASADI_MAX_NUM_THREADS 1", "#endif",
        "static int casadi_f3_mem_counter = 0;",
        "static int casadi_f3_unused_stack_counter = -1;",
        "static int casadi_f3_unused_stack[CASADI_MAX_NUM_THREADS];",
        "static struct casadi_sqpmethod_data casadi_f3_mem[CASADI_MAX_NUM_THREADS];",
        "static int casadi_f3_ref_counter = 0;",
        "static const casadi_int casadi_s0[3] = {1, 1, 1};",
        "static int casadi_f3(const casadi_real** arg, casadi_real** res) {", "}", ""])
    out = codegen.thread_local_memory(src)
    assert out.count("static CORRIDOR_THREAD_LOCAL ") == 4
    assert "static int casadi_f3_ref_counter = 0;" in out  # shared: counted under a lock
    assert codegen.THREAD_SAFE_MARK in out
    with pytest.raises(ValueError, match="static the patch does not handle"):
        codegen.thread_local_memory(src + "static double casadi_state[4];\n")
    with pytest.raises(ValueError, match="memory declarations differ"):
        codegen.thread_local_memory(src.replace("static int casadi_f3_unused_stack_counter = -1;\n", ""))


@needs_cc
def test_a_library_with_static_memory_is_called_under_its_lock(tmp_path):
    """Where the patch cannot apply (the code of another CasADi), calls hold the library's lock."""
    import casadi as ca

    x = ca.SX.sym("x", 2)
    fn = ca.Function("tiny", [x], [ca.sumsqr(x)])
    src = tmp_path / "tiny.c"
    cg = ca.CodeGenerator("tiny.c", {"with_header": False})
    cg.add(fn)
    cg.generate(str(tmp_path) + "/")
    lib = tmp_path / "tiny.so"
    codegen.compile_library(src, lib, libraries=())
    g = codegen.GeneratedFunction(lib, "tiny")
    assert not g.thread_safe and isinstance(g._lock, type(threading.Lock()))
    g.inputs[0][:] = [3.0, 4.0]
    assert g() == 0 and g.outputs[0][0] == 25.0
