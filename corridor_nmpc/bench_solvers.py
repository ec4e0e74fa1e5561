"""Per-step cost of the NMPC solvers, each configuration run alone, in one command.

Part 0 (side by side): per variant, every configuration's closed loop on recovery_line stepped in
turn, one ``predict`` each per sample, so that all see the same machine state; the ratios of their
median wall times per ``predict`` (to ``compiled``, the default, and to ``ipopt``) are the result.
``compiled`` is the generated whole solver (``controllers.codegen``); ``functions`` the previous
default (the NLP's functions compiled, inside CasADi's ``sqpmethod``); ``sqp`` the uncompiled
path. ``--ratios-only`` runs this part alone.

Part 1 (the paper's recovery scenarios by default, ``--scenarios`` for others; 631 samples, or
each scenario's own length with ``--n-samples 0``): for every variant and solver
configuration, one closed loop per scenario; per configuration: median, p99 and max of the CPU
time of ``predict`` (the controller's thread) and of its wall time, the warm-started steps that
needed an IPOPT retry, the cold starts, the steps over the real-time budget
(``last_info["deadline_missed"]``) and the largest closed-loop difference of e_lat against the
``--reference`` configuration's run of the same scenario (default ``ipopt``, the paper's solver).

Part 2 (campaigns, default configuration): random starts (``|e_lat,0| <= 0.12`` m,
``|e_psi,0| <= 0.3`` rad, every scenario of the paper) and plant mismatch (payload, rolling
resistance, viscous friction, actuator lag, torque noise, RK4 plant), at least
``--campaign-steps`` steps per variant each, with the variant's deployment deadline where its
record has one (``deadline_s="variant"``): retries, steps not solved, deadline misses, the fraction of
steps whose CPU (wall) time exceeded the deadline, and the worst case.

Configurations run one after the other, never interleaved (interleaving slows each 2-2.5x
through the caches). Times are from a shared machine: CPU time is what the budget measures;
wall time adds the preemption by other processes.

    corridor-nmpc bench solvers [--variants ...] [--configs ...] [--scenarios ...]
        [--reference CONFIG] [--n-samples N] [--campaign-steps N] [--out results/bench_solvers]
        [--quick] [--ratios-only] [--readme docs/results/solvers.md]
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import platform
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import gymnasium as gym
import numpy as np
from tqdm import tqdm

import corridor_env  # noqa: F401  (registers the env)
from controllers import NMPCPolicy
from controllers.modes import get_mode
from controllers.variants import VARIANTS
from corridor_env.costs import VARIANT_NAMES
from corridor_env.env_ids import ENV_ID
from corridor_env.scenarios import SCENARIOS as ALL_SCENARIOS
from corridor_env.scenarios import get_scenario

logger = logging.getLogger(__name__)

SCENARIOS = ("recovery_line", "recovery_circle")
CAMPAIGN_SCENARIOS = ("nominal_line", "nominal_circle", "recovery_line", "recovery_circle",
                      "hardware_line", "hardware_circle")
#: name -> NMPCPolicy.from_env keywords. ``sqp`` is the uncompiled path (the fallback without a
#: C compiler), ``compiled`` the default (the generated whole solver), ``functions`` the previous
#: default (compiled NLP functions in CasADi's sqpmethod), ``ipopt`` the paper's solver.
CONFIGS: dict[str, dict[str, Any]] = {
    "sqp": {"solver": "sqp", "compiled": False},
    # single shooting, uncompiled: the body-row variants' previous default (the paper's
    # variants use single shooting anyway: for them the same as sqp)
    "sqp_single": {"solver": "sqp", "compiled": False, "shooting": "single"},
    "compiled": {"solver": "sqp", "compiled": True},
    # the generated solver with CasADi's cold-started DAQP (the hot start's side-by-side reference)
    "compiled_cold": {"solver": "sqp", "compiled": True, "hot_start": False},
    # the generated solver linked against CasADi's libdaqp (the reference of the project's DAQP)
    "compiled_casadi_daqp": {"solver": "sqp", "compiled": True, "daqp": "casadi"},
    # the generated solver iterating to sqpmethod's own test (the body-row variants' previous
    # default; for the paper's variants the same as compiled)
    "compiled_sqpmethod": {"solver": "sqp", "compiled": True, "termination": "sqpmethod"},
    "functions": {"solver": "sqp", "compiled": True, "generate": "functions"},
    # the real-time iteration's feedback: the loop calls prepare() after each predict, outside
    # the timed call (controllers.rti); its preparation is timed apart (prepare_median_ms)
    "rti": {"solver": "rti", "compiled": True, "preparation": "manual"},
    "ipopt": {"solver": "ipopt", "compiled": False},
}
#: The configurations run by default (``sqp_single`` only on request: for the paper's variants it
#: is ``sqp``; ``compiled_cold``, ``compiled_casadi_daqp`` and ``compiled_sqpmethod`` only on
#: request).
DEFAULT_CONFIGS = ("sqp", "compiled", "functions", "rti", "ipopt")
DEFAULT = "compiled"
REFERENCE = "ipopt"
#: Plant mismatch of the campaign (ranges drawn per episode).
MISMATCH = {"payload_mass": (0.0, 100.0), "rolling_resistance": (0.0, 0.02),
            "viscous_friction": (0.0, 5.0), "actuator_lag": (0.0, 0.1),
            "torque_noise_std": (0.0, 1.0), "integrator": "rk4", "substeps": 4}
RANDOM_RANGE = (0.12, 0.3)
TARGETS = {"retry_pct_paper": 0.0, "retry_pct_random": 0.5, "p99_ms_recovery": 1.0,
           "median_ms_compiled_improved": 0.25, "rti_feedback_to_compiled": 0.5,
           "median_ms_footprint": 1.0, "p99_ms_footprint": 5.0, "agreement_m": 1e-6}


@dataclass
class Run:
    """Per-step records of one or more closed loops of one configuration."""

    cpu: list[float] = field(default_factory=list)
    wall: list[float] = field(default_factory=list)
    warm_wall: list[float] = field(default_factory=list)  # the steps that are not cold starts
    retries: int = 0
    cold: int = 0
    cold_ipopt_ok: int = 0
    missed: int = 0
    failed: int = 0
    e_lat: list[list[float]] = field(default_factory=list)
    prepare: list[float] = field(default_factory=list)  # wall s of prepare() (real-time iteration)

    def summary(self, budget_s: float) -> dict[str, Any]:
        """Statistics in ms and counts (``budget_s``: the step budget, for the overrun share)."""
        cpu = np.asarray(self.cpu) * 1e3
        wall = np.asarray(self.wall) * 1e3
        n = max(cpu.size, 1)
        warm = max(cpu.size - self.cold, 1)
        b = budget_s * 1e3
        return {
            "steps": int(cpu.size),
            "cpu_median_ms": float(np.median(cpu)), "cpu_p99_ms": float(np.percentile(cpu, 99)),
            "cpu_max_ms": float(cpu.max()),
            "wall_median_ms": float(np.median(wall)), "wall_p99_ms": float(np.percentile(wall, 99)),
            "wall_max_ms": float(wall.max()),
            "warm_wall_max_ms": 1e3 * max(self.warm_wall, default=0.0),
            "retries": self.retries, "retry_pct": 100.0 * self.retries / warm,
            "cold_starts": self.cold, "deadline_missed": self.missed,
            "deadline_missed_pct": 100.0 * self.missed / n, "failed_steps": self.failed,
            "cpu_over_budget_pct": 100.0 * float(np.mean(cpu > b)) if math.isfinite(b) else 0.0,
            "wall_over_budget_pct": 100.0 * float(np.mean(wall > b)) if math.isfinite(b) else 0.0,
            "prepare_median_ms": 1e3 * float(np.median(self.prepare)) if self.prepare else None,
        }


def run_loops(env: gym.Env, pol: NMPCPolicy, episodes: list[dict[str, Any]], run: Run,
              steps: int | None = None) -> None:
    """Closed loops of ``pol`` on ``env`` for each ``reset`` keyword set of ``episodes``."""
    for reset_kw in episodes:
        obs, _ = env.reset(**reset_kw)
        pol.reset()
        trace = []
        k = 0
        done = False
        while not done and (steps is None or k < steps):
            c0, t0 = time.thread_time(), time.perf_counter()
            action, _ = pol.predict(obs)
            run.wall.append(time.perf_counter() - t0)
            run.cpu.append(time.thread_time() - c0)
            if pol.settings.solver.preparation == "manual":  # between samples, not timed with predict
                t0 = time.perf_counter()
                pol.prepare()
                run.prepare.append(time.perf_counter() - t0)
            info = pol.last_info
            chain = info["steps"]  # the chain's steps that ran (controllers.status.STEP_NAMES)
            if chain and chain[0] == "ipopt_cold_start":
                run.cold += 1
                run.cold_ipopt_ok += bool(info["success"])
            else:
                run.retries += "ipopt_retry" in chain
                run.warm_wall.append(run.wall[-1])
            run.missed += bool(info["deadline_missed"])
            run.failed += not info["success"]
            obs, _, term, trunc, step_info = env.step(action)
            trace.append(float(step_info["e_lat"]))
            done = term or trunc
            k += 1
        run.e_lat.append(trace)


def make_policy(env: gym.Env, variant: str, config: str, deadline: bool = False
                ) -> tuple[NMPCPolicy, float]:
    """The policy of a configuration and its construction time (s); ``deadline``: with the
    variant's deployment deadline, where its record has one."""
    t0 = time.perf_counter()
    kw = dict(CONFIGS[config])
    if deadline and VARIANTS[variant].deadline_fraction is not None and get_mode(kw["solver"]).local:
        kw["deadline_s"] = "variant"
    pol = NMPCPolicy.from_env(env, variant=variant, **kw)
    return pol, time.perf_counter() - t0


def bench_ratios(variants: list[str], configs: list[str], n_samples: int,
                 progress: bool) -> dict[str, Any]:
    """Part 0: per variant, every configuration's closed loop on recovery_line stepped in
    lockstep (one ``predict`` of each per sample, in turn), so that every configuration sees the
    same machine state; median wall time per ``predict`` and its ratio to ``compiled`` and to
    ``ipopt``. Interleaving slows each configuration (caches), so the ratios are the result,
    not the absolute times."""
    out: dict[str, Any] = {}
    for variant in tqdm(variants, desc="side by side", disable=not progress):
        envs, pols, walls, cpus = {}, {}, {}, {}
        for config in configs:
            envs[config] = gym.make(ENV_ID, scenario="recovery_line",
                                    **({"n_samples": n_samples} if n_samples else {}))
            pols[config], _ = make_policy(envs[config], variant, config)
            walls[config], cpus[config] = [], []
        obs = {c: envs[c].reset(seed=0)[0] for c in configs}
        done = dict.fromkeys(configs, False)
        while not all(done.values()):
            for c in configs:
                if done[c]:
                    continue
                c0, t0 = time.thread_time(), time.perf_counter()
                action, _ = pols[c].predict(obs[c])
                walls[c].append(time.perf_counter() - t0)
                cpus[c].append(time.thread_time() - c0)
                pols[c].prepare()  # the real-time iteration's preparation, not timed
                obs[c], _, term, trunc, _ = envs[c].step(action)
                done[c] = term or trunc
        med = {c: float(np.median(walls[c][1:])) * 1e3 for c in configs}  # warm steps
        cpu = {c: float(np.median(cpus[c][1:])) * 1e3 for c in configs}
        row = {c: {"wall_median_ms": med[c], "wall_p99_ms": float(np.percentile(walls[c][1:], 99)) * 1e3,
                   "cpu_median_ms": cpu[c]} for c in configs}
        for c in configs:
            for ref in ("compiled", "ipopt"):
                if ref in med:
                    row[c][f"ratio_to_{ref}"] = med[c] / med[ref]
                    row[c][f"cpu_ratio_to_{ref}"] = cpu[c] / cpu[ref]
        out[variant] = row
    return out


def fatrop_status() -> dict[str, Any]:
    """Whether CasADi's bundled fatrop can solve this project's NLP, and why not."""
    available = bool(ca.has_nlpsol("fatrop"))
    return {
        "available_in_casadi": available,
        "benchmarked": False,
        "reason": ("fatrop needs a stage-wise NLP: per stage the states, then the inputs, the "
                   "dynamics rows before the path rows, and x0 fixed by bounds (see its structure "
                   "detection). The project's NLP orders w as all inputs, all slacks, then all "
                   "states, with X_0 a parameter; a stage-wise formulation would be a second NLP "
                   "of every corridor variant, not a solver option, so it is not benchmarked."),
    }


def bench_paper(variants: list[str], configs: list[str], n_samples: int,
                progress: bool, scenarios: tuple[str, ...] = SCENARIOS,
                reference: str = REFERENCE) -> dict[str, Any]:
    """Part 1: every variant x configuration alone on each of ``scenarios`` (``n_samples`` 0:
    each scenario's own length); closed loops compared with the ``reference`` configuration's."""
    out: dict[str, Any] = {}
    cases = [(v, c) for v in variants for c in configs]
    length = {} if n_samples == 0 else {"n_samples": n_samples}
    for variant, config in tqdm(cases, desc="paper scenarios", disable=not progress):
        per_scen = {}
        for scenario in scenarios:
            env = gym.make(ENV_ID, scenario=scenario, **length)
            pol, build_s = make_policy(env, variant, config)
            run = Run()
            run_loops(env, pol, [{}], run)
            row = run.summary(pol.settings.solver.deadline)
            row["build_s"] = build_s
            row["compiled"] = bool(pol.problem.compiled)
            row["budget_ms"] = pol.settings.solver.deadline * 1e3
            row["e_lat"] = run.e_lat[0]
            per_scen[scenario] = row
        out.setdefault(variant, {})[config] = per_scen
    for by_cfg in out.values():
        ref = by_cfg.get(reference)
        for by_scen in by_cfg.values():
            for scenario, row in by_scen.items():
                if ref is not None:
                    a = np.asarray(row["e_lat"])
                    b = np.asarray(ref[scenario]["e_lat"])
                    row["max_abs_de_lat_vs_reference_m"] = float(np.max(np.abs(a - b)))
        for by_scen in by_cfg.values():
            for row in by_scen.values():
                del row["e_lat"]
    return out


def bench_campaigns(variants: list[str], steps: int, episode_steps: int,
                    progress: bool) -> dict[str, Any]:
    """Part 2: random-start and plant-mismatch campaigns of the default configuration."""
    out: dict[str, Any] = {}
    per_scen = math.ceil(steps / len(CAMPAIGN_SCENARIOS) / episode_steps)
    cases = [(v, c) for v in variants for c in ("random_start", "plant_mismatch")]
    for variant, campaign in tqdm(cases, desc="campaigns", disable=not progress):
        run = Run()
        budget = math.inf
        for scenario in CAMPAIGN_SCENARIOS:
            kw: dict[str, Any] = {"n_samples": episode_steps + 1}
            if campaign == "random_start":
                kw["initial_error_range"] = RANDOM_RANGE
            else:
                kw["plant_effects"] = MISMATCH
            env = gym.make(ENV_ID, scenario=scenario, **kw)
            pol, _ = make_policy(env, variant, DEFAULT, deadline=True)
            budget = pol.settings.solver.deadline
            run_loops(env, pol, [{"seed": s} for s in range(per_scen)], run)
        row = run.summary(budget)
        row["budget_ms"] = budget * 1e3
        out.setdefault(variant, {})[campaign] = row
    return out


def to_markdown(result: dict[str, Any]) -> str:
    """Markdown tables of :func:`run` output."""
    ref = result.get("reference", REFERENCE)
    lines = [f"# NMPC solvers ({result['machine']})", ""]
    if result.get("command"):
        lines += [f"Generated by `{result['command']}`.", ""]
    lines += [f"CasADi {result['casadi']}; times in ms per `predict`; CPU = the controller's thread, "
              "wall = elapsed (shared machine). Retries: warm-started steps solved by the IPOPT "
              "retry (cold starts are IPOPT by design and listed apart). de_lat: largest "
              f"closed-loop |e_lat| difference against {ref}.", ""]
    lines += ["## Side by side (recovery_line, every configuration stepped in turn)", "",
              "Median wall and CPU time per warm `predict`, and their ratios to `compiled` (the "
              "default) and to `ipopt`, all measured in the same run.", "",
              "| variant | config | wall median ms | wall p99 ms | wall / compiled | wall / ipopt | "
              "CPU median ms | CPU / compiled | CPU / ipopt |", "|" + "---|" * 9]
    for variant, by_cfg in result.get("side_by_side", {}).items():
        for config, r in by_cfg.items():
            lines.append(f"| {variant} | {config} | {r['wall_median_ms']:.3f} | {r['wall_p99_ms']:.3f} | "
                         f"{r.get('ratio_to_compiled', float('nan')):.2f} | "
                         f"{r.get('ratio_to_ipopt', float('nan')):.3f} | {r['cpu_median_ms']:.3f} | "
                         f"{r.get('cpu_ratio_to_compiled', float('nan')):.2f} | "
                         f"{r.get('cpu_ratio_to_ipopt', float('nan')):.3f} |")
    lines += [""]
    if not result["paper"]:
        return "\n".join(lines) + "\n"
    samples = f"{result['n_samples']} samples" if result["n_samples"] else "full length"
    lines += [f"## Scenarios, each configuration alone ({samples})", "",
              "| variant | config | scenario | CPU median | CPU p99 | CPU max | wall median | "
              f"wall p99 | wall max | retries | cold | deadline missed | de_lat vs {ref} m | "
              "compiled | build s |", "|" + "---|" * 15]
    for variant, by_cfg in result["paper"].items():
        for config, by_scen in by_cfg.items():
            for scenario, r in by_scen.items():
                lines.append(
                    f"| {variant} | {config} | {scenario} | {r['cpu_median_ms']:.3f} | "
                    f"{r['cpu_p99_ms']:.3f} | {r['cpu_max_ms']:.2f} | {r['wall_median_ms']:.3f} | "
                    f"{r['wall_p99_ms']:.3f} | {r['wall_max_ms']:.2f} | {r['retries']} | "
                    f"{r['cold_starts']} | {r['deadline_missed']} | "
                    f"{r.get('max_abs_de_lat_vs_reference_m', float('nan')):.1e} | "
                    f"{'yes' if r['compiled'] else 'no'} | {r['build_s']:.1f} |")
    rti_rows = rti_summary(result)
    if rti_rows:
        lines += ["", "## Real-time iteration: feedback against the default SQP step", "",
                  "`rti` is timed on the feedback alone (`predict`; the loop calls `prepare()` "
                  "after it, timed apart). Worst wall median over the scenarios, each configuration "
                  f"alone; target: feedback <= {TARGETS['rti_feedback_to_compiled']} x compiled.", "",
                  "| variant | rti feedback median ms | compiled median ms | ratio | rti prepare "
                  "median ms | side by side ratio |", "|---|---|---|---|---|---|"]
        for variant, r in rti_rows.items():
            lines.append(f"| {variant} | {r['feedback_ms']:.3f} | {r['compiled_ms']:.3f} | "
                         f"{r['ratio']:.2f} | {r['prepare_ms']:.3f} | {r['side_by_side_ratio']:.2f} |")
    if result.get("campaigns"):
        lines += ["", f"## Campaigns, default configuration ({DEFAULT})", "",
                  "Failed: steps not solved (their action is a fallback's; with a deadline an "
                  "IPOPT retry only starts while time is left). Warm wall max: the slowest step "
                  "that is not a cold start (a cold start computes the first plan, before the "
                  "robot moves, without a time limit).", "",
                  "| variant | campaign | steps | retry % | failed % | deadline missed % | "
                  "CPU > budget % | wall > budget % | CPU median | CPU p99 | CPU max | wall max | "
                  "warm wall max | budget ms |", "|" + "---|" * 14]
        for variant, by_c in result["campaigns"].items():
            for campaign, r in by_c.items():
                lines.append(
                    f"| {variant} | {campaign} | {r['steps']} | {r['retry_pct']:.2f} | "
                    f"{100.0 * r['failed_steps'] / max(r['steps'], 1):.2f} | "
                    f"{r['deadline_missed_pct']:.2f} | {r['cpu_over_budget_pct']:.2f} | "
                    f"{r['wall_over_budget_pct']:.2f} | {r['cpu_median_ms']:.3f} | "
                    f"{r['cpu_p99_ms']:.3f} | {r['cpu_max_ms']:.2f} | {r['wall_max_ms']:.2f} | "
                    f"{r.get('warm_wall_max_ms', float('nan')):.2f} | {r['budget_ms']:.0f} |")
    fat = result["fatrop"]
    lines += ["", "## fatrop", "",
              f"Available in CasADi: {fat['available_in_casadi']}; benchmarked: "
              f"{fat['benchmarked']}. {fat['reason']}", ""]
    return "\n".join(lines) + "\n"


def rti_summary(result: dict[str, Any]) -> dict[str, dict[str, float]]:
    """Per variant with both ``rti`` and ``compiled`` alone: the worst wall median of the
    feedback and of the SQP step over the scenarios, their ratio, the median preparation, and
    the side-by-side ratio."""
    out = {}
    for variant, by_cfg in result.get("paper", {}).items():
        if "rti" not in by_cfg or DEFAULT not in by_cfg:
            continue
        fb = max(r["wall_median_ms"] for r in by_cfg["rti"].values())
        sqp = max(r["wall_median_ms"] for r in by_cfg[DEFAULT].values())
        prep = max((r.get("prepare_median_ms") or float("nan")) for r in by_cfg["rti"].values())
        side = result.get("side_by_side", {}).get(variant, {}).get("rti", {})
        out[variant] = {"feedback_ms": fb, "compiled_ms": sqp, "ratio": fb / sqp, "prepare_ms": prep,
                        "side_by_side_ratio": side.get("ratio_to_compiled", float("nan"))}
    return out


def readme_block(result: dict[str, Any], command: str) -> str:
    """The summary block of a run (docs/results/solvers.md): the side-by-side table (wall ms per
    warm ``predict``, one run) and, with the recovery part, the worst p99 and retries per configuration."""
    samples = result["n_samples"] or get_scenario("recovery_line").n_samples
    ref = result.get("reference", REFERENCE)
    lines = [f"Generated by `{command}` ({result['machine']}, CasADi {result['casadi']}, "
             f"recovery_line, {samples} samples, every configuration stepped in turn in "
             "one run; wall ms per warm `predict`, Python included).", "",
             "| variant | config | median ms | p99 ms | IPOPT / config | config / compiled |",
             "|---|---|---|---|---|---|"]
    for variant, by_cfg in result.get("side_by_side", {}).items():
        for config, r in by_cfg.items():
            inv = 1.0 / r["ratio_to_ipopt"] if r.get("ratio_to_ipopt") else float("nan")
            lines.append(f"| {variant} | {config} | {r['wall_median_ms']:.3f} | {r['wall_p99_ms']:.3f} | "
                         f"{inv:.1f} | {r.get('ratio_to_compiled', float('nan')):.2f} |")
    if result.get("paper"):
        scen = result.get("scenarios", list(SCENARIOS))
        length = f"{result['n_samples']} samples" if result["n_samples"] else "full length"
        lines += ["", f"Each configuration alone on {', '.join(scen)} "
                  f"({length}): worst wall median, p99 and max, IPOPT retries, largest "
                  f"closed-loop |e_lat| difference against {ref}.", "",
                  "| variant | config | wall median ms | wall p99 ms | wall max ms | retries | "
                  f"de_lat vs {ref} m |", "|---|---|---|---|---|---|---|"]
        for variant, by_cfg in result["paper"].items():
            for config, by_scen in by_cfg.items():
                rows = list(by_scen.values())
                worst = {k: max(r[k] for r in rows) for k in ("wall_median_ms", "wall_p99_ms", "wall_max_ms")}
                lines.append(
                    f"| {variant} | {config} | {worst['wall_median_ms']:.3f} | "
                    f"{worst['wall_p99_ms']:.3f} | {worst['wall_max_ms']:.2f} | "
                    f"{sum(r['retries'] for r in rows)} | "
                    f"{max(r.get('max_abs_de_lat_vs_reference_m', float('nan')) for r in rows):.1e} |")
    return "\n".join(lines) + "\n"


def run(variants: list[str], configs: list[str], n_samples: int, campaign_steps: int,
        episode_steps: int, progress: bool = True, paper: bool = True,
        scenarios: tuple[str, ...] = SCENARIOS, reference: str = REFERENCE) -> dict[str, Any]:
    """Every part; a JSON-ready dict (``n_samples`` 0: each scenario's own length)."""
    result: dict[str, Any] = {
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "casadi": ca.__version__, "n_samples": n_samples, "configs": CONFIGS,
        "scenarios": list(scenarios),
        "side_by_side": bench_ratios(variants, configs, n_samples, progress),
        "reference": reference,
        "paper": (bench_paper(variants, configs, n_samples, progress, scenarios, reference)
                  if paper else {}),
        "campaigns": (bench_campaigns(variants, campaign_steps, episode_steps, progress)
                      if campaign_steps > 0 else {}),
        "fatrop": fatrop_status(), "targets": TARGETS,
    }
    return result


def main(argv: list[str] | None = None) -> int:
    """Command line (``corridor-nmpc bench solvers``); returns the exit status."""
    parser = argparse.ArgumentParser(prog="corridor-nmpc bench solvers",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=list(VARIANT_NAMES),
                        help="NMPC variants (default: all)")
    parser.add_argument("--configs", nargs="+", default=list(DEFAULT_CONFIGS),
                        help=f"solver configurations of {' '.join(CONFIGS)} "
                             f"(default: {' '.join(DEFAULT_CONFIGS)})")
    parser.add_argument("--n-samples", type=int, default=631,
                        help="samples per episode of the side-by-side part and the scenarios, 0 for "
                             "each scenario's own length (default: 631)")
    parser.add_argument("--scenarios", nargs="+", default=list(SCENARIOS),
                        help=f"scenarios of the per-configuration part (default: {' '.join(SCENARIOS)})")
    parser.add_argument("--reference", default=None,
                        help="configuration whose closed loops the others are compared with "
                             f"(de_lat; one of --configs; default: {REFERENCE}, where it is run)")
    parser.add_argument("--campaign-steps", type=int, default=10_000,
                        help="steps per variant of each campaign, 0 to skip (default: 10000)")
    parser.add_argument("--episode-steps", type=int, default=200,
                        help="steps per campaign episode (default: 200)")
    parser.add_argument("--out", type=Path, default=Path("results/bench_solvers"),
                        help="output directory for NAME.json/.md (default: results/bench_solvers)")
    parser.add_argument("--name", default="bench_solvers",
                        help="file name (stem) of the outputs: docs/solvers keeps paper_variants and "
                             "improved_footprint (default: bench_solvers)")
    parser.add_argument("--quick", action="store_true",
                        help="smoke run: 60 samples, 600 campaign steps (default: off)")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    parser.add_argument("--ratios-only", action="store_true",
                        help="only the side-by-side part (ratios in one run; default: off)")
    parser.add_argument("--readme", type=Path, default=None,
                        help="also rewrite this document's block between <!-- bench-solvers:start --> "
                             "and <!-- bench-solvers:end --> (default: none)")
    args = parser.parse_args(argv)
    from corridor_nmpc.argtypes import out_dir, writable_file

    if args.readme is not None:
        writable_file(parser, args.readme, "--readme")
    out_dir(parser, args.out, "--out")
    if not args.name or Path(args.name).name != args.name or args.name.startswith("."):
        parser.error(f"--name must be a file name without a directory, got {args.name!r}")
    bad = sorted(set(args.variants) - set(VARIANT_NAMES))
    if bad:
        parser.error(f"unknown variant(s) {bad}; choose from {list(VARIANT_NAMES)}")
    bad = sorted(set(args.configs) - set(CONFIGS))
    if bad:
        parser.error(f"unknown configuration(s) {bad}; choose from {list(CONFIGS)}")
    if args.n_samples != 0 and args.n_samples < 3:
        parser.error("--n-samples must be 0 (each scenario's length) or >= 3")
    if args.reference is not None and args.reference not in args.configs:
        parser.error(f"--reference: {args.reference!r} is not among --configs {args.configs}")
    args.reference = args.reference or REFERENCE
    bad = sorted(set(args.scenarios) - set(ALL_SCENARIOS))
    if bad:
        parser.error(f"unknown scenario(s) {bad}; choose from {list(ALL_SCENARIOS)}")
    if args.campaign_steps < 0 or args.episode_steps < 1:
        parser.error("--campaign-steps must be >= 0 and --episode-steps >= 1")
    if args.quick:
        args.n_samples, args.campaign_steps, args.episode_steps = 60, 600, 50
    if args.ratios_only:
        args.campaign_steps = 0
    result = run(args.variants, args.configs, args.n_samples, args.campaign_steps,
                 args.episode_steps, progress=not args.no_progress, paper=not args.ratios_only,
                 scenarios=tuple(args.scenarios), reference=args.reference)
    words, skip = [], False
    for w in (argv if argv is not None else sys.argv[1:]):  # where it writes is not the run
        if skip:
            skip = False
        elif w in ("--out", "--readme", "--name"):
            skip = True
        elif not w.startswith(("--out=", "--readme=", "--name=")):
            words.append(w)
    result["command"] = command = " ".join(["corridor-nmpc", "bench", "solvers", *words])
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / f"{args.name}.json").write_text(json.dumps(result, indent=2))
    md = to_markdown(result)
    (args.out / f"{args.name}.md").write_text(md)
    print(md)
    print(f"wrote {args.out / (args.name + '.json')} and {args.out / (args.name + '.md')}")
    if args.readme is not None:
        from corridor_env.report import replace_marked_block

        replace_marked_block(args.readme, "bench-solvers", readme_block(result, command))
        print(f"rewrote the bench-solvers block of {args.readme}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
