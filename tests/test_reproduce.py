"""scripts/reproduce_paper.py: job list from the scenario data, tables.json schema, N/A, figures."""

import json
import sys
from pathlib import Path

import corridor_env
from corridor_env.metrics import METRIC_KEYS
from corridor_env.scenarios import MULTI_IC_PAIRS, MULTI_IC_STUDIES, SCENARIOS

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "scripts"))
import reproduce_paper  # noqa: E402


def test_jobs_cover_every_scenario_with_its_controllers():
    jobs = reproduce_paper.build_jobs()
    for name in reproduce_paper.SINGLE_SCENARIOS:
        assert sorted(j.controller for j in jobs if j.table == name) == sorted(SCENARIOS[name].controllers)
    for table, (base, _) in MULTI_IC_STUDIES.items():
        mine = [j for j in jobs if j.table == table]
        assert len(mine) == len(SCENARIOS[base].controllers) * len(MULTI_IC_PAIRS)
        ics = {(j.options["initial_lateral_error"], j.options["initial_heading_error"]) for j in mine}
        assert ics == set(MULTI_IC_PAIRS)
    line0 = [j for j in jobs if j.table == "multi_ic_line_alpha0"]
    assert all(j.env_kwargs["angle"] == 0.0 for j in line0)
    assert reproduce_paper.build_jobs(30)[0].env_kwargs["n_samples"] == 30


def test_short_study_writes_the_schema(tmp_path):
    out = tmp_path / "paper"
    code = reproduce_paper.main(["--out", str(out), "--only", "recovery_line", "multi_ic_circle",
                                 "--n-samples", "25", "--jobs", "2"])
    assert code == 0
    tables = json.loads((out / "tables.json").read_text())
    assert list(tables) == ["recovery_line", "multi_ic_circle"]
    assert list(tables["recovery_line"]) == list(corridor_env.VARIANTS)
    # The hard corridor is infeasible from e_lat,0 = 0.10 m > d_safe: the paper's N/A.
    assert tables["recovery_line"]["hard"] is None
    assert tables["multi_ic_circle"]["hard"] is None  # every multi-IC start has |e_lat,0| > d_safe
    for ctrl in ("standard", "soft_fixed", "soft_no_adaptive", "improved"):
        single = tables["recovery_line"][ctrl]
        assert set(METRIC_KEYS) <= set(single)
        assert single["latMax"] >= single["latP95"] >= 0.0
        assert single["latMax"] >= 0.1 - 1e-9  # the initial state is one of the samples
        multi = tables["multi_ic_circle"][ctrl]
        assert set(METRIC_KEYS) <= set(multi)
        assert all(set(v) == {"mean", "std"} for v in multi.values())
        assert multi["viol_pct"]["std"] >= 0.0
    md = (out / "tables.md").read_text()
    assert "| hard | N/A" in md and "±" in md
    runs = json.loads((out / "runs.json").read_text())
    assert len(runs) == 5 + 5 * len(MULTI_IC_PAIRS)
    hard = [r for r in runs if r["controller"] == "hard"]
    assert all(not r["first_success"] and "infeasible" in r["first_status"] for r in hard)
    assert (out / "recovery_line.png").stat().st_size > 0
    assert (out / "multi_ic_circle.png").stat().st_size > 0


def test_only_an_infeasible_first_step_is_the_papers_na():
    job = reproduce_paper.Job("recovery_line", "improved", {"scenario": "recovery_line"})
    metrics = {k: 0.0 for k in METRIC_KEYS}
    failed = reproduce_paper.JobResult(job, metrics, "Maximum_Iterations_Exceeded", False,
                                       {"previous_plan": 1})
    infeasible = reproduce_paper.JobResult(job, metrics, "infeasible_initial_state", False, {"soft": 3})
    assert not failed.infeasible_start and infeasible.infeasible_start
    assert reproduce_paper.tables_from_results([failed])["recovery_line"]["improved"] == metrics
    assert reproduce_paper.tables_from_results([infeasible])["recovery_line"]["improved"] is None
    md = reproduce_paper.tables_markdown(reproduce_paper.tables_from_results([failed]), "sqp",
                                         reproduce_paper.fallback_counts([failed]))
    assert "Fallback steps: improved: 1 × previous_plan" in md
