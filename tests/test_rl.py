"""RL baselines: the training env id, rl-zoo3 training smoke runs, RLPolicy loading (project and zoo
layouts, corrupt directories), one runner and evaluate_policy for all controllers."""

import json
import pickle
import shutil
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import yaml
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.monitor import Monitor

import corridor_env
from controllers import KanayamaPolicy, NMPCPolicy, RLPolicy
from controllers.rl import zip_algo
from corridor_env.metrics import METRIC_KEYS
from corridor_env.runner import run_episode
from corridor_env.training_distribution import RandomTrackingEnv
from corridor_env.wrappers import LogCostReward
from corridor_nmpc import training

ENV_ID = corridor_env.RANDOM_ENV_ID
REPO = Path(__file__).resolve().parents[1]
HYPERPARAMS = REPO / "models" / "hyperparams"


def _tiny_conf(algo: str, out: Path) -> Path:
    """The shipped hyperparameter file of ``algo``, shrunk to a few hundred steps."""
    conf = yaml.safe_load((HYPERPARAMS / f"{algo}.yml").read_text())
    entry = conf[ENV_ID]
    entry["n_timesteps"] = 256
    if algo == "sac":
        entry.update(learning_starts=64, batch_size=32, buffer_size=1000)
    else:
        entry.update(n_steps=64, batch_size=32, n_epochs=1)
    entry["callback"] = [{"corridor_nmpc.training.ValidationCallback": {"eval_freq": 128, "n_episodes": 2}},
                         {"corridor_nmpc.training.WallClockLimit": {"max_minutes": 10}}]
    path = out / f"{algo}.yml"
    path.write_text(yaml.safe_dump(conf))
    return path


def _zoo_train(algo: str, out: Path) -> Path:
    conf = _tiny_conf(algo, out)
    assert training.main(["--algo", algo, "--env", ENV_ID, "--conf-file", str(conf), "--seed", "0",
                          "--eval-freq", "-1", "--num-threads", "1", "--device", "cpu",
                          "-f", str(out / "logs"),
                          "--env-kwargs", "horizon:5", "n_samples:40", "--verbose", "0"]) == 0
    runs = sorted((out / "logs" / algo).glob(f"{ENV_ID}_*"))
    assert len(runs) == 1
    return runs[0]


@pytest.fixture(scope="module")
def ppo_run(tmp_path_factory):
    return _zoo_train("ppo", tmp_path_factory.mktemp("zoo_ppo"))


@pytest.fixture(scope="module")
def ppo_dir(ppo_run, tmp_path_factory):
    """The zoo run re-saved in the project layout."""
    return RLPolicy.load(ppo_run).save(tmp_path_factory.mktemp("ppo_project") / "ppo")


# ------------------------------------------------------------------ the training env id
def test_random_env_is_registered_with_training_defaults():
    env = gym.make(ENV_ID)
    obs, info = env.reset(seed=0)
    inner = env.unwrapped
    assert isinstance(inner, RandomTrackingEnv) and obs.shape == env.observation_space.shape
    assert inner.inner.n_samples >= 631 and inner.inner.obs_frame == "robot" and inner.inner.horizon == 20
    lo, hi = inner.line_speed
    assert lo < 0.5 and lo < 1.5 < hi and hi - 1.5 >= 0.25  # test speeds inside, not at an edge
    vec = gym.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", horizon=4, n_samples=50)
    assert vec.reset(seed=1)[0].shape == (2, 7 + 5 * 7)
    _, r, *_ = env.step(np.zeros(2))
    assert r <= 0.0


def test_random_env_rewards():
    log = RandomTrackingEnv(horizon=3, n_samples=10)
    raw = RandomTrackingEnv(horizon=3, n_samples=10, reward="env")
    log.reset(seed=4)
    raw.reset(seed=4)
    _, r_log, _, _, info = log.step(np.array([0.3, -0.2]))
    _, r_raw, _, _, info_raw = raw.step(np.array([0.3, -0.2]))
    assert info["stage_cost"] == pytest.approx(info_raw["stage_cost"])
    assert r_log == pytest.approx(-np.log1p(info["stage_cost"]))
    assert r_raw == pytest.approx(-raw.inner.reward_scale * info["stage_cost"])
    with pytest.raises(ValueError, match="reward"):
        RandomTrackingEnv(reward="shaped")


def test_random_tracking_env_draws_are_seeded_and_varied():
    env = RandomTrackingEnv(horizon=3, n_samples=5)
    configs = []
    for seed in range(20):
        obs, info = env.reset(seed=seed)
        assert obs.shape == env.observation_space.shape
        configs.append(info["path_config"])
        lat, psi = env.initial_error_range
        assert abs(info["e_lat"]) <= lat + 1e-9 and abs(info["e_psi"]) <= psi + 1e-6
    assert env.reset(seed=3)[1]["path_config"] == configs[3]
    kinds = {c["scenario"] for c in configs}
    assert kinds == {"recovery_line", "recovery_circle", "s_curve"}  # curving aisles by default
    rates = [c["angular_rate"] for c in configs if "angular_rate" in c]
    assert min(rates) < 0.0 < max(rates)  # both directions
    with pytest.raises(ValueError, match="line_speed"):
        RandomTrackingEnv(line_speed=(0.0, 1.0))
    with pytest.raises(ValueError, match="scenario"):
        RandomTrackingEnv(scenario="recovery_line")


def test_validation_draws_are_fixed_and_not_the_training_draws():
    val = RandomTrackingEnv(horizon=3, n_samples=5, validation_episodes=3)
    first = [val.reset()[1] for _ in range(3)]
    again = [val.reset()[1] for _ in range(3)]  # cycles through the same three
    assert [f["path_config"] for f in first] == [a["path_config"] for a in again]
    assert [f["e_lat"] for f in first] == [a["e_lat"] for a in again]
    assert val.reset(options={"validation_index": 4})[1]["path_config"] == first[1]["path_config"]
    assert val.reset(seed=123, options={"validation_index": 0})[1]["path_config"] == first[0]["path_config"]
    train = RandomTrackingEnv(horizon=3, n_samples=5)
    train_configs = [train.reset(seed=s)[1]["path_config"] for s in range(50)]
    assert not any(f["path_config"] in train_configs for f in first)
    other = RandomTrackingEnv(horizon=3, n_samples=5, validation_episodes=3, validation_seed=7)
    assert other.reset()[1]["path_config"] != first[0]["path_config"]
    with pytest.raises(ValueError, match="validation_index"):
        train.reset(options={"validation_index": 0})
    with pytest.raises(ValueError, match="validation_episodes"):
        RandomTrackingEnv(validation_episodes=-1)


def test_validation_case_is_the_reset_draw_as_a_standalone_env():
    val = RandomTrackingEnv(horizon=3, n_samples=5, validation_episodes=4)
    for i in (0, 3):
        obs, info = val.reset(options={"validation_index": i})
        env, seed = val.validation_case(i)
        obs2, info2 = env.reset(seed=seed)
        np.testing.assert_array_equal(obs, obs2)
        assert info2["e_lat"] == info["e_lat"] and env.plant_values == val.inner.plant_values
        assert env.obs_frame == val.inner.obs_frame
    glob, _ = val.validation_case(1, obs_frame="global")
    assert glob.obs_frame == "global"
    with pytest.raises(ValueError, match="index"):
        val.validation_case(-1)
    with pytest.raises(ValueError, match="radius"):
        val.validation_case(0, radius=3.0)
    with pytest.raises(ValueError, match="validation_episodes"):
        RandomTrackingEnv(horizon=3, n_samples=5).validation_case(0)


def test_log_cost_reward_wrapper_matches_the_env_option():
    env = LogCostReward(gym.make("CorridorTracking-v0", scenario="recovery_line", n_samples=10))
    env.reset(seed=0)
    _, r, _, _, info = env.step(np.zeros(2))
    assert r == pytest.approx(-np.log1p(info["stage_cost"]))


def test_eval_env_kwargs_drop_training_only_keys():
    env = RandomTrackingEnv(horizon=4, n_samples=50, heading_reference="tangent")
    assert env.eval_env_kwargs() == {"horizon": 4, "obs_frame": "robot", "heading_reference": "tangent"}
    assert RandomTrackingEnv(**env.config()).config() == env.config()


# ------------------------------------------------------------------ zoo training and loading
def test_zoo_run_directory_has_model_statistics_and_curves(ppo_run):
    params = ppo_run / ENV_ID
    for path in (ppo_run / f"{ENV_ID}.zip", ppo_run / "best_model.zip", ppo_run / "curve.csv",
                 ppo_run / "evaluations.npz", params / "vecnormalize.pkl", params / "best_vecnormalize.pkl",
                 params / "config.yml", params / "args.yml"):
        assert path.is_file(), path
    curve = training.read_curve(ppo_run / "curve.csv")
    assert len(curve["timesteps"]) >= 2 and np.all(np.diff(curve["timesteps"]) > 0)
    assert np.all(curve["val_latP95_mean"] <= curve["val_latP95_max"])
    evals = np.load(ppo_run / "evaluations.npz")
    assert evals["results"].shape == (len(curve["timesteps"]), 2)
    png = training.plot_curves(ppo_run)
    assert png.is_file() and png.stat().st_size > 10_000


def test_rl_policy_reads_zoo_runs(ppo_run):
    for which in ("final", "best"):
        pol = RLPolicy.load(ppo_run, which=which)
        assert pol.algo == "ppo" and pol.vecnormalize is not None
        assert pol.env_kwargs == {"horizon": 5, "obs_frame": "robot"}
        res = run_episode(pol.make_env("recovery_line", n_samples=12), pol, seed=0)
        assert len(res.log.action) == 11
    with pytest.raises(ValueError, match="which"):
        RLPolicy.load(ppo_run, which="last")


@pytest.mark.parametrize("algo", ["sac", "ppo_lagrangian"])
def test_zoo_training_other_algorithms(algo, tmp_path):
    run = _zoo_train(algo, tmp_path)
    pol = RLPolicy.load(run)
    assert pol.algo == algo and zip_algo(run / f"{ENV_ID}.zip") == algo
    if algo == "ppo_lagrangian":
        curve = training.read_curve(run / "curve.csv")
        assert np.isfinite(curve["lagrange"]).all() and pol.model.lagrange >= 0.0


def test_shipped_model_by_name():
    with pytest.raises(ValueError, match="shipped"):
        RLPolicy.load("no_such_model")


def _corrupt(src: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "run"
    shutil.copytree(src, dst)
    return dst


def test_corrupt_zoo_directories_name_the_file(ppo_run, tmp_path):
    d = _corrupt(ppo_run, tmp_path)
    (d / f"{ENV_ID}.zip").unlink()
    with pytest.raises(ValueError, match=f"{ENV_ID}.zip"):
        RLPolicy.load(d)
    shutil.rmtree(d)
    d = _corrupt(ppo_run, tmp_path)
    (d / ENV_ID / "args.yml").write_text("algo: [ppo\n")
    with pytest.raises(ValueError, match="args.yml"):
        RLPolicy.load(d)
    shutil.rmtree(d)
    d = _corrupt(ppo_run, tmp_path)
    (d / ENV_ID / "vecnormalize.pkl").write_bytes(b"not a pickle")
    with pytest.raises(ValueError, match="vecnormalize.pkl"):
        RLPolicy.load(d)
    (d / ENV_ID / "vecnormalize.pkl").write_bytes(pickle.dumps({"a": 1}))
    with pytest.raises(ValueError, match="vecnormalize.pkl"):
        RLPolicy.load(d)
    shutil.rmtree(d)
    d = _corrupt(ppo_run, tmp_path)
    (d / ENV_ID / "vecnormalize.pkl").unlink()
    with pytest.raises(ValueError, match="vecnormalize.pkl"):
        RLPolicy.load(d)
    shutil.rmtree(d)
    d = _corrupt(ppo_run, tmp_path)
    shutil.rmtree(d / ENV_ID)
    with pytest.raises(ValueError, match="args.yml"):
        RLPolicy.load(d)


def test_zip_of_another_algorithm_is_a_value_error(ppo_dir, tmp_path):
    from stable_baselines3 import SAC

    pol = RLPolicy.load(ppo_dir)
    d = tmp_path / "labelled_ppo"
    shutil.copytree(ppo_dir, d)
    SAC("MlpPolicy", pol.make_env("recovery_line", n_samples=5), learning_starts=1, buffer_size=10
        ).save(d / "model.zip")
    with pytest.raises(ValueError, match=r"model\.zip.*sac.*ppo"):
        RLPolicy.load(d)
    (d / "model.zip").write_bytes(b"PK not a zip")
    with pytest.raises(ValueError, match=r"model\.zip"):
        RLPolicy.load(d)


def test_corrupt_project_directories_name_the_file(ppo_dir, tmp_path):
    d = tmp_path / "p"
    shutil.copytree(ppo_dir, d)
    (d / "algo.json").write_text("{algo: ppo")
    with pytest.raises(ValueError, match="algo.json"):
        RLPolicy.load(d)
    (d / "algo.json").write_text(json.dumps({"algo": "dqn"}))
    with pytest.raises(ValueError, match="algo.json"):
        RLPolicy.load(d)
    (d / "algo.json").write_text(json.dumps({"algo": "ppo"}))
    (d / "env_kwargs.json").write_text(json.dumps({"horizon": 7, "obs_frame": "robot"}))
    with pytest.raises(ValueError, match="observations"):
        RLPolicy.load(d)
    (d / "env_kwargs.json").unlink()
    with pytest.raises(ValueError, match="env_kwargs.json"):
        RLPolicy.load(d)
    with pytest.raises(ValueError, match="directory"):
        RLPolicy.load(tmp_path / "missing" / "dir")


# ------------------------------------------------------------------ policy behaviour
def test_save_load_round_trip_identical_actions(ppo_dir, tmp_path):
    pol = RLPolicy.load(ppo_dir)
    env = pol.make_env("recovery_circle", n_samples=30)
    obs = [env.reset(seed=0)[0]]
    for _ in range(10):
        obs.append(env.step(env.action_space.sample())[0])
    obs = np.stack(obs)
    again = RLPolicy.load(pol.save(tmp_path / "copy"))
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


# ------------------------------------------------------------------ callbacks and curves
def test_wall_clock_limit_stops_training():
    from stable_baselines3 import PPO

    with pytest.raises(ValueError, match="max_minutes"):
        training.WallClockLimit(0)
    model = PPO("MlpPolicy", RandomTrackingEnv(horizon=3, n_samples=20), n_steps=32, batch_size=32,
                n_epochs=1, device="cpu")
    model.learn(10_000, callback=training.WallClockLimit(1e-9))
    assert model.num_timesteps < 10_000


def test_read_curve_names_a_bad_file(tmp_path):
    with pytest.raises(ValueError, match="curve.csv"):
        training.read_curve(tmp_path / "curve.csv")
    (tmp_path / "curve.csv").write_text("timesteps,val\n1,abc\n")
    with pytest.raises(ValueError, match="curve.csv"):
        training.read_curve(tmp_path / "curve.csv")


def test_export_run_writes_a_loadable_small_model_dir(ppo_run, tmp_path):
    out = training.export_run(ppo_run, tmp_path / "ppo", which="best")
    for name in ("model.zip", "vecnormalize.pkl", "algo.json", "env_kwargs.json", "curve.csv",
                 "config.yml", "args.yml", "training.json"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "training.json").read_text())
    curve = training.read_curve(ppo_run / "curve.csv")
    assert summary["timesteps"] == int(curve["timesteps"][-1]) and summary["model"] == "best"
    assert summary["best_at_timesteps"] in curve["timesteps"]
    a = RLPolicy.load(out)
    b = RLPolicy.load(ppo_run, which="best")
    obs = a.make_env("recovery_line", n_samples=5).reset(seed=0)[0]
    np.testing.assert_array_equal(a.predict(obs)[0], b.predict(obs)[0])


def test_random_curves_are_drawn_only_when_asked():
    plain = RandomTrackingEnv(horizon=3, n_samples=50, p_curve=0.0)
    assert all(plain.reset(seed=s)[1]["path_config"]["scenario"] != "s_curve" for s in range(30))
    curvy = RandomTrackingEnv(horizon=3, n_samples=50, p_curve=1.0, curve_kappa=0.4)
    for seed in range(5):
        cfg = curvy.reset(seed=seed)[1]["path_config"]
        kappas = np.array(cfg["segments"])[:, 1:]
        assert cfg["scenario"] == "s_curve" and np.abs(kappas).max() <= 0.4
        assert np.array(cfg["segments"])[:, 0].sum() >= cfg["speed"] * 0.05 * 50  # covers the episode
        # curvature continuous from one segment to the next
        np.testing.assert_array_equal(kappas[1:, 0], kappas[:-1, 1])
    with pytest.raises(ValueError, match="p_curve"):
        RandomTrackingEnv(p_curve=1.5)


def test_zoo_hyperparams_outside_the_zoo(tmp_path):
    kw, norm, n_envs = training.zoo_hyperparams("ppo", HYPERPARAMS / "ppo.yml")
    assert n_envs == 2 and norm["norm_obs"] and kw["policy"] == "MlpPolicy"
    assert callable(kw["learning_rate"]) and kw["learning_rate"](1.0) == pytest.approx(3e-4)
    assert kw["learning_rate"](0.5) == pytest.approx(1.5e-4)
    assert kw["policy_kwargs"]["net_arch"] == {"pi": [64, 64], "vf": [64, 64]}
    assert "callback" not in kw and "n_timesteps" not in kw
    lag, _, _ = training.zoo_hyperparams("ppo_lagrangian", HYPERPARAMS / "ppo_lagrangian.yml")
    assert {k: v for k, v in lag.items() if k not in ("cost_limit", "lagrange_lr", "lagrange_init",
                                                       "lagrange_max", "learning_rate", "cost_key",
                                                       "lr_floor", "cost_advantage")} == \
        {k: v for k, v in kw.items() if k != "learning_rate"}  # PPO's entry plus the Lagrangian
    (tmp_path / "bad.yml").write_text("other-env: {}\n")
    with pytest.raises(ValueError, match="bad.yml"):
        training.zoo_hyperparams("ppo", tmp_path / "bad.yml")


def test_is_model_dir_knows_both_layouts(ppo_run, ppo_dir, tmp_path):
    from controllers.rl import is_model_dir

    assert is_model_dir(ppo_run) and is_model_dir(ppo_dir) and not is_model_dir(tmp_path)


def test_cli_train_is_the_zoo_with_ppo_lagrangian(capsys):
    from corridor_nmpc import cli

    with pytest.raises(SystemExit) as exc:
        cli.main(["train", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert "--algo" in out and "ppo_lagrangian" in out and "--env-kwargs" in out
