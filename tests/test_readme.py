"""The README is a front page: short, its two Quickstart commands, links that resolve, and the
own-controller example gives sane results beyond the scenarios it prints (tests/test_doc_snippets.py
runs every block verbatim)."""

import re
from pathlib import Path

import numpy as np

from corridor_env.report import tables_markdown
from corridor_nmpc.experiments import evaluate

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
#: The set-up and main job, and the tests: what CI and a new user run.
QUICKSTART = ('python3 -m venv .venv && .venv/bin/pip install torch==2.13.0 && .venv/bin/pip install '
              '-e ".[dev]" && .venv/bin/corridor-nmpc reproduce --out results/paper',
              ".venv/bin/python -m pytest -q")


def _example() -> str:
    text = README.read_text()
    section = text[text.index("## Evaluate your own controller"):]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_readme_is_a_front_page():
    text = README.read_text()
    assert len(text.splitlines()) <= 120
    blocks = re.findall(r"```bash\n(.*?)\n```", text, re.S)
    assert blocks[:2] == list(QUICKSTART)
    for heading in ("## Quickstart", "## Run the improved NMPC", "## Evaluate your own controller",
                    "## Headline results", "## Cite"):
        assert heading in text
    assert "<!-- rl-results:start -->\n" in text and "<!-- rl-results:end -->" in text


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text()
    assert QUICKSTART[1].removeprefix(".venv/bin/") in ci


def test_readme_links_resolve():
    text = README.read_text()
    links = [t for t in re.findall(r"\]\(([^)#]+)(?:#[^)]*)?\)", text) if "://" not in t]
    assert links
    missing = [t for t in links if not (ROOT / t).exists()]
    assert not missing


def test_readme_controller_runs_through_evaluate():
    code = _example()
    assert "evaluate(" in code
    namespace: dict = {}
    exec(code.split("result = evaluate(")[0], namespace)  # the imports and the class
    result = evaluate({"mine": namespace["MyController"]}, ["recovery_line", "multi_ic_circle"],
                      n_samples=120, progress=False)
    single = result.tables["recovery_line"]["mine"]
    # it gets back into the corridor and never leaves the aisle
    assert single["recovery_s"] is not None and single["collision_pct"] == 0.0
    multi = result.tables["multi_ic_circle"]["mine"]
    assert multi["collision_pct"]["mean"] < 5.0 and np.isfinite(multi["latP95"]["mean"])
    assert "## recovery_line" in tables_markdown(result)
