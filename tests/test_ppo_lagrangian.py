"""PPO-Lagrangian: the multiplier's Adam step, the cost critic, the penalised advantage, saving."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

from controllers.ppo_lagrangian import CostRecorder, PPOLagrangian


class CostEnv(gym.Env):
    """Episodes of ``length`` steps, reward 0, ``info["contact_cost"]`` = 1 on every step when the
    action's first entry is positive (or always / never), else 0."""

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
        return np.zeros(2, np.float32), 0.0, False, self.k >= self.length, {"contact_cost": cost}


def _model(always, **kw):
    venv = VecNormalize(DummyVecEnv([lambda: CostEnv(10, always)] * 2), norm_reward=False)
    return PPOLagrangian("MlpPolicy", venv, n_steps=20, batch_size=20, n_epochs=1, device="cpu", seed=0, **kw)


def test_multiplier_is_an_adam_step_on_minus_lambda_times_the_constraint_violation():
    model = _model(True, cost_limit=2.0, lagrange_lr=0.1, lagrange_init=0.5)
    # Adam's first step moves a parameter by lr in the direction of -sign(gradient)
    assert model.update_lagrange(10.0) == pytest.approx(0.6, abs=1e-6)      # J_c > d: rises
    model2 = _model(True, cost_limit=2.0, lagrange_lr=0.1, lagrange_init=0.5)
    assert model2.update_lagrange(0.0) == pytest.approx(0.4, abs=1e-6)      # J_c < d: falls
    model3 = _model(True, cost_limit=2.0, lagrange_lr=1.0, lagrange_init=0.5)
    assert model3.update_lagrange(0.0) == 0.0                                # clamped at 0


def test_multiplier_rises_above_and_falls_below_the_budget_during_learning():
    up = _model(True, cost_limit=2.0, lagrange_lr=0.05)
    up.learn(120)
    costs = [c for _, c, _ in up.lagrange_history]
    lams = [lam for *_, lam in up.lagrange_history]
    assert costs and all(c == pytest.approx(10.0) for c in costs)            # every step costs 1
    assert np.all(np.diff([0.001, *lams]) > 0)
    down = _model(False, cost_limit=4.0, lagrange_lr=0.05, lagrange_init=1.0)
    down.learn(120)
    lams = [lam for *_, lam in down.lagrange_history]
    assert lams[0] < 1.0 and np.all(np.diff(lams) <= 0)


class _Snapshot(PPOLagrangian):
    def train(self):
        buf = self.rollout_buffer
        self.snap = (buf.advantages.copy(), (buf.returns - buf.values).copy(),
                     self._cost_advantages_raw.copy())
        super().train()


def test_penalised_advantage_combines_standardised_reward_and_centred_cost_advantages():
    venv = VecNormalize(DummyVecEnv([lambda: CostEnv(10, None)] * 2), norm_reward=False)
    model = _Snapshot("MlpPolicy", venv, n_steps=20, batch_size=20, n_epochs=1, device="cpu", seed=0,
                      lagrange_init=3.0, lagrange_lr=0.0)
    model.learn(40)
    combined, a_r, a_c = model.snap
    assert a_c.std() > 0                                   # the random policy pays cost on some steps
    a_r = (a_r - a_r.mean()) / (a_r.std() + 1e-8)
    np.testing.assert_allclose(combined, (a_r - 3.0 * (a_c - a_c.mean())) / 4.0, rtol=1e-4, atol=1e-5)


class ScaledCostEnv(CostEnv):
    """CostEnv with every cost multiplied by ``scale`` (a cost advantage of that spread)."""

    def __init__(self, scale: float) -> None:
        super().__init__(10, None)
        self.scale = scale

    def step(self, action):
        obs, r, term, trunc, info = super().step(action)
        return obs, r, term, trunc, {"contact_cost": self.scale * info["contact_cost"]}


@pytest.mark.parametrize("scale", [100.0, 0.01])
def test_standardised_cost_advantage_is_divided_by_its_spread_above_one(scale):
    venv = VecNormalize(DummyVecEnv([lambda: ScaledCostEnv(scale)] * 2), norm_reward=False)
    model = _Snapshot("MlpPolicy", venv, n_steps=20, batch_size=20, n_epochs=1, device="cpu", seed=0,
                      lagrange_init=3.0, lagrange_lr=0.0, cost_advantage="standardise")
    model.learn(40)
    combined, a_r, a_c = model.snap
    a_r = (a_r - a_r.mean()) / (a_r.std() + 1e-8)
    centred = a_c - a_c.mean()
    spread = centred.std()
    assert (spread > 1.0) == (scale > 1.0)             # large costs spread above one cost unit
    np.testing.assert_allclose(combined, (a_r - 3.0 * centred / max(spread, 1.0)) / 4.0,
                               rtol=1e-4, atol=1e-5)
    if scale > 1.0:                                      # not the centred-only form
        assert not np.allclose(combined, (a_r - 3.0 * centred) / 4.0, rtol=1e-3, atol=1e-3)


def test_cost_critic_learns_the_discounted_cost_return():
    model = _model(True, cost_limit=100.0, gamma=0.5, gae_lambda=1.0, learning_rate=3e-3)
    model.learn(2000)
    # every step costs 1 with gamma 0.5: V_c is about 2 (1 + 0.5 + 0.25 ...) away from the end
    v = model._cost_values(np.zeros((1, 2), np.float32))[0]
    assert 1.3 < v < 2.2


def test_recorder_sits_below_vecnormalize_once():
    model = _model(True)
    model.learn(40)
    assert isinstance(model.env, VecNormalize) and isinstance(model.env.venv, CostRecorder)
    model.learn(40, reset_num_timesteps=False)
    assert not isinstance(model.env.venv.venv, CostRecorder)


def test_learning_rate_has_a_floor():
    model = _model(True, learning_rate=lambda p: 1e-3 * p, lr_floor=0.1)
    assert model.lr_schedule(1.0) == pytest.approx(1e-3)
    assert model.lr_schedule(0.0) == pytest.approx(1e-4)


def test_multiplier_and_cost_critic_are_saved_and_bad_settings_rejected(tmp_path):
    model = _model(True, cost_limit=1.0, lagrange_lr=0.05)
    model.learn(40)
    model.save(tmp_path / "m.zip")
    again = PPOLagrangian.load(tmp_path / "m.zip", device="cpu")
    assert again.lagrange == pytest.approx(model.lagrange) and again.cost_limit == 1.0
    assert again.cost_advantage == "centre"
    scaled = _model(True, cost_advantage="standardise")
    scaled.save(tmp_path / "s.zip")
    assert PPOLagrangian.load(tmp_path / "s.zip", device="cpu").cost_advantage == "standardise"
    typo = PPOLagrangian.load(tmp_path / "s.zip", env=scaled.get_env(), device="cpu",
                              cost_advantage="standardize")
    with pytest.raises(ValueError, match="cost_advantage"):
        typo.learn(40)
    for p, q in zip(model.cost_critic.parameters(), again.cost_critic.parameters(), strict=True):
        assert th.equal(p, q)
    for bad in ({"cost_limit": -1.0}, {"lagrange_lr": float("nan")}, {"lagrange_init": True},
                {"lr_floor": 2.0}, {"cost_key": ""}, {"cost_net_arch": ()},
                {"cost_advantage": "scale"}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            _model(True, **bad)
