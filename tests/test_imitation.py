"""The imitation baseline: DAgger's data aggregation (a fake expert labels, the learner visits),
resumable checkpoints, the plan check and the safe policy's fallback chain, the model directory,
the registry entries and the input checks."""

from __future__ import annotations

import fnmatch
import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import corridor_env
from controllers import imitation as il_module
from controllers import registry
from controllers.base import POLICY_INFO_KEYS
from controllers.imitation import MLP, MODEL_FILES, ILPolicy, is_il_model_dir
from controllers.nmpc_settings import settings_from_env
from controllers.plan_check import PlanChecker, plan_parameters, shift_plan
from corridor_env.observation import convert_observations, obs_size
from corridor_nmpc import imitation
from corridor_nmpc.dagger import episode_seed
from corridor_nmpc.imitation import DAggerConfig

ROOT = Path(__file__).resolve().parents[1]
ENV = corridor_env.ENV_ID
PLAN = 4  # the fake expert's plan length


class FakeExpert:
    """A cheap expert: a proportional law on (e_lat, e_psi), the same in both frames' headers, so a
    label can be recomputed from the stored robot-frame observation."""

    plan_steps = PLAN
    torque_limit = 50.0

    def __init__(self) -> None:
        self.calls = 0

    def prepare(self, env):
        pass

    def reset(self):
        pass

    @staticmethod
    def plan_of(e_lat: np.ndarray, e_psi: np.ndarray) -> np.ndarray:
        turn = np.clip(-4.0 * e_lat - 2.0 * e_psi, -0.5, 0.5)
        steps = np.arange(1, PLAN + 1) / PLAN
        return np.stack([0.1 + turn[..., None] * steps, 0.1 - turn[..., None] * steps], axis=-1)

    def label(self, obs):
        self.calls += 1
        plan = self.plan_of(np.float64(obs[3]), np.float64(obs[5]))
        return plan[0], plan


def _tiny_config(**kw) -> DAggerConfig:
    base = dict(seed=3, rounds=2, samples_per_round=60, epochs=2, batch_size=32, hidden=(16,),
                beta_decay=0.0, validation_episodes=1, n_samples=25)
    return DAggerConfig(**{**base, **kw})


def _robot(obs: np.ndarray, horizon: int = 20) -> np.ndarray:
    return convert_observations(obs[None], "global", horizon, "robot", horizon, 50.0)[0]


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    run = tmp_path_factory.mktemp("dagger") / "run"
    rows = imitation.train(run, _tiny_config(), expert=FakeExpert(), progress=False)
    return run, rows


def _data(run: Path, r: int) -> dict[str, np.ndarray]:
    with np.load(run / f"round_{r:02d}" / "data.npz") as z:
        return {k: z[k] for k in z.files}


def test_dagger_aggregates_the_learners_states_labelled_by_the_expert(tiny_run):
    run, rows = tiny_run
    config = _tiny_config()
    d0, d1 = _data(run, 0), _data(run, 1)
    # round 0: behaviour cloning, the expert acts; round 1 (beta 0): the learner acts everywhere
    assert len(d0["obs"]) == len(d1["obs"]) == config.samples_per_round
    assert d0["expert_acted"].all() and not d1["expert_acted"].any()
    # every label is the expert's label of the stored state (recomputed from its observation)
    for d in (d0, d1):
        expected = FakeExpert.plan_of(d["obs"][:, 4].astype(np.float64), d["obs"][:, 6].astype(np.float64))
        np.testing.assert_allclose(d["labels"], expected.reshape(len(d["obs"]), -1), atol=1e-6)
    # the aggregate grows by round 1's samples: the second fit saw both rounds
    assert [r["samples"] for r in rows] == [60, 120]
    net1 = json.loads((run / "round_01" / "network.json").read_text())
    assert net1["samples"] == 120 and len(net1["data"]) == 2
    # round 1's states are the ones the round-0 network visits on round 1's episodes
    learner = imitation.load_round_network(run, 0)
    env = imitation._training_env(config)
    for e in np.unique(d1["episode"]):
        obs, _ = env.reset(seed=episode_seed(config.seed, 1, int(e)))
        stored = d1["obs"][d1["episode"] == e]
        for k in range(len(stored)):
            x = _robot(obs)
            np.testing.assert_array_equal(stored[k], x)
            action = np.clip(learner(x[None])[0, :2], -1.0, 1.0).astype(np.float32)
            obs, _, term, trunc, _ = env.step(action)
            if term or trunc:
                break
    # ... and not the expert's: its own rollout from the same start leaves the learner's path
    obs, _ = env.reset(seed=episode_seed(config.seed, 1, 0))
    expert_states = []
    for _ in range(10):
        expert_states.append(_robot(obs))
        obs, *_ = env.step(FakeExpert().label(obs)[0].astype(np.float32))
    assert not np.array_equal(np.array(expert_states), d1["obs"][:10])


def test_a_damaged_checkpoint_is_redone_and_gives_the_same_round(tiny_run, tmp_path):
    run, _ = tiny_run
    import shutil

    copy = tmp_path / "run"
    shutil.copytree(run, copy)
    digest = {name: imitation._sha256(copy / "round_01" / name) for name in ("data.npz", "network.npz")}
    (copy / "round_01" / "network.npz").write_bytes(b"not a numpy archive")
    (copy / "round_01" / "data.json").write_text('{"version": 1, "sha')  # truncated record
    (copy / "config.json").write_text("{")
    record = json.loads((copy / "round_00" / "round.json").read_text())
    del record["validation"]  # valid JSON with the right hashes, but incomplete
    (copy / "round_00" / "round.json").write_text(json.dumps(record))
    expert = FakeExpert()
    rows = imitation.train(copy, _tiny_config(), expert=expert, progress=False)
    assert len(rows) == 2 and expert.calls >= 60  # round 1 collected again, round 0 kept
    assert "latP95_mean" in json.loads((copy / "round_00" / "round.json").read_text())["validation"]
    for name, sha in digest.items():
        assert imitation._sha256(copy / "round_01" / name) == sha, name  # deterministic redo
    # a complete run resumes without work; a run with other settings is refused, naming them
    expert = FakeExpert()
    imitation.train(copy, _tiny_config(), expert=expert, progress=False)
    assert expert.calls == 0
    with pytest.raises(ValueError, match="epochs"):
        imitation.train(copy, _tiny_config(epochs=3), expert=FakeExpert(), progress=False)


def test_export_writes_a_loadable_model_dir_that_installs(tiny_run, tmp_path):
    run, rows = tiny_run
    out = imitation.export(run, tmp_path / "il" / "seed_0", "final")
    assert is_il_model_dir(out)
    for name in (*MODEL_FILES, "config.json", "training.json", "curve.csv", "curve.png"):
        assert (out / name).is_file(), name
    summary = json.loads((out / "training.json").read_text())
    assert summary["round"] == 1 and summary["samples"] == 120
    # the package-data patterns of pyproject ship every file of models/il_*/seed_K
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    patterns = setuptools["package-data"]["controllers.models"]
    for f in out.iterdir():
        assert any(fnmatch.fnmatch(f"il_nmpc_improved/seed_0/{f.name}", p) for p in patterns), f.name
    policy = ILPolicy.load(tmp_path / "il")  # the family directory: seed 0
    assert policy.seed == 0 and policy.plan_steps == PLAN
    with pytest.raises(ValueError, match="which"):
        imitation.export(run, tmp_path / "x", "nope")


def _random_policy(seed: int = 0, steps: int = 20, horizon: int = 20) -> ILPolicy:
    rng = np.random.default_rng(seed)
    n_in = obs_size("robot", horizon)
    w = [rng.normal(0, 0.1, (n_in, 8)), rng.normal(0, 0.1, (8, 2 * steps))]
    b = [rng.normal(0, 0.1, 8), rng.normal(0, 0.1, 2 * steps)]
    net = MLP(w, b, rng.normal(0, 0.1, n_in), rng.uniform(0.5, 2.0, n_in), "tanh")
    return ILPolicy(net, {"expert": "nmpc_improved", "horizon": horizon, "plan_steps": steps,
                          "torque_limit": 50.0})


def test_save_load_round_trip_and_robot_frame_input(tmp_path):
    policy = _random_policy()
    policy.save(tmp_path / "m")
    loaded = ILPolicy.load(tmp_path / "m")
    env = gym.make(ENV, scenario="recovery_circle")
    robot_env = gym.make(ENV, scenario="recovery_circle", obs_frame="robot")
    obs, _ = env.reset(seed=0)
    robot_obs, _ = robot_env.reset(seed=0)
    a = policy.adapt_to(env).predict(obs)[0]
    b = loaded.adapt_to(env).predict(obs)[0]
    np.testing.assert_array_equal(a, b)
    # the same action from the env's own robot-frame observation (float32 round-off)
    c = ILPolicy.load(tmp_path / "m").adapt_to(robot_env).predict(robot_obs)[0]
    np.testing.assert_allclose(a, c, atol=1e-5)
    assert set(loaded.last_info) == set(POLICY_INFO_KEYS)


def test_numpy_network_reproduces_the_fit():
    from corridor_nmpc.imitation_fit import fit_network

    rng = np.random.default_rng(0)
    x = rng.normal(size=(512, 6)).astype(np.float32)
    y = np.tanh(x @ rng.normal(size=(6, 4))).astype(np.float32)
    kw = dict(hidden=(32,), activation="relu", epochs=300, batch_size=64, learning_rate=3e-3, seed=1)
    net, losses = fit_network(x, y, **kw)
    mse = float(np.mean((net(x) - y) ** 2))
    # the numpy network is the fitted one: its error is the last epoch's loss (the learning rate
    # has annealed to 1 %), far below the targets' variance
    assert mse == pytest.approx(losses[-1], rel=0.05) and mse < 0.05 * float(np.var(y))
    again, _ = fit_network(x, y, **kw)
    np.testing.assert_array_equal(net(x), again(x))  # deterministic given the seed


def test_non_finite_input_and_output_give_zero_torque():
    policy = _random_policy().adapt_to(gym.make(ENV))
    obs, _ = gym.make(ENV).reset(seed=0)
    bad = obs.copy()
    bad[3] = np.nan
    actions, _ = policy.predict(np.stack([obs, bad]))
    assert np.all(actions[1] == 0) and policy.last_info[1]["status"] == "invalid_observation"
    assert policy.last_info[0]["status"] in ("ok", "clipped")
    policy.network.biases[-1][:] = np.nan
    action, _ = policy.predict(obs)
    assert np.all(action == 0) and policy.last_info["status"] == "invalid_output"
    assert policy.last_info["fallback_source"] == "zero"
    policy.network.biases[-1][:] = 3.0  # far beyond the limit: clipped, and said so
    action, _ = policy.predict(obs)
    assert np.all(action == 1.0) and policy.last_info["status"] == "clipped"


# ---------------------------------------------------------------------------------- plan check
@pytest.fixture(scope="module")
def line():
    env = gym.make(ENV, scenario="recovery_line", initial_lateral_error=0.0, initial_heading_error=0.0)
    obs, _ = env.reset(seed=0)
    settings = settings_from_env(env, "improved")
    P = plan_parameters(obs, settings.prediction_horizon)
    feedforward = P[5:].reshape(-1, 7)[:settings.prediction_horizon, 5:].copy()
    return env, obs, settings, P, feedforward


def test_plan_check_accepts_a_good_sequence_and_rejects_crafted_ones(line):
    _, _, settings, P, ff = line
    check = PlanChecker(settings)
    good = check.check(P, ff)
    assert good.ok and good.reason == "ok" and good.slack_max == 0.0
    assert check.check(P, ff, reference_cost=good.cost).ok  # Hose's condition: not worse
    assert check.check(P, ff, reference_cost=good.cost * (1 - 1e-6)).reason == "cost"
    turn = ff + np.array([40.0, -40.0])  # a hard yaw: the centre leaves the corridor within 1 s
    out = check.check(P, turn)
    assert out.reason == "corridor" and out.slack_max > 0.0
    over = ff.copy()
    over[5, 0] = 60.0  # beyond the 50 N·m limit
    assert check.check(P, over).reason == "torque_limit"
    nearly = ff.copy()
    nearly[5, 0] = 50.2  # within the 1 % tolerance: clipped to the limit and checked
    v = check.check(P, nearly)
    assert v.ok and v.clipped and v.inputs[5, 0] == 50.0
    nan = ff.copy()
    nan[0, 1] = np.nan
    assert check.check(P, nan).reason == "non_finite"


def test_plan_check_excess_may_shrink_but_never_grow(line):
    env, _, settings, _, _ = line
    obs, _ = env.reset(seed=0, options={"initial_lateral_error": 0.08, "initial_heading_error": 0.0})
    P = plan_parameters(obs, settings.prediction_horizon)
    ff = P[5:].reshape(-1, 7)[:settings.prediction_horizon, 5:]
    check = PlanChecker(settings)
    back = check.check(P, ff + np.array([-8.0, 8.0]))  # turning right, towards the path
    assert back.slack[1] > 0 and back.ok, back.slack
    away = check.check(P, ff + np.array([8.0, -8.0]))  # turning left, farther out
    assert away.reason == "corridor"


def test_plan_cost_is_the_nmpcs_objective(line):
    _, _, settings, P, ff = line
    from controllers.nlp import NLPProblem

    prob = NLPProblem(settings)
    check = PlanChecker(settings)
    rng = np.random.default_rng(0)
    for _ in range(3):
        U = np.clip(ff + rng.normal(0, 15.0, ff.shape), -50, 50)
        X = check.rollout(P, U)
        S = check.slack(check.lateral_errors(P, X))
        w = np.concatenate([U.ravel(), S])
        np.testing.assert_allclose(check.lateral_errors(P, X), np.asarray(prob.lateral(w, P)).ravel(),
                                   atol=1e-12)
        assert check.cost(P, U) == pytest.approx(float(prob.cost(w, P)), rel=1e-10)
    np.testing.assert_array_equal(shift_plan(ff)[:-1], ff[1:])


# ---------------------------------------------------------------------------------- safe policy
def _constant_policy(U: np.ndarray) -> ILPolicy:
    """An imitation policy whose network outputs ``U`` (N·m) whatever it sees."""
    n_in = obs_size("robot", 20)
    net = MLP([np.zeros((n_in, 1)), np.zeros((1, U.size))], [np.zeros(1), U.ravel() / 50.0],
              np.zeros(n_in), np.ones(n_in))
    return ILPolicy(net, {"expert": "nmpc_improved", "horizon": 20, "plan_steps": len(U),
                          "torque_limit": 50.0})


def test_safe_policy_falls_back_in_the_documented_order():
    from controllers.nmpc import NMPCPolicy
    from controllers.safe_imitation import SafeILPolicy

    env = gym.make(ENV, scenario="recovery_line", n_samples=40)
    obs, _ = env.reset(seed=0)
    nmpc = NMPCPolicy.from_env(env, variant="improved")
    zero = np.zeros((20, 2))
    safe = SafeILPolicy(_constant_policy(zero), nmpc)
    # no previous plan: the NMPC
    a, _ = safe.predict(obs, episode_start=np.array([True]))
    assert safe.last_info["fallback_source"] == "nmpc" and "no previous plan" in safe.last_info["status"]
    obs2, *_ = env.step(a)
    # a network plan as good as the optimum at the new state: accepted
    twin = NMPCPolicy.from_env(env, variant="improved")
    twin.predict(obs)
    twin.predict(obs2)
    safe.il.network.biases[-1][:] = (twin.predicted_inputs() / 50.0).ravel()
    state = {k: v.copy() for k, v in safe._plans.items()}
    a2, _ = safe.predict(obs2)
    assert safe.last_info["fallback_source"] is None and safe.last_info["status"] == "network"
    assert set(safe.last_info) == set(POLICY_INFO_KEYS)
    # a plan that leaves the corridor, and one beyond the torque limit: the shifted previous plan
    turning, beyond = np.tile([40.0, -40.0], (20, 1)), np.full((20, 2), 75.0)
    for bad, reason in ((turning, "corridor"), (beyond, "torque_limit")):
        safe._plans = {k: v.copy() for k, v in state.items()}
        safe.il.network.biases[-1][:] = (bad / 50.0).ravel()
        a3, _ = safe.predict(obs2)
        assert safe.last_info["fallback_source"] == "previous_plan", safe.last_info
        assert reason in safe.last_info["status"]
        np.testing.assert_allclose(a3 * 50.0, shift_plan(state[0])[0], atol=1e-4)
    # the network's plan is still beyond the limit and the shifted plan leaves the corridor: the NMPC
    safe._plans = {0: np.tile([40.0, -40.0], (20, 1))}
    safe.predict(obs2)
    assert safe.last_info["fallback_source"] == "nmpc"
    assert "previous plan: corridor" in safe.last_info["status"]
    stats = safe.stats()
    assert stats["steps"] == 5 and stats["counts"] == {"network": 1, "previous_plan": 2, "nmpc": 2, "zero": 0}
    assert stats["fallback_rate"] == pytest.approx(0.8) and stats["mean_ms"] > 0
    assert stats["rejections"] == {"corridor": 1, "torque_limit": 2}
    # a non-finite observation: zero torque, and the previous plan is forgotten
    bad = obs2.copy()
    bad[0] = np.inf
    a4, _ = safe.predict(bad)
    assert np.all(a4 == 0) and safe.last_info["status"] == "invalid_observation"
    safe.predict(obs2)
    assert "no previous plan" in safe.last_info["status"]


# ---------------------------------------------------------------------------------- registry
@pytest.fixture
def shipped(tmp_path, monkeypatch):
    """A models directory with an ``il_nmpc_improved/seed_0`` (a random network)."""
    _random_policy().save(tmp_path / "il_nmpc_improved" / "seed_0")
    monkeypatch.setattr(il_module, "models_dir", lambda: tmp_path)
    return tmp_path


def test_registry_entries_build_and_evaluate(shipped):
    from controllers.safe_imitation import SafeILPolicy
    from corridor_nmpc.experiments import evaluate

    assert {"il_nmpc_improved", "il_nmpc_improved_safe"} <= set(registry.names("imitation"))
    env = gym.make(ENV)
    assert isinstance(registry.make_controller("il_nmpc_improved", env), ILPolicy)
    safe = registry.make_controller("il_nmpc_improved_safe", env)
    assert isinstance(safe, SafeILPolicy) and safe.nmpc.variant == "improved"
    assert registry.entry(str(shipped / "il_nmpc_improved")).family == "imitation"  # a path works too
    result = evaluate({"il": "il_nmpc_improved", "il_safe": "il_nmpc_improved_safe"}, ["recovery_line"],
                      n_samples=30, progress=False)
    assert set(result.tables["recovery_line"]) == {"il", "il_safe"}


def test_missing_model_and_bad_inputs_name_the_parameter(tmp_path, monkeypatch):
    monkeypatch.setattr(il_module, "models_dir", lambda: tmp_path)
    with pytest.raises(ValueError, match=r"name_or_dir .*corridor_nmpc\.imitation train"):
        registry.make_controller("il_nmpc_improved", gym.make(ENV))
    for kw, name in (({"samples_per_round": 0}, "samples_per_round"), ({"hidden": ()}, "hidden"),
                     ({"beta_decay": 2.0}, "beta_decay"), ({"activation": "gelu"}, "activation"),
                     ({"epochs": 1.5}, "epochs")):
        with pytest.raises(ValueError, match=name):
            DAggerConfig(**kw)
    d = _random_policy().save(tmp_path / "m")
    (d / "weights.npz").write_bytes(b"garbage")
    with pytest.raises(ValueError, match="weights.npz"):
        ILPolicy.load(d)
    policy = _random_policy().adapt_to(gym.make(ENV))
    with pytest.raises(ValueError, match="observation"):
        policy.predict(np.zeros(5))
    with pytest.raises(ValueError, match="horizon"):
        _random_policy(horizon=30).adapt_to(gym.make(ENV))
    settings = settings_from_env(gym.make(ENV), "improved")
    with pytest.raises(ValueError, match="torque_tolerance"):
        PlanChecker(settings, torque_tolerance=-1.0)
    with pytest.raises(ValueError, match="U must"):
        PlanChecker(settings).check(np.zeros(PlanChecker(settings).n_p), np.zeros((3, 2)))
