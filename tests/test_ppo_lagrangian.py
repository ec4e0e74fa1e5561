"""PPO-Lagrangian: the dual step, the reward shaping and the multiplier during learning."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from corridor_nmpc.ppo_lagrangian import CostShaping, PPOLagrangian, dual_update


class CostEnv(gym.Env):
    """Episodes of ``length`` steps, reward 0, ``info["cost"]`` = 1 on every step when the action's
    first entry is positive, else 0 (so ``cost_rate`` of the random policy is about 1/2)."""

    def __init__(self, length: int = 10, always: bool | None = None) -> None:
        self.observation_space = spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)
        self.length, self.always, self.k = length, always, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.k = 0
        return np.zeros(2, np.float32), {}

    def step(self, action):
        self.k += 1
        cost = float(action[0] > 0) if self.always is None else float(self.always)
        return np.zeros(2, np.float32), 0.0, False, self.k >= self.length, {"cost": cost}


def test_dual_update_rises_above_and_falls_below_the_budget():
    assert dual_update(1.0, mean_cost=30.0, cost_limit=5.0, lr=0.01) == pytest.approx(1.25)
    assert dual_update(1.0, mean_cost=0.0, cost_limit=5.0, lr=0.01) == pytest.approx(0.95)
    assert dual_update(0.01, mean_cost=0.0, cost_limit=5.0, lr=0.01) == 0.0  # projected onto >= 0
    assert dual_update(1.0, mean_cost=5.0, cost_limit=5.0, lr=0.01) == 1.0
    assert dual_update(1.0, mean_cost=1e6, cost_limit=5.0, lr=0.01, lagrange_max=3.0) == 3.0


def _model(always, **kw):
    venv = VecNormalize(DummyVecEnv([lambda: CostEnv(10, always)] * 2), norm_reward=False)
    return PPOLagrangian("MlpPolicy", venv, n_steps=20, batch_size=20, n_epochs=1, device="cpu", **kw)


def test_multiplier_rises_when_the_episode_cost_exceeds_the_budget():
    model = _model(True, cost_limit=2.0, lagrange_lr=0.1)
    model.learn(120)
    costs = [c for _, c, _ in model.lagrange_history]
    assert costs and all(c == pytest.approx(10.0) for c in costs)  # every step costs 1
    lams = [lam for *_, lam in model.lagrange_history]
    assert np.all(np.diff([0.0, *lams]) > 0) and lams[-1] == pytest.approx(0.8 * len(lams))


def test_multiplier_falls_when_the_episode_cost_is_below_the_budget():
    model = _model(False, cost_limit=4.0, lagrange_lr=0.1, lagrange_init=1.0)
    model.learn(120)
    lams = [lam for *_, lam in model.lagrange_history]
    assert lams[0] == pytest.approx(0.6) and lams[-1] == 0.0 and np.all(np.diff(lams) <= 0)


def test_shaping_sits_below_vecnormalize_and_subtracts_lambda_cost():
    model = _model(True, lagrange_init=2.5)
    model.learn(40)
    assert isinstance(model.env, VecNormalize) and isinstance(model.env.venv, CostShaping)
    shaping = model.env.venv
    shaping.reset()
    shaping.step_async(np.zeros((2, 1)))
    _, rewards, _, infos = shaping.step_wait()
    np.testing.assert_allclose(rewards, -model.lagrange * np.array([i["cost"] for i in infos]))
    model.learn(40, reset_num_timesteps=False)  # not wrapped twice
    assert not isinstance(model.env.venv.venv, CostShaping)


def test_multiplier_is_saved_and_bad_settings_rejected(tmp_path):
    model = _model(True, cost_limit=1.0, lagrange_lr=0.05)
    model.learn(40)
    model.save(tmp_path / "m.zip")
    again = PPOLagrangian.load(tmp_path / "m.zip", device="cpu")
    assert again.lagrange == pytest.approx(model.lagrange) and again.cost_limit == 1.0
    for bad in ({"cost_limit": -1.0}, {"lagrange_lr": float("nan")}, {"lagrange_init": True}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            _model(True, **bad)
