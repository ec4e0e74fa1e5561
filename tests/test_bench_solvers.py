"""corridor-nmpc bench solvers: the side-by-side part runs and reports ratios from one run."""

from __future__ import annotations

import json

from controllers.cache import CACHE_ENV
from corridor_nmpc import bench_solvers
from corridor_nmpc.bench_solvers import main


def test_side_by_side_ratios(tmp_path, monkeypatch):
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    # the previous default's name on the uncompiled functions: nothing is compiled here
    monkeypatch.setitem(bench_solvers.CONFIGS, "functions", {"solver": "sqp", "compiled": False})
    out = tmp_path / "bench"
    assert main(["--variants", "standard", "--configs", "sqp", "functions", "ipopt", "--ratios-only",
                 "--n-samples", "6", "--no-progress", "--out", str(out)]) == 0
    result = json.loads((out / "bench_solvers.json").read_text())
    rows = result["side_by_side"]["standard"]
    assert set(rows) == {"sqp", "functions", "ipopt"}
    assert rows["ipopt"]["ratio_to_ipopt"] == 1.0 and rows["ipopt"]["cpu_ratio_to_ipopt"] == 1.0
    assert all(r["wall_median_ms"] > 0 and r["cpu_median_ms"] >= 0 for r in rows.values())
    assert "| standard | functions |" in (out / "bench_solvers.md").read_text()
    assert not (tmp_path / "cache").exists()
