"""Per-step NMPC solve times for every variant and solver on the recovery scenarios, in one run.

For each scenario and variant, all solver configurations (solver, QP solver, shooting) run their closed
loops in lockstep: every step calls each configuration once, in rotating order, so the load of a
shared machine hits them alike. Reported per configuration: median and p99 of the solver wall
time (``last_info["solve_time_s"]``), the median of ``predict`` (Python overhead included), the
speed-up over IPOPT with the same shooting (IPOPT median / this median), and the percentage of
steps whose default-solver solve failed and was retried by IPOPT on the same NLP (the status
``"...; ipopt: ..."``; cold starts, solved by IPOPT by design, are not counted; 0 for IPOPT).

    python scripts/bench_solvers.py [--n-samples 631] [--out results/bench_solvers.json]
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
from tqdm import tqdm

import corridor_env  # noqa: F401
from controllers import NMPCPolicy
from corridor_env.costs import VARIANTS

SCENARIOS = ("recovery_line", "recovery_circle")
#: (solver, QP solver, shooting); the first is the default of NMPCPolicy.from_env.
CONFIGS = (("sqp", "daqp", "single"), ("sqp", "qrqp", "multiple"), ("sqp", "qrqp", "single"),
           ("ipopt", None, "single"), ("ipopt", None, "multiple"))
DEFAULT = "sqp-daqp/single"
#: Extra configuration for the improved variant only: the default with the opt-in JIT.
JIT_NAME = "sqp-daqp/single+jit"
TARGET_MS = 0.5
TARGET_SPEEDUP = 4.0


def bench_case(scenario: str, variant: str, n_samples: int, jit: bool
               ) -> dict[str, dict[str, float]]:
    """Run every configuration in lockstep on its own env; returns timings per configuration."""
    runs = []
    configs = [(s, q, sh, False) for s, q, sh in CONFIGS]
    if variant == "improved" and jit:
        configs.append(("sqp", "daqp", "single", True))
    for solver, qpsol, shooting, use_jit in configs:
        env = gym.make("CorridorTracking-v0", scenario=scenario, n_samples=n_samples)
        kw: dict = {"qpsol": qpsol} if qpsol else {}
        if use_jit:
            kw["jit"] = True
        pol = NMPCPolicy.from_env(env, variant=variant, solver=solver, shooting=shooting, **kw)
        obs, _ = env.reset()
        pol.predict(obs)  # the cold start (IPOPT) builds the lazily created companion NLP
        pol.reset()
        name = f"{solver}-{qpsol}/{shooting}" if qpsol else f"{solver}/{shooting}"
        name += "+jit" if use_jit else ""
        runs.append({"name": name, "env": env, "pol": pol, "obs": obs,
                     "solve": [], "predict": [], "fallback": 0, "retry": 0, "e_lat": []})
    for k in range(n_samples - 1):
        order = runs[k % len(runs):] + runs[:k % len(runs)]
        for r in order:
            t0 = time.perf_counter()
            action, _ = r["pol"].predict(r["obs"])
            r["predict"].append(time.perf_counter() - t0)
            info = r["pol"].last_info
            r["solve"].append(info["solve_time_s"])
            r["fallback"] += bool(info["fallback"])
            r["retry"] += "; ipopt: " in info["status"]
            r["obs"], _, _, _, step_info = r["env"].step(action)
            r["e_lat"].append(step_info["e_lat"])
    out = {}
    for r in runs:
        solve = np.asarray(r["solve"]) * 1e3
        pred = np.asarray(r["predict"]) * 1e3
        out[r["name"]] = {"solve_median_ms": float(np.median(solve)),
                          "solve_p99_ms": float(np.percentile(solve, 99)),
                          "predict_median_ms": float(np.median(pred)),
                          "fallback_steps": r["fallback"],
                          "ipopt_retry_pct": 100.0 * r["retry"] / max(len(r["solve"]), 1),
                          "e_lat": r["e_lat"]}
    ref = np.asarray(out["ipopt/multiple"]["e_lat"])
    for name, row in out.items():
        shooting = name.split("/")[1].removesuffix("+jit")
        ipopt = out[f"ipopt/{shooting}"]
        row["speedup_solve_vs_ipopt"] = ipopt["solve_median_ms"] / row["solve_median_ms"]
        row["speedup_predict_vs_ipopt"] = ipopt["predict_median_ms"] / row["predict_median_ms"]
        row["max_abs_de_lat_vs_ipopt_m"] = float(np.max(np.abs(np.asarray(row["e_lat"]) - ref)))
    for row in out.values():
        del row["e_lat"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-samples", type=int, default=631, help="samples per episode (631)")
    parser.add_argument("--out", type=Path, default=None, help="optional JSON output file")
    parser.add_argument("--no-jit", action="store_true",
                        help="skip the opt-in JIT configuration (saves ~20 s of compilation)")
    args = parser.parse_args()

    results: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    cases = [(s, v) for s in SCENARIOS for v in VARIANTS]
    for scenario, variant in tqdm(cases, desc="bench"):
        results.setdefault(scenario, {})[variant] = bench_case(scenario, variant, args.n_samples,
                                                               jit=not args.no_jit)

    print(f"\nNMPC per-step times, {args.n_samples - 1} steps per run, lockstep; "
          f"{platform.processor() or platform.machine()}, shared machine (noisy).")
    print("speed-up = IPOPT median / this median, IPOPT with the same shooting.\n")
    print("| scenario | variant | solver/shooting | solve median ms | solve p99 ms | predict median ms "
          "| speed-up solve | speed-up predict | fallback steps | IPOPT retry % "
          "| max abs de_lat vs ipopt m |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for scenario, by_var in results.items():
        for variant, by_cfg in by_var.items():
            for name, r in by_cfg.items():
                print(f"| {scenario} | {variant} | {name} | {r['solve_median_ms']:.3f} | "
                      f"{r['solve_p99_ms']:.3f} | {r['predict_median_ms']:.3f} | "
                      f"{r['speedup_solve_vs_ipopt']:.1f}x | {r['speedup_predict_vs_ipopt']:.1f}x | "
                      f"{r['fallback_steps']} | {r['ipopt_retry_pct']:.1f} | "
                      f"{r['max_abs_de_lat_vs_ipopt_m']:.1e} |")
    print(f"\nTarget (issue 3): improved, default solver ({DEFAULT}): median predict <= "
          f"{TARGET_MS} ms and >= {TARGET_SPEEDUP:.0f}x faster than IPOPT (predict, Python included).")
    for scenario in SCENARIOS:
        r = results[scenario]["improved"][DEFAULT]
        ok = r["predict_median_ms"] <= TARGET_MS and r["speedup_predict_vs_ipopt"] >= TARGET_SPEEDUP
        print(f"  {scenario}: predict median {r['predict_median_ms']:.3f} ms, "
              f"{r['speedup_predict_vs_ipopt']:.1f}x vs IPOPT -> {'met' if ok else 'NOT met'}")
        if JIT_NAME in results[scenario]["improved"]:
            rj = results[scenario]["improved"][JIT_NAME]
            print(f"  {scenario} with jit=True: predict median {rj['predict_median_ms']:.3f} ms, "
                  f"{rj['speedup_predict_vs_ipopt']:.1f}x vs IPOPT")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"n_samples": args.n_samples, "results": results}, indent=2))
        print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
