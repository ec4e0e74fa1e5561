"""corridor_env.sweep and corridor-nmpc robustness: the output schema on a tiny grid, its statistics."""

import json
import math

import numpy as np
import pytest

from corridor_env import sweep
from corridor_env.metrics import bootstrap_mean_interval, summarise, t_quantile_975
from corridor_nmpc.cli import main


def test_t_quantile_and_ci():
    assert t_quantile_975(1) == pytest.approx(12.706)
    assert t_quantile_975(9) == pytest.approx(2.262, abs=2e-3)
    assert t_quantile_975(12) == pytest.approx(2.179, abs=1e-3)
    assert t_quantile_975(49) == pytest.approx(2.010, abs=1e-3)
    assert math.isnan(t_quantile_975(0))
    s = summarise([1.0, 2.0, 3.0, None])
    assert s["mean"] == 2.0 and s["std"] == 1.0 and s["n"] == 3 and s["n_none"] == 1
    assert s["ci95"] == pytest.approx(4.303 / math.sqrt(3))
    assert s["ci_low"] == pytest.approx(2.0 - s["ci95"]) and s["ci_high"] == pytest.approx(2.0 + s["ci95"])
    assert summarise([None])["mean"] is None


def test_bounded_intervals_stay_in_range():
    # A t interval of (0, 0, 30) % goes below 0; the bootstrap interval of a bounded metric does not.
    values = [0.0, 0.0, 30.0]
    t = summarise(values)
    assert t["ci_low"] < 0.0
    b = summarise(values, bounded=True)
    assert 0.0 <= b["ci_low"] <= b["mean"] <= b["ci_high"] <= 30.0
    assert bootstrap_mean_interval(values) == bootstrap_mean_interval(values)  # seeded
    assert summarise([100.0, 100.0], bounded=True)["ci_high"] == 100.0
    with pytest.raises(ValueError, match="values"):
        bootstrap_mean_interval([])


def test_conditions_cover_the_axes():
    full = sweep.conditions(quick=False)
    axes = {c.axis for c in full}
    assert axes == set(sweep.AXES)
    levels = {a: [c.level for c in full if c.axis == a] for a in axes}
    assert min(levels["payload"]) == 0 and max(levels["payload"]) == 300
    assert levels["delay"] == [0, 1, 2, 3]
    assert min(levels["speed"]) == 0.08 and max(levels["speed"]) == 1.5
    assert set(levels["aisle"]) == {"s_curve", "aisle_turn", "lane_change"}
    # the base condition (nominal plant, recovery line at 0.5 m/s) is shared, hence run once
    base = {c.signature for c in full if not c.env_kwargs and c.scenario == sweep.BASE_SCENARIO}
    assert len(base) == 1
    assert [c.axis for c in sweep.conditions(axes=["delay"])] == ["delay"] * 4
    with pytest.raises(ValueError, match="axes"):
        sweep.conditions(axes=["nope"])


def test_sweep_output_schema_on_a_tiny_grid(tmp_path):
    out = tmp_path / "rob"
    argv = ["robustness", "--out", str(out), "--quick", "--n-ic", "2", "--n-samples", "6",
            "--axes", "payload", "delay", "--controllers", "nmpc_improved", "kanayama", "--n-jobs", "1"]
    assert main(argv) == 0
    doc = json.loads((out / "robustness.json").read_text())
    assert set(doc) == {"meta", "conditions", "results", "episodes"}
    assert doc["meta"]["n_ic"] == 2 and doc["meta"]["controllers"] == ["nmpc_improved", "kanayama"]
    assert [c["key"] for c in doc["conditions"]] == ["payload=0 kg", "payload=300 kg", "delay=0 samples",
                                                     "delay=2 samples"]
    assert len(doc["results"]) == 4 * 2
    for r in doc["results"]:
        assert {"axis", "level", "label", "condition", "controller", "n_episodes", "metrics"} <= set(r)
        assert r["n_episodes"] == 2 and r["n_errors"] == 0
        assert set(r["metrics"]) == set(sweep.METRICS)
        for s in r["metrics"].values():
            assert set(s) == {"mean", "std", "ci95", "ci_low", "ci_high", "n", "n_none"}
        for key in ("viol_pct", "body_collision_pct"):
            s = r["metrics"][key]
            assert 0.0 <= s["ci_low"] <= s["ci_high"] <= 100.0
    # per-episode records: seeds, initial errors within the IC range, plant draws
    for task in doc["episodes"]:
        assert [e["seed"] for e in task["episodes"]] == [0, 1]
        for e in task["episodes"]:
            assert abs(e["initial"][0]) <= sweep.IC_RANGE[0] and abs(e["initial"][1]) <= sweep.IC_RANGE[1]
            assert np.isfinite(e["metrics"]["clearance_min"])
        if task["condition"] == "payload=300 kg":
            assert all(e["plant"]["payload_mass"] == 300.0 for e in task["episodes"])
    # the shared base condition gives identical numbers on both axes, paired across controllers
    res = {(r["condition"], r["controller"]): r for r in doc["results"]}
    assert res[("payload=0 kg", "kanayama")]["metrics"] == res[("delay=0 samples", "kanayama")]["metrics"]
    md = (out / "robustness.md").read_text()
    assert "## payload" in md and "## delay" in md and "nmpc_improved" in md and "[" in md
    assert "sample std (ddof=1)" in md  # the CI's std, not the paper tables' population std
    for name in ("axis_payload.png", "axis_delay.png", "heatmap_body_collision_pct.png",
                 "heatmap_clearance_min.png"):
        assert (out / name).stat().st_size > 0
    (out / "robustness.md").unlink()
    assert main(["robustness", "--out", str(out), "--replot"]) == 0
    assert (out / "robustness.md").read_text() == md
