"""run_episode with trivial policies: log shapes and consistency, policy info, metrics."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

import corridor_env  # noqa: F401
from corridor_env import dynamics
from corridor_env.metrics import METRIC_KEYS, compute_metrics
from corridor_env.observation import GLOBAL_HEADER
from corridor_env.runner import run_episode

TAU_COLS = slice(len(GLOBAL_HEADER) + 5, len(GLOBAL_HEADER) + 7)   # preview row 0: tau_r_ref, tau_l_ref


class FeedForward:
    """Applies the feed-forward torque of the current reference, read from the observation."""

    def __init__(self, torque_limit: float, solve_time_s: float | None = 0.002, batch_info=False):
        self.torque_limit = torque_limit
        self.solve_time_s = solve_time_s
        self.batch_info = batch_info
        self.calls: list[tuple] = []
        self.last_info = None

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls.append((state, None if episode_start is None else bool(episode_start[0]), deterministic))
        action = np.asarray(observation[TAU_COLS], dtype=np.float64) / self.torque_limit
        if self.solve_time_s is not None:
            info = {"status": "ok", "solve_time_s": self.solve_time_s}
            self.last_info = [info] if self.batch_info else info
        return action.astype(np.float32), (0 if state is None else state + 1)


class Wobble(FeedForward):
    """Feed-forward plus a deterministic out-of-range wobble (exercises clipping)."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        action, state = super().predict(observation, state, episode_start, deterministic)
        return (action + 1.5 * np.array([np.sin(state), np.cos(state)], np.float32)).reshape(1, 2), state


def test_feed_forward_on_the_line_keeps_the_initial_offset():
    env = gym.make("CorridorTracking-v0", scenario="nominal_line", n_samples=50)
    res = run_episode(env, FeedForward(50.0), seed=0)
    log, m = res.log, res.metrics
    n = 50
    assert log.t.shape == (n,) and log.state.shape == (n, 5) and log.reference.shape == (n, 5)
    assert log.e_lat.shape == log.e_lon.shape == log.e_psi.shape == (n,)
    assert log.action.shape == log.torque.shape == (n - 1, 2)
    assert log.reward.shape == log.predict_time_s.shape == (n - 1,)
    assert len(log.policy_info) == n - 1 and not log.terminated
    np.testing.assert_allclose(log.t, np.arange(n) * 0.05)
    np.testing.assert_allclose(log.e_lat, 0.04, atol=1e-9)          # drives parallel to the line
    assert tuple(k for k in m if k in METRIC_KEYS) == METRIC_KEYS
    assert m["latMax"] == pytest.approx(0.04, abs=1e-9) and m["latP95"] == pytest.approx(0.04, abs=1e-9)
    assert m["lonMax"] < 1e-9 and m["psiMax"] < 1e-12
    assert m["viol_pct"] == 0.0 and m["recovery_s"] == 0.0
    assert m["t_ms"] == pytest.approx(2.0)                           # the policy's solve_time_s


@pytest.mark.parametrize("scenario", ["recovery_circle", "hardware_line"])
def test_log_is_consistent_with_the_model_and_the_metrics(scenario):
    env = gym.make("CorridorTracking-v0", scenario=scenario, n_samples=60)
    base = env.unwrapped
    policy = Wobble(base.params.torque_limit)
    res = run_episode(env, policy, seed=0, options={"initial_lateral_error": 0.07})
    log = res.log
    assert log.e_lat[0] == pytest.approx(0.07, abs=1e-4)
    np.testing.assert_allclose(log.torque, np.clip(log.action, -1, 1) * base.params.torque_limit, rtol=1e-12)
    assert np.any(np.abs(log.action) > 1)                              # clipping was exercised
    for k in range(len(log.torque)):
        np.testing.assert_allclose(log.state[k + 1], dynamics.step(log.state[k], log.torque[k], base.params),
                                   rtol=1e-12, atol=1e-14)
        np.testing.assert_array_equal(log.reference[k], base.reference_window(k, 1)[0][0])
    expected = compute_metrics(log.e_lat, log.e_lon, log.e_psi, base.params.d_safe, base.params.dt,
                               [0.002] * len(log.action))
    for key in METRIC_KEYS:
        assert res.metrics[key] == expected[key]
    assert res.metrics["viol_pct"] == pytest.approx(100 * np.mean(np.abs(log.e_lat) > 0.05))
    assert np.all(log.reward <= 0)


def test_policy_protocol_episode_start_state_and_deterministic():
    env = gym.make("CorridorTracking-v0", scenario="recovery_line", n_samples=6)
    policy = FeedForward(50.0)
    run_episode(env, policy, seed=0, deterministic=False)
    assert [c[1] for c in policy.calls] == [True, False, False, False, False]
    assert [c[0] for c in policy.calls] == [None, 0, 1, 2, 3]         # recurrent state threaded through
    assert all(c[2] is False for c in policy.calls)


def test_batch_last_info_and_no_info():
    env = gym.make("CorridorTracking-v0", scenario="recovery_line", n_samples=8)
    res = run_episode(env, FeedForward(50.0, batch_info=True), seed=0)
    assert len(res.log.policy_info) == 7 and res.log.policy_info[0]["status"] == "ok"
    res = run_episode(env, FeedForward(50.0, solve_time_s=None), seed=0)
    assert res.log.policy_info == []
    np.testing.assert_array_equal(res.log.solve_times_s(), res.log.predict_time_s)
    assert res.metrics["t_ms"] == pytest.approx(1e3 * res.log.predict_time_s.mean())


def test_terminated_episode_is_logged():
    env = gym.make("CorridorTracking-v0", scenario="recovery_line", terminate_on_collision=True,
                   initial_lateral_error=0.15)
    res = run_episode(env, FeedForward(50.0), seed=0)
    assert res.log.terminated
    assert res.log.t.shape == (2,) and res.log.action.shape == (1, 2)
    assert res.metrics["viol_pct"] == 100.0 and res.metrics["recovery_s"] is None


# ---------------------------------------------------------------- the predict contract
class _Bare:
    """Returns the action alone, not (action, state)."""

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(2, np.float32)


class _NoKeywords:
    def predict(self, observation):
        return np.zeros(2), None


class _ThreeTorques:
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return np.zeros(3), state


class _NotNumbers:
    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        return "left", state


@pytest.mark.parametrize("policy, expected", [
    (_Bare(), ["_Bare.predict must return (action, state)", "ndarray of shape (2,)", "return action, state"]),
    (_NoKeywords(), ["_NoKeywords.predict(observation)", "stable-baselines3's arguments", "state"]),
    (_ThreeTorques(), ["an action of ndarray of shape (3,)", "must be 2 numbers, shape (2,)"]),
    (_NotNumbers(), ["an action of str", "must be 2 numbers"]),
    (object(), ["has no predict method"]),
])
def test_a_contract_violation_says_what_was_expected_and_what_came_back(policy, expected):
    from corridor_env.runner import PREDICT_CONTRACT, PolicyContractError

    env = gym.make("CorridorTracking-v0", scenario="recovery_line", n_samples=5)
    with pytest.raises(PolicyContractError) as exc:
        run_episode(env, policy, seed=0)
    text = str(exc.value)
    assert PREDICT_CONTRACT in text
    for part in expected:
        assert part in text, text
    assert isinstance(exc.value, ValueError) and isinstance(exc.value, TypeError)


def test_evaluate_names_the_label_the_step_and_the_contract():
    from corridor_env.evaluation import PolicyError, evaluate

    with pytest.raises(PolicyError) as exc:
        evaluate({"mine": lambda env: _Bare()}, ["recovery_line"], n_samples=5, progress=False)
    text = str(exc.value)
    assert "policy 'mine'" in text and "broke the contract at step 0" in text and "(action, state)" in text
    with pytest.raises(PolicyError, match="its factory returned a policy that breaks the contract"):
        evaluate({"mine": lambda env: _NoKeywords()}, ["recovery_line"], n_samples=5, progress=False)


def test_a_one_env_batch_action_and_a_list_pair_are_within_the_contract():
    class Batch:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return np.zeros((1, 2)), state

    class ListPair:
        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return [np.zeros(2), state]

    env = gym.make("CorridorTracking-v0", scenario="recovery_line", n_samples=4)
    for policy in (Batch(), ListPair()):
        assert run_episode(env, policy, seed=0).log.action.shape == (3, 2)
