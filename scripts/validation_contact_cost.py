#!/usr/bin/env python
"""Contact cost of registered controllers on the RL validation draws (the measure PPO-Lagrangian's
checkpoints are selected on against its budget ``cost_limit``; in training the budget constrains
the training episodes' cost, which also charges an episode ended off the path its remaining
samples).

    python scripts/validation_contact_cost.py --controllers nmpc_improved kanayama_tl

For each controller: the mean, median and maximum over the draws of the samples with the centre
past the wall clearance or the body through a wall (``corridor_nmpc.training.episode_contact_cost``),
full-length episodes as the validation runs them, and the number of draws above ``--budget``.
"""

import argparse
import sys

import numpy as np

from controllers import make_controller
from controllers.registry import controller_env_kwargs
from corridor_env.runner import run_episode
from corridor_env.training_distribution import RandomTrackingEnv
from corridor_nmpc.training import episode_contact_cost


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--controllers", nargs="+", default=["nmpc_improved", "kanayama_tl"])
    ap.add_argument("--n-episodes", type=int, default=50, help="validation draws (default 50, as training)")
    ap.add_argument("--budget", type=float, default=51.0,
                    help="a budget to count the draws above (default 51, the shipped PPO-Lagrangian's)")
    args = ap.parse_args(argv)
    if args.n_episodes < 1:
        raise ValueError(f"--n-episodes must be positive, got {args.n_episodes}")
    source = RandomTrackingEnv(validation_episodes=args.n_episodes, terminate_lateral=None)
    print(f"{'controller':<18} {'mean':>7} {'median':>7} {'max':>5} {'> budget':>9}")
    for name in args.controllers:
        costs = []
        for i in range(args.n_episodes):
            kwargs = {"obs_frame": "global", **controller_env_kwargs(name)}
            env, seed = source.validation_case(i, **kwargs)
            result = run_episode(env, make_controller(name, env), seed=seed)
            costs.append(episode_contact_cost(result.log, env.params))
        c = np.asarray(costs)
        print(f"{name:<18} {c.mean():7.1f} {np.median(c):7.1f} {c.max():5.0f} "
              f"{int(np.count_nonzero(c > args.budget)):>4d}/{len(c)}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
