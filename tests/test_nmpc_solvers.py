"""NMPC solvers: the default reaches the IPOPT optimum, same closed loop, obs == global state."""

from __future__ import annotations

import time

import casadi as ca
import gymnasium as gym
import numpy as np
import pytest

import corridor_env  # noqa: F401
from controllers import NMPCPolicy
from controllers.nlp import HESSIAN_AUGMENTATION
from controllers.solvers import DEADLINE_FRACTION
from corridor_env.costs import PAPER_VARIANTS
from corridor_env.dynamics import ACTION_DIM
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
    for variant in PAPER_VARIANTS:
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
    for variant in PAPER_VARIANTS:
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


# ---------------------------------------------------------------- real-time solver behaviour
def test_recovery_transient_needs_no_ipopt_retry():
    """Steps 1 and 2 of the recovery starts, where sqpmethod's QP was indefinite (torques at
    their bounds), are solved by the default solver itself."""
    for scenario in ("recovery_line", "recovery_circle"):
        env = make_env(scenario, n_samples=40)
        res = run_episode(env, NMPCPolicy.from_env(env, variant="improved"))
        statuses = [i["detail"] for i in res.log.policy_info]
        assert statuses[0].startswith("ipopt (cold start)"), statuses[0]
        assert all("; ipopt: " not in s for s in statuses[1:]), statuses[:5]
        assert all(i["success"] and not i["fallback"] for i in res.log.policy_info[1:])


def test_convexified_hessian_changes_only_torques_at_their_bounds():
    """The Hessian sqpmethod gets is the exact one plus kappa |lambda_i| a_i a_i^T (corridor rows)
    on the free variables; rows and columns of the torques on a bound are decoupled with a
    positive diagonal. On the first recovery step the exact Hessian is indefinite (the measured
    cause of the old SQP failures), the convexified one positive definite."""
    env = make_env("recovery_line")
    pol = NMPCPolicy.from_env(env, variant="improved")
    prob = pol.problem
    w_sym = ca.SX.sym("w", prob.n_w)
    lam = ca.SX.sym("lam", prob.n_g)
    J, g = prob.cost(w_sym, prob._P), prob.constraints(w_sym, prob._P)
    exact = ca.Function("H", [w_sym, prob._P, lam], [ca.hessian(J + ca.dot(lam, g), w_sym)[0]])
    jac = ca.Function("A", [w_sym, prob._P], [ca.jacobian(g, w_sym)])
    convex = prob._convexified_hessian(J, g, w_sym, {})
    obs, _ = env.reset()
    pol.predict(obs)
    obs, *_ = env.step(pol.predict(obs)[0])
    P, w1, lam1 = pol._P.copy(), pol.last_solution(), pol._memory[0]["main"].lam_g
    assert np.linalg.eigvalsh(exact(w1, P, lam1).full())[0] < -1e-3
    Pf = np.concatenate([P, prob.theta])  # the runtime parameters after P
    assert np.linalg.eigvalsh(convex(w1, Pf, 1.0, lam1).full())[0] > 0.0
    limit = env.unwrapped.params.torque_limit
    n_tau = ACTION_DIM * prob.N
    point = np.clip(w1, -0.5 * limit, 0.5 * limit)
    point[0], point[3] = limit, -limit  # two torques on their bounds
    A = jac(point, P).full()
    H_exact = exact(point, P, lam1).full() + HESSIAN_AUGMENTATION * A.T @ np.diag(np.abs(lam1)) @ A
    H = convex(point, Pf, 1.0, lam1).full()
    at = np.zeros(prob.n_w, dtype=bool)
    at[[0, 3]] = True
    free = ~at
    np.testing.assert_allclose(H[np.ix_(free, free)], H_exact[np.ix_(free, free)], rtol=1e-10,
                               atol=1e-9)
    assert np.all(H[np.ix_(at, free)] == 0.0) and np.all(np.diag(H)[at] > 0.0)
    assert at[:n_tau].sum() == 2


def test_converged_uses_ipopt_scaling():
    """The KKT test accepts the IPOPT optimum and rejects a perturbed point."""
    env = make_env("recovery_line")
    ipo = NMPCPolicy.from_env(env, variant="improved", solver="ipopt")
    obs, _ = env.reset()
    ipo.predict(obs)
    prob, P = ipo.problem, ipo._P.copy()
    out = prob.step(ipo.last_solution(), P, np.zeros(prob.n_w), np.zeros(prob.n_g)).full().ravel()
    n = prob.n_w
    w, lam_w, lam_g = np.clip(out[:n], prob.lbw, prob.ubw), out[n:2 * n], out[2 * n:2 * n + prob.n_g]
    assert prob.converged(w, P, lam_w, lam_g)
    bad = w.copy()
    bad[5] = 0.5 * bad[5] + 1.0
    assert not prob.converged(bad, P, lam_w, lam_g)


def test_rti_one_iteration_close_to_converged_closed_loop():
    runs = {}
    for solver in ("sqp", "rti"):
        env = make_env("recovery_line", n_samples=N_SAMPLES)
        pol = NMPCPolicy.from_env(env, variant="improved", solver=solver)
        runs[solver] = run_episode(env, pol)
    infos = runs["rti"].log.policy_info
    one = [i["iterations"] == 1 for i in infos[1:]]
    assert sum(one) >= 0.8 * len(one)  # most warm steps: one SQP iteration, and a solution
    assert all(i["success"] for i in infos)
    assert not any(i["detail"] == "Maximum_Iterations_Exceeded" for i in infos)
    diff = np.max(np.abs(runs["sqp"].log.e_lat - runs["rti"].log.e_lat))
    assert diff < 0.01, diff


def _worst_e_lat(scenario: str, solver: str, options: dict, n_samples: int) -> tuple[float, list]:
    env = make_env(scenario, n_samples=n_samples)
    res = run_episode(env, NMPCPolicy.from_env(env, variant="improved", solver=solver),
                      options=options)
    return float(np.max(np.abs(res.log.e_lat))), res.log.policy_info


def test_rti_status_is_honest_and_rti_stays_with_sqp_from_hard_starts():
    """From the start where one real-time iteration per step once left the aisle with success
    reported on every step, and from random starts: an iterate that is not a solution is said so
    and continued (SQP iterations, then the IPOPT retry); RTI's worst |e_lat| stays within 2 cm
    of SQP's."""
    rng = np.random.default_rng(3)
    starts = [("nominal_circle", {"initial_lateral_error": 0.093, "initial_heading_error": 0.261})]
    for scenario in ("nominal_circle", "recovery_line", "recovery_circle"):
        e, psi = rng.uniform(-0.12, 0.12), rng.uniform(-0.3, 0.3)
        starts.append((scenario, {"initial_lateral_error": e, "initial_heading_error": psi}))
    not_converged = 0
    for scenario, options in starts:
        sqp, _ = _worst_e_lat(scenario, "sqp", options, 151)
        rti, infos = _worst_e_lat(scenario, "rti", options, 151)
        assert abs(rti - sqp) <= 0.02, (scenario, options, rti, sqp)
        for info in infos:
            assert not (info["success"] and "Maximum_Iterations_Exceeded" == info["detail"])
            if info["detail"].startswith("RTI_Not_Converged"):
                not_converged += 1
                assert "KKT residual" in info["detail"]
                # the chain went on: more iterations, the IPOPT retry or a fallback
                assert info["iterations"] > 1 or info["fallback"]
    assert not_converged > 0


def test_deadline_out_of_time_applies_the_shifted_previous_plan():
    """With a deployment deadline too small for an IPOPT retry a failed SQP step applies the
    previous plan, shifted, and says so; a deadline that no step meets is flagged on every step;
    nothing raises, the torque stays within its bounds."""
    env = make_env("recovery_line", n_samples=20)
    pol = NMPCPolicy.from_env(env, variant="improved", max_iter=1, deadline_s=1e-6)
    obs, _ = env.reset()
    seen = False
    for k in range(8):
        action, _ = pol.predict(obs)
        info = pol.last_info
        assert np.all(np.abs(action) <= 1.0) and info["deadline_missed"] is True
        if k == 0:  # the cold start runs without a time limit: the first plan exists
            assert info["success"] and "cold start" in info["detail"]
        elif not info["success"]:
            assert "deadline: no time for the IPOPT retry" in info["detail"]
            if info["fallback_source"] == "previous_plan":
                seen = True
        obs, *_ = env.step(action)
    assert seen


class _Slow:
    """A solver call that sleeps 30 ms first (wall time, no CPU time)."""

    def __init__(self, step):
        self.step = step

    def __call__(self, *args):
        time.sleep(0.03)
        return self.step(*args)

    def stats(self):
        return self.step.stats()


def test_deadline_is_wall_time_from_the_call_of_predict(monkeypatch):
    """A step that sleeps (no CPU time) past the deadline is flagged; without a deadline nothing
    is, and time decides nothing."""
    env = make_env("recovery_line", n_samples=20)
    for deadline, flagged in ((0.02, True), (None, False)):
        pol = NMPCPolicy.from_env(env, variant="improved", deadline_s=deadline)
        obs, _ = env.reset()
        obs, *_ = env.step(pol.predict(obs)[0])
        monkeypatch.setattr(pol.problem, "step", _Slow(pol.problem.step))
        pol.predict(obs)
        assert pol.last_info["success"] and pol.last_info["deadline_missed"] is flagged
        monkeypatch.undo()


def test_deadline_is_opt_in_and_bad_solver_options():
    env = make_env("recovery_line")
    dt = env.unwrapped.params.dt
    assert NMPCPolicy.from_env(env).settings.solver.deadline_s is None  # evaluation: none
    assert NMPCPolicy.from_env(env, deadline_s="variant").settings.solver.deadline_s == pytest.approx(
        DEADLINE_FRACTION * dt)
    assert NMPCPolicy.from_env(env, solver="ipopt").settings.solver.deadline_s is None
    with pytest.raises(ValueError, match="deadline"):
        NMPCPolicy.from_env(env, variant="footprint", deadline_s="variant")  # no default deadline
    assert NMPCPolicy.from_env(env, variant="footprint", deadline_s=0.03).settings.solver.deadline_s == 0.03
    assert NMPCPolicy.from_env(env, solver="rti").settings.solver.max_iter == 1
    for bad in (0.0, -1.0, "20ms", float("nan")):
        with pytest.raises(ValueError, match="deadline_s"):
            NMPCPolicy.from_env(env, deadline_s=bad)
    with pytest.warns(DeprecationWarning, match="realtime"), pytest.raises(ValueError, match="realtime"):
        NMPCPolicy.from_env(env, realtime="yes")
    with pytest.raises(ValueError, match="max_iter"):
        NMPCPolicy.from_env(env, solver="rti", max_iter=3)
    with pytest.raises(ValueError, match="compiled"):
        NMPCPolicy.from_env(env, compiled="yes")
    with pytest.warns(DeprecationWarning, match="jit"), pytest.raises(ValueError, match="jit"):
        NMPCPolicy.from_env(env, compiled=True, jit=True)
