"""Kanayama et al. (1990) tracking law + inverse-dynamics inner loop (controllers/kanayama.py)."""

import math

import gymnasium as gym
import numpy as np
import pytest

import corridor_env  # noqa: F401
from controllers import KanayamaPolicy
from controllers.kanayama import KANAYAMA_GAINS
from corridor_env.dynamics import inverse_dynamics
from corridor_env.runner import run_episode


def make(scenario="recovery_line", **kw):
    return gym.make("CorridorTracking-v0", scenario=scenario, **kw)


def test_published_gains_are_the_default():
    pol = KanayamaPolicy.from_env(make())
    assert (pol.k_x, pol.k_y, pol.k_theta) == (10.0, 64.0, 16.0) == tuple(KANAYAMA_GAINS.values())
    assert pol.gains == "kanayama1990"
    assert pol.lateral_gains(0.5) == (64.0, 16.0)


def test_torque_limited_rule_is_critically_damped_and_within_yaw_acceleration():
    pol = KanayamaPolicy.from_env(make(), gains="torque_limited")
    p = pol.params
    for v_r in (0.08, 0.5, 1.5):
        k_y, k_theta = pol.lateral_gains(v_r)
        assert k_theta == pytest.approx(2.0 * math.sqrt(k_y))  # K_y = K_theta^2 / 4
        w_n = v_r * math.sqrt(k_y)
        assert 2.0 * w_n**3 * p.wall_clearance / v_r == pytest.approx(pol.yaw_accel_max)


def test_zero_error_commands_the_reference():
    env = make("nominal_circle", initial_lateral_error=0.0)
    pol = KanayamaPolicy.from_env(env)
    obs, info = env.reset(seed=0)
    v_c, w_c = pol.commands(obs)
    ref = info["reference"]
    assert v_c == pytest.approx(ref[3], abs=1e-6)  # float32 observation
    assert w_c == pytest.approx(ref[4], abs=1e-6)


def test_unsaturated_inner_loop_is_deadbeat_on_the_model():
    env = make("nominal_circle", initial_lateral_error=0.002, initial_heading_error=0.001)
    pol = KanayamaPolicy.from_env(env)
    obs, _ = env.reset(seed=0)
    v_c, w_c = pol.commands(obs)
    action, _ = pol.predict(obs)
    assert pol.last_info["status"] == "ok"
    _, _, _, _, info = env.step(action)
    assert info["state"][3] == pytest.approx(v_c, abs=1e-5)
    assert info["state"][4] == pytest.approx(w_c, abs=1e-5)


def test_recovers_into_the_corridor_on_recovery_line_and_stays():
    env = make("recovery_line")
    res = run_episode(env, KanayamaPolicy.from_env(env, gains="torque_limited"), seed=0)
    d_safe = env.unwrapped.params.d_safe
    rec = res.metrics["recovery_s"]
    assert rec is not None and rec < 2.0
    after = res.log.t > rec
    assert np.all(np.abs(res.log.e_lat[after]) <= d_safe)
    assert res.metrics["latP95"] < d_safe
    assert np.all(np.abs(res.log.action) <= 1.0)


def test_published_gains_stay_within_the_torque_limit():
    """The controller's own output (before the env clips) is within the limit, and its
    status is ``saturated`` exactly when the raw inverse-dynamics demand exceeds the limit."""
    env = make("recovery_line", n_samples=60)
    pol = KanayamaPolicy.from_env(env)
    p = pol.params
    obs, _ = env.reset(seed=0)
    flags = []
    for _ in range(59):
        action, _ = pol.predict(obs)
        info = pol.last_info
        assert np.all(np.abs(action) <= 1.0) and np.isfinite(info["solve_time_s"])
        # the raw demand, recomputed from the control law (commands + deadbeat inner loop)
        v_c, w_c = pol.commands(obs)
        row0, row1 = obs[6:13].astype(float), obs[13:20].astype(float)
        raw = inverse_dynamics((row1[3] - row0[3]) / p.dt + (v_c - float(obs[1])) / p.dt,
                               (row1[4] - row0[4]) / p.dt + (w_c - float(obs[2])) / p.dt, p)
        peak = float(np.max(np.abs(raw)))
        saturated = info["status"] == "saturated"
        assert saturated == (peak > p.torque_limit)
        if saturated:  # scaled back onto the limit, ratio of the two wheels kept
            assert float(np.max(np.abs(action))) == pytest.approx(1.0, abs=1e-6)
            np.testing.assert_allclose(action, raw / peak, rtol=1e-5, atol=1e-6)
        else:
            np.testing.assert_allclose(action, raw / p.torque_limit, rtol=1e-5, atol=1e-6)
        flags.append(saturated)
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            break
    assert any(flags)  # the published gains saturate on this robot (see the module doc)


def test_batch_matches_single():
    env = make("recovery_circle")
    pol = KanayamaPolicy.from_env(env)
    obs0, _ = env.reset(seed=0)
    obs1, *_ = env.step(np.array([0.3, -0.2]))
    batch, _ = pol.predict(np.stack([obs0, obs1]))
    assert isinstance(pol.last_info, list) and len(pol.last_info) == 2
    np.testing.assert_array_equal(batch[0], pol.predict(obs0)[0])
    np.testing.assert_array_equal(batch[1], pol.predict(obs1)[0])


def test_bad_input():
    env = make()
    with pytest.raises(ValueError, match="gains"):
        KanayamaPolicy.from_env(env, gains="tuned")
    with pytest.raises(ValueError, match="k_y"):
        KanayamaPolicy.from_env(env, k_y=-1.0)
    with pytest.raises(ValueError, match="k_gain"):  # unknown keyword: ValueError, not TypeError
        KanayamaPolicy.from_env(env, k_gain=1.0)
    for name, bad in (("k_x", "10"), ("k_theta", None), ("k_y", True), ("inner_time_constant", "0.1"),
                      ("inner_time_constant", True), ("inner_time_constant", 0.0)):
        with pytest.raises(ValueError, match=name):
            KanayamaPolicy.from_env(env, **{name: bad})
    with pytest.raises(ValueError, match="horizon"):
        KanayamaPolicy(env.unwrapped.params, True)
    with pytest.raises(ValueError, match="obs_frame"):
        KanayamaPolicy.from_env(make(obs_frame="robot"))
    pol = KanayamaPolicy.from_env(env)
    with pytest.raises(ValueError, match="observation"):
        pol.predict(np.zeros(5))
    obs, _ = env.reset(seed=0)
    obs = obs.copy()
    obs[0] = np.nan
    action, _ = pol.predict(obs)
    assert np.all(action == 0.0) and pol.last_info["fallback"]
