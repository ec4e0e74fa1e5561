"""The env pickles and deep-copies (raw and through ``gym.make``), and a copy steps exactly as the
original would: same RNG state, same plant state (delay buffer, actuator lag), same draws."""

from __future__ import annotations

import copy
import pickle
from types import MappingProxyType

import gymnasium as gym
import numpy as np
import pytest

import corridor_env  # noqa: F401  (registers the env)
from corridor_env.costs import PARAMETER_SETS
from corridor_env.env import CorridorTrackingEnv
from corridor_env.scenarios import SCENARIOS

#: Every source of randomness and every piece of plant state active at once.
EFFECTS = dict(payload_mass=(0.0, 100.0), torque_noise_std=2.0, torque_bias_r=1.0, actuator_lag=0.05,
               input_delay=2, noise_position=0.003, noise_heading=0.01, noise_velocity=0.01,
               noise_yaw_rate=0.01, rolling_resistance=0.01, viscous_friction=2.0, integrator="rk4",
               substeps=2)
CASES = {
    "nominal": dict(scenario="recovery_line"),
    "circle_robot_frame": dict(scenario="recovery_circle", obs_frame="robot", initial_error_range=(0.1, 0.1)),
    "plant_effects": dict(scenario="recovery_line", **EFFECTS),
    "aisle_effects": dict(scenario="aisle_turn", **EFFECTS),
}
COPIES = {"deepcopy": copy.deepcopy, "pickle": lambda e: pickle.loads(pickle.dumps(e))}


def _actions(n: int) -> np.ndarray:
    return np.random.default_rng(7).uniform(-1.2, 1.2, size=(n, 2)).astype(np.float32)


def _rollout(env: gym.Env, actions: np.ndarray) -> list[tuple]:
    out = []
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        out.append((obs, r, term, trunc, info["state"], info["applied_torque"], info["e_lat"]))
    return out


def _assert_same(a: list[tuple], b: list[tuple]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            np.testing.assert_array_equal(u, v)


@pytest.mark.parametrize("name", ["Scenario", "ParameterSet"])
def test_mapping_fields_pickle_and_stay_read_only(name):
    objs = SCENARIOS.values() if name == "Scenario" else PARAMETER_SETS.values()
    for obj in objs:
        for c in (pickle.loads(pickle.dumps(obj)), copy.deepcopy(obj)):
            assert c == obj and c is not obj
            maps = ((c.path_params, c.robot_overrides) if name == "Scenario" else (c.penalties,))
            assert all(isinstance(m, MappingProxyType) for m in maps)


@pytest.mark.parametrize("how", sorted(COPIES))
@pytest.mark.parametrize("case", sorted(CASES))
@pytest.mark.parametrize("wrapped", [False, True], ids=["raw", "gym_make"])
def test_copy_steps_identically(case, how, wrapped):
    kwargs = dict(CASES[case])
    env = gym.make("CorridorTracking-v0", **kwargs) if wrapped else CorridorTrackingEnv(**kwargs)
    env.reset(seed=3)
    _rollout(env, _actions(5))            # mid-episode: delay buffer filled, lag state non-zero
    clone = COPIES[how](env)
    base, twin = env.unwrapped, clone.unwrapped
    assert twin is not base
    assert twin.np_random.bit_generator.state == base.np_random.bit_generator.state
    assert twin.plant._rng is twin.np_random          # the shared generator stays shared
    assert twin.k == base.k
    np.testing.assert_array_equal(twin.state, base.state)
    actions = _actions(40)
    _assert_same(_rollout(clone, actions), _rollout(env, actions))
    # and a new episode from the same seed is the same in both
    o1, _ = env.reset(seed=11)
    o2, _ = clone.reset(seed=11)
    np.testing.assert_array_equal(o1, o2)
    _assert_same(_rollout(clone, actions[:10]), _rollout(env, actions[:10]))


def test_copy_is_independent_of_the_original():
    env = CorridorTrackingEnv("recovery_line", **EFFECTS)
    env.reset(seed=0)
    clone = copy.deepcopy(env)
    before = env.state, env.np_random.bit_generator.state
    _rollout(clone, _actions(10))
    np.testing.assert_array_equal(env.state, before[0])
    assert env.np_random.bit_generator.state == before[1]
    assert env.k == 0 and clone.k == 10


def test_env_that_has_rendered_still_copies():
    env = CorridorTrackingEnv("recovery_line", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    clone = pickle.loads(pickle.dumps(env))
    assert env._renderer is not None and clone._renderer is None
    np.testing.assert_array_equal(clone.render(), frame)
    env.close()
    clone.close()
