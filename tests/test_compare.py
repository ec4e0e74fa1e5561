"""scripts/compare.py: every controller on the same scenarios, JSON/markdown/figures."""

import json
import sys
from pathlib import Path

import pytest
from stable_baselines3 import PPO

import corridor_env  # noqa: F401
from controllers import RLPolicy
from corridor_env.metrics import METRIC_KEYS
from corridor_env.scenarios import episodes_of

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import compare  # noqa: E402


@pytest.fixture(scope="module")
def rl_dir(tmp_path_factory):
    """An untrained PPO saved in the model-directory layout (no VecNormalize)."""
    env_kwargs = {"horizon": 4, "obs_frame": "robot"}
    import gymnasium as gym

    env = gym.make("CorridorTracking-v0", scenario="recovery_line", **env_kwargs)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=64, seed=0, device="cpu")
    return RLPolicy(model, env_kwargs, "ppo").save(tmp_path_factory.mktemp("rl") / "tiny")


def test_compare_writes_json_markdown_and_figures(rl_dir, tmp_path):
    out = tmp_path / "cmp"
    ctrls = ["nmpc_hard", "nmpc_improved", "kanayama", "kanayama_tl", "rl_tiny"]
    assert compare.main(["--scenario", "recovery_line", "--scenario", "recovery_circle", "--rl", str(rl_dir),
                         "--controllers", *ctrls, "--n-samples", "12", "--n-jobs", "2",
                         "--out", str(out)]) == 0
    data = json.loads((out / "comparison.json").read_text())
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
    md = (out / "comparison.md").read_text()
    assert "## recovery_circle" in md and "rl_tiny" in md and "fallback on" in md
    assert "N/A in the paper's sense" in md
    for scenario in data:
        assert (out / f"e_lat_{scenario}.png").stat().st_size > 1000


def test_compare_multi_ic_mean_and_std(rl_dir, tmp_path):
    out = tmp_path / "multi"
    assert compare.main(["--scenario", "multi_ic_circle", "--rl", str(rl_dir), "--controllers", "kanayama_tl",
                         "rl_tiny", "--n-samples", "12", "--n-jobs", "1", "--out", str(out)]) == 0
    data = json.loads((out / "comparison.json").read_text())["multi_ic_circle"]
    for entry in data.values():
        assert entry["n_episodes"] == 10
        assert entry["latMax_std"] > 0.0  # the ten initial errors differ
        assert entry["latMax"] >= 0.08 - 1e-3  # latMax >= |e_lat,0|, whose mean over the pairs is 0.08
    assert (out / "e_lat_multi_ic_circle.png").is_file()


def test_episodes_of_scenarios_and_studies():
    base, overrides, options = episodes_of("multi_ic_line_alpha0")
    assert base == "recovery_line" and overrides == {"angle": 0.0} and len(options) == 10
    assert episodes_of("recovery_circle") == ("recovery_circle", {}, [None])
    with pytest.raises(ValueError, match="scenario"):
        episodes_of("nope")


def test_rl_and_nmpc_envs_share_the_initial_state(rl_dir):
    a = compare.run_task("recovery_circle", "rl_tiny", {"rl_tiny": str(rl_dir)}, 5, None)
    b = compare.run_task("recovery_circle", "kanayama_tl", {}, 5, None)
    assert a["runs"][0]["e_lat"][0] == pytest.approx(b["runs"][0]["e_lat"][0])
    assert a["runs"][0]["e_lat"][0] == pytest.approx(0.10, abs=1e-4)  # chord vs tangent heading
