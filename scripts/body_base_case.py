#!/usr/bin/env python
"""The body-safe variant on the robustness sweep's base case, beside the variants it builds on.

    python scripts/body_base_case.py --n-ic 50 --n-samples 200 --out docs/robustness/base_case.md

The base condition of ``corridor-nmpc robustness`` (recovery line path at 0.5 m/s, nominal plant,
the sweep's seeded initial errors), the same seeds for every controller; per controller the mean
[95 % interval] over the episodes of viol %, the share of samples with the body through a wall,
the smallest wall clearance, latP95 and the mean solve time (``corridor_env.metrics.summarise``,
the sweep's statistics). The targets of the body-safe variant: viol <= 5 %, body <= 0.5 %.
``--termination sqpmethod`` runs the body-row variants with sqpmethod's own convergence test (the
form before their records' scaled-KKT default).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

from controllers.solvers import TERMINATIONS
from controllers.variants import VARIANTS
from corridor_env.evaluation import PolicySpec
from corridor_env.sweep import aggregate, conditions
from corridor_nmpc.argtypes import worker_count
from corridor_nmpc.experiments import run_sweep

CONTROLLERS = ("nmpc_standard", "nmpc_improved", "nmpc_footprint", "nmpc_improved_footprint")
#: (metric key, column header, scale to the printed unit)
COLUMNS = (("viol_pct", "viol %", 1.0), ("body_collision_pct", "body through a wall %", 1.0),
           ("clearance_min", "clearance_min mm", 1e3), ("latP95", "latP95 mm", 1e3),
           ("t_ms", "t ms", 1.0))


def _cell(stats: dict[str, Any], scale: float) -> str:
    """``mean [ci_low, ci_high]`` of a :func:`corridor_env.metrics.summarise` record, scaled."""
    if stats["mean"] is None:
        return "n/a"
    return (f"{scale * stats['mean']:.2f} [{scale * stats['ci_low']:.2f}, {scale * stats['ci_high']:.2f}]"
            if stats["ci_low"] is not None else f"{scale * stats['mean']:.2f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-ic", type=int, default=50, help="seeded initial conditions (default 50)")
    ap.add_argument("--n-samples", type=int, default=200, help="episode length (default 200)")
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    ap.add_argument("--n-jobs", type=worker_count, default=-1, help="parallel workers (-1: all cores)")
    ap.add_argument("--termination", choices=TERMINATIONS, default=None,
                    help="the body-row variants' SQP termination (default: their records')")
    ap.add_argument("--out", default=None, help="also write the table to this Markdown file")
    args = ap.parse_args(argv)
    if args.n_ic < 2 or args.n_samples < 2:
        ap.error("--n-ic and --n-samples must be at least 2")
    base = [c for c in conditions(axes=["payload"]) if c.level == 0.0]
    body = {f"nmpc_{name}" for name, spec in VARIANTS.items() if spec.body is not None}
    policies = {name: (PolicySpec(name, overrides={"termination": args.termination})
                       if args.termination and name in body else name) for name in args.controllers}
    result = run_sweep(base, policies, list(range(args.n_ic)), args.n_samples, n_jobs=args.n_jobs,
                       progress=False)
    results, _ = aggregate(result, base)
    cmd = f"python scripts/body_base_case.py --n-ic {args.n_ic} --n-samples {args.n_samples}"
    if args.termination:
        cmd += f" --termination {args.termination}"
    if list(args.controllers) != list(CONTROLLERS):
        cmd += " --controllers " + " ".join(args.controllers)
    lines = [f"Base case, {args.n_ic} ICs, {args.n_samples}-sample episodes, mean [95 % interval] "
             f"(`{cmd}`; t ms: mean wall time per step on the shared machine, cold start included):",
             "", "| controller | " + " | ".join(h for _, h, _ in COLUMNS) + " |",
             "|---" * (len(COLUMNS) + 1) + "|"]
    for entry in results:
        m = entry["metrics"]
        lines.append(f"| {entry['controller'].removeprefix('nmpc_')} | "
                     + " | ".join(_cell(m[k], s) for k, _, s in COLUMNS) + " |")
    text = "\n".join(lines) + "\n"
    print(text, end="")
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write("# The body-safe variant on the sweep's base case\n\n" + text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
