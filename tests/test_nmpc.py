"""NMPCPolicy: settings, variants, API (predict, batch, evaluate_policy), failure handling."""

from __future__ import annotations

import dataclasses
import logging
import math
import os

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import corridor_env  # noqa: F401
from controllers import NMPCPolicy, settings_from_env
from controllers.nlp import NLPProblem, _shift_index
from controllers.status import Status
from corridor_env.costs import HARDWARE, PAPER_VARIANTS, SIMULATION, SOFT_VARIANTS

_CACHE: dict = {}


def make_env(scenario: str = "recovery_line", **kw):
    return gym.make("CorridorTracking-v0", scenario=scenario, **kw)


def policy(variant: str, scenario: str = "recovery_line", solver: str = "sqp") -> NMPCPolicy:
    """Policies are cached per (variant, scenario, solver); callers reset them."""
    key = (variant, scenario, solver)
    if key not in _CACHE:
        _CACHE[key] = NMPCPolicy.from_env(make_env(scenario), variant=variant, solver=solver)
    pol = _CACHE[key]
    pol.reset()
    return pol


# ---------------------------------------------------------------- settings and variants
def test_variants_differ_only_in_penalty():
    env = make_env()
    base = settings_from_env(env, "soft_fixed")
    for v in PAPER_VARIANTS:
        s = settings_from_env(env, v)
        assert s.penalty == SIMULATION.penalty(v)
        assert dataclasses.replace(s, variant="soft_fixed", penalty=base.penalty,
                                   fallback_penalty=None) == base
    # Same NLP structure for the soft variants; objectives differ by the penalty sum exactly.
    probs = {v: NLPProblem(settings_from_env(env, v)) for v in SOFT_VARIANTS}
    ref = probs["soft_fixed"]
    obs, _ = env.reset()
    P = np.zeros(ref.n_p)
    P[2:5] = obs[:3]
    P[5:] = obs[6:]
    P[7::7] += obs[0]
    rng = np.random.default_rng(0)
    N = ref.N
    for _ in range(3):
        w = rng.normal(size=ref.n_w)
        w[2 * N:3 * N] = np.abs(w[2 * N:3 * N]) * 0.05  # slacks
        S = w[2 * N:3 * N]
        for v, prob in probs.items():
            assert (prob.n_w, prob.n_g) == (ref.n_w, ref.n_g)
            np.testing.assert_array_equal(prob.lbg, ref.lbg)
            np.testing.assert_array_equal(prob.ubw, ref.ubw)
            np.testing.assert_allclose(prob.constraints(w, P), ref.constraints(w, P), rtol=0, atol=0)
            dJ = float(prob.cost(w, P) - ref.cost(w, P))
            pen = SIMULATION.penalty(v)
            expected = float(np.sum(pen(S)) - np.sum(SIMULATION.penalty("soft_fixed")(S)))
            assert dJ == pytest.approx(expected, rel=1e-9, abs=1e-6)


def test_from_env_uses_env_model_horizon_and_parameter_set():
    env = make_env("hardware_line", horizon=12)
    s = NMPCPolicy.from_env(env, variant="improved").settings
    assert s.params == env.unwrapped.params and s.params.torque_limit == 5.0
    assert s.prediction_horizon == 12
    assert s.weights == HARDWARE.weights and s.penalty == HARDWARE.penalty("improved")
    assert s.parameter_set == "hardware"


def test_overrides_and_bad_input():
    env = make_env()
    pol = NMPCPolicy.from_env(env, variant="improved", prediction_horizon=8, Q=(1, 2, 3, 4, 5), gamma=7.0,
                              shooting="single", solver="ipopt", max_iter=50)
    s = pol.settings
    assert s.prediction_horizon == 8 and s.weights.Q == (1, 2, 3, 4, 5) and s.penalty.gamma == 7.0
    assert s.shooting == "single" and s.solver.name == "ipopt" and s.solver.max_iter == 50
    obs, _ = env.reset()
    action, _ = pol.predict(obs)  # parses a 20-step observation with an 8-step horizon
    assert action.shape == (2,) and pol.last_info["success"]
    with pytest.raises(ValueError, match="unknown_weight"):
        NMPCPolicy.from_env(env, unknown_weight=1.0)
    with pytest.raises(ValueError, match="horizon"):
        NMPCPolicy.from_env(env, prediction_horizon=21)
    with pytest.raises(ValueError, match="Q"):
        NMPCPolicy.from_env(env, Q=(1, 2))
    with pytest.raises(ValueError, match="gamma"):
        NMPCPolicy.from_env(env, variant="hard", gamma=1.0)
    with pytest.raises(ValueError, match="rho_base"):
        NMPCPolicy.from_env(env, rho_base=-1.0)
    with pytest.raises(ValueError, match="variant"):
        NMPCPolicy.from_env(env, variant="fancy")
    with pytest.raises(ValueError, match="solver"):
        NMPCPolicy.from_env(env, solver="snopt")
    with pytest.raises(ValueError, match="qp_solver"):
        NMPCPolicy.from_env(env, qp_solver="osqp")
    for bad in ("mine", None, 1):
        with pytest.raises(ValueError, match="daqp"):
            NMPCPolicy.from_env(env, daqp=bad)
    with pytest.raises(ValueError, match="compiled"):
        NMPCPolicy.from_env(env, compiled="yes")
    for bad in (True, "1e-6", None):  # booleans are not numbers here
        with pytest.raises(ValueError, match="tol"):
            NMPCPolicy.from_env(env, tol=bad)
    with pytest.raises(ValueError, match="max_iter"):
        NMPCPolicy.from_env(env, max_iter=True)
    with pytest.raises(ValueError, match="horizon"):
        NMPCPolicy.from_env(env, prediction_horizon=True)
    assert NMPCPolicy.from_env(env,
                               shooting="multiple").settings.solver.resolve_qp_solver("multiple") == "qrqp"
    with pytest.raises(ValueError, match="obs_frame"):
        NMPCPolicy.from_env(make_env(obs_frame="robot"))
    with pytest.raises(ValueError, match="observation"):
        policy("improved").predict(np.zeros(5))


def test_one_chord_heading_for_numpy_math_casadi_and_the_precheck():
    import casadi as ca

    from corridor_env.geometry import chord_heading, chord_headings

    rng = np.random.default_rng(3)
    xy = rng.normal(size=(6, 2))
    d = np.diff(xy, axis=0)
    ref = chord_headings(xy)
    np.testing.assert_array_equal(ref, np.arctan2(d[:, 1], d[:, 0]))
    for (dx, dy), h in zip(d, ref, strict=True):
        assert chord_heading(dx, dy, math.atan2) == pytest.approx(h, abs=1e-15)
        assert float(chord_heading(ca.DM(dx), ca.DM(dy), ca.atan2)) == pytest.approx(h, abs=1e-15)
    # the hard pre-check is the NLP's own rows: e_lat,0 is the env's e_lat at reset
    env = make_env("recovery_circle")
    pol = policy("hard", "recovery_circle")
    obs, info = env.reset(options={"initial_lateral_error": 0.03, "initial_heading_error": 0.1})
    pol._act(obs.astype(np.float64), 0)
    e0, _ = pol.problem.fixed_lateral_errors(pol._P)
    assert e0 == pytest.approx(info["e_lat"], abs=1e-5)  # float32 observation


def test_policy_holds_no_env():
    pol = policy("improved")
    for value in vars(pol).values():
        assert not isinstance(value, gym.Env)


def test_shift_index_is_along_time():
    # two blocks: inputs (3 steps x 2) then slacks (3 steps x 1)
    idx = _shift_index([(0, 3, 2), (6, 3, 1)], 9)
    w = np.array([10, 11, 20, 21, 30, 31, 1, 2, 3])
    np.testing.assert_array_equal(w[idx], [20, 21, 30, 31, 30, 31, 2, 3, 3])


@pytest.mark.parametrize("shooting", ["single", "multiple"])
def test_warm_start_is_the_solution_shifted_in_time(shooting):
    env = make_env()
    pol = NMPCPolicy.from_env(env, variant="improved", shooting=shooting)
    obs, _ = env.reset()
    for _ in range(3):
        obs, *_ = env.step(pol.predict(obs)[0])
    prob, N = pol.problem, pol.settings.prediction_horizon
    P = np.zeros(prob.n_p)
    P[2:5] = obs[:3]
    P[5:] = obs[6:]
    P[7::7] += obs[0]
    res = pol._solve(prob, P, pol._guess(prob, P, pol._memory[0]["main"]))  # the next warm solve
    assert res.success, res.detail
    mem: dict = {}
    pol._store(prob, res, P, mem, "main", None)
    warm = mem["main"]

    def blocks(v, off, dim):  # (N, dim) time-major block of a vector
        return v[off:off + N * dim].reshape(N, dim)

    layout = [(0, 2), (2 * N, 1)] + ([(3 * N, 5)] if shooting == "multiple" else [])
    for vec, raw in ((warm.w, res.w), (warm.lam_w, res.lam_w)):
        for off, dim in layout:
            new, old = blocks(vec, off, dim), blocks(raw, off, dim)
            np.testing.assert_array_equal(new[:-1], old[1:])  # one step along time
            np.testing.assert_array_equal(new[-1], old[-1])  # last step repeated
    g_layout = ([(0, 5)] if shooting == "multiple" else []) + [(5 * N if shooting == "multiple" else 0, 2)]
    for off, dim in g_layout:
        new, old = blocks(warm.lam_g, off, dim), blocks(res.lam_g, off, dim)
        np.testing.assert_array_equal(new[:-1], old[1:])
        np.testing.assert_array_equal(new[-1], old[-1])
    # the next step starts from that guess (states moved into the new robot-centred frame)
    obs, *_ = env.step(pol.predict(obs)[0])
    P2 = P.copy()
    P2[2:5] = obs[:3]
    P2[5:] = obs[6:]
    P2[7::7] += obs[0]
    x0, _, _ = pol._guess(prob, P2, warm)
    np.testing.assert_array_equal(x0[:3 * N], warm.w[:3 * N])
    if shooting == "multiple":
        X_guess = blocks(x0, 3 * N, 5)
        X_pred = blocks(res.w, 3 * N, 5)  # X_1..X_N in the old frame
        # the old X_2 (new X_1 guess) relative to the new reference sample 0 is unchanged
        ref_old = P[5 + 7:5 + 7 + 3]  # reference sample 1 in the old frame
        ref_new = P2[5:5 + 3]  # the same sample in the new frame
        np.testing.assert_allclose(X_guess[0, :3] - ref_new, X_pred[1, :3] - ref_old, atol=1e-6)


# ---------------------------------------------------------------- feasibility and bounds
@settings(max_examples=int(os.environ.get("NMPC_HYPOTHESIS_EXAMPLES", "6")), deadline=None,
          derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(e_lat=st.floats(-0.3, 0.3), e_psi=st.floats(-0.4, 0.4),
       variant=st.sampled_from(SOFT_VARIANTS), scenario=st.sampled_from(["recovery_line",
                                                                         "recovery_circle"]))
def test_soft_variants_feasible_from_any_start(e_lat, e_psi, variant, scenario):
    env = make_env(scenario)
    pol = policy(variant, scenario)
    obs, _ = env.reset(options={"initial_lateral_error": e_lat, "initial_heading_error": e_psi})
    for _ in range(3):
        action, _ = pol.predict(obs)
        info = pol.last_info
        # feasible and solved (a default-solver failure may be re-solved by IPOPT, same NLP)
        assert info["success"] and info["fallback_source"] in (None, "ipopt"), info
        assert np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1.0)
        plan = pol.predicted_inputs()
        assert np.all(np.abs(plan) <= pol.settings.params.torque_limit * (1 + 1e-9))
        obs, *_ = env.step(action)


@pytest.mark.parametrize("e_lat", [0.0, 0.03, 0.0495, -0.0495, 0.0505, -0.0505, 0.06, 0.1, -0.2])
def test_hard_infeasible_exactly_outside_corridor(e_lat):
    env = make_env("recovery_line")
    pol = policy("hard")
    obs, info = env.reset(options={"initial_lateral_error": e_lat, "initial_heading_error": 0.0})
    action, _ = pol.predict(obs)
    li = pol.last_info
    outside = abs(info["e_lat"]) > env.unwrapped.params.d_safe
    assert outside == (abs(e_lat) > 0.05)
    assert li["success"] == (not outside)
    assert ("infeasible" in li["status"]) == outside
    assert li["fallback"] == outside
    # the status is an enum; detail and steps say the rest
    assert li["status"] is (Status.INFEASIBLE_INITIAL_STATE if outside else Status.SOLVED)
    assert li["steps"] == (("precheck", "soft") if outside else ("ipopt_cold_start",))
    assert li["detail"] == ("infeasible_initial_state" if outside else li["detail"])
    assert np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1.0)
    if outside:
        assert li["fallback_source"] == "soft"
        # the applied plan is the soft fallback's, not an older main-problem plan
        assert pol.last_solution().size == NLPProblem(pol.settings.replace(
            variant="improved", penalty=pol.settings.fallback_penalty, fallback_penalty=None)).n_w
    limit = env.unwrapped.params.torque_limit
    np.testing.assert_allclose(pol.predicted_inputs()[0], action * limit, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("shooting", ["single", "multiple"])
def test_hard_nlp_with_fixed_rows_is_infeasible_exactly_outside_corridor(shooting):
    """The NLP itself, rows i = 0 and 1 kept (test-only ``fixed_rows``), solved by IPOPT: it is
    infeasible exactly when |e_lat,0| or |e_lat,1| exceeds d_safe, which is the pre-check."""
    env = make_env("recovery_line")
    s = settings_from_env(env, "hard", "ipopt", shooting=shooting)
    prob = NLPProblem(s, fixed_rows=True)
    assert prob.n_g == NLPProblem(s).n_g + 2
    d = env.unwrapped.params.d_safe
    pol = policy("hard")
    seen = set()
    for e_lat, e_psi in ((0.0, 0.0), (0.045, 0.0), (-0.0495, 0.0), (0.0505, 0.0), (-0.06, 0.0),
                         (0.0497, 0.3), (-0.0497, -0.3), (0.0497, -0.3)):
        obs, _ = env.reset(options={"initial_lateral_error": e_lat, "initial_heading_error": e_psi})
        pol._act(obs.astype(np.float64), 0)  # fills pol._P (the parameter vector) from obs
        P = pol._P.copy()
        e0, e1 = prob.fixed_lateral_errors(P)
        assert e0 == pytest.approx(e_lat, abs=1e-6)
        outside = abs(e0) > d or abs(e1) > d
        seen.add((abs(e0) > d, abs(e1) > d))
        w0 = prob.initial_guess(P)
        prob.step(w0, P, np.zeros(prob.n_w), np.zeros(prob.n_g))
        stats = prob.step.stats()
        assert bool(stats["success"]) == (not outside), (e_lat, e_psi, e0, e1, stats["return_status"])
        if outside:
            assert "nfeasib" in stats["return_status"], stats["return_status"]
    # starts on both sides of d_safe, including e_lat,0 inside with e_lat,1 outside
    assert {(False, False), (True, True), (False, True)} <= seen, seen


def test_every_predicted_input_within_bounds_all_variants():
    for scenario in ("recovery_line", "hardware_circle"):
        env = make_env(scenario, n_samples=15)
        limit = env.unwrapped.params.torque_limit
        for variant in PAPER_VARIANTS:
            pol = policy(variant, scenario)
            obs, _ = env.reset(options={"initial_heading_error": 0.3})
            done = False
            while not done:
                action, _ = pol.predict(obs)
                assert action.dtype == np.float32 and np.all(np.abs(action) <= 1.0)
                plan = pol.predicted_inputs()
                if plan is not None and pol.last_info["success"]:
                    assert np.all(np.abs(plan) <= limit * (1 + 1e-9))
                obs, _, term, trunc, _ = env.step(action)
                done = term or trunc


# ---------------------------------------------------------------- failure handling
def test_solver_exception_and_nan_give_documented_fallbacks(monkeypatch, caplog):
    env = make_env()
    pol = NMPCPolicy.from_env(env, variant="improved")
    obs, _ = env.reset()
    pol.predict(obs)
    obs, *_ = env.step(pol.predict(obs)[0])

    class Broken:
        def __call__(self, *args):
            raise RuntimeError("boom")

        def stats(self):
            return {}

    monkeypatch.setattr(pol.problem, "step", Broken())
    for companion in list(pol._extra):  # the IPOPT retry and the cold start fail the same way
        pol._extra[companion] = pol.problem
    prev = pol.predicted_inputs()
    with caplog.at_level(logging.DEBUG, logger="controllers.nmpc"):
        action, _ = pol.predict(obs)
    info = pol.last_info
    assert not info["success"] and info["fallback"] and info["fallback_source"] == "previous_plan"
    assert "exception" in info["detail"] and info["status"] == "not_solved"
    assert np.all(np.isfinite(action)) and np.all(np.abs(action) <= 1.0)
    # the retry and the fallback are logged at debug level, with status and source
    msgs = [r.getMessage() for r in caplog.records if r.levelno == logging.DEBUG]
    assert any("IPOPT retry" in m and "exception" in m for m in msgs), msgs
    assert any("fallback previous_plan" in m and "exception" in m for m in msgs), msgs
    # the applied plan is the previous one shifted one step (last input repeated)
    plan = pol.predicted_inputs()
    np.testing.assert_array_equal(plan[:-1], prev[1:])
    np.testing.assert_array_equal(plan[-1], prev[-1])
    limit = env.unwrapped.params.torque_limit
    np.testing.assert_allclose(plan[0], action * limit, rtol=1e-6, atol=1e-6)
    pol.reset()
    action, _ = pol.predict(obs)
    assert pol.last_info["fallback_source"] == "feedforward" and np.all(np.abs(action) <= 1.0)
    assert pol.predicted_inputs() is None and pol.last_solution() is None  # no plan applied
    bad = obs.copy()
    bad[10] = np.nan
    action, _ = pol.predict(bad)
    assert pol.last_info["fallback_source"] == "zero" and np.all(action == 0.0)
    assert pol.predicted_inputs() is None


def test_no_solver_output_on_stdout(capfd):
    env = make_env(n_samples=4)
    for solver in ("sqp", "ipopt"):
        pol = NMPCPolicy.from_env(env, variant="improved", solver=solver)
        obs, _ = env.reset()
        for _ in range(3):
            obs, *_ = env.step(pol.predict(obs)[0])
    out = capfd.readouterr()
    assert out.out == ""


# ---------------------------------------------------------------- SB3 API
def test_batch_predict_matches_single_and_keeps_memories():
    envs = [make_env("recovery_line"), make_env("recovery_circle")]
    batch = NMPCPolicy.from_env(envs[0], variant="improved")
    singles = [NMPCPolicy.from_env(e, variant="improved") for e in envs]
    obs = [e.reset(options={"initial_lateral_error": 0.08 * (-1) ** i})[0] for i, e in enumerate(envs)]
    for k in range(4):
        acts, _ = batch.predict(np.stack(obs), episode_start=np.array([k == 0, k == 0]))
        assert acts.shape == (2, 2) and isinstance(batch.last_info, list) and len(batch.last_info) == 2
        for i, e in enumerate(envs):
            a_i, _ = singles[i].predict(obs[i])
            np.testing.assert_allclose(acts[i], a_i, atol=1e-6)
            obs[i], *_ = e.step(acts[i])
    # episode_start resets only that env's memory
    batch.predict(np.stack(obs), episode_start=np.array([True, False]))
    assert 0 in batch._memory and 1 in batch._memory


def test_evaluate_policy_runs_on_a_vec_env():
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    venv = make_vec_env("CorridorTracking-v0", n_envs=2,
                        env_kwargs={"scenario": "recovery_circle", "n_samples": 20})
    pol = NMPCPolicy.from_env(venv.envs[0], variant="improved")
    mean, std = evaluate_policy(pol, venv, n_eval_episodes=2)
    assert math.isfinite(mean) and math.isfinite(std) and mean < 0
    venv.close()


def test_per_call_torque_bounds_hold_for_every_problem_of_the_chain():
    env = make_env(n_samples=30)
    pol = NMPCPolicy.from_env(env, variant="hard")
    limit = env.unwrapped.params.torque_limit
    pol.set_torque_bounds([-8.0, -6.0], [7.0, 9.0])
    assert all(np.array_equal(p.torque_bounds()[0], [-8.0, -6.0]) for p in pol._extra.values())
    obs, _ = env.reset()
    for _ in range(10):
        action, _ = pol.predict(obs)
        tau = action.astype(np.float64) * limit
        assert -8.0 - 1e-4 <= tau[0] <= 7.0 + 1e-4 and -6.0 - 1e-4 <= tau[1] <= 9.0 + 1e-4, tau
        obs, *_ = env.step(action)
    assert pol.last_info["success"] or pol.last_info["fallback"]
    with pytest.raises(ValueError, match="torque bounds"):
        pol.set_torque_bounds([1.0, 1.0], [0.0, 0.0])
