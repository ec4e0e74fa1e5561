"""RL baselines: training smoke runs, RLPolicy save/load, one runner and evaluate_policy for all."""

import json
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

import corridor_env  # noqa: F401
from controllers import KanayamaPolicy, NMPCPolicy, RLPolicy
from corridor_env.metrics import METRIC_KEYS
from corridor_env.runner import run_episode
from corridor_env.wrappers import LogCostReward, RandomTrackingEnv

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import train_rl  # noqa: E402


@pytest.fixture(scope="module")
def ppo_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("ppo")
    assert train_rl.main(["--algo", "ppo", "--timesteps", "256", "--out", str(out), "--n-envs", "2",
                          "--eval-freq", "256", "--no-progress", "--hp", "n_steps=64",
                          "--horizon", "5", "--n-samples", "40"]) == 0
    return out


def test_ppo_smoke_training_writes_everything(ppo_dir):
    for name in ("model.zip", "vecnormalize.pkl", "env_kwargs.json", "algo.json", "hyperparams.json",
                 "curve.csv", "curve.png"):
        assert (ppo_dir / name).is_file(), name
    record = json.loads((ppo_dir / "hyperparams.json").read_text())
    assert record["algo"] == "ppo" and record["timesteps_done"] >= 256
    assert record["hyperparams"]["model"]["n_steps"] == 64
    assert record["env_kwargs"] == {"horizon": 5, "obs_frame": "robot"}
    assert "--timesteps 256" in record["command"]


def test_sac_smoke_training(tmp_path):
    assert train_rl.main(["--algo", "sac", "--timesteps", "300", "--out", str(tmp_path), "--vec-env", "dummy",
                          "--eval-freq", "300", "--no-progress", "--hp", "learning_starts=100",
                          "--hp", "batch_size=32", "--horizon", "5", "--n-samples", "40"]) == 0
    pol = RLPolicy.load(tmp_path)
    assert pol.algo == "sac" and pol.vecnormalize is not None
    rows = (tmp_path / "curve.csv").read_text().splitlines()
    assert len(rows) >= 2 and rows[0].startswith("timesteps,")


def test_save_load_round_trip_identical_actions(ppo_dir, tmp_path):
    pol = RLPolicy.load(ppo_dir)
    env = pol.make_env("recovery_circle", n_samples=30)
    obs = [env.reset(seed=0)[0]]
    for _ in range(10):
        obs.append(env.step(env.action_space.sample())[0])
    obs = np.stack(obs)
    copy_dir = pol.save(tmp_path / "copy")
    again = RLPolicy.load(copy_dir)
    a1, _ = pol.predict(obs)
    a2, _ = again.predict(obs)
    np.testing.assert_array_equal(a1, a2)
    # the normalisation happens inside: raw model on raw obs differs from the policy's action
    raw, _ = pol.model.predict(obs, deterministic=True)
    assert not np.allclose(np.clip(raw, -1, 1), a1)
    single, _ = again.predict(obs[3])
    np.testing.assert_allclose(single, a2[3], rtol=1e-5, atol=1e-7)  # batched matmul rounding
    assert isinstance(again.last_info, dict) and again.last_info["solve_time_s"] >= 0.0


def test_rl_policy_rejects_mismatched_observations(ppo_dir):
    pol = RLPolicy.load(ppo_dir)
    default_env = gym.make("CorridorTracking-v0", scenario="recovery_line")
    with pytest.raises(ValueError, match="observation"):
        pol.predict(default_env.reset(seed=0)[0])
    with pytest.raises(ValueError, match="directory"):
        RLPolicy.load(ppo_dir / "missing")


def test_rl_policy_non_finite_observation_gives_zero_torque(ppo_dir):
    """Same documented fallback as NMPC and Kanayama: zero torque, status invalid_observation."""
    pol = RLPolicy.load(ppo_dir)
    env = pol.make_env("recovery_line", n_samples=20)
    obs0 = env.reset(seed=0)[0]
    obs1 = env.step(np.array([0.2, 0.1]))[0]
    good, _ = pol.predict(obs0)
    bad = obs0.copy()
    bad[2] = np.nan
    action, _ = pol.predict(bad)
    assert np.all(action == 0.0) and action.shape == good.shape
    info = pol.last_info
    assert info["status"] == "invalid_observation" and not info["success"] and info["fallback"]
    inf = obs1.copy()
    inf[-1] = np.inf
    batch, _ = pol.predict(np.stack([obs0, inf, obs1]))
    assert [i["status"] for i in pol.last_info] == ["ok", "invalid_observation", "ok"]
    np.testing.assert_array_equal(batch[1], 0.0)
    np.testing.assert_allclose(batch[0], good, rtol=1e-5, atol=1e-7)  # batched matmul rounding
    np.testing.assert_allclose(batch[2], pol.predict(obs1)[0], rtol=1e-5, atol=1e-7)


def _controllers(ppo_dir):
    rl = RLPolicy.load(ppo_dir)
    env = gym.make("CorridorTracking-v0", scenario="recovery_line", n_samples=15)
    return [
        ("rl", rl, rl.make_env("recovery_line", n_samples=15)),
        ("nmpc", NMPCPolicy.from_env(env, variant="improved"), env),
        ("kanayama", KanayamaPolicy.from_env(env), env),
    ]


def test_all_controllers_through_the_same_runner(ppo_dir):
    for name, policy, env in _controllers(ppo_dir):
        res = run_episode(env, policy, seed=0)
        assert set(METRIC_KEYS) <= set(res.metrics), name
        assert len(res.log.policy_info) == 14, name
        assert res.metrics["t_ms"] is not None and res.metrics["t_ms"] >= 0.0, name
        assert np.all(np.abs(res.log.action) <= 1.0), name
    states0 = [run_episode(env, pol, seed=0).log.state[0] for _, pol, env in _controllers(ppo_dir)]
    np.testing.assert_allclose(states0[0], states0[1])
    np.testing.assert_allclose(states0[0], states0[2])


def test_sb3_evaluate_policy_on_each(ppo_dir):
    for name, policy, env in _controllers(ppo_dir):
        mean, std = evaluate_policy(policy, Monitor(env), n_eval_episodes=1, deterministic=True)
        assert np.isfinite(mean) and mean < 0.0 and std == 0.0, name


def test_random_tracking_env_draws_are_seeded_and_varied():
    env = RandomTrackingEnv(horizon=3, obs_frame="robot", n_samples=5)
    configs = []
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        assert obs.shape == env.observation_space.shape
        configs.append(info["path_config"])
        lat, psi = env.initial_error_range
        assert abs(info["e_lat"]) <= lat + 1e-9 and abs(info["e_psi"]) <= psi + 1e-6
    assert env.reset(seed=3)[1]["path_config"] == configs[3]
    kinds = {c["scenario"] for c in configs}
    assert kinds == {"recovery_line", "recovery_circle"}
    rates = [c["angular_rate"] for c in configs if "angular_rate" in c]
    assert min(rates) < 0.0 < max(rates)  # both directions
    with pytest.raises(ValueError, match="line_speed"):
        RandomTrackingEnv(line_speed=(0.0, 1.0))
    with pytest.raises(ValueError, match="scenario"):
        RandomTrackingEnv(scenario="recovery_line")


def test_log_cost_reward_is_monotone_in_the_stage_cost():
    env = LogCostReward(RandomTrackingEnv(horizon=3, n_samples=10))
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.zeros(2))
    assert r == pytest.approx(-np.log1p(info["stage_cost"]))
