"""The RL report: aggregation over seeds, targets, markdown and the README block, on synthetic scores."""

import json

import numpy as np
import pytest

from corridor_nmpc import rl_report


def _scores(rng):
    cases = [f"c{i}" for i in range(6)]

    def label(lat, body, col=0.0):
        return {c: {"latP95": float(lat * (1 + 0.1 * rng.random())), "body_collision_pct": float(body),
                    "collision_pct": float(col), "viol_pct": 1.0} for c in cases}

    by = {f"ppo/s{k}": label(0.02, 2.0) for k in range(3)}
    by.update({f"ppo_lagrangian/s{k}": label(0.01, 1.0) for k in range(3)})
    by["ppo_lagrangian/s2"]["c0"]["collision_pct"] = 5.0          # one seed, one case past the wall
    by.update({"nmpc_improved": label(0.008, 1.5), "nmpc_standard": label(0.03, 0.5),
               "kanayama_tl": label(0.006, 3.0)})
    return {"heldout": by}


def test_aggregate_targets_and_markdown():
    rng = np.random.default_rng(0)
    scores = _scores(rng)
    algos = {"ppo": [0, 1, 2], "ppo_lagrangian": [0, 1, 2]}
    agg = rl_report.aggregate(scores, algos, reps=100)
    g = agg["heldout"]["groups"]
    assert g["ppo"]["n_runs"] == 3 and g["nmpc_improved"]["n_runs"] == 1
    lo, hi = g["ppo"]["latP95"]["ci"]
    assert lo <= g["ppo"]["latP95"]["iqm"] <= hi
    assert g["ppo_lagrangian"]["cases_with_centre_past_wall"] == 1
    assert g["ppo_lagrangian"]["cases_with_centre_past_wall_iqm"] == 0     # the median seed is clean
    assert g["ppo_lagrangian"]["failed_pct"]["worst_seed"] == pytest.approx(100 / 6)
    # PPO-Lagrangian beats PPO's latP95 everywhere, loses to Kanayama's
    assert g["ppo_lagrangian"]["poi_latP95_vs_kanayama_tl"][0] == 0.0
    assert g["ppo"]["poi_body_collision_pct_vs_nmpc_improved"][0] == 0.0
    t = rl_report.targets(agg)
    assert any("centre past the wall" in x and "met" in x for x in t)
    assert any("latP95" in x and "1.5x" in x for x in t)
    assert any("body contact" in x and "met" in x for x in t)      # 1.0 % <= 1.5 %
    report = {"budget": "test", "training": {}, "matched_samples": {}, "aggregate": agg, "targets": t}
    md = rl_report.to_markdown(report)
    assert "## Suite `heldout` (6 cases)" in md and "ppo_lagrangian" in md


def test_matched_samples_takes_the_largest_common_count():
    training = {"ppo": [{"curve": {"timesteps": [100, 200, 300], "val_latP95_mean": [3.0, 2.0, 1.0],
                                   "val_contact_cost": [30, 20, 10]}}],
                "sac": [{"curve": {"timesteps": [50, 150, 250], "val_latP95_mean": [9.0, 8.0, 7.0],
                                   "val_contact_cost": [90, 80, 70]}}]}
    ms = rl_report.matched_samples(training)
    assert ms["timesteps"] == 250
    assert ms["algos"]["ppo"]["val_latP95_mean"] == [2.0] and ms["algos"]["sac"]["val_latP95_mean"] == [7.0]


def test_readme_block_is_replaced_between_its_markers(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text(f"top\n{rl_report.README_START}\nold\n{rl_report.README_END}\nbottom\n")
    rl_report.update_readme(readme, "new table")
    assert readme.read_text() == f"top\n{rl_report.README_START}\nnew table\n{rl_report.README_END}\nbottom\n"
    (tmp_path / "bad.md").write_text("no markers")
    with pytest.raises(ValueError, match="markers"):
        rl_report.update_readme(tmp_path / "bad.md", "x")


def test_evaluate_all_scores_the_baselines_by_name_through_the_harness(tmp_path):
    scores = rl_report.evaluate_all(tmp_path, {}, suites=("aisles",), n_jobs=1, n_samples=3)
    assert set(scores["aisles"]) == set(rl_report.BASELINES)
    for by_case in scores["aisles"].values():
        assert set(by_case) == {"s_curve", "aisle_turn", "lane_change"}
        assert all(set(m) == set(rl_report.SCORE_KEYS) for m in by_case.values())


def test_a_campaign_run_directory_is_found_after_the_campaign_moved(tmp_path):
    from corridor_nmpc.rl_report import run_directory

    run = tmp_path / "ppo_s3"
    zoo = run / "logs" / "ppo" / "CorridorTrackingRandom-v0_1"
    zoo.mkdir(parents=True)
    done = run / "done.json"
    done.write_text(json.dumps({"algo": "ppo", "seed": 3, "run_dir": "logs/ppo/CorridorTrackingRandom-v0_1"}))
    assert run_directory(done) == zoo                        # relative to the run (new campaigns)
    other = tmp_path / "original" / "ppo_s3" / "logs" / "ppo" / "CorridorTrackingRandom-v0_1"
    other.mkdir(parents=True)
    done.write_text(json.dumps({"algo": "ppo", "seed": 3, "run_dir": str(other)}))
    assert run_directory(done) == zoo                        # a copy reads its own files
    done.write_text(json.dumps({"algo": "ppo", "seed": 3, "run_dir": "/elsewhere/logs/ppo/x_1"}))
    assert run_directory(done) == zoo                        # the one run directory there
    (zoo.parent / "CorridorTrackingRandom-v0_2").mkdir()
    with pytest.raises(ValueError, match="2 zoo run directories"):
        run_directory(done)
