"""corridor-nmpc: bad arguments exit with status 2 and name the flag, before any work starts."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import corridor_nmpc
from corridor_nmpc import __version__
from corridor_nmpc.cli import build_parser, main


def usage_error(argv, flag, tmp_path, capsys):
    """Run ``argv`` ({tmp} = tmp_path, where ``file`` is a file): exit status 2, a message on
    stderr naming ``flag``, no traceback."""
    (tmp_path / "file").write_text("not a directory")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert flag in err and "Traceback" not in err, err


@pytest.mark.parametrize("argv, flag", [
    (["compare", "--scenario", "nope", "--out", "{tmp}/o"], "--scenario"),
    (["compare", "--nmpc-solver", "bogus", "--out", "{tmp}/o"], "--nmpc-solver"),
    (["compare", "--controllers", "rl_nope", "--out", "{tmp}/o"], "--controllers"),
    (["compare", "--rl", "{tmp}/missing", "--out", "{tmp}/o"], "--rl"),
    (["compare", "--out", "{tmp}/file"], "--out"),
    (["compare", "--n-jobs", "0", "--out", "{tmp}/o"], "--n-jobs"),
    (["compare", "--n-samples", "1", "--out", "{tmp}/o"], "--n-samples"),
    (["reproduce", "--out", "{tmp}/file"], "--out"),
    (["reproduce", "--only", "nope", "--out", "{tmp}/o"], "--only"),
    (["reproduce", "--solver", "bogus"], "--solver"),
    (["reproduce", "--jobs", "x"], "--jobs"),
    (["robustness", "--out", "{tmp}/o", "--models", "{tmp}/missing"], "--models"),
    (["robustness", "--out", "{tmp}/o", "--models", "{tmp}", "--controllers", "rl_ppo"], "--models"),
    (["robustness", "--out", "{tmp}/o", "--axes", "nope"], "--axes"),
    (["robustness", "--out", "{tmp}/o", "--n-ic", "0"], "--n-ic"),
    (["robustness", "--out", "{tmp}/file"], "--out"),
    (["robustness", "--out", "{tmp}/o", "--replot"], "--replot"),
    (["robustness", "--out", "{tmp}/o", "--checkpoint", "{tmp}/file"], "--checkpoint"),
    (["bench"], "bench"),
    (["bench", "nope"], "which"),
])
def test_bad_arguments_exit_2_naming_the_flag(argv, flag, tmp_path, capsys):
    usage_error(argv, flag, tmp_path, capsys)
    assert not (tmp_path / "o" / "tables.json").exists()  # no work was done


def test_every_flag_has_help_text():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        for action in p._actions:
            if action.option_strings and action.dest not in ("help",):
                assert action.help, (name, action.dest)


def test_console_entry_point_runs_from_any_directory(tmp_path):
    # the same code as this test process imports, run from an unrelated directory
    root = str(Path(corridor_nmpc.__file__).resolve().parents[1])
    env = {**os.environ, "PYTHONPATH": root}
    out = subprocess.run([sys.executable, "-m", "corridor_nmpc.cli", "--version"], cwd=tmp_path,
                         capture_output=True, text=True, check=True, env=env)
    assert __version__ in out.stdout
    listing = subprocess.run([sys.executable, "-m", "corridor_nmpc.cli", "list"], cwd=tmp_path,
                             capture_output=True, text=True, check=True, env=env).stdout
    assert "nmpc_footprint" in listing and "kanayama_tl" in listing and "paper" in listing


@pytest.mark.parametrize("argv, flag", [
    (["compare", "--seed", "-1", "--out", "{tmp}/o"], "--seed"),
    (["compare", "--seed", "x", "--out", "{tmp}/o"], "--seed"),
    (["compare", "--out", "{tmp}/file/sub"], "--out"),
    (["robustness", "--out", "{tmp}/o", "--scheduler", "tcp://127.0.0.1:9"], "--scheduler"),
    (["robustness", "--out", "{tmp}/o", "--n-jobs", "-2"], "--n-jobs"),
    (["delay", "--out", "{tmp}/o", "--n-ic", "0"], "--n-ic"),
    (["delay", "--out", "{tmp}/o", "--n-samples", "1"], "--n-samples"),
    (["delay", "--out", "{tmp}/o", "--scenarios", "nope"], "--scenarios"),
    (["delay", "--out", "{tmp}/o", "--n-jobs", "0"], "--n-jobs"),
    (["delay", "--out", "{tmp}/o", "--address", "auto"], "--address"),
    (["delay", "--out", "{tmp}/file"], "--out"),
    (["delay", "--out", "{tmp}/o", "--replot"], "--replot"),
    (["delay"], "--out"),
    (["bench", "env", "--steps", "0"], "--steps"),
    (["bench", "env", "--scenario", "nope"], "--scenario"),
    (["list", "extra"], "unrecognized"),
])
def test_more_bad_arguments_exit_2_and_write_nothing(argv, flag, tmp_path, capsys):
    usage_error(argv, flag, tmp_path, capsys)
    assert not (tmp_path / "o").exists()  # nothing written, not even the directory


def test_an_unreachable_scheduler_is_a_usage_error_naming_it(tmp_path, capsys, monkeypatch):
    pytest.importorskip("distributed")
    from corridor_env import sweep

    monkeypatch.setattr(sweep, "CONNECT_TIMEOUT_S", 1.0)
    address = "tcp://127.0.0.1:9"  # the discard port: nothing listens
    with pytest.raises(SystemExit) as exc:
        main(["robustness", "--quick", "--axes", "speed", "--controllers", "kanayama", "--backend", "dask",
              "--scheduler", address, "--out", str(tmp_path / "o")])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert f"--scheduler {address}" in err and "no dask scheduler answers" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


SUBCOMMANDS = ("reproduce", "compare", "robustness", "delay", "train", "rl-report", "bench", "list", "cache",
               "export-c")


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_every_subcommand_help_exits_0_in_plain_text(command):
    root = str(Path(corridor_nmpc.__file__).resolve().parents[1])
    proc = subprocess.run([sys.executable, "-m", "corridor_nmpc.cli", command, "--help"], capture_output=True,
                          text=True, env={**os.environ, "PYTHONPATH": root}, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "usage:" in proc.stdout and "Traceback" not in proc.stderr
    assert "``" not in proc.stdout and ":mod:" not in proc.stdout and ":func:" not in proc.stdout


def test_the_subcommand_list_is_the_parser():
    from corridor_nmpc import cli

    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    assert tuple(sub.choices) == cli.SUBCOMMANDS == SUBCOMMANDS


def test_main_help_has_no_markup_and_its_examples_parse(capsys):
    from corridor_nmpc import cli

    with pytest.raises(SystemExit) as exc:
        main(["--help"])
    assert exc.value.code == 0
    text = capsys.readouterr().out
    assert "``" not in text and ":mod:" not in text
    examples = [line.split()[1:] for line in cli.__doc__.splitlines()
                if line.strip().startswith("corridor-nmpc ")]
    assert len(examples) >= 6 and {e[0] for e in examples} == set(SUBCOMMANDS)
    parser = build_parser()
    for words in examples:
        if words[0] in ("train", "bench"):
            continue  # their options belong to the zoo and the benchmark (tested below)
        parser.parse_args(words)  # every required flag is there


def test_train_help_gives_the_project_defaults_first(capsys):
    pytest.importorskip("rl_zoo3")
    with pytest.raises(SystemExit) as exc:
        main(["train", "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    ours = out.index("CorridorTrackingRandom-v0")
    assert ours < out.index("--n-timesteps") and "models/hyperparams" in out


def test_train_defaults_to_the_training_env(monkeypatch):
    from corridor_nmpc import training

    seen = {}
    monkeypatch.setattr(training, "main", lambda argv: seen.setdefault("argv", argv) and 0)
    assert main(["train", "--algo", "ppo", "-n", "10"]) == 0
    argv = seen["argv"]
    assert argv[argv.index("--env") + 1] == "CorridorTrackingRandom-v0"
    seen.clear()
    main(["train", "--env", "CorridorTrackingRandom-v0"])
    assert seen["argv"].count("--env") == 1
    seen.clear()
    main(["train", "--env=CorridorTrackingRandom-v0"])  # the zoo's = form is the user's --env too
    assert "--env" not in seen["argv"]


def test_bench_help_and_bench_env_run(capsys):
    assert main(["bench", "--help"]) == 0
    assert "solvers" in capsys.readouterr().out
    assert main(["bench", "env", "--steps", "5", "--repeats", "1"]) == 0
    out = capsys.readouterr().out
    assert "ratio CorridorTracking-v0 (global) / Pendulum-v1" in out


def test_delay_replot_rewrites_the_tables(tmp_path):
    from corridor_env.report import write_delay_study

    eps = [{"latP95": 0.01, "viol_pct": 0.0, "collision_pct": 0.0, "clearance_min": 0.05,
            "body_collision_pct": 0.0, "psiP95": 0.01, "t_ms": 1.0, "fallback_pct": 0.0}] * 2
    doc = {"meta": {"n_ic": 2, "n_samples": 10, "ic_range": [0.1, 0.05]},
           "cells": [{"scenario": "aisle_turn", "variant": "improved", "assumed": 0, "true": 0,
                      "seeds": [0, 1], "episodes": eps}]}
    write_delay_study(doc, tmp_path)
    (tmp_path / "delay.md").unlink()
    assert main(["delay", "--out", str(tmp_path), "--replot"]) == 0
    assert "| improved | 0 | 0 | 10.0" in (tmp_path / "delay.md").read_text()


# ---------------------------------------------------------------------------- optional extras
def _no_module(monkeypatch, *names):
    """Simulate an install without ``names`` (``import name`` raises ModuleNotFoundError)."""
    for name in names:
        monkeypatch.setitem(sys.modules, name, None)


@pytest.mark.parametrize("argv", [["train", "--help"], ["train", "--algo", "ppo"], ["bench", "rl"]])
def test_a_path_without_the_rl_extra_names_the_extra(argv, monkeypatch, capsys):
    _no_module(monkeypatch, "rl_zoo3")
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    captured = capsys.readouterr()
    assert 'pip install "corridor-nmpc[rl]"' in captured.err and "Traceback" not in captured.err
    assert captured.err.strip().splitlines()[-1].startswith("corridor-nmpc ")  # argparse's one line
    if "--help" in argv:  # the project's part of the help is still shown
        assert "CorridorTrackingRandom-v0" in captured.out


@pytest.mark.parametrize("argv", [
    ["robustness", "--quick", "--backend", "dask", "--out", "{tmp}/o"],
    ["robustness", "--quick", "--backend", "ray", "--out", "{tmp}/o"],
    ["delay", "--backend", "dask", "--out", "{tmp}/o"],
])
def test_a_cluster_backend_without_the_cluster_extra_names_the_extra(argv, tmp_path, monkeypatch, capsys):
    _no_module(monkeypatch, "distributed", "ray")
    usage_error(argv, '--backend', tmp_path, capsys)
    assert not (tmp_path / "o").exists()


def test_the_extra_is_named_in_the_message(monkeypatch, tmp_path, capsys):
    _no_module(monkeypatch, "distributed")
    with pytest.raises(SystemExit):
        main(["robustness", "--quick", "--backend", "dask", "--out", str(tmp_path / "o")])
    assert 'pip install "corridor-nmpc[cluster]"' in capsys.readouterr().err


@pytest.mark.parametrize("argv, flag", [
    (["train", "--env", "NoSuchEnv-v0"], "--env NoSuchEnv-v0"),
    (["train", "--env", "CorridorTrackingRandom-v1"], "did you mean 'CorridorTrackingRandom-v0'"),
    (["train", "--algo", "nope"], "--algo nope"),
    (["train", "--algo", "a2c"], "--conf-file"),
    (["train", "--conf-file", "{tmp}/missing.yml"], "--conf-file"),
    (["train", "--env", "CorridorTracking-v0"], "no hyperparameters for --env CorridorTracking-v0"),
    (["train", "--vec-env", "nope"], "--vec-env"),
    (["train", "-f", "{tmp}/file"], "--log-folder"),
    (["train", "--hyperparams", "n_envs"], "--hyperparams n_envs"),
    (["train", "--gym-packages", "no_such_package_here"], "--gym-packages"),
    (["train", "-i", "{tmp}/file"], "--trained-agent"),
])
def test_train_bad_values_are_usage_errors_naming_the_flag(argv, flag, tmp_path, capsys, monkeypatch):
    pytest.importorskip("rl_zoo3")
    from corridor_nmpc import training

    monkeypatch.setattr(training, "main", lambda argv: pytest.fail("the zoo ran"))
    usage_error(argv, flag, tmp_path, capsys)


def test_train_flags_needing_optional_packages_say_what_to_install(monkeypatch, tmp_path, capsys):
    pytest.importorskip("rl_zoo3")
    _no_module(monkeypatch, "tensorboard", "wandb")
    usage_error(["train", "-tb", "{tmp}/tb"], "pip install tensorboard", tmp_path, capsys)
    usage_error(["train", "--track"], "pip install wandb", tmp_path, capsys)


# ---------------------------------------------------------------------------- suites, list
def test_list_shows_every_suite_and_the_extras(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    from corridor_env.evaluation import SUITE_NAMES

    assert "heldout" in SUITE_NAMES
    suites = out[out.index("suites:"):out.index("extras:")]
    for name in SUITE_NAMES:
        assert f"  {name} " in suites
    assert "rl " in out[out.index("extras:"):] and "cluster" in out and "video" in out


@pytest.mark.parametrize("name, suggestion", [("papr", "paper"), ("heldou", "heldout"),
                                              ("recovery_lin", "recovery_line")])
def test_an_unknown_scenario_lists_the_suites_with_a_suggestion(name, suggestion, tmp_path, capsys):
    usage_error(["compare", "--scenarios", name, "--out", "{tmp}/o"], f"did you mean {suggestion!r}",
                tmp_path, capsys)
    usage_error(["compare", "--scenarios", name, "--out", "{tmp}/o"], "paper, aisles, heldout",
                tmp_path, capsys)


def test_help_texts_name_the_suites(capsys):
    with pytest.raises(SystemExit):
        main(["compare", "--help"])
    assert "heldout" in capsys.readouterr().out


# ---------------------------------------------------------------------------- export-c
@pytest.mark.parametrize("argv, flag", [
    (["--prediction-horizon", "1"], "--prediction-horizon"),
    (["--prediction-horizon", "1001"], "--prediction-horizon"),
    (["--steps", "100000"], "--steps"),
    (["--steps", "300", "--scenario", "lane_change"], "--steps"),
    (["--variant", "improved_footprint"], "--variant"),
])
def test_export_c_out_of_range_values_are_usage_errors_before_any_work(argv, flag, tmp_path, capsys):
    args = ["export-c", "--variant", "improved", "--out", "{tmp}/o", *argv]
    usage_error(args, flag, tmp_path, capsys)
    assert not (tmp_path / "o").exists()


def test_export_c_states_its_limits_and_offers_only_what_it_exports(capsys):
    with pytest.raises(SystemExit):
        main(["export-c", "--help"])
    out = capsys.readouterr().out
    usage = out[:out.index("--out")]
    assert "improved_footprint" not in usage
    assert "{standard,hard,soft_fixed,soft_no_adaptive,improved}" in usage
    assert "2 to 1000" in out and "recovery_line 630" in out and "lane_change 220" in out


def test_export_c_takes_a_horizon_beyond_the_default_preview(tmp_path):
    out = tmp_path / "exp"
    assert main(["export-c", "--variant", "standard", "--prediction-horizon", "25", "--steps", "2",
                 "--out", str(out)]) == 0
    assert "#define NMPC_HORIZON 25" in (out / "nmpc_layout.h").read_text()


# ---------------------------------------------------------------------------- unwritable outputs
def _unwritable(tmp_path):
    """Directories nobody can write to: /proc (even root), and a read-only one for other users."""
    dirs = [Path("/proc")]
    if os.geteuid() != 0:
        ro = tmp_path / "ro"
        ro.mkdir()
        ro.chmod(0o555)
        dirs.append(ro)
    return dirs


@pytest.mark.parametrize("flag, argv", [
    ("--checkpoint", ["robustness", "--quick", "--axes", "speed", "--controllers", "kanayama",
                      "--out", "{tmp}/o", "--checkpoint", "{dir}"]),
    ("--out", ["robustness", "--quick", "--axes", "speed", "--controllers", "kanayama", "--out", "{dir}/o"]),
    ("--out", ["compare", "--scenarios", "recovery_line", "--out", "{dir}/o"]),
    ("--out", ["reproduce", "--out", "{dir}"]),
    ("--out", ["export-c", "--variant", "standard", "--out", "{dir}/x"]),
    ("--log-folder", ["train", "-f", "{dir}/logs"]),
])
def test_an_unwritable_output_or_checkpoint_is_a_usage_error_before_any_work(flag, argv, tmp_path, capsys):
    if argv[0] == "train":
        pytest.importorskip("rl_zoo3")
    for d in _unwritable(tmp_path):
        usage_error([a.replace("{dir}", str(d)) for a in argv], flag, tmp_path, capsys)
        assert not (tmp_path / "o").exists()


def test_a_library_checkpoint_that_cannot_be_written_is_a_value_error():
    from corridor_env.evaluation import evaluate

    with pytest.raises(ValueError, match="checkpoint"):
        evaluate({"zero": lambda env: None}, ["recovery_line"], checkpoint="/proc/ckpt", keep_series=False,
                 progress=False)


# ---------------------------------------------------------------------------- robustness: nothing dropped
def test_a_delay_only_controller_outside_the_delay_axis_is_a_usage_error(tmp_path, capsys):
    usage_error(["robustness", "--quick", "--axes", "speed", "--controllers", "nmpc_improved_dc",
                 "--out", "{tmp}/o"], "delay axis", tmp_path, capsys)


# ---------------------------------------------------------------------------- deprecated spellings
@pytest.mark.parametrize("command, old, new, value, dest, expected", [
    ("reproduce", "--jobs", "--n-jobs", "3", "n_jobs", 3),
    ("compare", "--nmpc-solver", "--solver", "ipopt", "solver", "ipopt"),
    ("compare", "--scenario", "--scenarios", "recovery_line", "scenarios", ["recovery_line"]),
])
def test_old_flag_spellings_still_work_and_warn_once(command, old, new, value, dest, expected, capsys):
    from corridor_nmpc.argtypes import reset_deprecation_warnings

    reset_deprecation_warnings()
    tail = ["--out", "x"] if command == "compare" else []
    parser = build_parser()
    a = parser.parse_args([command, new, value, *tail])
    assert capsys.readouterr().err == ""
    b = parser.parse_args([command, old, value, *tail])
    assert getattr(a, dest) == getattr(b, dest) == expected
    err = capsys.readouterr().err
    assert err.count("deprecated") == 1 and f"use {new}" in err and "1.1.0" in err
    parser.parse_args([command, old, value, *tail])
    assert "deprecated" not in capsys.readouterr().err  # once per process
    sub = next(x for x in parser._actions if x.__class__.__name__ == "_SubParsersAction").choices[command]
    assert not re.search(rf"{old}(?![\w-])", sub.format_help())  # the help shows the new spelling only


def test_every_subcommand_spells_workers_and_the_nmpc_solver_alike():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.__class__.__name__ == "_SubParsersAction")
    for name, p in sub.choices.items():
        flags = {o for a in p._actions if a.help != "==SUPPRESS==" for o in a.option_strings}
        assert not {"--jobs", "--nmpc-solver"} & flags, (name, flags)
        if name != "export-c":  # one scenario there; a list everywhere else
            assert "--scenario" not in flags, (name, flags)
        if name in ("reproduce", "compare", "robustness", "delay", "rl-report"):
            assert "--n-jobs" in flags, name
        if name in ("reproduce", "compare"):
            assert "--solver" in flags, name
