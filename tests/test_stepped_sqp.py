"""The stepped SQP (``termination="kkt"``): SQP iterations one per call, stopped by the scaled KKT
test; the body-row variants' default."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from test_codegen import needs_cc, shared_cache  # noqa: F401 - a cache for this module's compiled test

import corridor_env  # noqa: F401
from controllers import NMPCPolicy
from controllers.nlp import CACHE_ENV, NLPProblem
from controllers.nmpc_settings import settings_from_env
from controllers.solvers import TERMINATIONS, SolverOptions
from controllers.variants import VARIANTS, Variant

HORIZON = 6
BODY = {"variant": "improved_footprint", "prediction_horizon": HORIZON, "compiled": False}


def make_env(scenario: str = "hardware_circle", **kw):
    return gym.make("CorridorTracking-v0", scenario=scenario, **kw)


def test_records_and_overrides_choose_the_termination():
    assert TERMINATIONS == ("sqpmethod", "kkt")
    for name, spec in VARIANTS.items():
        assert spec.termination == ("kkt" if spec.body is not None else "sqpmethod"), name
    env = make_env()
    assert settings_from_env(env, "improved").solver.termination == "sqpmethod"
    assert settings_from_env(env, "improved_footprint").solver.termination == "kkt"
    options = settings_from_env(env, "improved_footprint", termination="sqpmethod").solver
    assert options.termination == "sqpmethod"
    assert settings_from_env(env, "improved", termination="kkt").solver.stepped
    assert not settings_from_env(env, "improved", solver="ipopt", termination="kkt").solver.stepped
    for bad in ("scaled", 1, ""):
        with pytest.raises(ValueError, match="termination"):
            SolverOptions(termination=bad)
        with pytest.raises(ValueError, match="termination"):
            settings_from_env(env, "improved", termination=bad)
        with pytest.raises(ValueError, match="termination"):
            Variant("x", VARIANTS["improved"].centre, penalty="improved", termination=bad)


@needs_cc
def test_the_artifact_does_not_depend_on_the_termination(shared_cache, monkeypatch):  # noqa: F811
    """The loop is the policy's: both terminations of one solver use the same compiled artifact."""
    monkeypatch.setenv(CACHE_ENV, str(shared_cache))
    env = make_env()
    kw = {"prediction_horizon": 4, "compiled": True, "max_iter": 1}
    a = NLPProblem(settings_from_env(env, "standard", **kw))
    b = NLPProblem(settings_from_env(env, "standard", termination="kkt", **kw))
    assert a.compiled and a.cache_file is not None and a.cache_file == b.cache_file and not b.built


def _episode(pol, steps: int, scenario: str = "hardware_circle"):
    env = make_env(scenario)
    obs, _ = env.reset(seed=0)
    infos, actions, e_lat = [], [], []
    for _ in range(steps):
        action, _ = pol.predict(obs)
        infos.append(dict(pol.last_info))
        actions.append(action)
        obs, _, _, _, info = env.step(action)
        e_lat.append(info["e_lat"])
    return np.array(actions), infos, np.array(e_lat)


def test_stepped_sqp_stops_at_the_first_iterate_that_passes_the_scaled_test():
    """hardware_circle starts with the body through the outer wall, so body rows are active with
    multipliers near the exact penalty's 1e6: sqpmethod's unscaled test runs 4-7 iterations per
    step, the stepped SQP stops as soon as the scaled KKT test passes (1-3), every step solved.
    That test scales the objective by 100 / |grad J|_inf (IPOPT's scaling), and the body slack's
    linear weight makes |grad J|_inf 1e6: the torques it accepts differ from sqpmethod's by up to
    0.4 N m (of 5), the closed loop's e_lat by less than 1 mm over these 1.5 s."""
    env = make_env()
    stepped = NMPCPolicy.from_env(env, **BODY)
    plain = NMPCPolicy.from_env(env, termination="sqpmethod", **BODY)
    assert stepped.problem.settings.solver.max_iter == 1 and stepped.settings.solver.max_iter == 50
    a_s, i_s, e_s = _episode(stepped, 30)
    a_p, i_p, e_p = _episode(plain, 30)
    assert all(i["success"] and i["fallback_source"] is None for i in i_s[1:] + i_p[1:])
    it_s = [i["iterations"] for i in i_s[1:]]
    it_p = [i["iterations"] for i in i_p[1:]]
    assert min(it_s) >= 1 and max(it_s) <= 3 and min(it_p) >= 4  # the point of the stepped SQP
    assert all(i["detail"].startswith("Solve_Succeeded (scaled KKT") for i in i_s[1:])
    limit = env.unwrapped.params.torque_limit
    np.testing.assert_allclose(a_s * limit, a_p * limit, rtol=0, atol=0.5)
    np.testing.assert_allclose(e_s, e_p, rtol=0, atol=1e-3)


def _force_not_converged(monkeypatch, pol):
    """From now on the main problem's iterates never pass the KKT test."""
    monkeypatch.setattr(pol.problem, "kkt_status", lambda *a, **k: (False, "forced"))


def _warm_policy(**kw):
    """A stepped policy three steps into hardware_circle, and the observation of the next step."""
    env = make_env()
    pol = NMPCPolicy.from_env(env, **BODY, **kw)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, *_ = env.step(pol.predict(obs)[0])
    return env, pol, obs


def test_stepped_sqp_stops_at_max_iter_then_retries(monkeypatch):
    env, pol, obs = _warm_policy(max_iter=4)
    calls = []
    solve = pol._solve
    monkeypatch.setattr(pol, "_solve", lambda *a: calls.append(a[0]) or solve(*a))
    _force_not_converged(monkeypatch, pol)
    action, _ = pol.predict(obs)
    info = pol.last_info
    main = [c for c in calls if c is pol.problem]
    if "zero step" not in info["detail"]:
        assert len(main) == 4 and "iteration limit reached (4)" in info["detail"]
    # the chain goes on: the IPOPT retry solves the step
    assert info["success"] and info["fallback_source"] == "ipopt" and np.all(np.abs(action) <= 1)
    assert len(calls) == len(main) + 1 and "; ipopt: " in info["detail"]


def test_stepped_sqp_stops_on_a_zero_step(monkeypatch):
    """A call that returns its own starting point ends the iterations (the next would too)."""
    env, pol, obs = _warm_policy()
    solve = pol._solve
    calls = []

    def stuck(prob, P, guess, state=None):
        res = solve(prob, P, guess, state)
        calls.append(prob)
        if prob is pol.problem and len(calls) > 1:  # from the second call on: no step
            res.w, res.success = guess[0].copy(), False
        return res

    monkeypatch.setattr(pol, "_solve", stuck)
    _force_not_converged(monkeypatch, pol)
    pol.predict(obs)
    info = pol.last_info
    assert "zero step after 2 iterations" in info["detail"]
    assert [c is pol.problem for c in calls] == [True, True, False]  # two calls, then IPOPT


def test_stepped_sqp_stops_iterating_at_the_deployment_deadline(monkeypatch):
    """With a deadline the loop stops once it has passed: the step is flagged, the retry is
    skipped, the shifted previous plan is applied, and the next step iterates on from the
    interrupted iterate (its warm start), with the plan kept for the fallback."""
    # a deadline no step of this test reaches: only the patched _time_left runs out
    env, pol, obs = _warm_policy(deadline_s=60.0)
    limit = env.unwrapped.params.torque_limit
    plan = pol.predicted_inputs()
    _force_not_converged(monkeypatch, pol)
    monkeypatch.setattr(pol, "_time_left", lambda: 0.0)
    action, _ = pol.predict(obs)
    info = pol.last_info
    assert "deadline: no time for SQP iteration 2" in info["detail"]
    assert info["iterations"] == 1 and info["deadline_missed"] is True and not info["success"]
    assert info["fallback_source"] == "previous_plan" and np.all(np.abs(action) <= 1)
    np.testing.assert_allclose(action * limit, plan[1], rtol=0, atol=limit * 1e-7)  # float32 action
    warm = next(iter(pol._memory[0].values()))
    assert warm.plan is not None and not np.array_equal(warm.w[:2], warm.plan[0][:2])
    np.testing.assert_array_equal(warm.plan[0][:2 * (HORIZON - 2)], plan[2:].ravel())
    # a second interruption in a row: still the same plan, shifted once more
    obs, *_ = env.step(action)
    action, _ = pol.predict(obs)
    assert pol.last_info["fallback_source"] == "previous_plan"
    np.testing.assert_allclose(action * limit, plan[2], rtol=0, atol=limit * 1e-7)
    iterate = next(iter(pol._memory[0].values()))
    np.testing.assert_array_equal(iterate.plan[0][:2 * (HORIZON - 3)], plan[3:].ravel())
    # the next step starts from the interrupted iterate, converges and stores a plain solution
    monkeypatch.undo()
    starts = []
    solve = pol._solve
    monkeypatch.setattr(pol, "_solve", lambda prob, P, guess, state=None: starts.append(guess[0].copy())
                        or solve(prob, P, guess, state))
    obs, *_ = env.step(action)
    pol.predict(obs)
    assert pol.last_info["success"] and next(iter(pol._memory[0].values())).plan is None
    np.testing.assert_array_equal(starts[0][:2 * HORIZON], iterate.w[:2 * HORIZON])
    # without a deadline time decides nothing: the same forced step iterates on
    monkeypatch.undo()
    env, free, obs = _warm_policy(max_iter=3)
    _force_not_converged(monkeypatch, free)
    monkeypatch.setattr(free, "_time_left", lambda: 0.0)
    free.predict(obs)
    assert "deadline" not in free.last_info["detail"] and free.last_info["deadline_missed"] is False


def test_rti_of_a_stepped_variant_continues_with_stepped_sqp_iterations():
    env = make_env()
    pol = NMPCPolicy.from_env(env, solver="rti", **BODY)
    extra = [c for c in pol._extra if c.solver == "sqp"]
    assert len(extra) == 1 and pol._extra[extra[0]].settings.solver.max_iter == 1
    _, infos, _ = _episode(pol, 30)
    assert all(i["success"] for i in infos[1:])
    more = [i for i in infos[1:] if i["iterations"] > 1]  # steps that needed more than the RTI
    assert more and all(i["fallback_source"] is None and "; ipopt:" not in i["detail"]
                        and i["detail"].startswith("RTI_Not_Converged") for i in more)


def test_a_plain_failure_after_an_interruption_restarts_from_the_plan(monkeypatch):
    """The interrupted iterate is dropped when the next step fails otherwise: the warm start is the
    plan again (primal and dual), not an iterate chain that never converged."""
    env, pol, obs = _warm_policy(deadline_s=60.0)
    _force_not_converged(monkeypatch, pol)
    monkeypatch.setattr(pol, "_time_left", lambda: 0.0)
    action, _ = pol.predict(obs)
    plan = next(iter(pol._memory[0].values())).plan
    assert plan is not None
    # now a failure that is not an interruption: every solve (the IPOPT retry too) fails
    monkeypatch.setattr(pol, "_time_left", lambda: 60.0)
    solve = pol._solve

    def failing(prob, P, guess, state=None):
        res = solve(prob, P, guess, state)
        res.success = False
        return res

    monkeypatch.setattr(pol, "_solve", failing)
    obs, *_ = env.step(action)
    pol.predict(obs)
    assert not pol.last_info["success"] and pol.last_info["fallback_source"] == "previous_plan"
    warm = next(iter(pol._memory[0].values()))
    assert warm.plan is None
    N = HORIZON
    np.testing.assert_array_equal(warm.w[:2 * (N - 1)], plan[0][2:2 * N])
    np.testing.assert_array_equal(warm.lam_g, plan[2][pol.problem.shift_g])
