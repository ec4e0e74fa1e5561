"""CorridorTracking-v0: actions, observation layout, reward, info, episode end, seeding, checkers, render."""

from __future__ import annotations

import math
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

import corridor_env  # noqa: F401
from corridor_env import dynamics
from corridor_env.costs import get_parameter_set, quadratic, slack
from corridor_env.env import CorridorTrackingEnv
from corridor_env.geometry import chord_headings, tracking_errors, wrap_angle
from corridor_env.observation import GLOBAL_HEADER, PREVIEW_COLUMNS, ROBOT_HEADER
from corridor_env.params import LENGTH_TOL
from corridor_env.paths import ReferencePath

REQUIRED_INFO = {"k", "t", "e_lat", "e_lon", "e_psi", "violation", "cost", "slack", "collision",
                 "state", "reference", "torque", "stage_cost"}
H_G, H_R, C = len(GLOBAL_HEADER), len(ROBOT_HEADER), len(PREVIEW_COLUMNS)


def make(**kw):
    return gym.make("CorridorTracking-v0", **kw)


def random_actions(n: int, seed: int = 0, scale: float = 1.0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-scale, scale, (n, 2)).astype(np.float32)


# ---------------------------------------------------------------- spaces and actions
def test_spaces():
    env = make(scenario="recovery_line")
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert env.observation_space.shape == (H_G + 21 * C,) and env.observation_space.dtype == np.float32
    robot = make(scenario="recovery_line", obs_frame="robot", horizon=5)
    assert robot.observation_space.shape == (H_R + 6 * C,)
    assert (H_G, H_R, C) == (6, 7, 7)


@pytest.mark.parametrize("scenario,action,torque", [
    ("recovery_line", [2.0, -3.0], [50.0, -50.0]),
    ("recovery_line", [0.5, -0.25], [25.0, -12.5]),
    ("recovery_line", [1.0, -1.0], [50.0, -50.0]),
    ("hardware_line", [1.5, 0.2], [5.0, 1.0]),
    ("hardware_circle", [-7.0, 1e9], [-5.0, 5.0]),
])
def test_actions_are_scaled_and_clipped(scenario, action, torque):
    env = make(scenario=scenario)
    env.reset(seed=0)
    X0 = env.unwrapped.state
    _, _, _, _, info = env.step(np.array(action, dtype=np.float64))
    np.testing.assert_allclose(info["torque"], torque, rtol=1e-12)
    # the plant integrates the applied (clipped) torque
    np.testing.assert_allclose(info["state"], dynamics.step(X0, np.array(torque), env.unwrapped.params),
                               rtol=1e-13)


def test_action_types_accepted():
    env = make()
    env.reset(seed=0)
    for a in ([0.1, -0.2], (0.1, -0.2), np.array([0.1, -0.2], np.float32), np.array([0, 1]),
              np.array([[0.1, -0.2]])):
        _, _, _, _, info = env.step(a)
        assert info["torque"].shape == (2,)
    _, _, _, _, info = env.step(np.array([0.3, -0.7], np.float32))
    np.testing.assert_allclose(info["torque"], [15.0, -35.0], rtol=1e-6)


@pytest.mark.parametrize("bad", [[math.nan, 0.0], [0.0, math.inf], [-math.inf, 0.0],
                                 np.array([np.nan, np.nan], np.float32)])
def test_non_finite_actions_raise(bad):
    env = make()
    env.reset(seed=0)
    X = env.unwrapped.state
    with pytest.raises(ValueError, match="finite"):
        env.step(bad)
    np.testing.assert_array_equal(env.unwrapped.state, X)   # nothing happened


@pytest.mark.parametrize("bad", [np.zeros(3), np.zeros(1), 0.5, np.zeros((2, 2)), [[0.1], [0.2], [0.3]]])
def test_wrong_action_shape_raises(bad):
    env = make().unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(bad)


# ---------------------------------------------------------------- info, cost, reward
def test_info_keys_at_reset_and_step():
    env = make(scenario="recovery_circle")
    _, info = env.reset(seed=0)
    assert REQUIRED_INFO <= set(info)
    assert info["k"] == 0 and info["t"] == 0.0 and info["stage_cost"] == 0.0
    np.testing.assert_array_equal(info["torque"], [0.0, 0.0])
    for k in range(1, 4):
        _, _, _, _, info = env.step(np.zeros(2, np.float32))
        assert REQUIRED_INFO <= set(info)
        assert info["k"] == k and info["t"] == pytest.approx(k * 0.05)
        assert isinstance(info["violation"], (bool, np.bool_))
        assert isinstance(info["collision"], (bool, np.bool_))
        assert info["state"].shape == (5,) and info["reference"].shape == (5,)
        np.testing.assert_array_equal(info["state"], env.unwrapped.state)
        np.testing.assert_array_equal(info["reference"], env.unwrapped.reference_window(k, 1)[0][0])
    # info arrays are copies: mutating them does not touch the env
    info["state"][:] = 99.0
    assert not np.any(env.unwrapped.state == 99.0)


def _check_corridor_info(info, d_safe=0.05, clearance=0.10):
    """The env's contract (CorridorTrackingEnv doc): the boolean checks and ``cost`` allow
    LENGTH_TOL of round-off beyond the bound, ``slack`` is the exact excess."""
    a = abs(info["e_lat"])
    assert info["cost"] >= 0.0
    assert info["violation"] == (a > d_safe + LENGTH_TOL)
    assert info["cost"] == (1.0 if a > d_safe + LENGTH_TOL else 0.0)
    assert info["slack"] == pytest.approx(max(0.0, a - d_safe), abs=1e-15)
    assert info["collision"] == (a > clearance + LENGTH_TOL)


@settings(max_examples=40, deadline=None)
@given(st.floats(-0.2, 0.2), st.floats(-0.1, 0.1), st.sampled_from(["recovery_line", "recovery_circle"]))
@example(-0.05, 0.0, "recovery_line")  # a start on the bound: |e_lat| = d_safe + 1e-17 (round-off)
@example(0.0500001, 0.0, "recovery_line")  # 1e-7 beyond it: a violation
def test_cost_violation_slack_collision(e_lat0, e_psi0, scenario):
    env = make(scenario=scenario, n_samples=6)
    _, info = env.reset(options={"initial_lateral_error": e_lat0, "initial_heading_error": e_psi0})
    _check_corridor_info(info)
    for a in random_actions(5, seed=int(abs(e_lat0) * 1e6)):
        _, _, _, _, info = env.step(a)
        _check_corridor_info(info)


def test_cost_is_zero_inside_the_corridor_on_a_nominal_run():
    env = make(scenario="nominal_line", n_samples=40)
    _, info = env.reset(seed=0)
    costs = [info["cost"]]
    truncated = False
    while not truncated:   # feed-forward torque (zero on the line) keeps e_lat at 0.04 < d_safe
        _, _, _, truncated, info = env.step(np.zeros(2))
        costs.append(info["cost"])
        assert info["e_lat"] == pytest.approx(0.04, abs=1e-9)
    assert costs == [0.0] * 40


def _stage_cost(env, info_prev, info):
    """The improved NMPC's stage cost at (X_{k+1}, tau_k), from costs.py and the info alone."""
    base = env.unwrapped
    pset = get_parameter_set(base.scenario.parameter_set)
    k = info["k"]
    tau_ref = base.reference_window(k - 1, 1)[1][0]
    ref_states, _ = base.reference_window(k, 2)
    heading = chord_headings(ref_states[:, :2])[0]
    e_lat, _, _ = tracking_errors(info["state"], ref_states[0, :2], heading)
    S = float(slack(e_lat, base.params.d_safe))
    pen = pset.penalty("improved")
    return (quadratic(info["state"] - ref_states[0], pset.weights.Q)
            + quadratic(info["torque"] - tau_ref, pset.weights.R) + (pen(S) if S > 0 else 0.0))


@pytest.mark.parametrize("scenario", ["recovery_circle", "recovery_line", "hardware_circle"])
@pytest.mark.parametrize("scale", [1e-3, 0.5])
def test_reward_is_minus_scaled_improved_stage_cost(scenario, scale):
    env = make(scenario=scenario, reward_scale=scale)
    _, info = env.reset(seed=0)
    penalised = 0
    for a in random_actions(25, seed=1, scale=1.2):
        prev = info
        _, reward, _, _, info = env.step(a)
        expected = _stage_cost(env, prev, info)
        assert info["stage_cost"] == pytest.approx(expected, rel=1e-12, abs=1e-12)
        assert reward == pytest.approx(-scale * expected, rel=1e-12, abs=1e-15)
        penalised += info["slack"] > 0
    assert penalised > 0   # the slack penalty term was exercised


def test_reward_by_hand_simulation_weights():
    """One step, the docs/formulation.md §4 simulation weights typed in: Q, R, and the improved penalty."""
    env = make(scenario="recovery_line", initial_lateral_error=0.2)
    env.reset(seed=0)
    _, reward, _, _, info = env.step(np.array([0.2, 0.1]))
    dX = info["state"] - info["reference"]
    Q, R = [150, 200, 150, 8, 2], [0.01, 0.01]
    S = abs(info["e_lat"]) - 0.05
    assert S > 0
    stage = (sum(q * d * d for q, d in zip(Q, dX, strict=True))
             + sum(r * t * t for r, t in zip(R, info["torque"], strict=True))   # tau_ref = 0 on a line
             + 200 * S + 5e4 * S**2 + 5e4 * 500 * S**3)
    assert reward == pytest.approx(-1e-3 * stage, rel=1e-12)


# ---------------------------------------------------------------- episode end
@pytest.mark.parametrize("scenario,samples", [("nominal_line", 631), ("recovery_circle", 631),
                                              ("hardware_line", 1280)])
def test_truncation_after_the_scenarios_samples(scenario, samples):
    env = make(scenario=scenario)
    env.reset(seed=0)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        _, _, terminated, truncated, info = env.step(np.zeros(2, np.float32))
        steps += 1
        assert steps <= samples
    assert truncated and not terminated
    assert steps == samples - 1 and info["k"] == samples - 1


def test_n_samples_override():
    env = make(scenario="recovery_line", n_samples=3)
    env.reset(seed=0)
    assert not env.step(np.zeros(2))[3]
    assert env.step(np.zeros(2))[3]


def test_terminate_on_collision():
    on = make(scenario="recovery_line", initial_lateral_error=0.15, terminate_on_collision=True)
    _, info = on.reset(seed=0)
    assert info["collision"]
    _, _, terminated, truncated, info = on.step(np.zeros(2))
    assert terminated and info["collision"] and not truncated
    off = make(scenario="recovery_line", initial_lateral_error=0.15)
    off.reset(seed=0)
    _, _, terminated, _, info = off.step(np.zeros(2))
    assert info["collision"] and not terminated
    inside = make(scenario="recovery_line", initial_lateral_error=0.02, terminate_on_collision=True)
    inside.reset(seed=0)
    assert not inside.step(np.zeros(2))[2]


# ---------------------------------------------------------------- seeding
def _rollout(env, seed, n=20):
    obs, info = env.reset(seed=seed)
    out = [obs]
    for a in random_actions(n, seed=5):
        obs, _, _, _, info = env.step(a)
        out.append(obs)
    return np.array(out), info


def test_same_seed_same_episode_and_different_seeds_differ():
    kw = dict(scenario="recovery_circle", initial_error_range=(0.1, 0.05))
    a, ia = _rollout(make(**kw), seed=123)
    b, ib = _rollout(make(**kw), seed=123)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(ia["state"], ib["state"])
    c, _ = _rollout(make(**kw), seed=124)
    assert not np.array_equal(a[0], c[0])
    # unseeded resets continue the seeded stream identically
    e1, e2 = make(**kw), make(**kw)
    e1.reset(seed=7)
    e2.reset(seed=7)
    np.testing.assert_array_equal(e1.reset()[0], e2.reset()[0])


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_seeded_initial_errors_lie_in_the_range(seed):
    env = make(scenario="recovery_line", initial_error_range=(0.1, 0.05))
    _, info = env.reset(seed=seed)
    assert abs(info["e_lat"]) <= 0.1 + 1e-12 and abs(info["e_psi"]) <= 0.05 + 1e-12
    # options override the draw
    _, info = env.reset(seed=seed, options={"initial_lateral_error": 0.03})
    assert info["e_lat"] == pytest.approx(0.03, abs=1e-12)


# ---------------------------------------------------------------- observation
def _rows(obs, header):
    return obs[header:].reshape(-1, C).astype(np.float64)


@pytest.mark.parametrize("scenario", ["recovery_circle", "recovery_line", "hardware_circle"])
def test_global_observation_reconstructs_reference_window_and_state(scenario):
    env = make(scenario=scenario)
    obs, info = env.reset(seed=0)
    base = env.unwrapped
    for i, a in enumerate(random_actions(40, seed=2)):
        if i in (0, 1, 39):
            X = base.state
            ref_states, ref_torques = base.reference_window()
            assert ref_states.shape == (21, 5)
            rows = _rows(obs, H_G)
            # header
            np.testing.assert_allclose(obs[0], wrap_angle(X[2]), atol=1e-6)
            np.testing.assert_allclose(obs[1:3], X[3:5], rtol=1e-6, atol=1e-7)
            np.testing.assert_allclose(obs[3:6], [info["e_lat"], info["e_lon"], info["e_psi"]],
                                       rtol=1e-6, atol=1e-8)
            # preview rows relative to the robot's position, unwrapped heading difference
            np.testing.assert_allclose(rows[:, 0] + X[0], ref_states[:, 0], rtol=1e-6, atol=1e-5)
            np.testing.assert_allclose(rows[:, 1] + X[1], ref_states[:, 1], rtol=1e-6, atol=1e-5)
            np.testing.assert_allclose(rows[:, 2] + X[2], ref_states[:, 2], rtol=1e-6, atol=1e-5)
            np.testing.assert_allclose(rows[:, 3:5], ref_states[:, 3:5], rtol=1e-6, atol=1e-7)
            np.testing.assert_allclose(rows[:, 5:], ref_torques, rtol=1e-6, atol=1e-7)
            assert env.observation_space.contains(obs)
        obs, _, _, _, info = env.step(a)


def test_observation_alone_gives_the_corridor_errors():
    """What the NMPC needs is in the observation: chord headings and e_lat from the preview alone."""
    env = make(scenario="recovery_circle")
    obs, info = env.reset(seed=0)
    for a in random_actions(10, seed=3):
        obs, _, _, _, info = env.step(a)
    rows = _rows(obs, H_G)
    heading = chord_headings(rows[:, :2])      # translation invariant
    k = info["k"]
    np.testing.assert_allclose(heading, env.unwrapped._ref_heading[k:k + 20], atol=2e-5)
    e_lat, e_lon, e_psi = tracking_errors(np.array([0.0, 0.0, obs[0]]), rows[0, :2], heading[0])
    assert e_lat == pytest.approx(info["e_lat"], abs=1e-6)
    assert e_lon == pytest.approx(info["e_lon"], abs=1e-6)
    assert e_psi == pytest.approx(info["e_psi"], abs=2e-5)


class SpeedingUpCircle(ReferencePath):
    """A user path with non-zero feed-forward torques: a circle run at increasing speed."""

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        phi = 0.1 * t + 0.05 * t**2          # omega = 0.1 + 0.1 t, omega_dot = 0.1
        out = np.zeros((t.size, 7))
        out[:, 0], out[:, 1] = 2.0 * np.cos(phi), 2.0 * np.sin(phi)
        out[:, 2] = phi + np.pi / 2
        out[:, 3] = 2.0 * (0.1 + 0.1 * t)
        out[:, 4] = 0.1 + 0.1 * t
        out[:, 5], out[:, 6] = 0.2, 0.1
        return out


@pytest.mark.parametrize("scenario,path", [("recovery_circle", None), ("hardware_line", None),
                                           ("recovery_circle", SpeedingUpCircle())])
def test_robot_frame_observation(scenario, path):
    g, r = make(scenario=scenario, path=path), make(scenario=scenario, path=path, obs_frame="robot")
    og, ig = g.reset(seed=0)
    orb, ir = r.reset(seed=0)
    lim = g.unwrapped.params.torque_limit
    for i, a in enumerate(random_actions(30, seed=4)):
        if i in (0, 29):
            X = g.unwrapped.state
            np.testing.assert_array_equal(X, r.unwrapped.state)
            rg, rr = _rows(og, H_G), _rows(orb, H_R)
            c, s = math.cos(X[2]), math.sin(X[2])
            np.testing.assert_allclose(orb[:H_R], [c, s, X[3], X[4], ir["e_lat"], ir["e_lon"], ir["e_psi"]],
                                       rtol=1e-6, atol=1e-7)
            np.testing.assert_allclose(rr[:, 0], c * rg[:, 0] + s * rg[:, 1], rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(rr[:, 1], -s * rg[:, 0] + c * rg[:, 1], rtol=1e-5, atol=1e-5)
            np.testing.assert_allclose(np.hypot(rr[:, 0], rr[:, 1]), np.hypot(rg[:, 0], rg[:, 1]),
                                       rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(rr[:, 2], wrap_angle(rg[:, 2]), atol=1e-5)
            assert np.all(np.abs(rr[:, 2]) <= math.pi)
            np.testing.assert_allclose(rr[:, 3:5], rg[:, 3:5], rtol=1e-6)
            np.testing.assert_allclose(rr[:, 5:], rg[:, 5:] / lim, rtol=1e-6, atol=1e-9)
            if path is not None:
                assert np.all(np.abs(rg[:, 5:]) > 1.0)    # the torque scaling is exercised
        og, _, _, _, ig = g.step(a)
        orb, _, _, _, ir = r.step(a)


def test_robot_frame_rows_point_ahead_and_wrap():
    """On the line, driving along it: the next reference points are straight ahead (+x body)."""
    env = make(scenario="recovery_line", obs_frame="robot", initial_lateral_error=0.0)
    obs, _ = env.reset(seed=0)
    rows = _rows(obs, H_R)
    np.testing.assert_allclose(rows[:, 0], 0.5 * 0.05 * np.arange(21), atol=1e-6)
    np.testing.assert_allclose(rows[:, 1], 0.0, atol=1e-6)
    # a heading offset of 2 pi is invisible in the robot frame but not in the global one
    env2 = make(scenario="recovery_line", obs_frame="robot", initial_lateral_error=0.0,
                initial_heading_error=2 * math.pi)
    obs2, _ = env2.reset(seed=0)
    np.testing.assert_allclose(obs2, obs, atol=1e-5)
    g = make(scenario="recovery_line", initial_lateral_error=0.0, initial_heading_error=2 * math.pi)
    og, _ = g.reset(seed=0)
    np.testing.assert_allclose(_rows(og, H_G)[:, 2], -2 * math.pi, atol=1e-5)


def test_reference_window_is_a_copy_and_extends():
    env = make(scenario="recovery_line", n_samples=5)
    env.reset(seed=0)
    s, t = env.unwrapped.reference_window(0, 3)
    s[:] = 1e9
    assert env.unwrapped.reference_window(0, 3)[0][0, 0] == 0.0
    far, _ = env.unwrapped.reference_window(2000, 4)   # beyond the cache: extended on demand
    np.testing.assert_allclose(far[:, 3], 0.5)
    assert t.shape == (3, 2)


def test_plant_step_hook_is_used():
    class Frozen(CorridorTrackingEnv):
        def _plant_step(self, X, tau):
            return X.copy()

    env = Frozen(scenario="recovery_line")
    env.reset(seed=0)
    X0 = env.state
    env.step(np.ones(2))
    np.testing.assert_array_equal(env.state, X0)


# ---------------------------------------------------------------- registration, checkers, render
def test_gym_make_without_prior_import_in_a_subprocess():
    code = ("import sys, gymnasium as gym\n"
            "assert 'corridor_env' not in sys.modules\n"
            "env = gym.make('corridor_env:CorridorTracking-v0', scenario='nominal_circle')\n"
            "obs, info = env.reset(seed=0)\n"
            "print(obs.shape[0], type(env.unwrapped).__name__)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == [str(H_G + 21 * C), "CorridorTrackingEnv"]


@pytest.mark.parametrize("frame", ["global", "robot"])
def test_gymnasium_check_env(frame):
    from gymnasium.utils.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(CorridorTrackingEnv(scenario="recovery_circle", obs_frame=frame), skip_render_check=True)
        check_env(CorridorTrackingEnv(scenario="nominal_line", obs_frame=frame, render_mode="rgb_array"))


@pytest.mark.parametrize("frame", ["global", "robot"])
def test_sb3_check_env(frame):
    from stable_baselines3.common.env_checker import check_env

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(CorridorTrackingEnv(scenario="recovery_line", obs_frame=frame), warn=True)


def test_rgb_array_render():
    env = make(scenario="recovery_circle", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.shape[0] > 100 and frame.shape[1] > 100
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3    # something is drawn
    env.step(np.zeros(2))
    assert env.render().shape == frame.shape
    env.close()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert CorridorTrackingEnv().render() is None


def test_renderer_is_built_from_parameters_and_reference():
    """The renderer needs no env: parameters, the reference and its headings, then draw(state, k);
    the env's frame is exactly that renderer's."""
    from corridor_env.render import CorridorRenderer

    env = make(scenario="recovery_line", render_mode="rgb_array", n_samples=50)
    env.reset(seed=0)
    env.step(np.array([0.4, 0.1]))
    base = env.unwrapped
    states, _ = base.reference_window(0, base.n_samples)
    renderer = CorridorRenderer(base.params, states, base.error_headings(0, base.n_samples),
                                title=base.scenario.name)
    mine = renderer.draw(base.state, base.k)
    np.testing.assert_array_equal(mine, env.render())
    moved = base.state + np.array([0.3, 0.0, 0.5, 0.0, 0.0])
    assert not np.array_equal(renderer.draw(moved, base.k), mine)   # the state is drawn
    with pytest.raises(ValueError, match="headings"):
        CorridorRenderer(base.params, states, np.zeros(3))
    renderer.close()
    env.close()


def _naive_obs(env) -> np.ndarray:
    """The observation written the straightforward way (the layout table of the env docstring)."""
    base = env.unwrapped
    X = base.state
    states, torques = base.reference_window()
    rows = np.concatenate([states, torques], axis=1)
    rows[:, 0] -= X[0]
    rows[:, 1] -= X[1]
    rows[:, 2] -= X[2]
    info = base._info(base._errors(), 0.0)
    if base.obs_frame == "global":
        header = [wrap_angle(X[2]), X[3], X[4], info["e_lat"], info["e_lon"], info["e_psi"]]
    else:
        c, s = math.cos(X[2]), math.sin(X[2])
        dx, dy = rows[:, 0].copy(), rows[:, 1].copy()
        rows[:, 0] = c * dx + s * dy
        rows[:, 1] = -s * dx + c * dy
        rows[:, 2] = np.pi - np.mod(np.pi - rows[:, 2], 2.0 * np.pi)
        rows[:, 5:] /= base.params.torque_limit
        header = [c, s, X[3], X[4], info["e_lat"], info["e_lon"], info["e_psi"]]
    return np.concatenate([np.array(header), rows.ravel()]).astype(np.float32)


@pytest.mark.parametrize("frame", ["global", "robot"])
@pytest.mark.parametrize("scenario,path", [("recovery_circle", None), ("hardware_line", None),
                                           ("recovery_circle", SpeedingUpCircle())])
def test_fast_observation_equals_the_straightforward_one(frame, scenario, path):
    """The optimised env.step (buffers, in-place ufuncs) produces the same float32 observation."""
    env = make(scenario=scenario, path=path, obs_frame=frame, initial_heading_error=3.0)
    obs, _ = env.reset(seed=0)
    for a in random_actions(60, seed=6, scale=1.5):
        np.testing.assert_array_equal(obs, _naive_obs(env))
        obs, _, _, _, _ = env.step(a)


def test_boundary_round_off_is_not_a_collision():
    """The recovery start sits exactly on the 0.10 m wall clearance; the first Euler step moves it along
    the 45° line and round-off gives e_lat = 0.1 + 2e-17: on the boundary, not past it."""
    env = gym.make("CorridorTracking-v0", scenario="recovery_line")
    env.reset(seed=0)
    base = env.unwrapped
    tau_ref = base.reference_window(0, 1)[1][0] / base.params.torque_limit
    _, _, _, _, info = env.step(tau_ref)
    assert abs(info["e_lat"]) >= base.params.wall_clearance  # round-off puts it on or past the boundary
    assert abs(info["e_lat"]) - base.params.wall_clearance < 1e-12
    assert not info["collision"] and info["violation"] and info["cost"] == 1.0
    env.reset(options={"initial_lateral_error": 0.1 + 1e-6})
    assert env.step(tau_ref)[4]["collision"]  # a micrometre past the wall is a collision
