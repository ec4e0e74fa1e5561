#!/usr/bin/env python
"""The body-through-the-wall stall of ``improved_footprint`` against the prediction horizon.

    python scripts/body_stall.py --scenario hardware_circle --horizons 20 40

For each horizon N (the env's preview is widened to N when needed): the share of samples with the
body through a wall, the first sample with the body clear, the smallest and last wall clearance,
e_lat at the start and the end, the steps not solved, and the median and p99 wall time per
``predict``; then the best clearance an aligned body can have on the scenario's circle (the
steady state a body-safe controller could reach).
"""

import argparse
import math
import sys
import time

import gymnasium as gym
import numpy as np

import corridor_env  # noqa: F401
from controllers import make_controller
from corridor_env.footprint import circle_wall_clearance
from corridor_env.scenarios import get_scenario


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="hardware_circle")
    ap.add_argument("--horizons", type=int, nargs="+", default=[20, 40])
    ap.add_argument("--variant", default="nmpc_improved_footprint")
    args = ap.parse_args(argv)
    for n in args.horizons:
        env = gym.make("CorridorTracking-v0", scenario=args.scenario, horizon=max(n, 20))
        policy = make_controller(args.variant, env, horizon=n)
        obs, _ = env.reset(seed=0)
        clearance, e_lat, wall, failed, done = [], [], [], 0, False
        while not done:
            t0 = time.perf_counter()
            action, _ = policy.predict(obs, deterministic=True)
            wall.append(time.perf_counter() - t0)
            failed += not policy.last_info["success"]
            obs, _, term, trunc, info = env.step(action)
            done = term or trunc
            clearance.append(info["wall_clearance"])
            e_lat.append(info["e_lat"])
        c = np.asarray(clearance)
        first = int(np.argmax(c >= 0)) if (c >= 0).any() else None
        print(f"N = {n}: {len(c)} samples, body through a wall {100 * np.mean(c < 0):.1f} %, first clear "
              f"sample {first}, clearance min {c.min():+.4f} last {c[-1]:+.4f} m, e_lat first "
              f"{e_lat[0]:+.4f} last {e_lat[-1]:+.4f} m, not solved {failed}, wall median "
              f"{1e3 * np.median(wall):.2f} p99 {1e3 * np.percentile(wall, 99):.1f} ms", flush=True)
    scenario = get_scenario(args.scenario)
    radius = scenario.path_params.get("radius")
    if radius is not None:
        params = env.unwrapped.params
        offsets = np.linspace(-params.wall_clearance, params.wall_clearance, 401)
        best = [circle_wall_clearance(np.array([radius + e, 0.0, math.pi / 2, 0.0, 0.0]), (0.0, 0.0),
                                      radius, params) for e in offsets]
        k = int(np.argmax(best))
        print(f"aligned body on the R = {radius} m circle: best clearance {best[k]:+.4f} m with the centre "
              f"{abs(offsets[k]):.4f} m {'inside' if offsets[k] < 0 else 'outside'} the path")
    return 0


if __name__ == "__main__":
    sys.exit(main())
