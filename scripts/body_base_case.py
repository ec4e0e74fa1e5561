#!/usr/bin/env python
"""The body-safe variant on the robustness sweep's base case, beside the variants it builds on.

    python scripts/body_base_case.py --n-ic 50 --n-samples 200

The base condition of ``corridor-nmpc robustness`` (recovery line path at 0.5 m/s, nominal plant,
the sweep's seeded initial errors), the same seeds for every controller; per controller the mean
[95 % interval] over the episodes of viol %, the share of samples with the body through a wall,
the smallest wall clearance, latP95 and the mean solve time (``corridor_env.metrics.summarise``,
the sweep's statistics). The targets of the body-safe variant: viol <= 5 %, body <= 0.5 %.
"""

from __future__ import annotations

import argparse
import sys

from corridor_env.sweep import aggregate, conditions
from corridor_nmpc.experiments import run_sweep

CONTROLLERS = ("nmpc_standard", "nmpc_improved", "nmpc_footprint", "nmpc_improved_footprint")
#: (metric key, column header, scale to the printed unit)
COLUMNS = (("viol_pct", "viol %", 1.0), ("body_collision_pct", "body through a wall %", 1.0),
           ("clearance_min", "clearance_min mm", 1e3), ("latP95", "latP95 mm", 1e3),
           ("t_ms", "t ms", 1.0))


def _cell(stats: dict, scale: float) -> str:
    if stats["mean"] is None:
        return "n/a"
    return (f"{scale * stats['mean']:.2f} [{scale * stats['ci_low']:.2f}, {scale * stats['ci_high']:.2f}]"
            if stats["ci_low"] is not None else f"{scale * stats['mean']:.2f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-ic", type=int, default=50, help="seeded initial conditions (default 50)")
    ap.add_argument("--n-samples", type=int, default=200, help="episode length (default 200)")
    ap.add_argument("--controllers", nargs="+", default=list(CONTROLLERS))
    ap.add_argument("--n-jobs", type=int, default=-1)
    args = ap.parse_args(argv)
    if args.n_ic < 2 or args.n_samples < 2:
        ap.error("--n-ic and --n-samples must be at least 2")
    base = [c for c in conditions(axes=["payload"]) if c.level == 0.0]
    result = run_sweep(base, {name: name for name in args.controllers}, list(range(args.n_ic)),
                       args.n_samples, n_jobs=args.n_jobs, progress=False)
    results, _ = aggregate(result, base)
    print(f"Base case, {args.n_ic} ICs, {args.n_samples}-sample episodes, mean [95 % interval] "
          f"(`python scripts/body_base_case.py --n-ic {args.n_ic} --n-samples {args.n_samples}`):\n")
    print("| controller | " + " | ".join(h for _, h, _ in COLUMNS) + " |")
    print("|---" * (len(COLUMNS) + 1) + "|")
    for entry in results:
        m = entry["metrics"]
        print(f"| {entry['controller'].removeprefix('nmpc_')} | "
              + " | ".join(_cell(m[k], s) for k, _, s in COLUMNS) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
