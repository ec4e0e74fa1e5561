"""The batched envs (corridor_env.vector_env) against gymnasium's SyncVectorEnv of the single env, the
tube clearance's certified search against its definition, and the SB3 adapter under training."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import corridor_env  # noqa: F401  (registers the ids)
from corridor_env.backends import SCALAR
from corridor_env.footprint import body_reach, outline_local
from corridor_env.params import RobotParams
from corridor_env.paths import CurvaturePath, WaypointPath
from corridor_env.scenarios import get_scenario
from corridor_env.training_distribution import RandomTrackingEnv
from corridor_env.tube import (
    TubeGrid,
    TubeStack,
    outline_points,
    tube_clearance,
    window_bounds,
    window_clearance,
)
from corridor_env.vector_env import ENV_INFO_KEYS, RandomTrackingVectorEnv, TrackingVectorEnv
from corridor_env.wrappers import ContactCost

ID, RANDOM_ID = corridor_env.ENV_ID, corridor_env.RANDOM_ENV_ID
MODES = {"same_step": AutoresetMode.SAME_STEP, "next_step": AutoresetMode.NEXT_STEP}
TOL = 1e-9
#: Numeric info keys compared with info_keys="all" (the others hold dicts).
NUMERIC_KEYS = ENV_INFO_KEYS + ("contact_cost", "terminated_off_path", "remaining_samples")


def _pair(env_id: str, n: int, mode: str, contact: bool, info_keys: object = None, **kw):
    batched = gym.make_vec(env_id, num_envs=n, vectorization_mode="vector_entry_point", autoreset_mode=mode,
                           contact_cost=contact, info_keys=info_keys, **kw)
    sync = gym.make_vec(env_id, num_envs=n, vectorization_mode="sync",
                        vector_kwargs={"autoreset_mode": MODES[mode]},
                        wrappers=[ContactCost] if contact else [], **kw)
    return batched, sync


def _same_info(a: dict, b: dict, keys: tuple[str, ...], where: str) -> None:
    for key in keys:
        if key not in b:
            assert not np.any(a.get(f"_{key}", False)), (where, key)
            continue
        mask = b[f"_{key}"]
        np.testing.assert_array_equal(a[f"_{key}"], mask, err_msg=f"{where} mask of {key}")
        x = np.asarray(a[key])[mask].astype(np.float64)
        y = np.asarray(b[key])[mask].astype(np.float64)
        np.testing.assert_allclose(x, y, rtol=0, atol=TOL, err_msg=f"{where} {key}")


def _compare(batched, sync, steps: int, seed: int, scale: float, keys: tuple[str, ...]) -> dict[str, int]:
    """Step both with the same actions; assert equal observations, rewards, ends and infos.
    Returns counts of what the run exercised."""
    ob, ib = batched.reset(seed=seed)
    os_, is_ = sync.reset(seed=seed)
    np.testing.assert_allclose(ob, os_, rtol=0, atol=TOL)
    _same_info(ib, is_, keys, "reset")
    rng = np.random.default_rng(seed)
    seen = {"terminated": 0, "truncated": 0}
    n = batched.num_envs
    for t in range(steps):
        a = (rng.uniform(-1, 1, (n, 2)) * scale).astype(np.float32)
        rb, rs = batched.step(a), sync.step(a)
        where = f"step {t}"
        np.testing.assert_allclose(rb[0], rs[0], rtol=0, atol=TOL, err_msg=f"{where} obs")
        np.testing.assert_allclose(rb[1], rs[1], rtol=0, atol=TOL, err_msg=f"{where} reward")
        np.testing.assert_array_equal(rb[2], rs[2], err_msg=f"{where} terminated")
        np.testing.assert_array_equal(rb[3], rs[3], err_msg=f"{where} truncated")
        _same_info(rb[4], rs[4], keys, where)
        if "final_obs" in rs[4]:
            np.testing.assert_array_equal(rb[4]["_final_obs"], rs[4]["_final_obs"])
            for i in np.flatnonzero(rs[4]["_final_obs"]):
                np.testing.assert_allclose(rb[4]["final_obs"][i], rs[4]["final_obs"][i], rtol=0, atol=TOL)
            _same_info(rb[4]["final_info"], rs[4]["final_info"], keys, f"{where} final_info")
        seen["terminated"] += int(rs[2].sum())
        seen["truncated"] += int(rs[3].sum())
    return seen


# ---------------------------------------------------------------- equal to SyncVectorEnv
WAYPOINTS = WaypointPath(waypoints=((0.0, 0.0), (2.0, 0.3), (4.0, 0.0), (6.0, 0.8)), speed=0.4)


@pytest.mark.parametrize("mode", list(MODES))
@pytest.mark.parametrize("kw", [
    {"scenario": "recovery_line", "obs_frame": "robot"},
    {"scenario": "recovery_circle", "payload_mass": (0.0, 80.0), "torque_noise_std": (0.0, 1.0),
     "input_delay": (0, 3), "actuator_lag": 0.03, "noise_position": 0.01, "sensing_delay": 2},
    {"scenario": "s_curve", "plant_preset": "hardware", "obs_frame": "robot", "terminate_on_collision": True},
    {"scenario": "lane_change", "path": WAYPOINTS, "rolling_resistance": 0.02, "viscous_friction": 5.0,
     "torque_quantisation": 0.05, "torque_bias_r": 1.0},
], ids=["line", "circle-plant-ranges", "curve-hardware", "waypoints-friction"])
def test_tracking_env_equals_sync(mode, kw):
    batched, sync = _pair(ID, 3, mode, True, info_keys="all", n_samples=45,
                          initial_error_range=(0.1, 0.1), **kw)
    assert isinstance(batched, TrackingVectorEnv) and batched.metadata["autoreset_mode"] == MODES[mode]
    seen = _compare(batched, sync, 100, seed=7, scale=0.4, keys=NUMERIC_KEYS)
    assert seen["truncated"] + seen["terminated"] >= 3 * 2      # every robot ran past episode ends


@pytest.mark.parametrize("mode", list(MODES))
@pytest.mark.parametrize("frame", ["robot", "global"])
def test_training_env_equals_sync(mode, frame):
    """Every path kind of the distribution, the plant randomised, early termination off the path,
    the contact cost and its tail, both frames."""
    batched, sync = _pair(RANDOM_ID, 6, mode, True, info_keys="all", p_plant=0.7, p_curve=0.5, n_samples=80,
                          obs_frame=frame)
    assert isinstance(batched, RandomTrackingVectorEnv)
    seen = _compare(batched, sync, 160, seed=3, scale=1.0, keys=NUMERIC_KEYS)
    assert seen["terminated"] >= 5 and seen["truncated"] >= 1   # off-path ends and time limits
    kinds = set(batched.unwrapped._kind.tolist())
    assert len(kinds) >= 2


def test_training_defaults_equal_sync_with_the_training_keys():
    """The default info keys (cost, contact cost) and the log-cost reward at the shipped defaults."""
    batched, sync = _pair(RANDOM_ID, 8, "same_step", True)
    assert batched.unwrapped.info_keys == ("cost", "contact_cost")
    seen = _compare(batched, sync, 120, seed=11, scale=0.6, keys=("cost", "contact_cost"))
    assert seen["terminated"] > 0


def test_validation_draws_equal_the_single_env():
    kw = {"validation_episodes": 3, "n_samples": 30}
    batched, sync = _pair(RANDOM_ID, 2, "same_step", False, info_keys=("cost", "validation_index"), **kw)
    _compare(batched, sync, 70, seed=0, scale=0.3, keys=("cost", "validation_index"))
    obs, info = batched.reset(seed=1, options={"validation_index": 2})
    single = RandomTrackingEnv(**kw)
    o1, _ = single.reset(seed=1, options={"validation_index": 2})
    np.testing.assert_array_equal(obs[0], o1)
    assert info["validation_index"].tolist() == [2, 2]


def test_reset_seeds_masks_and_rng_streams():
    """Per-robot seeds; a masked reset resets only its robots, and a robot's generator continues as
    the single env's does (its noise drawn ahead in blocks is put back)."""
    kw = {"scenario": "recovery_circle", "initial_error_range": (0.1, 0.1), "noise_position": 0.02}
    env = gym.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point", **kw)
    single = gym.make(ID, **kw)
    obs, _ = env.reset(seed=[5, None, 9])
    np.testing.assert_array_equal(obs[0], single.reset(seed=5)[0])
    np.testing.assert_array_equal(obs[2], single.reset(seed=9)[0])
    a = np.full((3, 2), 0.1, np.float32)
    for _ in range(70):             # more steps than one block of the noise streams
        obs = env.step(a)[0]
        single.step(a[2])
    again, info = env.reset(options={"reset_mask": np.array([False, False, True])})
    np.testing.assert_array_equal(again[:2], obs[:2])       # the other robots keep their state
    np.testing.assert_array_equal(again[2], single.reset()[0])
    assert info["_cost"].tolist() == [False, False, True]


# ---------------------------------------------------------------- the tube's certified search
def _random_tube_states(rng, n, scale, lag=0.0):
    dist = RandomTrackingEnv(p_curve=1.0)
    P = RobotParams()
    hairpin = CurvaturePath(segments=((3.0, 0.0, 0.0), (math.pi * 0.7, 1 / 0.7, 1 / 0.7), (3.0, 0.0, 0.0)),
                            speed=0.3)                 # legs 1.4 m apart: the window holds both
    paths = [get_scenario("aisle_turn").make_path(), hairpin]
    while len(paths) < n:
        c = dist.draw_config(rng)
        paths.append(CurvaturePath(segments=c["segments"], speed=c["speed"], heading0=c["heading0"]))
    stack = TubeStack(n)
    for r, path in enumerate(paths):
        stack.set(r, TubeGrid(path, P))
    t = rng.uniform(0.0, 20.0, n)
    state, v, e_lon, e_lat = np.zeros((n, 3)), np.zeros(n), np.zeros(n), np.zeros(n)
    for r, path in enumerate(paths):
        ev = path.evaluate(np.array([t[r], t[r] + 0.05, t[r] - lag]))
        heading = math.atan2(ev[1, 1] - ev[0, 1], ev[1, 0] - ev[0, 0])
        state[r] = ev[2, :3] + rng.normal(0.0, scale, 3) * (1.0, 1.0, 3.0)   # lag s behind the reference
        dx, dy = state[r, 0] - ev[0, 0], state[r, 1] - ev[0, 1]
        e_lat[r] = -dx * math.sin(heading) + dy * math.cos(heading)
        e_lon[r] = dx * math.cos(heading) + dy * math.sin(heading)
        v[r] = ev[0, 3]
    return P, paths, stack, t, state, v, e_lon, e_lat


@pytest.mark.parametrize("newton", [1, 2])
@pytest.mark.parametrize("scale, lag", [(0.03, 0.0), (0.1, 0.0), (0.5, 0.0), (0.05, 4.0)])
def test_tube_search_equals_the_definition(scale, lag, newton, monkeypatch):
    """Bit for bit the nearest vertex in the window and its segments (the single env's clearance),
    near the path (certified), far from it (scanned), lagging behind the reference (a window beyond
    a quarter turn: the far vertices' bound), from a rough candidate (one Newton step: the descent)."""
    import corridor_env.tube as tube

    monkeypatch.setattr(tube, "NEWTON_STEPS", newton)
    rng = np.random.default_rng(int(scale * 100 + lag))
    P, paths, stack, t, state, v, e_lon, e_lat = _random_tube_states(rng, 24, scale, lag)
    local, reach = outline_local(P), body_reach(P)
    rows = np.arange(len(paths))
    fast = tube_clearance(stack, rows, state[:, 0], state[:, 1], state[:, 2], t, v, e_lon, e_lat, local,
                          reach, P.aisle_width)
    h = stack.h[rows]
    a, b = window_bounds(t, v, e_lon, e_lat, reach, h)
    px, py = outline_points(state[:, 0], state[:, 1], state[:, 2], local)
    j, certified = tube.nearest_vertices(stack, rows, a, b, px, py, t, h, e_lon)
    if newton == 2 or (scale < 0.2 and lag == 0.0):
        assert certified.mean() > 0.5                          # the search, not the scan, decided
    for r, path in enumerate(paths):
        grid = TubeGrid(path, P)
        lo, hi = window_bounds(t[r], v[r], e_lon[r], e_lat[r], reach, grid.h, be=SCALAR)
        grid.ensure(lo, hi + 1)
        pts = np.stack([px[r], py[r]], axis=1)
        window = grid.xy[lo - grid.i0:hi - grid.i0 + 1]
        assert fast[r] == window_clearance(pts, window, P.aisle_width), r
        if certified[r]:       # the certified vertices are the scan's, tie for tie
            d2 = (pts[:, :1] - window[None, :, 0]) ** 2 + (pts[:, 1:] - window[None, :, 1]) ** 2
            np.testing.assert_array_equal(j[r], lo + d2.argmin(axis=1))


# ---------------------------------------------------------------- bad keywords
@pytest.mark.parametrize("env_id, kw, name", [
    (ID, {"num_envs": 0}, "num_envs"),
    (ID, {"autoreset_mode": "whenever"}, "autoreset_mode"),
    (ID, {"autoreset_mode": AutoresetMode.DISABLED}, "autoreset_mode"),
    (ID, {"info_keys": ["e_lat", "nope"]}, "info_keys"),
    (ID, {"info_keys": ["contact_cost"]}, "info_keys"),
    (ID, {"contact_cost": "yes"}, "contact_cost"),
    (ID, {"render_mode": "rgb_array"}, "render_mode"),
    (ID, {"max_episode_steps": 100}, "max_episode_steps"),
    (ID, {"horizon": 0}, "horizon"),
    (ID, {"bogus": 1.0}, "bogus"),
    (RANDOM_ID, {"p_curve": 2.0}, "p_curve"),
    (RANDOM_ID, {"speed": 1.0}, "speed"),
])
def test_bad_keyword_is_a_value_error_naming_it(env_id, kw, name):
    kw = {"num_envs": 2, **kw}
    with pytest.raises(ValueError, match=name):
        gym.make_vec(env_id, vectorization_mode="vector_entry_point", **kw)


def test_bad_actions_and_step_before_reset():
    from gymnasium.error import ResetNeeded

    env = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point")
    with pytest.raises(ResetNeeded):
        env.step(np.zeros((2, 2), np.float32))
    env.reset(seed=0)
    for bad, match in ((np.zeros((3, 2)), "shape"), (np.array([[0.0, np.nan], [0.0, 0.0]]), "finite"),
                       (np.array([["a", "b"], ["c", "d"]]), "actions")):
        with pytest.raises(ValueError, match=match):
            env.step(bad)
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="initial_lateral_error"):
        env.reset(options={"initial_lateral_error": math.nan})


# ---------------------------------------------------------------- stable-baselines3
def test_adapter_equals_dummy_vec_env():
    """SB3's view: observations, rewards, dones, terminal observations, timeouts, costs."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    from corridor_env.sb3_vec_env import make_batched_vec_env

    kw = {"n_samples": 40, "p_plant": 1.0}
    ours = make_batched_vec_env(RANDOM_ID, 4, seed=2, env_kwargs=kw, contact_cost=True)
    dummy = make_vec_env(lambda: gym.make(RANDOM_ID, **kw), n_envs=4, seed=2, vec_env_cls=DummyVecEnv,
                         wrapper_class=ContactCost)
    np.testing.assert_allclose(ours.reset(), dummy.reset(), rtol=0, atol=TOL)
    rng = np.random.default_rng(0)
    ends = 0
    for _ in range(90):
        a = rng.uniform(-1, 1, (4, 2)).astype(np.float32)
        (o1, r1, d1, i1), (o2, r2, d2, i2) = ours.step(a), dummy.step(a)
        np.testing.assert_allclose(o1, o2, rtol=0, atol=TOL)
        np.testing.assert_allclose(r1, r2, rtol=0, atol=1e-6)     # float32 rewards
        np.testing.assert_array_equal(d1, d2)
        for x, y in zip(i1, i2, strict=True):
            assert x["cost"] == pytest.approx(y["cost"], abs=TOL)
            assert x["contact_cost"] == pytest.approx(y["contact_cost"], abs=TOL)
            assert x.get("TimeLimit.truncated") == y.get("TimeLimit.truncated")
            assert ("terminal_observation" in x) == ("terminal_observation" in y)
            if "terminal_observation" in y:
                np.testing.assert_allclose(x["terminal_observation"], y["terminal_observation"], atol=TOL)
            if "episode" in y:
                assert x["episode"]["l"] == y["episode"]["l"]
                assert x["episode"]["r"] == pytest.approx(y["episode"]["r"], rel=1e-5)
        ends += int(d1.sum())
    assert ends >= 4


def test_sb3_trains_on_the_adapter_with_vecnormalize_and_the_callbacks(tmp_path):
    import torch
    from stable_baselines3.common.vec_env import VecNormalize

    from controllers.ppo_lagrangian import CostRecorder, PPOLagrangian
    from corridor_env.sb3_vec_env import make_batched_vec_env
    from corridor_nmpc.training import ValidationCallback, read_curve

    torch.set_num_threads(1)
    batched = make_batched_vec_env(RANDOM_ID, 16, seed=0, env_kwargs={"n_samples": 60, "horizon": 5},
                                   monitor_dir=tmp_path, contact_cost=True)
    venv = VecNormalize(batched, gamma=0.99)
    model = PPOLagrangian("MlpPolicy", venv, n_steps=64, batch_size=256, n_epochs=2, seed=0, device="cpu",
                          cost_limit=5.0, cost_key="contact_cost")
    model.learn(3072, callback=ValidationCallback(eval_freq=2048, n_episodes=2))
    assert model.num_timesteps >= 3072
    assert isinstance(model.env.venv.venv, CostRecorder)        # between VecNormalize and VecMonitor
    assert model.episode_costs or model._recent_costs            # the recorder read info["contact_cost"]
    assert model.lagrange != 0.001                               # ... and the multiplier moved
    curve = read_curve(tmp_path / "curve.csv")                  # the run directory of the VecMonitor
    assert len(curve["timesteps"]) == 2 and np.isfinite(curve["val_return"]).all()
    assert np.isfinite(curve["train_cost"][-1])                  # training episodes' costs, from the infos
    assert (tmp_path / "monitor.csv").is_file() and venv.obs_rms.count > 3072


def test_zoo_entry_point_trains_on_the_batched_env(tmp_path):
    import yaml

    from corridor_nmpc import training

    conf = yaml.safe_load((training.hyperparams_dir() / "ppo.yml").read_text())
    entry = conf[RANDOM_ID]
    entry.update(n_timesteps=512, n_steps=32, batch_size=128, n_epochs=1, n_envs=8)
    entry["callback"] = [{"corridor_nmpc.training.ValidationCallback": {"eval_freq": 256, "n_episodes": 1}}]
    path = tmp_path / "ppo.yml"
    path.write_text(yaml.safe_dump(conf))
    assert training.main(["--algo", "ppo", "--env", RANDOM_ID, "--conf-file", str(path), "--seed", "0",
                          "--eval-freq", "-1", "--num-threads", "1", "--device", "cpu",
                          "-f", str(tmp_path / "logs"), "--vec-env", "batched",
                          "--env-kwargs", "horizon:5", "n_samples:40",
                          "--verbose", "0"]) == 0
    run = next((tmp_path / "logs" / "ppo").glob(f"{RANDOM_ID}_*"))
    assert (run / "monitor.csv").is_file() and (run / "curve.csv").is_file()
    assert (run / RANDOM_ID / "vecnormalize.pkl").is_file()
    with pytest.raises(ValueError, match="env_wrapper"):
        training.batched_wrapper_keywords(["corridor_env.wrappers.LogCostReward"], "ppo")
    assert training.batched_wrapper_keywords(entry["env_wrapper"], "ppo") == {}
    assert training.batched_wrapper_keywords(entry["env_wrapper"], "ppo_lagrangian") == {"contact_cost": True}
