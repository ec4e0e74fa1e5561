"""corridor_env.observation: layout names and sizes, encoding (= the env's observation), decoding."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest

import corridor_env  # noqa: F401
from corridor_env import env as env_module
from corridor_env.geometry import offset_curve
from corridor_env.observation import (
    GLOBAL_HEADER,
    OBS_FRAMES,
    PREVIEW_COLUMNS,
    ROBOT_HEADER,
    ROW_SIZE,
    ObservationEncoder,
    decode_global,
    encode_observation,
    header_names,
    header_size,
    obs_size,
)


def test_layout_names_and_sizes():
    assert (len(GLOBAL_HEADER), len(ROBOT_HEADER), ROW_SIZE) == (6, 7, 7)
    assert PREVIEW_COLUMNS[:5] == ("dx_ref", "dy_ref", "dtheta_ref", "v_ref", "omega_ref")
    assert header_names("global") == GLOBAL_HEADER and header_names("robot") == ROBOT_HEADER
    assert [header_size(f) for f in OBS_FRAMES] == [6, 7]
    assert obs_size("global", 20) == 6 + 21 * 7 and obs_size("robot", 5) == 7 + 6 * 7
    # the env's names are the same objects (one layout)
    assert env_module.GLOBAL_HEADER is GLOBAL_HEADER and env_module.PREVIEW_COLUMNS is PREVIEW_COLUMNS
    for frame in OBS_FRAMES:
        env = gym.make("CorridorTracking-v0", obs_frame=frame, horizon=7)
        assert env.observation_space.shape == (obs_size(frame, 7),)


def test_bad_frame_and_rows_raise():
    with pytest.raises(ValueError, match="obs_frame"):
        header_size("body")
    with pytest.raises(ValueError, match="obs_frame"):
        ObservationEncoder("body", 3, 50.0)
    with pytest.raises(ValueError, match="ref_rows"):
        encode_observation("global", np.zeros(5), np.zeros(3), np.zeros((4, 5)), 50.0)


@pytest.mark.parametrize("frame", OBS_FRAMES)
@pytest.mark.parametrize("scenario", ["recovery_circle", "hardware_line", "s_curve"])
def test_encode_observation_is_the_env_observation(frame, scenario):
    env = gym.make("CorridorTracking-v0", scenario=scenario, obs_frame=frame, horizon=6,
                   initial_heading_error=3.0)
    obs, info = env.reset(seed=0)
    base = env.unwrapped
    rng = np.random.default_rng(3)
    for _ in range(15):
        states, torques = base.reference_window()
        rows = np.concatenate([states, torques], axis=1)
        mine = encode_observation(frame, base.state, (info["e_lat"], info["e_lon"], info["e_psi"]),
                                  rows, base.params.torque_limit)
        np.testing.assert_array_equal(mine, obs)
        obs, _, _, _, info = env.step(rng.uniform(-1, 1, 2))


def test_decode_global_gives_the_reference_relative_to_the_robot():
    env = gym.make("CorridorTracking-v0", scenario="recovery_circle", horizon=5)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        obs, *_ = env.step(np.array([0.3, -0.1]))
    base = env.unwrapped
    X = base.state
    states, torques = base.reference_window()
    dec = decode_global(obs.astype(np.float64))
    assert dec.theta == pytest.approx(math.remainder(X[2], 2 * math.pi), abs=1e-6)
    assert (dec.v, dec.omega) == pytest.approx((X[3], X[4]), abs=1e-6)
    assert dec.rows.shape == (6, ROW_SIZE)
    np.testing.assert_allclose(dec.rows[:, 0] + X[0], states[:, 0], atol=1e-5)
    np.testing.assert_allclose(dec.rows[:, 1] + X[1], states[:, 1], atol=1e-5)
    np.testing.assert_allclose(dec.rows[:, 2] + X[2], states[:, 2], atol=1e-5)
    np.testing.assert_allclose(dec.rows[:, 3:5], states[:, 3:5], atol=1e-6)
    np.testing.assert_allclose(dec.rows[:, 5:], torques, rtol=1e-6)
    two = decode_global(obs, 2)
    assert two.rows.shape == (2, ROW_SIZE)
    np.testing.assert_array_equal(two.rows, dec.rows[:2])


def test_offset_curve_is_on_the_left_normal():
    states = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    heading = np.array([0.0, math.pi / 2, math.pi])
    pts = offset_curve(states, heading, 0.5)
    np.testing.assert_allclose(pts, [[0.0, 0.5], [0.5, 0.0], [1.0, 0.5]], atol=1e-15)
