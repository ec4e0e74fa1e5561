#!/usr/bin/env python
"""Compare every NMPC variant, the classic Kanayama controller and RL models on the same scenarios.

    python scripts/compare.py --out results/compare                       # defaults below
    python scripts/compare.py --scenario recovery_line --rl models/ppo --out /tmp/cmp

Scenarios: any name of ``corridor_env.SCENARIOS`` (one episode, the scenario's initial errors) or of
``corridor_env.MULTI_IC_STUDIES`` (the ten SPEC §5 initial-error pairs; mean ± std). Default: the
recovery and multi-IC ones. RL models (``--rl DIR``, default ``models/ppo`` and ``models/sac`` when
present) run on envs built from their saved env kwargs (``RLPolicy.make_env``): same plant, path
and initial state, their own observation layout.

Writes ``comparison.json`` as ``{scenario: {controller: {metric: value, "action_ms": median compute
per action, ...}}}``, ``comparison.md`` and ``e_lat_<scenario>.png`` (lateral error over time).
The body metrics ``clearance_min`` / ``body_collision_pct`` of ``corridor_env.metrics`` are
tabulated when the metrics module provides them. Extra keys per entry (all from
``corridor_env.metrics``): ``collision_pct`` (% of samples with the centre beyond the wall clearance
W_aisle/2 - W_robot/2, the env's ``info["collision"]``), ``fallback_pct`` (% of steps where the
controller reported a fallback), ``infeasible_start`` (episodes whose first step the controller
reported infeasible: the paper's N/A, the numbers are then those of its fallback), ``n_episodes``;
multi-IC entries add ``<metric>_std`` and ``never_recovered`` (episode count).
Episodes run in parallel over ``--n-jobs`` processes (joblib).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from corridor_env.costs import VARIANTS
from corridor_env.scenarios import episodes_of

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_SCENARIOS = ("recovery_line", "recovery_circle", "multi_ic_line", "multi_ic_circle",
                     "multi_ic_line_alpha0")
KANAYAMA = {"kanayama": "kanayama1990", "kanayama_tl": "torque_limited"}
TABLE_KEYS = ("latP95", "latMax", "lonP95", "psiP95", "viol_pct", "recovery_s", "collision_pct",
              "clearance_min", "body_collision_pct", "fallback_pct", "action_ms")


def _make(controller: str, rl_dirs: dict[str, str], base: str, env_kw: dict[str, Any],
          nmpc_solver: str | None) -> tuple[Any, Any]:
    """(env, policy) for one controller name."""
    import gymnasium as gym

    import corridor_env  # noqa: F401

    if controller in rl_dirs:
        import torch

        from controllers.rl import RLPolicy

        torch.set_num_threads(1)
        policy = RLPolicy.load(rl_dirs[controller])
        return policy.make_env(base, **env_kw), policy
    env = gym.make("CorridorTracking-v0", scenario=base, **env_kw)
    if controller in KANAYAMA:
        from controllers.kanayama import KanayamaPolicy

        return env, KanayamaPolicy.from_env(env, gains=KANAYAMA[controller])
    from controllers import NMPCPolicy

    variant = controller.removeprefix("nmpc_")
    kw = {"solver": nmpc_solver} if nmpc_solver else {}
    return env, NMPCPolicy.from_env(env, variant=variant, **kw)


def run_task(scenario: str, controller: str, rl_dirs: dict[str, str], n_samples: int | None,
             nmpc_solver: str | None) -> dict[str, Any]:
    """All episodes of one (scenario, controller): per-episode metrics, e_lat series, step times."""
    from corridor_env.metrics import fallback_pct
    from corridor_env.runner import run_episode

    base, overrides, options = episodes_of(scenario)
    env_kw = dict(overrides)
    if n_samples is not None:
        env_kw["n_samples"] = n_samples
    t0 = time.perf_counter()
    env, policy = _make(controller, rl_dirs, base, env_kw, nmpc_solver)
    runs = []
    for opt in options:
        if hasattr(policy, "reset"):
            policy.reset()
        res = run_episode(env, policy, seed=0, options=opt)
        info = res.log.policy_info
        runs.append({
            "metrics": res.metrics,
            "e_lat": res.log.e_lat.tolist(),
            "t": res.log.t.tolist(),
            "step_s": res.log.solve_times_s().tolist(),
            "fallback_pct": fallback_pct(info) or 0.0,
            "infeasible_start": bool(info) and str(info[0].get("status", "")).startswith("infeasible"),
            "options": opt,
        })
    env.close()
    return {"scenario": scenario, "controller": controller, "runs": runs,
            "task_s": time.perf_counter() - t0}


def summarise(task: dict[str, Any]) -> dict[str, Any]:
    """One comparison.json entry: metrics (mean over episodes), stds for multi-IC, action_ms."""
    from corridor_env.metrics import aggregate_metrics

    runs = task["runs"]
    entry: dict[str, Any] = {}
    if len(runs) == 1:
        entry.update(runs[0]["metrics"])
    else:
        for key, agg in aggregate_metrics([r["metrics"] for r in runs]).items():
            entry[key] = agg["mean"]
            entry[f"{key}_std"] = agg["std"]
        never = sum(r["metrics"]["recovery_s"] is None for r in runs)
        entry["never_recovered"] = never
    entry["infeasible_start"] = sum(r["infeasible_start"] for r in runs)
    entry["fallback_pct"] = float(np.mean([r["fallback_pct"] for r in runs]))
    entry["action_ms"] = float(1e3 * np.median(np.concatenate([r["step_s"] for r in runs])))
    entry["n_episodes"] = len(runs)
    return entry


def _fmt(value: Any, key: str) -> str:
    if value is None:
        return "never" if key == "recovery_s" else "—"
    if isinstance(value, float) and not math.isfinite(value):
        return "—"
    if key in ("viol_pct", "collision_pct", "fallback_pct", "body_collision_pct"):
        return f"{value:.1f}"
    if key in ("action_ms", "recovery_s"):
        return f"{value:.2f}"
    return f"{value:.4f}" if abs(value) < 10 else f"{value:.3g}"


def write_markdown(results: dict[str, dict[str, dict[str, Any]]], path: Path, header: str) -> None:
    lines = [header, ""]
    for scenario, table in results.items():
        lines += [f"## {scenario}", "",
                  "| controller | " + " | ".join(TABLE_KEYS) + " | notes |",
                  "|---|" + "---|" * (len(TABLE_KEYS) + 1)]
        for ctrl, m in table.items():
            cells = []
            for key in TABLE_KEYS:
                cell = _fmt(m.get(key), key)
                if m.get(f"{key}_std") is not None and key not in ("action_ms",):
                    cell += f" ± {_fmt(m[f'{key}_std'], key)}"
                cells.append(cell)
            notes = []
            if m.get("infeasible_start"):
                notes.append(f"**N/A in the paper's sense**: infeasible at the first step in "
                             f"{m['infeasible_start']}/{m['n_episodes']} episodes; numbers are its "
                             "fallback's")
            if m.get("fallback_pct", 0.0) > 0:
                notes.append(f"fallback on {m['fallback_pct']:.1f}% of steps")
            if (m.get("collision_pct") or 0.0) > 0:
                notes.append(f"**leaves the aisle** (centre beyond the wall clearance on "
                             f"{m['collision_pct']:.1f}% of samples)")
            if (m.get("body_collision_pct") or 0.0) > 0:
                notes.append(f"**body through the wall** on {m['body_collision_pct']:.1f}% of samples")
            if m.get("never_recovered"):
                notes.append(f"{m['never_recovered']}/{m['n_episodes']} episodes never get back into "
                             "the corridor")
            elif m.get("n_episodes") == 1 and m.get("recovery_s") is None:
                notes.append("never gets back into the corridor")
            lines.append(f"| {ctrl} | " + " | ".join(cells) + " | " + "; ".join(notes) + " |")
        lines.append("")
    path.write_text("\n".join(lines) + "\n")


def plot_scenario(scenario: str, tasks: list[dict[str, Any]], path: Path, d_safe: float, wall: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(9, 4.2))
    multi = len(tasks[0]["runs"]) > 1
    for task in tasks:
        t = np.asarray(task["runs"][0]["t"])
        if multi:
            y = np.mean([np.abs(r["e_lat"]) for r in task["runs"]], axis=0)
        else:
            y = np.asarray(task["runs"][0]["e_lat"])
        ax.plot(t, y, lw=1.2, label=task["controller"])
    for s in (1, -1) if not multi else (1,):
        ax.axhline(s * d_safe, color="k", ls="--", lw=0.8)
        ax.axhline(s * wall, color="r", ls=":", lw=0.8)
    lim = 2.5 * wall
    ax.set_ylim(-0.01 if multi else -lim, lim)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("mean |e_lat| over the 10 ICs [m]" if multi else "e_lat [m]")
    ax.set_title(f"{scenario}: lateral error (dashed: ±d_safe, dotted: wall clearance; "
                 f"clipped at ±{lim:.2f} m)", fontsize=9)
    ax.legend(fontsize=7, ncol=3)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario", action="append", help="scenario or multi-IC study (repeatable)")
    ap.add_argument("--rl", action="append", type=Path, help="RL model directory (repeatable)")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--controllers", nargs="*", default=None,
                    help="subset of controller names (nmpc_<variant>, kanayama, kanayama_tl, rl names)")
    ap.add_argument("--nmpc-solver", default=None, help="passed to NMPCPolicy.from_env (default: its own)")
    ap.add_argument("--n-samples", type=int, default=None, help="override episode length (quick runs)")
    ap.add_argument("--n-jobs", type=int, default=2)
    args = ap.parse_args(argv)

    from joblib import Parallel, delayed
    from tqdm import tqdm

    from corridor_env import get_scenario

    scenarios = args.scenario or list(DEFAULT_SCENARIOS)
    for s in scenarios:
        episodes_of(s)  # validates
    rl_paths = args.rl if args.rl is not None else [p for p in (ROOT / "models/ppo", ROOT / "models/sac")
                                                    if (p / "model.zip").is_file()]
    rl_dirs: dict[str, str] = {}
    for p in rl_paths:
        if not (p / "model.zip").is_file():
            ap.error(f"--rl {p}: no model.zip")
        name = f"rl_{p.name}"
        while name in rl_dirs:
            name += "_"
        rl_dirs[name] = str(p.resolve())
    controllers = [f"nmpc_{v}" for v in VARIANTS] + list(KANAYAMA) + list(rl_dirs)
    if args.controllers is not None:
        unknown = set(args.controllers) - set(controllers)
        if unknown:
            ap.error(f"unknown controllers {sorted(unknown)}; available: {controllers}")
        controllers = [c for c in controllers if c in args.controllers]
    args.out.mkdir(parents=True, exist_ok=True)

    jobs = [(s, c) for s in scenarios for c in controllers]
    t0 = time.time()
    done: list[dict[str, Any]] = []
    gen = Parallel(n_jobs=args.n_jobs, return_as="generator_unordered")(
        delayed(run_task)(s, c, rl_dirs, args.n_samples, args.nmpc_solver) for s, c in jobs)
    for task in tqdm(gen, total=len(jobs), desc="compare", unit="task"):
        done.append(task)
    order = {job: i for i, job in enumerate(jobs)}
    done.sort(key=lambda t: order[(t["scenario"], t["controller"])])

    results: dict[str, dict[str, dict[str, Any]]] = {s: {} for s in scenarios}
    for task in done:
        results[task["scenario"]][task["controller"]] = summarise(task)
    (args.out / "comparison.json").write_text(json.dumps(results, indent=2) + "\n")
    command = " ".join([sys.argv[0], *(argv or sys.argv[1:])])
    header = ("# Controller comparison\n\nCommand: `python " + command
              + f"`  \nWall time {time.time() - t0:.0f} s on {args.n_jobs} processes. Lengths in m, angles "
              "in rad; multi-IC rows are mean ± std over the ten SPEC §5 pairs. action_ms: median compute "
              "per action (NMPC solve, network inference, control law), noisy on a shared machine. "
              "collision_pct: % of samples with the centre's |e_lat| beyond the wall clearance (0.10 m); "
              "clearance_min / body_collision_pct: the rectangular body's smallest wall distance and "
              "% of samples with the body through a wall (corridor_env.metrics).\n\nRL models: "
              + (", ".join(f"{k} = `{v}`" for k, v in rl_dirs.items()) or "none"))
    write_markdown(results, args.out / "comparison.md", header)
    for s in scenarios:
        tasks = [t for t in done if t["scenario"] == s]
        base = get_scenario(episodes_of(s)[0])
        from corridor_env import RobotParams

        params = RobotParams(**base.robot_overrides)
        plot_scenario(s, tasks, args.out / f"e_lat_{s}.png", params.d_safe, params.wall_clearance)
    print((args.out / "comparison.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
