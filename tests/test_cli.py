"""corridor-nmpc: bad arguments exit with status 2 and name the flag, before any work starts."""

import os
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
    (["robustness", "--out", "{tmp}/o", "--models", "{tmp}", "--controllers", "rl_ppo"], "--controllers"),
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
    main(["train", "--env", "CorridorTracking-v0"])
    assert seen["argv"].count("--env") == 1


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
