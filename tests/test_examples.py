"""Every script of ``examples/`` (the site's gallery) runs to the end and prints what it says.

Each runs in a fresh interpreter from an empty directory, with the uncompiled NMPC functions
(``CORRIDOR_NMPC_COMPILE=0``; ``export_c.py`` compiles its exported C solver with make on purpose).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = sorted((ROOT / "examples").glob("*.py"))
#: A line each script prints when it did its work.
EXPECTED = {
    "first_episode.py": "recovery_s     0.5000",
    "own_controller.py": "wrote runs.json, tables.json, tables.md",
    "nmpc_rti.py": "('rti',)",
    "batched_env.py": "largest difference from SyncVectorEnv: 0.0e+00",
    "export_c.py": " 0 above 1e-06",
}


def test_every_example_is_checked():
    assert sorted(p.name for p in EXAMPLES) == sorted(EXPECTED)


@pytest.mark.parametrize("script", EXAMPLES, ids=lambda p: p.name)
def test_example_runs(script, tmp_path):
    if script.name == "export_c.py" and (shutil.which("make") is None or shutil.which("gcc") is None):
        pytest.skip("needs make and gcc")
    env = {**os.environ, "CORRIDOR_NMPC_COMPILE": "0", "MPLBACKEND": "Agg", "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, str(script), str(tmp_path / "out")] if script.name in
                         ("own_controller.py", "export_c.py") else [sys.executable, str(script)],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
    assert EXPECTED[script.name] in run.stdout, run.stdout
