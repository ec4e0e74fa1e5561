"""Reproduce the paper's simulation study (SPEC §5–§7): every scenario with the paper's controllers.

Usage::

    python scripts/reproduce_paper.py [--out results/paper] [--jobs 2] [--solver sqp]

Writes ``DIR/tables.json`` (``{scenario: {controller: {metric: value} | null}}``; multi-IC metrics as
``{"mean": x, "std": y}``; ``null`` where the controller was infeasible at the first step, the paper's
N/A), ``DIR/tables.md`` in the paper's table layout, ``DIR/runs.json`` (every episode's metrics and
first-step solver status, including the hard variant's fallback runs) and one figure per scenario.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from joblib import Parallel, delayed  # noqa: E402
from tqdm import tqdm  # noqa: E402

import corridor_env  # noqa: E402,F401
from controllers import SOLVERS, NMPCPolicy  # noqa: E402
from corridor_env.metrics import METRIC_KEYS, aggregate_metrics  # noqa: E402
from corridor_env.render import offset_curve  # noqa: E402
from corridor_env.runner import run_episode  # noqa: E402
from corridor_env.scenarios import MULTI_IC_PAIRS, MULTI_IC_STUDIES, SCENARIOS  # noqa: E402

log = logging.getLogger("reproduce_paper")

#: Table order of the scenarios (tables.json keys; multi_ic_line_alpha0 is this project's addition).
SINGLE_SCENARIOS = ("nominal_line", "nominal_circle", "recovery_line", "recovery_circle",
                    "hardware_line", "hardware_circle")
MULTI_SCENARIOS = tuple(MULTI_IC_STUDIES)
ZOOM_SAMPLES = 80  # trajectory panels show the first 4 s


@dataclass(frozen=True)
class Job:
    """One closed-loop episode of the study."""

    table: str
    controller: str
    env_kwargs: Mapping[str, Any]
    options: Mapping[str, float] | None = None
    ic_index: int | None = None


@dataclass
class JobResult:
    job: Job
    metrics: dict[str, float | None]
    first_status: str
    first_success: bool
    fallback_steps: dict[str, int]  # fallback source -> number of steps
    series: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def infeasible_start(self) -> bool:
        """The controller reported the first step infeasible (not merely a solver failure)."""
        return not self.first_success and self.first_status.startswith("infeasible")


def build_jobs(n_samples: int | None = None) -> list[Job]:
    """All episodes of the study, from the scenario data (``n_samples`` shortens every episode)."""
    extra = {} if n_samples is None else {"n_samples": n_samples}
    jobs: list[Job] = []
    for name in SINGLE_SCENARIOS:
        scen = SCENARIOS[name]
        for ctrl in scen.controllers:
            jobs.append(Job(name, ctrl, {"scenario": name, **extra}))
    for table, (base, path_overrides) in MULTI_IC_STUDIES.items():
        scen = SCENARIOS[base]
        for ctrl in scen.controllers:
            for i, (e_lat, e_psi) in enumerate(MULTI_IC_PAIRS):
                jobs.append(Job(table, ctrl, {"scenario": base, **path_overrides, **extra},
                                {"initial_lateral_error": e_lat, "initial_heading_error": e_psi}, i))
    return jobs


def run_job(job: Job, solver: str) -> JobResult:
    """Run one episode (in a worker process)."""
    env = gym.make("CorridorTracking-v0", **job.env_kwargs)
    policy = NMPCPolicy.from_env(env, variant=job.controller, solver=solver)
    result = run_episode(env, policy, seed=0, options=dict(job.options) if job.options else None)
    env.close()
    info = result.log.policy_info
    if not info:
        raise RuntimeError(f"{job.controller} logged no per-step solver info (last_info); cannot tell "
                           "a feasible first step from an infeasible one")
    first = info[0]
    lg = result.log
    series = {"t": lg.t, "x": lg.state[:, 0], "y": lg.state[:, 1], "e_lat": lg.e_lat,
              "e_lon": lg.e_lon, "e_psi": lg.e_psi}
    if job.ic_index is None:
        series.update(x_ref=lg.reference[:, 0], y_ref=lg.reference[:, 1])
    sources = Counter(str(i.get("fallback_source")) for i in info if i.get("fallback"))
    return JobResult(job, result.metrics, str(first.get("status")), bool(first.get("success")),
                     dict(sources), series)


def tables_from_results(results: list[JobResult]) -> dict[str, dict[str, Any]]:
    """tables.json content: per scenario and controller, metrics, mean/std over ICs, or None (N/A)."""
    tables: dict[str, dict[str, Any]] = {}
    for table in SINGLE_SCENARIOS + MULTI_SCENARIOS:
        rows = [r for r in results if r.job.table == table]
        tables[table] = {}
        for ctrl in dict.fromkeys(r.job.controller for r in rows):
            runs = [r for r in rows if r.job.controller == ctrl]
            if any(r.infeasible_start for r in runs):
                tables[table][ctrl] = None  # infeasible at the first step: the paper's N/A
            elif table in MULTI_SCENARIOS:
                tables[table][ctrl] = aggregate_metrics([r.metrics for r in runs])
            else:
                tables[table][ctrl] = dict(runs[0].metrics)
    return tables


_FORMATS = {"latP95": "{:.4f}", "latMax": "{:.4f}", "lonP95": "{:.4f}", "lonMax": "{:.4f}",
            "psiP95": "{:.4f}", "psiMax": "{:.4f}", "viol_pct": "{:.1f}", "t_ms": "{:.2f}",
            "recovery_s": "{:.2f}"}
_HEADERS = {"latP95": "latP95 (m)", "latMax": "latMax (m)", "lonP95": "lonP95 (m)",
            "lonMax": "lonMax (m)", "psiP95": "psiP95 (rad)", "psiMax": "psiMax (rad)",
            "viol_pct": "viol%", "t_ms": "t_ms", "recovery_s": "recovery (s)"}


def _fmt(key: str, value: Any) -> str:
    if value is None:
        return "never" if key == "recovery_s" else "—"
    if isinstance(value, dict):
        if value["mean"] is None:
            return "—"
        return f"{_FORMATS[key].format(value['mean'])} ± {_FORMATS[key].format(value['std'])}"
    return _FORMATS[key].format(value)


def fallback_counts(results: list[JobResult]) -> dict[str, dict[str, Counter[str]]]:
    """table -> controller -> fallback source -> steps, summed over a table's episodes."""
    out: dict[str, dict[str, Counter[str]]] = {}
    for r in results:
        out.setdefault(r.job.table, {}).setdefault(r.job.controller, Counter()).update(r.fallback_steps)
    return out


def tables_markdown(tables: dict[str, dict[str, Any]], solver: str,
                    fallbacks: dict[str, dict[str, Counter[str]]] | None = None) -> str:
    """The paper's table layout: one table per scenario, controllers as rows, metrics as columns.

    Under each table, the steps on which a shown controller used a documented fallback (e.g. the
    IPOPT second chance after an SQP failure), so no row hides solver trouble."""
    lines = ["# Reproduced simulation study", "",
             f"Solver: `{solver}`. N/A: infeasible at the first step (hard corridor started outside it). "
             "Multi-IC rows: mean ± std over the ten initial conditions of SPEC §5. "
             "recovery: time of the first sample back within d_safe.", ""]
    for table, rows in tables.items():
        title = table
        if table in MULTI_IC_STUDIES:
            base, over = MULTI_IC_STUDIES[table]
            title += f" (base {base}{', ' + str(dict(over)) if over else ''})"
        else:
            title += f" — {SCENARIOS[table].description}"
        lines += [f"## {title}", "", "| controller | " + " | ".join(_HEADERS[k] for k in METRIC_KEYS) + " |",
                  "|---|" + "---|" * len(METRIC_KEYS)]
        for ctrl, metrics in rows.items():
            if metrics is None:
                cells = ["N/A"] * len(METRIC_KEYS)
            else:
                cells = [_fmt(k, metrics[k]) for k in METRIC_KEYS]
            lines.append(f"| {ctrl} | " + " | ".join(cells) + " |")
        used = {c: n for c, n in (fallbacks or {}).get(table, {}).items() if n and rows.get(c) is not None}
        if used:
            parts = [f"{c}: " + ", ".join(f"{k} × {src}" for src, k in sorted(n.items()))
                     for c, n in used.items()]
            lines += ["", "Fallback steps: " + "; ".join(parts)]
        lines.append("")
    return "\n".join(lines)


def plot_single(table: str, rows: list[JobResult], out: Path) -> None:
    """Trajectory in the corridor and the three errors over time, all controllers overlaid."""
    scen = SCENARIOS[table]
    env = gym.make("CorridorTracking-v0", **rows[0].job.env_kwargs)
    base = env.unwrapped
    d_safe = base.params.d_safe
    n = base.n_samples
    ref_states, _ = base.reference_window(0, n)
    heading = base.error_headings(0, n)
    env.close()
    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    ax = axes[0, 0]
    walls = (base.params.aisle_width / 2, -base.params.aisle_width / 2)
    for off in walls:
        w = offset_curve(ref_states, heading, off)
        ax.plot(w[:, 0], w[:, 1], "k-", lw=1.0)
    for off in (d_safe, -d_safe):
        w = offset_curve(ref_states, heading, off)
        ax.plot(w[:, 0], w[:, 1], "g--", lw=0.8)
    ax.plot(ref_states[:, 0], ref_states[:, 1], color="0.5", lw=0.8, label="reference")
    for r in rows:
        ax.plot(r.series["x"], r.series["y"], lw=1.2, label=_label(r))
    # Zoom on the first seconds, where the recovery happens: at full scale the 0.1 m band is invisible.
    zoom = ref_states[: min(n, ZOOM_SAMPLES), :2]
    lo, hi = zoom.min(axis=0) - 0.4, zoom.max(axis=0) + 0.4
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(f"{table}: first {ZOOM_SAMPLES * base.params.dt:.0f} s of the trajectory "
                 "(walls black, ±d_safe green)", fontsize=9)
    ax.legend(fontsize=8)
    for ax, key, unit in ((axes[0, 1], "e_lat", "m"), (axes[1, 0], "e_lon", "m"),
                          (axes[1, 1], "e_psi", "rad")):
        for r in rows:
            ax.plot(r.series["t"], r.series[key], lw=1.2, label=_label(r))
        if key == "e_lat":
            for off in (d_safe, -d_safe):
                ax.axhline(off, color="g", ls="--", lw=0.8)
            ax.axhline(base.params.wall_clearance, color="k", lw=0.8)
            ax.axhline(-base.params.wall_clearance, color="k", lw=0.8)
        ax.set_xlabel("t (s)")
        ax.set_ylabel(f"{key} ({unit})")
        ax.grid(alpha=0.3)
    axes[0, 1].set_title("lateral error (±d_safe dashed, wall clearance solid)")
    axes[0, 1].legend(fontsize=8)
    fig.suptitle(scen.description)
    fig.tight_layout()
    fig.savefig(out / f"{table}.png", dpi=110)
    plt.close(fig)


def plot_multi(table: str, rows: list[JobResult], out: Path, d_safe: float) -> None:
    """Lateral error over time for the ten initial conditions, one panel per controller."""
    ctrls = list(dict.fromkeys(r.job.controller for r in rows))
    fig, axes = plt.subplots(1, len(ctrls), figsize=(4 * len(ctrls), 3.5), sharey=True, squeeze=False)
    for ax, ctrl in zip(axes[0], ctrls, strict=True):
        for r in rows:
            if r.job.controller == ctrl:
                ax.plot(r.series["t"], r.series["e_lat"], lw=0.9)
        for off in (d_safe, -d_safe):
            ax.axhline(off, color="g", ls="--", lw=0.8)
        na = any(r.infeasible_start for r in rows if r.job.controller == ctrl)
        ax.set_title(ctrl + (" (N/A: fallback shown)" if na else ""), fontsize=9)
        ax.set_xlabel("t (s)")
        ax.set_xlim(0, 10)
        ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("e_lat (m)")
    fig.suptitle(f"{table}: lateral error, ten initial conditions (first 10 s)")
    fig.tight_layout()
    fig.savefig(out / f"{table}.png", dpi=110)
    plt.close(fig)


def _label(r: JobResult) -> str:
    return r.job.controller + (" (N/A, fallback)" if r.infeasible_start else "")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("results/paper"), help="output directory")
    parser.add_argument("--jobs", type=int, default=2, help="parallel worker processes (default 2)")
    parser.add_argument("--solver", default="sqp", choices=SOLVERS,
                        help="NMPC solver (default: sqp, the fast default; ipopt: the paper's settings)")
    parser.add_argument("--only", nargs="*", default=None,
                        help="restrict to these table keys (e.g. recovery_line multi_ic_circle)")
    parser.add_argument("--n-samples", type=int, default=None,
                        help="shorten every episode to this many samples (smoke runs; not the paper's study)")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error("--jobs must be at least 1")
    if args.n_samples is not None and args.n_samples < 2:
        parser.error("--n-samples must be at least 2")
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    args.out.mkdir(parents=True, exist_ok=True)
    jobs = build_jobs(args.n_samples)
    if args.only:
        unknown = set(args.only) - set(SINGLE_SCENARIOS + MULTI_SCENARIOS)
        if unknown:
            parser.error(f"unknown --only keys {sorted(unknown)}")
        jobs = [j for j in jobs if j.table in args.only]
    # Longest jobs first keeps both workers busy to the end.
    jobs.sort(key=lambda j: -j.env_kwargs.get("n_samples", SCENARIOS[j.env_kwargs["scenario"]].n_samples))
    t0 = time.perf_counter()
    results: list[JobResult] = list(tqdm(
        Parallel(n_jobs=args.jobs, return_as="generator")(delayed(run_job)(j, args.solver) for j in jobs),
        total=len(jobs), desc="episodes", unit="ep"))
    wall = time.perf_counter() - t0
    tables = tables_from_results(results)
    tables = {k: v for k, v in tables.items() if v}
    (args.out / "tables.json").write_text(json.dumps(tables, indent=2))
    (args.out / "tables.md").write_text(tables_markdown(tables, args.solver, fallback_counts(results)))
    runs = [{"table": r.job.table, "controller": r.job.controller, "env_kwargs": dict(r.job.env_kwargs),
             "options": dict(r.job.options) if r.job.options else None, "first_status": r.first_status,
             "first_success": r.first_success, "fallback_steps": r.fallback_steps, "metrics": r.metrics}
            for r in results]
    (args.out / "runs.json").write_text(json.dumps(runs, indent=2))
    d_safe = corridor_env.RobotParams().d_safe
    for table in tables:
        rows = sorted((r for r in results if r.job.table == table), key=lambda r: r.job.controller)
        order = list(corridor_env.VARIANTS)
        rows.sort(key=lambda r: (order.index(r.job.controller), r.job.ic_index or 0))
        if table in MULTI_SCENARIOS:
            plot_multi(table, rows, args.out, d_safe)
        else:
            plot_single(table, rows, args.out)
    log.info("%d episodes in %.1f s on %d workers; results in %s", len(results), wall, args.jobs, args.out)
    print((args.out / "tables.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
