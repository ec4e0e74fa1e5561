"""NMPC solvers: the default reaches the IPOPT optimum, same closed loop, obs == global state."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import corridor_env  # noqa: F401
from controllers import NMPCPolicy
from corridor_env.costs import VARIANTS
from corridor_env.runner import run_episode

# Closed-loop comparisons use the first 100 samples (5 s) of the 631-sample recovery scenarios:
# the whole recovery transient, at a fraction of the run time.
N_SAMPLES = 100


def make_env(scenario: str, **kw):
    return gym.make("CorridorTracking-v0", scenario=scenario, **kw)


@pytest.mark.parametrize("scenario", ["recovery_line", "recovery_circle", "hardware_circle"])
@pytest.mark.parametrize("shooting", ["multiple", "single"])
def test_default_solver_reaches_ipopt_optimum(scenario, shooting):
    """Same NLP, same observation, each solver warm-started from its own previous solution as in
    closed loop: the default reaches IPOPT's optimum (inputs and objective) at every step."""
    env = make_env(scenario)
    limit = env.unwrapped.params.torque_limit
    for variant in VARIANTS:
        sqp = NMPCPolicy.from_env(env, variant=variant, shooting=shooting)
        ipo = NMPCPolicy.from_env(env, variant=variant, solver="ipopt", shooting=shooting)
        obs, _ = env.reset(options={"initial_lateral_error": 0.04, "initial_heading_error": 0.08})
        for k in range(12):
            a_s, _ = sqp.predict(obs)
            a_i, _ = ipo.predict(obs)
            i_s, i_i = sqp.last_info, ipo.last_info
            assert i_s["success"] == i_i["success"], (variant, k, i_s, i_i)
            if i_i["success"]:
                # the sqp result is its own (no IPOPT retry), except possibly on the cold start
                assert i_s["fallback_source"] is None or k == 0, (variant, k, i_s)
                prob, P, w_s = sqp.problem, sqp._P, sqp.last_solution()
                g = prob.constraints(w_s, P).full().ravel()
                assert np.all(g <= prob.ubg + 1e-6) and np.all(g >= prob.lbg - 1e-6)
                # same optimal objective on the same NLP (both at tolerance 1e-6)
                J_s = float(prob.cost(w_s, P))
                J_i = float(ipo.problem.cost(ipo.last_solution(), P))
                assert J_s == pytest.approx(J_i, rel=5e-5, abs=1e-8), (variant, k)
                # and the same inputs, unless the hard corridor is active: there the optimum is
                # degenerate and IPOPT's bound relaxation (1e-8) moves it by up to ~0.2 % of
                # the torque range (objective values still agree, checked above)
                e_max = float(np.max(np.abs(prob.lateral(w_s, P).full())))
                if not (variant == "hard" and e_max > env.unwrapped.params.d_safe - 1e-6):
                    np.testing.assert_allclose(sqp.predicted_inputs(), ipo.predicted_inputs(),
                                               atol=1e-3 * limit)
            obs, *_ = env.step(a_i)


@pytest.mark.parametrize("scenario", ["recovery_line", "recovery_circle"])
def test_default_and_ipopt_same_closed_loop(scenario):
    for variant in VARIANTS:
        runs = {}
        for solver in ("sqp", "ipopt"):
            env = make_env(scenario, n_samples=N_SAMPLES)
            runs[solver] = run_episode(env, NMPCPolicy.from_env(env, variant=variant, solver=solver))
        diff = np.max(np.abs(runs["sqp"].log.e_lat - runs["ipopt"].log.e_lat))
        assert diff < 1e-3, (variant, diff)
        assert np.all(np.isfinite(runs["sqp"].log.action))


def test_single_and_multiple_shooting_same_closed_loop():
    runs = {}
    for shooting in ("single", "multiple"):
        env = make_env("recovery_circle", n_samples=60)
        runs[shooting] = run_episode(env, NMPCPolicy.from_env(env, variant="improved",
                                                              shooting=shooting))
    assert np.max(np.abs(runs["single"].log.e_lat - runs["multiple"].log.e_lat)) < 1e-3


@pytest.mark.parametrize("scenario", ["recovery_circle", "nominal_line"])
def test_nmpc_from_observation_equals_nmpc_from_global_state(scenario):
    env = make_env(scenario, n_samples=40)
    base = env.unwrapped
    from_obs = NMPCPolicy.from_env(env, variant="improved")
    from_state = NMPCPolicy.from_env(env, variant="improved")
    obs, _ = env.reset(options={"initial_heading_error": 0.05})
    limit = base.params.torque_limit
    done = False
    while not done:
        a_obs, _ = from_obs.predict(obs)
        tau, info = from_state.solve_global(base.state, *base.reference_window())
        assert info["success"] and from_obs.last_info["success"]
        a_state = np.clip(tau / limit, -1.0, 1.0)
        # float32 observation vs float64 state: agreement far below the torque resolution
        np.testing.assert_allclose(a_obs, a_state, atol=1e-4)
        obs, _, term, trunc, _ = env.step(a_obs)
        done = term or trunc


def test_improved_reenters_corridor_on_recovery_line():
    env = make_env("recovery_line", n_samples=N_SAMPLES)
    res = run_episode(env, NMPCPolicy.from_env(env, variant="improved"))
    d = env.unwrapped.params.d_safe
    e = np.abs(res.log.e_lat)
    assert e[0] > d
    inside = np.nonzero(e <= d)[0]
    assert inside.size > 0
    assert np.all(e[inside[0]:] <= d + 1e-9)  # re-enters and stays
    assert res.metrics["recovery_s"] is not None and res.metrics["recovery_s"] < 2.0
    assert all(i["success"] for i in res.log.policy_info)
