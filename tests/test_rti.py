"""The real-time iteration split into preparation and feedback (controllers.rti): prepared at the
parameters it is then fed, it is one SQP iteration with a full step, to 1e-9; prepared at
predicted parameters, its QP is the first-order correction in them (the same in C and in
Python); in the policy, predict does only the feedback when the loop prepared, and the closed
loop stays with SQP's."""

from __future__ import annotations

import dataclasses
import shutil

import gymnasium as gym
import numpy as np
import pytest

import corridor_env  # noqa: F401
from controllers.nlp import NLPProblem
from controllers.nmpc import NMPCPolicy
from controllers.nmpc_settings import settings_from_env
from controllers.solvers import SolverOptions

HORIZON = 6
needs_cc = pytest.mark.skipif(shutil.which("gcc") is None, reason="needs a C compiler")


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


def _parameters(env) -> np.ndarray:
    base = env.unwrapped
    states, torques = base.reference_window()
    return np.concatenate([base.state, np.concatenate([states[:HORIZON + 1], torques[:HORIZON + 1]],
                                                      axis=1).ravel()])


def _problems(variant: str, compiled: bool, scenario: str = "recovery_line"):
    env = gym.make("CorridorTracking-v0", scenario=scenario)
    env.reset(seed=0)
    s = settings_from_env(env, variant, solver="rti", prediction_horizon=HORIZON, compiled=compiled)
    split = NLPProblem(s)
    assert split.rti is not None and split.rti.compiled == compiled
    # one sqpmethod iteration from the same guess, uncompiled: the full real-time iteration
    full = NLPProblem(s.replace(solver=dataclasses.replace(s.solver, name="sqp", max_iter=1, compiled=False,
                                                           termination="sqpmethod")))
    ipopt = NLPProblem(s.replace(solver=SolverOptions(name="ipopt", compiled=False)))
    P = _parameters(env)
    out = ipopt.step(ipopt.initial_guess(P), P, np.zeros(ipopt.n_w), np.zeros(ipopt.n_g)).full().ravel()
    n_w, n_g = ipopt.n_w, ipopt.n_g
    return split, full, P, (out[:n_w], out[n_w:2 * n_w], out[2 * n_w:2 * n_w + n_g])


def _measurements(P, n=4, seed=0):
    """Parameters with the measured state moved by millimetres and milliradians: from the
    solution at ``P`` sqpmethod then takes a QP step, as a real-time iteration does."""
    rng = np.random.default_rng(seed)
    for _ in range(n):
        Q = P.copy()
        Q[:5] += rng.normal(0.0, 1.0, 5) * (3e-3, 3e-3, 5e-3, 1e-2, 1e-2)
        yield Q


@pytest.mark.parametrize("compiled", [False, pytest.param(True, marks=needs_cc)])
@pytest.mark.parametrize("variant", ["improved", "standard"])
def test_feedback_at_the_prepared_parameters_is_one_full_sqp_iteration(cache, monkeypatch, compiled, variant):
    monkeypatch.setenv("CORRIDOR_NMPC_CACHE", str(cache))
    split, full, P, solution = _problems(variant, compiled)
    n = 2 * split.n_w + split.n_g
    state = split.rti.new_state()
    w0, lw, lg = solution
    for Q in _measurements(P):
        assert state.prepare(w0, lw, lg, np.concatenate([Q, split.theta]))
        a = state.feedback(Q, split.theta)
        b = full.step(w0, Q, lw, lg).full().ravel()
        assert np.max(np.abs(b[:split.n_w] - w0)) > 1e-6  # sqpmethod took its step
        np.testing.assert_allclose(a[:n], b[:n], rtol=0, atol=1e-9)
        assert state.stats()["success"] == split.converged(a[:split.n_w], Q, a[split.n_w:2 * split.n_w],
                                                          a[2 * split.n_w:n])


@needs_cc
@pytest.mark.parametrize("variant", ["improved", "hard"])
def test_compiled_and_uncompiled_feedback_agree_off_the_prepared_parameters(cache, monkeypatch, variant):
    """The QP's vectors corrected to first order in dp = p - p_prepared: C (DAQP called
    directly, its prepared factorisation and working set) and Python (CasADi's DAQP interface,
    set up in the feedback) give the same iterate."""
    monkeypatch.setenv("CORRIDOR_NMPC_CACHE", str(cache))
    scenario = "nominal_line" if variant == "hard" else "recovery_line"
    c_split, _, P, solution = _problems(variant, True, scenario)
    py_split, _, _, _ = _problems(variant, False, scenario)
    rng = np.random.default_rng(1)
    c_state, py_state = c_split.rti.new_state(), py_split.rti.new_state()
    w0, lw, lg = solution
    for Q in _measurements(P, n=3, seed=2):
        pf = np.concatenate([Q, c_split.theta])
        pred = np.concatenate([P, c_split.theta])
        pred[5:c_split.n_p] += rng.normal(0.0, 1e-3, c_split.n_p - 5)  # and a reference off by mm
        assert c_state.prepare(w0, lw, lg, pred) and py_state.prepare(w0, lw, lg, pred)
        a = c_state.feedback(pf)
        b = py_state.feedback(pf)
        assert c_state.stats()["return_status"] == py_state.stats()["return_status"]
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-8)


def test_the_feedback_is_exact_to_first_order_in_the_parameters():
    """From the solution at p, prepared at p + eps d and fed p: the iterate differs from the one
    prepared at p (the solution itself, up to round-off) by O(eps^2): halving eps quarters the
    difference (the tangential predictor; away from a solution the error is O(eps |step|))."""
    split, _, P, solution = _problems("improved", False)
    w0, lw, lg = solution
    pf = np.concatenate([P, split.theta])
    exact, near = split.rti.new_state(), split.rti.new_state()
    exact.prepare(w0, lw, lg, pf)
    ref = exact.feedback(pf)[:split.n_w]
    d = np.zeros_like(pf)
    d[2:5] = (1.0, 0.5, 0.2)  # heading, speed, yaw rate of the measured state
    errors = []
    for eps in (1e-3, 5e-4, 2.5e-4):
        near.prepare(w0, lw, lg, pf + eps * d)
        errors.append(np.max(np.abs(near.feedback(pf)[:split.n_w] - ref)))
    assert errors[0] > 1e-9  # the prediction error shows
    for big, small in zip(errors, errors[1:], strict=False):
        assert 3.0 < big / small < 5.0, errors


def _closed_loop(policy, scenario, steps=120, manual=False):
    env = gym.make("CorridorTracking-v0", scenario=scenario)
    obs, _ = env.reset(seed=0)
    actions, e_lat, infos = [], [], []
    for _ in range(steps):
        a, _ = policy.predict(obs)
        infos.append(dict(policy.last_info))
        if manual:
            policy.prepare()
        obs, _, term, trunc, info = env.step(a)
        actions.append(a)
        e_lat.append(info["e_lat"])
        if term or trunc:
            break
    return np.array(actions), np.array(e_lat), infos


@pytest.mark.parametrize("compiled", [False, pytest.param(True, marks=needs_cc)])
def test_manual_preparation_gives_the_automatic_closed_loop(cache, monkeypatch, compiled):
    """preparation="manual" with the loop calling prepare() is bitwise the closed loop of
    preparation="auto"; without prepare() the feedback prepares at the measured parameters
    (the full iteration); every loop stays within 1e-5 m of SQP's."""
    monkeypatch.setenv("CORRIDOR_NMPC_CACHE", str(cache))
    env = gym.make("CorridorTracking-v0", scenario="recovery_circle")
    kw = dict(variant="improved", prediction_horizon=HORIZON, compiled=compiled)
    auto = NMPCPolicy.from_env(env, solver="rti", **kw)
    manual = NMPCPolicy.from_env(env, solver="rti", preparation="manual", **kw)
    a_auto, e_auto, i_auto = _closed_loop(auto, "recovery_circle")
    a_man, e_man, _ = _closed_loop(manual, "recovery_circle", manual=True)
    np.testing.assert_array_equal(a_man, a_auto)
    a_none, e_none, _ = _closed_loop(NMPCPolicy.from_env(env, solver="rti", preparation="manual", **kw),
                                     "recovery_circle")
    _, e_sqp, _ = _closed_loop(NMPCPolicy.from_env(env, solver="sqp", **kw), "recovery_circle")
    for e in (e_auto, e_none):
        assert np.max(np.abs(e - e_sqp)) < 1e-5
    assert not np.array_equal(a_none, a_auto)  # prepared at other parameters: other rounding
    # most steps are one feedback that passes the KKT test; the others say so and continue
    one = [i["success"] and i["iterations"] == 1 and not i["fallback"] for i in i_auto[1:]]
    assert sum(one) >= 0.8 * len(one)
    for i in i_auto[1:]:
        if i["detail"].startswith("RTI_Not_Converged"):
            assert "; sqp: " in i["detail"] and i["steps"] == ("rti", "sqp")  # (generated: no count)
            assert compiled or i["iterations"] > 1


def test_prepare_is_a_no_op_for_other_solvers_and_preparation_is_checked():
    env = gym.make("CorridorTracking-v0")
    pol = NMPCPolicy.from_env(env, prediction_horizon=HORIZON, compiled=False)
    obs, _ = env.reset(seed=0)
    pol.predict(obs)
    pol.prepare()  # nothing pending, nothing to do
    assert pol.problem.rti is None
    with pytest.raises(ValueError, match="preparation"):
        NMPCPolicy.from_env(env, solver="rti", preparation="later")
    # multiple shooting keeps sqpmethod's full real-time iteration
    body = NMPCPolicy.from_env(env, variant="improved_footprint", solver="rti", prediction_horizon=HORIZON,
                               compiled=False)
    assert body.problem.rti is None
    body.predict(obs)
    body.prepare()
    assert body.last_info["status"]
