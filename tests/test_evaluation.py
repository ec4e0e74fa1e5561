"""corridor_env.evaluation and the harness above it (corridor_nmpc.experiments, which resolves
controller names): any policy on a suite in one call, equal to run_episode."""

import json
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import corridor_env  # noqa: F401
from corridor_env.evaluation import (
    AISLE_TABLES,
    PAPER_TABLES,
    SUITES,
    Case,
    PolicyError,
    PolicySpec,
    case_of,
    cases_of,
    paper_pairs,
)
from corridor_env.evaluation import evaluate as evaluate_factories
from corridor_env.metrics import METRIC_KEYS
from corridor_env.report import tables_markdown, write_evaluation
from corridor_env.runner import run_episode
from corridor_env.scenarios import MULTI_IC_PAIRS, SCENARIOS
from corridor_nmpc.experiments import evaluate

ROOT = Path(__file__).resolve().parents[1]


class ProportionalPolicy:
    """A user's own controller, defined outside the project: feed-forward torque plus a
    proportional lateral correction, from the global observation alone."""

    def __init__(self, env: gym.Env, gain: float = 40.0) -> None:
        self.limit = env.unwrapped.params.torque_limit
        self.gain = gain
        self.calls = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        obs = np.asarray(observation, dtype=np.float64)
        e_lat = obs[3]
        tau_r, tau_l = obs[6 + 5], obs[6 + 6]
        tau = np.array([tau_r - self.gain * e_lat, tau_l + self.gain * e_lat]) / self.limit
        return np.clip(tau, -1.0, 1.0).astype(np.float32), state


def test_user_policy_metrics_equal_run_episode():
    result = evaluate_factories({"mine": ProportionalPolicy}, ["recovery_line"], n_samples=60,
                                progress=False)
    env = gym.make("CorridorTracking-v0", scenario="recovery_line", n_samples=60)
    direct = run_episode(env, ProportionalPolicy(env), seed=0)
    got = result.tables["recovery_line"]["mine"]
    assert set(got) == set(direct.metrics)
    for key, value in direct.metrics.items():
        if key == "t_ms":  # wall time of predict, measured anew
            continue
        assert got[key] == value, key
    [rec] = result.episodes
    assert rec.case == "recovery_line" and rec.label == "mine" and rec.seed == 0
    assert rec.first_status is None and not rec.infeasible_start  # no last_info: nothing reported
    np.testing.assert_array_equal(rec.series["e_lat"], direct.log.e_lat)


def test_parallel_equals_serial_and_names_resolve():
    policies = {"improved": "nmpc_improved", "ktl": "kanayama_tl", "mine": ProportionalPolicy}
    a = evaluate(policies, ["recovery_circle", "multi_ic_line"], n_samples=15, progress=False)
    b = evaluate(policies, ["recovery_circle", "multi_ic_line"], n_samples=15, n_jobs=2, progress=False)
    def keys(res):
        return [(r.case, r.label, r.index) for r in res.episodes]

    assert keys(a) == keys(b)
    for ra, rb in zip(a.episodes, b.episodes, strict=True):
        for key in METRIC_KEYS:
            if key != "t_ms":
                assert ra.metrics[key] == rb.metrics[key], (ra.case, ra.label, key)
    multi = a.tables["multi_ic_line"]["ktl"]
    assert set(multi) >= set(METRIC_KEYS) and all(set(v) == {"mean", "std"} for v in multi.values())
    assert len(a.records("multi_ic_line", "mine")) == len(MULTI_IC_PAIRS)


def test_na_rule_and_only():
    result = evaluate({"hard": "nmpc_hard", "standard": "nmpc_standard"}, ["recovery_line", "nominal_line"],
                      n_samples=8, only={"nominal_line": ["standard"]}, progress=False)
    assert result.tables["recovery_line"]["hard"] is None  # infeasible first step: the paper's N/A
    assert result.tables["recovery_line"]["standard"] is not None
    assert list(result.tables["nominal_line"]) == ["standard"]
    summary = result.summary("recovery_line", "hard")
    assert summary["infeasible_start"] == 1 and summary["fallback_pct"] > 0
    md = tables_markdown(result)
    assert "| hard | N/A" in md


def test_suites_are_the_scenario_data():
    assert SUITES["paper"] == PAPER_TABLES and SUITES["aisles"] == AISLE_TABLES
    paper = cases_of("paper")
    assert [c.name for c in paper] == list(PAPER_TABLES)
    multi = [c for c in paper if c.multi]
    assert {c.name for c in multi} == {"multi_ic_line", "multi_ic_circle", "multi_ic_line_alpha0"}
    assert all(len(c.episodes) == len(MULTI_IC_PAIRS) for c in multi)
    assert case_of("multi_ic_line_alpha0").env_kwargs == {"angle": 0.0}
    pairs = paper_pairs()
    assert pairs["hardware_line"] == list(SCENARIOS["hardware_line"].controllers)
    assert [c.name for c in cases_of("aisles", n_samples=10)] == list(AISLE_TABLES)
    assert cases_of("aisles", n_samples=10)[0].n_samples == 10


@pytest.mark.parametrize("kwargs, match", [
    ({"policies": {}}, "policies"),
    ({"policies": {"x": "nmpc_nope"}}, "nmpc_nope"),
    ({"policies": {"x": 3}}, "policy"),
    ({"suite": ["nope"]}, "scenario"),
    ({"suite": []}, "suite"),
    ({"n_jobs": 0}, "n_jobs"),
    ({"seed": -1}, "seed"),
    ({"n_samples": 1}, "n_samples"),
    ({"only": {"nope": ["x"]}}, "only"),
])
def test_bad_arguments_name_the_parameter(kwargs, match):
    args = {"policies": {"x": "kanayama"}, "suite": ["recovery_line"], **kwargs}
    policies, suite = args.pop("policies"), args.pop("suite")
    with pytest.raises((ValueError, TypeError), match=match):
        evaluate(policies, suite, progress=False, **args)


def test_case_objects_and_seeds():
    case = Case("seeded", "recovery_line", {"initial_error_range": (0.1, 0.05), "n_samples": 5},
                ((0, None), (1, None), (2, None)), multi=True)
    result = evaluate({"k": "kanayama_tl"}, [case], seed=10, progress=False)
    seeds = [r.seed for r in result.episodes]
    assert seeds == [10, 11, 12]
    starts = {r.initial for r in result.episodes}
    assert len(starts) == 3  # each seed draws its own initial errors
    again = evaluate({"k": PolicySpec("kanayama_tl")}, [case], seed=10, progress=False)
    assert [r.initial for r in again.episodes] == [r.initial for r in result.episodes]
    with pytest.raises(ValueError, match="scenario"):
        Case("x", "nope")
    with pytest.raises(ValueError, match="overrides"):
        PolicySpec(ProportionalPolicy, overrides={"a": 1})


def test_save_writes_tables_runs_and_figures(tmp_path):
    result = evaluate({"improved": "nmpc_improved", "hard": "nmpc_hard"},
                      ["recovery_line", "multi_ic_circle"], n_samples=12, n_jobs=2, progress=False)
    out = write_evaluation(result, tmp_path / "ev")
    tables = json.loads((out / "tables.json").read_text())
    assert tables == json.loads(json.dumps(result.tables))
    runs = json.loads((out / "runs.json").read_text())["runs"]
    assert len(runs) == 2 * (1 + len(MULTI_IC_PAIRS))
    assert all(not r["first_success"] and r["infeasible_start"] for r in runs if r["controller"] == "hard")
    assert (out / "recovery_line.png").stat().st_size > 1000 and (out / "multi_ic_circle.png").is_file()
    # the figures drawn by two processes are the same files
    par = write_evaluation(result, tmp_path / "par", n_jobs=2)
    for name in ("recovery_line.png", "multi_ic_circle.png", "tables.json", "runs.json"):
        assert (par / name).read_bytes() == (out / name).read_bytes(), name
    (tmp_path / "file").write_text("x")
    with pytest.raises(ValueError, match="out"):
        write_evaluation(result, tmp_path / "file")
    for bad in (0, 1.5, "2"):
        with pytest.raises(ValueError, match="n_jobs"):
            write_evaluation(result, tmp_path / "bad", n_jobs=bad)


def test_paper_suite_reproduces_the_published_tables():
    """evaluate on the paper suite gives the published cells (docs/paper/tables.json) to 1e-6."""
    published = json.loads((ROOT / "docs/paper/tables.json").read_text())
    result = evaluate({"improved": "nmpc_improved"}, "paper", n_jobs=2, progress=False)
    tables = result.tables
    compared = 0
    for case, row in published.items():
        if "improved" not in row:
            continue
        ref, got = row["improved"], tables[case]["improved"]
        for key, value in ref.items():
            if key == "t_ms":
                continue
            if isinstance(value, dict):
                for stat in ("mean", "std"):
                    assert got[key][stat] == pytest.approx(value[stat], abs=1e-6), (case, key, stat)
            elif value is None:
                assert got[key] is None, (case, key)
            else:
                assert got[key] == pytest.approx(value, abs=1e-6), (case, key)
            compared += 1
    assert compared > 50


class _Raises:
    """Raises on its third step."""

    def __init__(self, env):
        self.steps = 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.steps += 1
        if self.steps == 3:
            raise ZeroDivisionError("boom")
        return np.zeros(2, dtype=np.float32), state


@pytest.mark.parametrize("n_jobs", [1, 2])
def test_a_failing_policy_names_its_label_case_and_step(n_jobs):
    with pytest.raises(PolicyError, match=r"policy 'bad' on case 'recovery_line' .*step 2: "
                                          r"ZeroDivisionError: boom") as exc:
        evaluate_factories({"bad": _Raises}, ["recovery_line"], n_samples=10, n_jobs=n_jobs, progress=False)
    assert (exc.value.label, exc.value.case, exc.value.step) == ("bad", "recovery_line", 2)


def test_a_failing_factory_names_its_label_and_case():
    def factory(env):
        raise KeyError("no such thing")

    with pytest.raises(PolicyError, match="policy 'f' on case 'recovery_line': its factory raised KeyError"):
        evaluate_factories({"f": factory}, ["recovery_line"], n_samples=5, progress=False)


def test_names_below_the_harness_are_deprecated(tmp_path):
    import controllers.registry  # noqa: F401  (registers the name resolver)

    with pytest.warns(DeprecationWarning, match="corridor_nmpc.experiments.evaluate"):
        old = evaluate_factories({"k": "kanayama"}, ["recovery_line"], n_samples=5, progress=False)
    new = evaluate({"k": "kanayama"}, ["recovery_line"], n_samples=5, progress=False)
    assert old.episodes[0].metrics["latP95"] == new.episodes[0].metrics["latP95"]
    with pytest.warns(DeprecationWarning, match="tables_markdown"):
        assert old.to_markdown() == tables_markdown(old)
    with pytest.warns(DeprecationWarning, match="write_evaluation"):
        out = old.save(tmp_path / "old", figures=False)
    assert json.loads((out / "tables.json").read_text()) == json.loads(json.dumps(old.tables))


def test_results_are_plain_data():
    # the result holds no reference to its writer: a JSON round trip of its documents loses nothing
    result = evaluate_factories({"mine": ProportionalPolicy}, ["recovery_line"], n_samples=5,
                                progress=False, keep_series=False)
    doc = json.loads(json.dumps({"tables": result.tables, "runs": [r.to_json() for r in result.episodes]}))
    got = doc["tables"]["recovery_line"]["mine"]
    assert got["latP95"] == result.tables["recovery_line"]["mine"]["latP95"]


def test_names_without_the_registry_say_where_to_go(monkeypatch):
    from corridor_env import evaluation

    monkeypatch.setattr(evaluation, "_name_resolver", None)
    with pytest.raises(ValueError, match="corridor_nmpc.experiments.evaluate"):
        evaluate_factories({"k": "kanayama"}, ["recovery_line"], n_samples=5, progress=False)


def test_a_checkpointed_evaluation_resumes_with_the_same_numbers(tmp_path):
    cases = [Case(f"c{k}", "recovery_line", {"initial_error_range": (0.1, 0.05), "n_samples": 8,
                                             "torque_noise_std": 1.0 * k},
                  ((0, None), (1, None)), multi=True) for k in range(2)]
    policies = {"k": "kanayama_tl", "p": "kanayama"}
    plain = evaluate(policies, cases, seed=3, progress=False, keep_series=False)
    ckpt = tmp_path / "ckpt"
    first = evaluate(policies, cases, seed=3, progress=False, keep_series=False, checkpoint=ckpt)
    files = sorted(ckpt.glob("*.json"))
    assert len(files) == 4  # one per (case, label) task
    files[0].unlink()  # an interrupted run: one task missing
    edited = json.loads(files[1].read_text())
    for d in edited:
        d["action_ms"] += 1e3
    files[1].write_text(json.dumps(edited))
    files[2].write_text("{not json")  # a damaged file: its task runs again
    resumed = evaluate(policies, cases, seed=3, progress=False, keep_series=False, checkpoint=ckpt)
    assert len(sorted(ckpt.glob("*.json"))) == 4
    def untimed(res):  # t_ms is wall time, the one metric that differs between runs
        return [(r.case, r.label, r.index, {k: v for k, v in r.metrics.items() if k != "t_ms"})
                for r in res.episodes]

    for res in (first, resumed):
        assert untimed(res) == untimed(plain)
    # the second file's tasks were loaded, not run again (its edited timing is what came back)
    assert any(r.action_ms > 999 for r in resumed.episodes)
    # another seed is another task
    evaluate(policies, cases[:1], seed=4, progress=False, keep_series=False, checkpoint=ckpt)
    assert len(sorted(ckpt.glob("*.json"))) == 6
    # a label that now stands for another controller, or for the same one with other overrides,
    # is another task (the registry's names resolve to specs whose fields are in the key)
    from corridor_env.evaluation import task_key
    from corridor_nmpc.experiments import resolve_policies

    specs = [resolve_policies({"k": v})["k"] for v in ("kanayama_tl", "kanayama")]
    keys = {task_key(cases[0], "k", spec, 3) for spec in specs}
    assert len(keys) == 2
    n = len(sorted(ckpt.glob("*.json")))
    other = evaluate({"k": "kanayama"}, cases[:1], seed=3, progress=False, keep_series=False, checkpoint=ckpt)
    assert len(sorted(ckpt.glob("*.json"))) == n + 1
    assert untimed(other)[0][3] == untimed(plain)[2][3]  # kanayama's episodes, not kanayama_tl's
    # a file whose episodes are not the task's (here: empty) is run again
    files = sorted(ckpt.glob("*.json"))
    files[0].write_text("[]")
    evaluate(policies, cases, seed=3, progress=False, keep_series=False, checkpoint=ckpt)
    assert json.loads(files[0].read_text()) != []
    with pytest.raises(ValueError, match="keep_series"):
        evaluate(policies, cases, progress=False, checkpoint=ckpt)


@pytest.mark.parametrize("suite, suggestion", [("papr", "paper"), ("heldou", "heldout"),
                                               (["recovery_line", "multi_ic_lin"], "multi_ic_line")])
def test_an_unknown_suite_lists_the_suites_and_suggests_one(suite, suggestion):
    with pytest.raises(ValueError) as exc:
        cases_of(suite)
    text = str(exc.value)
    assert "suite (paper, aisles, heldout)" in text and "recovery_line" in text and "multi_ic_circle" in text
    assert f"did you mean {suggestion!r}" in text


def test_a_suite_in_a_list_stands_for_its_cases():
    assert [c.name for c in cases_of(["aisles", "recovery_line"])] == [*AISLE_TABLES, "recovery_line"]
    with pytest.raises(ValueError, match="duplicate"):
        cases_of(["aisles", "s_curve"])


def test_only_names_labels_of_policies_and_idle_cases_are_said(caplog):
    from controllers import KanayamaPolicy

    with pytest.raises(ValueError, match=r"only: label\(s\) \['nope'\]"):
        evaluate({"k": KanayamaPolicy.from_env}, ["recovery_line"], only={"recovery_line": ["nope"]},
                 progress=False)
    with caplog.at_level("WARNING", logger="corridor_env.evaluation"):
        result = evaluate({"k": KanayamaPolicy.from_env, "k2": KanayamaPolicy.from_env},
                          ["recovery_line", "nominal_line"], n_samples=4, progress=False,
                          only={"recovery_line": ["k"], "nominal_line": ["k"]})
    assert "'k2'" in caplog.text and "run on no case" in caplog.text
    assert result.records("recovery_line", "k2") == []


def test_a_mistyped_choice_suggests_the_closest():
    with pytest.raises(ValueError, match="did you mean 'recovery_line'"):
        gym.make("CorridorTracking-v0", scenario="recovery_lin")
    with pytest.raises(ValueError, match="did you mean 'robot'"):
        gym.make("CorridorTracking-v0", obs_frame="robt")
