"""A first episode.

The improved NMPC on the paper's recovery line: the robot starts 0.1 m off the path, outside the
corridor; the script runs one episode and prints the paper's metrics.
"""

import gymnasium as gym

import corridor_env  # noqa: F401  (registers CorridorTracking-v0)
from controllers import NMPCPolicy
from corridor_env.runner import run_episode


def main() -> None:
    env = gym.make("CorridorTracking-v0", scenario="recovery_line")
    policy = NMPCPolicy.from_env(env, variant="improved")
    result = run_episode(env, policy)
    for name in ("latP95", "latMax", "psiP95", "viol_pct", "recovery_s", "clearance_min"):
        print(f"{name:14s} {result.metrics[name]:.4f}")
    info = result.log.policy_info
    print("first step:", info[0]["steps"], "last step:", info[-1]["steps"])


if __name__ == "__main__":
    main()
