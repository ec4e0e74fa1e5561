#!/usr/bin/env python
"""Robustness sweep (issue 5): plant mismatch, speeds and curving aisles, every controller.

    python scripts/robustness.py --out results/robustness            # full sweep (hours on 2 cores)
    python scripts/robustness.py --out /tmp/rob --quick              # tiny grid, under a minute

One axis at a time around a base condition (the recovery line's path, 0.5 m/s, nominal plant):

* ``payload``: 0, 100, 200, 300 kg (inertia: spread over the footprint, ``corridor_env.plant``);
* ``disturbance``: none, constant 5 N·m on both wheels, white 5 N·m (σ) per wheel, both;
* ``delay``: 0, 1, 2, 3 samples of input delay;
* ``noise``: none, low (2 mm, 5 mrad, 0.01 m/s, 0.01 rad/s), high (5 mm, 10 mrad, 0.02, 0.02);
* ``speed``: 0.08, 0.5, 1.0, 1.5 m/s on the line;
* ``aisle``: ``s_curve``, ``aisle_turn``, ``lane_change`` (the corridor follows the path).

Every condition runs every controller: the six NMPC variants (the paper's five and ``footprint``),
the classic Kanayama controller, and each RL model found under ``models/`` (a directory with
``model.zip``; its own observation layout, the same plant and path) over ``--n-ic`` seeded
initial conditions (default 50; seed s draws e_lat,0 ~ U(±0.10 m), e_psi,0 ~ U(±0.05 rad) and
the plant's random effects, the same for every controller, so comparisons are paired). The plant
differs from the controllers' nominal model [1.19]; the controllers are not re-tuned.

Outputs in ``--out``: ``robustness.json`` (``meta``, ``conditions``, ``results``: one entry per
(axis, level, controller) with mean, std, 95% CI half-width (Student t) and n of each metric, and
``episodes``: every episode's metrics), ``robustness.md`` (means ± 95% CI), ``axis_<axis>.png``
(metric vs level per controller) and ``heatmap_<metric>.png`` (controller x condition).

Two standard deviations, on purpose: the ``std`` here is the *sample* std (ddof=1), as a confidence
interval needs (half-width ``t_0.975,n-1 · s / sqrt(n)``); the paper's "mean ± std" over ten ICs
(``corridor_env.metrics.aggregate_metrics``) is the *population* std
(ddof=0). The fallback % is ``corridor_env.metrics.fallback_pct`` (0 for controllers without policy
infos); every other per-episode metric is ``corridor_env.runner.run_episode``'s.

Parallelism: joblib over all cores (``--n-jobs``, default -1) with one task per (condition,
controller). The same sweep runs on a cluster by choosing another joblib backend, one line:
``with joblib.parallel_config(backend="dask"):`` around the call (after ``dask.distributed.Client(
address)``), or ``backend="ray"`` after ``ray.util.joblib.register_ray()``; ``--backend dask|ray``
does exactly that.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
IC_RANGE = (0.10, 0.05)
BASE_SCENARIO = "recovery_line"
NMPC_VARIANTS = ("standard", "hard", "soft_fixed", "soft_no_adaptive", "improved", "footprint")
CLASSIC = ("kanayama",)
METRICS = ("latP95", "latMax", "lonP95", "psiP95", "viol_pct", "clearance_min", "body_collision_pct",
           "t_ms", "recovery_s", "fallback_pct")
TABLE_METRICS = ("latP95", "viol_pct", "clearance_min", "body_collision_pct", "psiP95", "t_ms")
HEATMAP_METRICS = ("body_collision_pct", "clearance_min", "latP95")


@dataclass(frozen=True)
class Condition:
    """One point of the sweep: an axis, its level, and the env keywords that realise it."""

    axis: str
    level: Any
    label: str
    scenario: str = BASE_SCENARIO
    env_kwargs: dict[str, Any] = field(default_factory=dict)

    @property
    def key(self) -> str:
        return f"{self.axis}={self.label}"

    @property
    def signature(self) -> str:
        """Identical runs share a signature (the base condition appears on every axis)."""
        return json.dumps([self.scenario, self.env_kwargs], sort_keys=True)


def _noise(pos: float, head: float, vel: float, yaw: float) -> dict[str, float]:
    return {"noise_position": pos, "noise_heading": head, "noise_velocity": vel, "noise_yaw_rate": yaw}


def conditions(quick: bool) -> list[Condition]:
    """The sweep's conditions, one axis at a time around the base (the base appears once per axis)."""
    c: list[Condition] = []
    payloads = (0.0, 300.0) if quick else (0.0, 100.0, 200.0, 300.0)
    c += [Condition("payload", m, f"{m:g} kg", env_kwargs={"payload_mass": m} if m else {}) for m in payloads]
    dist = {"none": {}, "bias 5 N·m": {"torque_bias_r": 5.0, "torque_bias_l": 5.0},
            "noise σ 5 N·m": {"torque_noise_std": 5.0},
            "bias+noise": {"torque_bias_r": 5.0, "torque_bias_l": 5.0, "torque_noise_std": 5.0}}
    if quick:
        dist = {k: dist[k] for k in ("none", "bias+noise")}
    c += [Condition("disturbance", i, k, env_kwargs=v) for i, (k, v) in enumerate(dist.items())]
    delays = (0, 2) if quick else (0, 1, 2, 3)
    c += [Condition("delay", d, f"{d} samples", env_kwargs={"input_delay": d} if d else {}) for d in delays]
    noise = {"none": {}, "low": _noise(0.002, 0.005, 0.01, 0.01), "high": _noise(0.005, 0.01, 0.02, 0.02)}
    if quick:
        noise = {k: noise[k] for k in ("none", "high")}
    c += [Condition("noise", i, k, env_kwargs=v) for i, (k, v) in enumerate(noise.items())]
    speeds = (0.08, 1.5) if quick else (0.08, 0.5, 1.0, 1.5)
    c += [Condition("speed", v, f"{v:g} m/s", env_kwargs={"speed": v} if v != 0.5 else {}) for v in speeds]
    aisles = ("aisle_turn",) if quick else ("s_curve", "aisle_turn", "lane_change")
    c += [Condition("aisle", a, a, scenario=a) for a in aisles]
    return c


def find_rl_models(models_dir: Path) -> dict[str, str]:
    """``{"rl_<name>": dir}`` for each directory under ``models_dir`` holding a ``model.zip``."""
    if not models_dir.is_dir():
        return {}
    return {f"rl_{d.name}": str(d) for d in sorted(models_dir.iterdir()) if (d / "model.zip").is_file()}


def _policy_and_env(controller: str, rl_dirs: dict[str, str], cond: Condition, env_kw: dict[str, Any]):
    import gymnasium as gym

    import corridor_env  # noqa: F401

    if controller in rl_dirs:
        import torch

        from controllers.rl import RLPolicy

        torch.set_num_threads(1)
        policy = RLPolicy.load(rl_dirs[controller])
        return policy.make_env(cond.scenario, **env_kw), policy
    env = gym.make("CorridorTracking-v0", scenario=cond.scenario, **env_kw)
    if controller in CLASSIC:
        from controllers import KanayamaPolicy

        return env, KanayamaPolicy.from_env(env)
    from controllers import NMPCPolicy

    return env, NMPCPolicy.from_env(env, variant=controller.removeprefix("nmpc_"))


def run_task(cond: Condition, controller: str, seeds: list[int], n_samples: int | None,
             rl_dirs: dict[str, str]) -> dict[str, Any]:
    """Every seeded episode of one (condition, controller): the per-episode metrics."""
    from corridor_env.metrics import fallback_pct
    from corridor_env.runner import run_episode

    t0 = time.perf_counter()
    env_kw = {**cond.env_kwargs, "initial_error_range": IC_RANGE}
    if n_samples is not None:
        env_kw["n_samples"] = n_samples
    try:
        env, policy = _policy_and_env(controller, rl_dirs, cond, env_kw)
    except Exception as exc:  # noqa: BLE001 - e.g. an RL model being rewritten: record it
        return {"axis": cond.axis, "level": cond.level, "label": cond.label, "condition": cond.key,
                "signature": cond.signature, "controller": controller,
                "episodes": [{"seed": s, "error": f"{type(exc).__name__}: {exc}"} for s in seeds],
                "task_s": time.perf_counter() - t0}
    episodes = []
    for seed in seeds:
        if hasattr(policy, "reset"):
            policy.reset()
        try:
            res = run_episode(env, policy, seed=seed)
        except Exception as exc:  # noqa: BLE001 - record, never lose the sweep
            episodes.append({"seed": seed, "error": f"{type(exc).__name__}: {exc}"})
            continue
        m = dict(res.metrics)
        fb = fallback_pct(res.log.policy_info)
        m["fallback_pct"] = 0.0 if fb is None else fb  # no policy infos (e.g. Kanayama): no fallback
        base = env.unwrapped
        episodes.append({"seed": seed, "metrics": m,
                         "initial": [float(res.log.e_lat[0]), float(res.log.e_psi[0])],
                         "plant": {k: v for k, v in base.plant_values.items() if v not in (0, 0.0)}})
    env.close()
    return {"axis": cond.axis, "level": cond.level, "label": cond.label, "condition": cond.key,
            "signature": cond.signature, "controller": controller, "episodes": episodes,
            "task_s": time.perf_counter() - t0}


# ---------------------------------------------------------------------------- statistics
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262)


def t_quantile_975(df: int) -> float:
    """Two-sided 95% Student-t quantile: a table for df <= 9, a Cornish-Fisher expansion above
    (within 1e-3 of the exact value there)."""
    if df < 1:
        return math.nan
    if df <= len(_T975):
        return _T975[df - 1]
    z = 1.959964
    return (z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * df**3))


def summarise(values: Iterable[float | None]) -> dict[str, Any]:
    """mean, std (sample std, ddof=1 - not the paper's population std of ``aggregate_metrics``),
    ci95 (Student-t half-width), n, and n_none (episodes where the metric is None)."""
    vals = list(values)
    arr = np.array([v for v in vals if v is not None and np.isfinite(v)], dtype=np.float64)
    n = int(arr.size)
    out: dict[str, Any] = {"mean": None, "std": None, "ci95": None, "n": n, "n_none": len(vals) - n}
    if n:
        out["mean"] = float(arr.mean())
        out["std"] = float(arr.std(ddof=1)) if n > 1 else 0.0
        out["ci95"] = float(t_quantile_975(n - 1) * out["std"] / math.sqrt(n)) if n > 1 else None
    return out


def aggregate(tasks: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One results entry per (condition, controller)."""
    out = []
    for task in tasks:
        eps = [e for e in task["episodes"] if "metrics" in e]
        entry = {k: task[k] for k in ("axis", "level", "label", "condition", "controller")}
        entry["n_episodes"] = len(eps)
        entry["n_errors"] = len(task["episodes"]) - len(eps)
        entry["metrics"] = {m: summarise(e["metrics"].get(m) for e in eps) for m in METRICS}
        out.append(entry)
    return out


# ---------------------------------------------------------------------------- outputs
_LENGTHS = ("latP95", "latMax", "lonP95", "clearance_min")  # shown in mm


def _cell(s: dict[str, Any], metric: str) -> str:
    if s["mean"] is None:
        return "n/a"
    scale, fmt = ((1e3, "{:.1f}") if metric in _LENGTHS
                  else (1.0, "{:.2f}") if metric in ("viol_pct", "body_collision_pct", "t_ms", "fallback_pct")
                  else (1.0, "{:.3f}"))
    text = fmt.format(scale * s["mean"])
    if s["ci95"] is not None:
        text += " ± " + fmt.format(scale * s["ci95"])
    if s.get("n_none"):
        text += f" ({s['n_none']} n/a)"
    return text


_HEAD = {"latP95": "latP95 [mm]", "latMax": "latMax [mm]", "lonP95": "lonP95 [mm]", "psiP95": "psiP95 [rad]",
         "viol_pct": "viol %", "clearance_min": "clearance_min [mm]", "body_collision_pct": "body coll. %",
         "t_ms": "t [ms]", "recovery_s": "recovery [s]", "fallback_pct": "fallback %"}


def write_markdown(results: list[dict[str, Any]], meta: dict[str, Any], path: Path) -> None:
    lines = ["# Robustness sweep", "",
             f"Command: `{meta['command']}`", "",
             f"{meta['n_ic']} seeded initial conditions per cell (e_lat,0 ~ U(±{IC_RANGE[0]} m), "
             f"e_psi,0 ~ U(±{IC_RANGE[1]} rad)), {meta['n_samples'] or 'scenario'} samples per episode; "
             "mean ± 95% CI (Student t). Lengths in mm. `t` is the controller's mean compute per step "
             "(noisy: shared machine). Plant effects: corridor_env.plant; the controllers keep the "
             "nominal model.", "",
             "The CI uses the sample std (ddof=1); the ± of the paper tables (metrics.aggregate_metrics) "
             "is the population std (ddof=0) over the ICs, not a CI.", ""]
    axes: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        axes.setdefault(r["axis"], []).append(r)
    for axis, rows in axes.items():
        head = " | ".join(_HEAD[m] for m in TABLE_METRICS)
        lines += [f"## {axis}", "", f"| level | controller | {head} |",
                  "|---|---|" + "---|" * len(TABLE_METRICS)]
        for r in sorted(rows, key=lambda r: (str(type(r["level"])), r["level"], r["controller"])):
            cells = [_cell(r["metrics"][m], m) for m in TABLE_METRICS]
            lines.append(f"| {r['label']} | {r['controller']} | " + " | ".join(cells) + " |")
        lines.append("")
    path.write_text("\n".join(lines) + "\n")


def plot(results: list[dict[str, Any]], controllers: list[str], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    written = []
    axes: dict[str, list[dict[str, Any]]] = {}
    for r in results:
        axes.setdefault(r["axis"], []).append(r)
    for axis, rows in axes.items():
        labels = list(dict.fromkeys(r["label"] for r in sorted(
            rows, key=lambda r: (str(type(r["level"])), r["level"]))))
        fig, axs = plt.subplots(1, 4, figsize=(17, 3.8))
        for ax, metric in zip(axs, ("clearance_min", "body_collision_pct", "latP95", "t_ms"), strict=True):
            scale = 1e3 if metric in _LENGTHS else 1.0
            for i, ctrl in enumerate(controllers):
                by = {r["label"]: r["metrics"][metric] for r in rows if r["controller"] == ctrl}
                xs = np.arange(len(labels)) + (i - len(controllers) / 2) * 0.04
                ys = [by[lab]["mean"] if lab in by and by[lab]["mean"] is not None else np.nan
                      for lab in labels]
                es = [by[lab]["ci95"] or 0.0 if lab in by else 0.0 for lab in labels]
                ax.errorbar(xs, scale * np.asarray(ys), yerr=scale * np.asarray(es), marker="o", ms=3,
                            capsize=2, label=ctrl)
            if metric == "clearance_min":
                ax.axhline(0.0, color="k", lw=0.8)
            ax.set_xticks(range(len(labels)), labels, rotation=20, fontsize=8)
            ax.set_title(_HEAD[metric])
            ax.grid(alpha=0.3)
        axs[0].legend(fontsize=7)
        fig.suptitle(f"{axis} (mean ± 95% CI)")
        fig.tight_layout()
        p = out / f"axis_{axis}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    conds = list(dict.fromkeys(r["condition"] for r in results))
    for metric in HEATMAP_METRICS:
        grid = np.full((len(controllers), len(conds)), np.nan)
        for r in results:
            mean = r["metrics"][metric]["mean"]
            if mean is not None:
                scale = 1e3 if metric in _LENGTHS else 1.0
                grid[controllers.index(r["controller"]), conds.index(r["condition"])] = scale * mean
        fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(conds)), 0.45 * len(controllers) + 2))
        im = ax.imshow(grid, aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(conds)), conds, rotation=60, ha="right", fontsize=7)
        ax.set_yticks(range(len(controllers)), controllers, fontsize=8)
        fig.colorbar(im, ax=ax, label=_HEAD[metric])
        ax.set_title(f"{_HEAD[metric]} (mean)")
        fig.tight_layout()
        p = out / f"heatmap_{metric}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        written.append(p)
    return written


# ---------------------------------------------------------------------------- main
def sweep(conds: list[Condition], controllers: list[str], seeds: list[int], n_samples: int | None,
          rl_dirs: dict[str, str], n_jobs: int) -> list[dict[str, Any]]:
    """Run every (condition, controller) task on joblib's current backend."""
    from joblib import Parallel, delayed
    from tqdm import tqdm

    unique = list({c.signature: c for c in reversed(conds)}.values())[::-1]
    jobs = [(c, ctrl) for c in unique for ctrl in controllers]
    gen = Parallel(n_jobs=n_jobs, return_as="generator_unordered")(
        delayed(run_task)(c, ctrl, seeds, n_samples, rl_dirs) for c, ctrl in jobs)
    done = {(t["signature"], t["controller"]): t
            for t in tqdm(gen, total=len(jobs), desc="robustness", unit="task")}
    tasks = []
    for c in conds:  # every condition, the shared runs copied under its own axis and label
        for ctrl in controllers:
            t = dict(done[(c.signature, ctrl)])
            t.update(axis=c.axis, level=c.level, label=c.label, condition=c.key)
            tasks.append(t)
    return tasks


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--quick", action="store_true", help="tiny grid (under a minute)")
    parser.add_argument("--n-ic", type=int, default=None, help="seeded initial conditions per cell "
                        "(default 50; 3 with --quick)")
    parser.add_argument("--n-samples", type=int, default=None, help="episode length in samples "
                        "(default: the scenario's; 40 with --quick)")
    parser.add_argument("--controllers", nargs="+", default=None,
                        help="subset, e.g. nmpc_improved nmpc_footprint kanayama rl_ppo")
    parser.add_argument("--axes", nargs="+", default=None, help="subset of the axes")
    parser.add_argument("--models", type=Path, default=ROOT / "models", help="RL model directories")
    parser.add_argument("--n-jobs", type=int, default=-1, help="joblib workers (default: all cores)")
    parser.add_argument("--replot", action="store_true",
                        help="only rewrite robustness.md and the plots from OUT/robustness.json")
    parser.add_argument("--backend", default=None, choices=("loky", "dask", "ray"),
                        help="joblib backend (dask: needs a dask.distributed Client; ray: ray installed)")
    args = parser.parse_args(argv)
    if args.replot:
        doc = json.loads((args.out / "robustness.json").read_text())
        write_markdown(doc["results"], doc["meta"], args.out / "robustness.md")
        plot(doc["results"], doc["meta"]["controllers"], args.out)
        return 0
    if args.n_ic is not None and args.n_ic < 1:
        parser.error("--n-ic must be positive")
    n_ic = args.n_ic or (3 if args.quick else 50)
    n_samples = args.n_samples or (40 if args.quick else None)
    rl_dirs = find_rl_models(args.models)
    if args.quick:
        default = ["nmpc_improved", "nmpc_footprint", "kanayama"]
    else:
        default = [f"nmpc_{v}" for v in NMPC_VARIANTS] + list(CLASSIC) + list(rl_dirs)
    controllers = args.controllers or default
    known = {f"nmpc_{v}" for v in NMPC_VARIANTS} | set(CLASSIC) | set(rl_dirs)
    bad = [c for c in controllers if c not in known]
    if bad:
        parser.error(f"unknown controller(s) {bad}; known: {sorted(known)}")
    conds = conditions(args.quick)
    if args.axes:
        conds = [c for c in conds if c.axis in args.axes]
        if not conds:
            parser.error(f"no condition on axes {args.axes}")
    seeds = list(range(n_ic))
    args.out.mkdir(parents=True, exist_ok=True)

    import joblib

    t0 = time.perf_counter()
    if args.backend == "dask":
        from dask.distributed import Client  # noqa: F401  (a Client must exist: the scheduler)
    if args.backend == "ray":
        from ray.util.joblib import register_ray

        register_ray()
    if args.backend:
        with joblib.parallel_config(backend=args.backend):
            tasks = sweep(conds, controllers, seeds, n_samples, rl_dirs, args.n_jobs)
    else:
        tasks = sweep(conds, controllers, seeds, n_samples, rl_dirs, args.n_jobs)
    results = aggregate(tasks)
    meta = {"command": "python scripts/robustness.py " + " ".join(argv if argv is not None else sys.argv[1:]),
            "quick": args.quick, "n_ic": n_ic, "n_samples": n_samples, "ic_range": IC_RANGE,
            "controllers": controllers, "rl_models": rl_dirs, "seeds": seeds,
            "wall_time_s": time.perf_counter() - t0, "n_jobs": args.n_jobs,
            "backend": args.backend or "loky"}
    doc = {"meta": meta,
           "conditions": [{"axis": c.axis, "level": c.level, "label": c.label, "key": c.key,
                           "scenario": c.scenario, "env_kwargs": c.env_kwargs} for c in conds],
           "results": results,
           "episodes": [{"condition": t["condition"], "controller": t["controller"], "task_s": t["task_s"],
                         "episodes": t["episodes"]} for t in tasks]}
    (args.out / "robustness.json").write_text(json.dumps(doc, indent=1, default=float) + "\n")
    write_markdown(results, meta, args.out / "robustness.md")
    plot(results, controllers, args.out)
    print(f"wrote {args.out / 'robustness.json'}, robustness.md and plots in {meta['wall_time_s']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
