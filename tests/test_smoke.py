import gymnasium as gym
import numpy as np

import corridor_env  # noqa: F401


def test_env_steps_to_truncation():
    env = gym.make("CorridorTracking-v0", scenario="nominal_line", n_samples=5)
    obs, info = env.reset(seed=0)
    assert obs.shape == env.observation_space.shape
    steps = 0
    truncated = False
    while not truncated:
        obs, reward, terminated, truncated, info = env.step(np.zeros(2, dtype=np.float32))
        steps += 1
    assert steps == 4
