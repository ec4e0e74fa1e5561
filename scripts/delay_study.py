#!/usr/bin/env python
"""Dead-time compensation study (corridor_env.sweep.delay_study): the improved, standard and
improved_footprint NMPC on a 3-sample input delay, uncompensated, compensated, and compensated
with the delay off by one sample, on the recovery line and circle and the three aisles.

    python scripts/delay_study.py --out results/delay --n-ic 50 --n-jobs 2
    python scripts/delay_study.py --out results/delay --backend dask --scheduler tcp://host:8786

Writes delay.json (every episode's metrics) and delay.md (the tables).
"""

import argparse
import json
import sys
import time
from pathlib import Path

from corridor_env.sweep import BACKENDS, DELAY_SCENARIOS, backend, delay_markdown, delay_study


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    parser.add_argument("--n-ic", type=int, default=50,
                        help="seeded initial conditions per cell (default 50)")
    parser.add_argument("--n-samples", type=int, default=None,
                        help="episode length in samples (default: the scenario's)")
    parser.add_argument("--scenarios", nargs="+", default=list(DELAY_SCENARIOS), choices=DELAY_SCENARIOS,
                        help="scenarios (default: all five)")
    parser.add_argument("--n-jobs", type=int, default=-1, help="parallel workers (default -1: all cores)")
    parser.add_argument("--backend", default="loky", choices=BACKENDS, help="joblib backend (default loky)")
    parser.add_argument("--scheduler", default=None, help="dask scheduler address (default: a LocalCluster)")
    parser.add_argument("--replot", action="store_true", help="only rewrite delay.md from OUT/delay.json")
    args = parser.parse_args(argv)
    if args.replot:
        doc = json.loads((args.out / "delay.json").read_text())
        (args.out / "delay.md").write_text(delay_markdown(doc))
        return 0
    if args.n_ic < 1:
        parser.error("--n-ic must be positive")
    if args.n_samples is not None and args.n_samples < 2:
        parser.error("--n-samples must be at least 2")
    if args.n_jobs == 0 or args.n_jobs < -1:
        parser.error("--n-jobs must be positive or -1")
    if args.scheduler is not None and args.backend != "dask":
        parser.error("--scheduler applies to --backend dask only")
    t0 = time.perf_counter()
    with backend(args.backend, args.scheduler, None if args.n_jobs == -1 else args.n_jobs):
        doc = delay_study(list(range(args.n_ic)), args.n_samples, args.n_jobs, args.scenarios)
    words = sys.argv[1:] if argv is None else argv
    doc["meta"].update(command="python scripts/delay_study.py " + " ".join(words),
                       wall_time_s=time.perf_counter() - t0, backend=args.backend)
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "delay.json").write_text(json.dumps(doc, indent=1) + "\n")
    (args.out / "delay.md").write_text(delay_markdown(doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
