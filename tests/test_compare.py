"""corridor-nmpc compare: every controller on the same scenarios, JSON/markdown/figures."""

import json

import gymnasium as gym
import pytest
from stable_baselines3 import PPO

import corridor_env  # noqa: F401
from controllers import RLPolicy
from corridor_env.metrics import METRIC_KEYS
from corridor_nmpc.cli import main
from corridor_nmpc.experiments import evaluate


@pytest.fixture(scope="module")
def rl_dir(tmp_path_factory):
    """An untrained PPO saved in the model-directory layout (no VecNormalize)."""
    env_kwargs = {"horizon": 4, "obs_frame": "robot"}
    env = gym.make("CorridorTracking-v0", scenario="recovery_line", **env_kwargs)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, seed=0, device="cpu")
    return RLPolicy(model, env_kwargs, "ppo").save(tmp_path_factory.mktemp("rl") / "tiny")


def test_compare_writes_json_markdown_and_figures(rl_dir, tmp_path):
    out = tmp_path / "cmp"
    ctrls = ["nmpc_hard", "nmpc_improved", "kanayama", "kanayama_tl", "rl_tiny"]
    assert main(["compare", "--scenario", "recovery_line", "--scenario", "recovery_circle",
                 "--rl", str(rl_dir), "--controllers", *ctrls, "--n-samples", "12", "--n-jobs", "2",
                 "--out", str(out)]) == 0
    data = json.loads((out / "tables.json").read_text())
    assert list(data) == ["recovery_line", "recovery_circle"]
    for scenario, table in data.items():
        assert list(table) == ctrls, scenario
        for ctrl, entry in table.items():
            assert set(METRIC_KEYS) <= set(entry), (scenario, ctrl)
            assert entry["action_ms"] >= 0.0 and entry["n_episodes"] == 1
            assert 0.0 <= entry["collision_pct"] <= 100.0 and 0.0 <= entry["fallback_pct"] <= 100.0
        # the hard NMPC is infeasible from 0.10 m: its fallback shows in the table
        assert table["nmpc_hard"]["fallback_pct"] > 0.0
        assert table["nmpc_hard"]["infeasible_start"] == 1 and table["nmpc_improved"]["infeasible_start"] == 0
    md = (out / "tables.md").read_text()
    assert "## recovery_circle" in md and "rl_tiny" in md and "fallback on" in md
    assert "N/A in the paper's sense" in md
    for scenario in data:
        assert (out / f"e_lat_{scenario}.png").stat().st_size > 1000


def test_compare_multi_ic_mean_and_std(rl_dir, tmp_path):
    out = tmp_path / "multi"
    assert main(["compare", "--scenario", "multi_ic_circle", "--rl", str(rl_dir),
                 "--controllers", "kanayama_tl", "rl_tiny", "--n-samples", "12", "--n-jobs", "1",
                 "--out", str(out)]) == 0
    data = json.loads((out / "tables.json").read_text())["multi_ic_circle"]
    for entry in data.values():
        assert entry["n_episodes"] == 10
        assert entry["latMax_std"] > 0.0  # the ten initial errors differ
        assert entry["latMax"] >= 0.08 - 1e-3  # latMax >= |e_lat,0|, whose mean over the pairs is 0.08
    assert (out / "e_lat_multi_ic_circle.png").is_file()


def test_rl_and_nmpc_envs_share_the_initial_state(rl_dir):
    result = evaluate({"rl": str(rl_dir), "ktl": "kanayama_tl"}, ["recovery_circle"], n_samples=5,
                      progress=False)
    a, b = result.records("recovery_circle", "rl")[0], result.records("recovery_circle", "ktl")[0]
    assert a.initial[0] == pytest.approx(b.initial[0])
    assert a.initial[0] == pytest.approx(0.10, abs=1e-4)  # chord vs tangent heading


def test_an_rl_model_given_with_rl_is_run_beside_the_named_controllers(rl_dir, tmp_path, caplog):
    out = tmp_path / "cmp"
    with caplog.at_level("INFO", logger="corridor_nmpc"):
        assert main(["compare", "--rl", str(rl_dir), "--controllers", "kanayama_tl", "--scenarios",
                     "recovery_line", "--n-samples", "5", "--n-jobs", "1", "--out", str(out)]) == 0
    table = json.loads((out / "tables.json").read_text())["recovery_line"]
    assert list(table) == ["kanayama_tl", "rl_tiny"]  # the model's row is there
    assert "rl_tiny" in caplog.text  # and said


def test_compare_takes_a_suite_and_runs_each_case_once(tmp_path, caplog):
    out = tmp_path / "suite"
    assert main(["compare", "--scenarios", "aisles", "s_curve", "--controllers", "kanayama_tl", "kanayama_tl",
                 "--n-samples", "4", "--n-jobs", "1", "--out", str(out)]) == 0
    data = json.loads((out / "tables.json").read_text())
    assert list(data) == ["s_curve", "aisle_turn", "lane_change"]
    assert list(data["s_curve"]) == ["kanayama_tl"]
    assert "more than once" in caplog.text
