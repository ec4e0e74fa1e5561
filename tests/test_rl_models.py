"""Shipped RL models: plain-install loading, seeds, acting on any env's layout, training pieces."""

import subprocess
import sys
import textwrap

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import corridor_env  # noqa: F401
from controllers.rl import DECLARED_SEED, RLPolicy, model_seeds, models_dir, shipped_models
from corridor_env.observation import convert_observations
from corridor_env.training_distribution import TRAINING_PLANT_RANGES, RandomTrackingEnv
from corridor_env.wrappers import ContactCost, contact_cost


def test_every_shipped_model_loads_and_acts_without_rl_zoo3():
    code = textwrap.dedent("""
        import sys
        class Block:
            def find_spec(self, name, path=None, target=None):
                if name.split(".")[0] == "rl_zoo3":
                    raise ModuleNotFoundError("no rl_zoo3 here")
        sys.meta_path.insert(0, Block())
        import gymnasium as gym, corridor_env
        from controllers.rl import RLPolicy, model_seeds, models_dir, shipped_models
        n = 0
        for name in shipped_models():
            for seed in model_seeds(models_dir() / name) or [None]:
                p = RLPolicy.from_env(gym.make("CorridorTracking-v0"), name, seed=seed)
                obs, _ = gym.make("CorridorTracking-v0").reset(seed=0)
                a, _ = p.predict(obs)
                assert a.shape == (2,)
                n += 1
        assert n > 0 and "rl_zoo3" not in sys.modules
        print("loaded", n)
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "loaded" in out.stdout


def test_seeds_are_declared_and_checked():
    names = shipped_models()
    assert names
    for name in names:
        seeds = model_seeds(models_dir() / name)
        if seeds:
            assert DECLARED_SEED in seeds
            assert RLPolicy.load(name).seed == DECLARED_SEED
            with pytest.raises(ValueError, match="seed"):
                RLPolicy.load(name, seed=max(seeds) + 100)
    with pytest.raises(ValueError, match="seed"):
        RLPolicy.load(names[0], seed=-1)


@pytest.mark.parametrize("scenario", ["recovery_circle", "s_curve"])
def test_a_policy_acts_on_the_default_env_as_on_its_own(scenario):
    name = shipped_models()[0]
    own = RLPolicy.load(name)
    env_own = own.make_env(scenario)
    env_default = gym.make("CorridorTracking-v0", scenario=scenario)
    adapted = RLPolicy.from_env(env_default, name)
    o1, _ = env_own.reset(seed=1)
    o2, _ = env_default.reset(seed=1)
    worst = 0.0
    for _ in range(100):
        a1, _ = own.predict(o1)
        a2, _ = adapted.predict(o2)
        worst = max(worst, float(np.max(np.abs(a1 - a2))))
        o1, *_ = env_own.step(a1)
        o2, *_ = env_default.step(a1)            # the same action: the states stay identical
    assert worst < 1e-5


def test_observation_conversion_matches_the_env_and_rejects_the_impossible():
    g = gym.make("CorridorTracking-v0", scenario="recovery_line", angle=3.0)
    r = gym.make("CorridorTracking-v0", scenario="recovery_line", angle=3.0, obs_frame="robot", horizon=5)
    og, _ = g.reset(seed=0)
    orr, _ = r.reset(seed=0)
    conv = convert_observations(og[None], "global", 20, "robot", 5, 50.0)[0]
    np.testing.assert_allclose(conv, orr, atol=1e-5)
    with pytest.raises(ValueError, match="global"):
        convert_observations(orr[None], "robot", 5, "global", 5, 50.0)
    with pytest.raises(ValueError, match="horizon"):
        convert_observations(og[None], "global", 20, "robot", 30, 50.0)
    with pytest.raises(ValueError, match="preview"):
        RLPolicy.from_env(gym.make("CorridorTracking-v0", horizon=3), shipped_models()[0])


def test_training_distribution_randomises_the_plant_and_uses_the_nmpc_preview():
    env = RandomTrackingEnv(p_plant=1.0)
    assert env.observation_space.shape[0] == 7 + 21 * 7
    seen = []
    for seed in range(4):
        _, info = env.reset(seed=seed)
        seen.append(info["plant"]["torque_bias_r"])
        for key, (lo, hi) in TRAINING_PLANT_RANGES.items():
            assert lo <= info["plant"][key] <= hi, key
    assert len(set(seen)) == 4
    _, info = RandomTrackingEnv(p_plant=0.0).reset(seed=0)
    assert info["plant"]["torque_bias_r"] == 0.0 and info["plant"]["payload_mass"] == 0.0
    with pytest.raises(ValueError, match="p_plant"):
        RandomTrackingEnv(p_plant=1.5)
    with pytest.raises(ValueError):
        RandomTrackingEnv(plant_ranges={"not_an_effect": (0, 1)})


def test_contact_cost_counts_wall_and_body_contact_and_the_remaining_samples():
    assert contact_cost({"collision": False, "body_collision": False}) == 0.0
    assert contact_cost({"collision": False, "body_collision": True}) == 1.0
    assert contact_cost({"collision": True, "body_collision": True, "remaining_samples": 7}) == 8.0
    env = ContactCost(RandomTrackingEnv(initial_error_range=(0.10, 0.10)))
    env.reset(seed=0)
    total, done = 0.0, False
    while not done:
        _, _, term, trunc, info = env.step(np.array([1.0, -1.0]))   # spin into the wall
        total += info["contact_cost"]
        done = term or trunc
    assert info.get("terminated_off_path") and total >= info["remaining_samples"]


def test_terminal_reward_tail_is_not_clipped_by_the_shipped_normalisation():
    import ast

    import yaml

    conf = yaml.safe_load((models_dir() / "hyperparams" / "ppo.yml").read_text())
    kwargs = ast.literal_eval(next(iter(conf.values()))["normalize"])
    for clip, clipped in ((kwargs.get("clip_reward", 10.0), False), (10.0, True)):
        venv = VecNormalize(DummyVecEnv([lambda: RandomTrackingEnv()]), **{**kwargs, "clip_reward": clip})
        venv.training = False                    # fixed statistics: unit return variance
        venv.ret_rms.var[...] = 1.0 - venv.epsilon
        venv.seed(0)
        venv.reset()
        dones = [False]
        while not dones[0]:
            _, r, dones, infos = venv.step(np.array([[1.0, -1.0]]))
        assert infos[0].get("terminated_off_path")
        raw = float(venv.get_original_reward()[0])
        # the early-termination step carries the discounted tail, far beyond 10 per step
        assert raw < -100.0
        assert float(r[0]) == pytest.approx(-10.0 if clipped else raw, rel=1e-5)


def test_a_shape_error_names_the_call_that_works():
    name = shipped_models()[0]
    env = gym.make("CorridorTracking-v0")
    obs, _ = env.reset(seed=0)
    own = RLPolicy.load(name)
    if own.obs_dim == obs.shape[0]:
        pytest.skip("this model is trained on the default layout")
    with pytest.raises(ValueError, match=r"RLPolicy\.from_env\(env, name_or_dir\)") as exc:
        own.predict(obs)
    assert "a global-frame observation with horizon 20" in str(exc.value)  # what was passed
    adapted = RLPolicy.from_env(env, name)
    other, _ = gym.make("CorridorTracking-v0", horizon=25).reset(seed=0)
    with pytest.raises(ValueError, match=r"policy\.adapt_to\(env\)") as exc:
        adapted.predict(other)
    assert "make_env()" in str(exc.value)


def test_make_env_after_from_env_gives_an_env_the_policy_acts_on():
    from corridor_env.runner import run_episode

    name = shipped_models()[0]
    adapted = RLPolicy.from_env(gym.make("CorridorTracking-v0"), name)
    env = adapted.make_env("recovery_circle", n_samples=30)
    a = run_episode(env, adapted, seed=3).log.action
    b = run_episode(RLPolicy.load(name).make_env("recovery_circle", n_samples=30), RLPolicy.load(name),
                    seed=3).log.action
    np.testing.assert_array_equal(a, b)  # the model's own layout, as the unadapted policy sees it
    obs, _ = gym.make("CorridorTracking-v0").reset(seed=0)
    assert adapted.predict(obs)[0].shape == (2,)  # and still the env it was adapted to


def test_every_controller_shape_error_names_a_from_env():
    from controllers import KanayamaPolicy, NMPCPolicy

    env = gym.make("CorridorTracking-v0")
    wrong, _ = gym.make("CorridorTracking-v0", horizon=25).reset(seed=0)
    nmpc = NMPCPolicy.from_env(env, variant="standard", compiled=False)
    for policy, call in ((KanayamaPolicy.from_env(env), "KanayamaPolicy.from_env(env)"),
                         (nmpc, "NMPCPolicy.from_env")):
        with pytest.raises(ValueError) as exc:
            policy.predict(wrong)
        assert call in str(exc.value) and "horizon 25" in str(exc.value)
