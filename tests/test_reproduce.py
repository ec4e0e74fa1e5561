"""corridor-nmpc reproduce: the paper's study from the scenario data, tables.json schema, N/A, figures."""

import json

import corridor_env
from corridor_env.evaluation import PAPER_TABLES, paper_pairs
from corridor_env.metrics import METRIC_KEYS, infeasible_start
from corridor_env.scenarios import MULTI_IC_PAIRS, MULTI_IC_STUDIES, SCENARIOS
from corridor_nmpc.cli import main


def test_paper_pairs_cover_every_table_with_its_controllers():
    pairs = paper_pairs()
    assert list(pairs) == list(PAPER_TABLES)
    for name in PAPER_TABLES:
        base = MULTI_IC_STUDIES[name][0] if name in MULTI_IC_STUDIES else name
        assert pairs[name] == list(SCENARIOS[base].controllers)
    assert paper_pairs({"improved": "nmpc_improved"})["recovery_line"][-1] == "nmpc_improved"


def test_short_study_writes_the_schema(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # works from any directory
    out = tmp_path / "paper"
    code = main(["reproduce", "--out", str(out), "--only", "recovery_line", "multi_ic_circle",
                 "--n-samples", "25", "--n-jobs", "2"])
    assert code == 0
    tables = json.loads((out / "tables.json").read_text())
    assert list(tables) == ["recovery_line", "multi_ic_circle"]
    assert list(tables["recovery_line"]) == list(corridor_env.PAPER_VARIANTS)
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
    assert "| hard | N/A" in md and "±" in md and "Solver: `sqp`" in md
    assert "docs/formulation.md §6" in md  # definitions in the project's own document
    runs = json.loads((out / "runs.json").read_text())["runs"]
    assert len(runs) == 5 + 5 * len(MULTI_IC_PAIRS)
    hard = [r for r in runs if r["controller"] == "hard"]
    assert all(not r["first_success"] and "infeasible" in r["first_status"] for r in hard)
    assert (out / "recovery_line.png").stat().st_size > 0
    assert (out / "multi_ic_circle.png").stat().st_size > 0


def test_only_an_infeasible_first_step_is_the_papers_na():
    assert not infeasible_start([{"status": "Maximum_Iterations_Exceeded", "success": False}])
    assert infeasible_start([{"status": "infeasible_initial_state", "success": False}])
    assert infeasible_start([{"status": "infeasible_first_prediction", "success": False}])
    assert not infeasible_start([{"status": "infeasible_initial_state", "success": True}])
    assert not infeasible_start([])
