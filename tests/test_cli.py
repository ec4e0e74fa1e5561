"""corridor-nmpc: bad arguments exit with status 2 and name the flag, before any work starts."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

import corridor_nmpc
from corridor_nmpc import __version__
from corridor_nmpc.cli import build_parser, main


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
    (["bench"], "bench"),
    (["bench", "nope"], "which"),
])
def test_bad_arguments_exit_2_naming_the_flag(argv, flag, tmp_path, capsys):
    (tmp_path / "file").write_text("not a directory")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert flag in err, err
    assert "Traceback" not in err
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
