"""The real-time iteration with its preparation and feedback.

``solver="rti"`` with ``preparation="manual"``: ``predict`` does only the feedback on the new
measurement, and the loop calls ``prepare()`` after applying the action, between samples. The
script times both phases and counts the steps that needed more than one iteration.
"""

import collections
import time

import gymnasium as gym
import numpy as np

import corridor_env  # noqa: F401  (registers CorridorTracking-v0)
from controllers import NMPCPolicy


def main() -> None:
    env = gym.make("CorridorTracking-v0", scenario="recovery_circle", n_samples=300)
    policy = NMPCPolicy.from_env(env, variant="improved", solver="rti", preparation="manual")
    obs, info = env.reset(seed=0)
    feedback, preparation, steps = [], [], collections.Counter()
    for _ in range(299):
        t0 = time.perf_counter()
        action, _ = policy.predict(obs)          # feedback: the measurement is in obs
        feedback.append(time.perf_counter() - t0)
        obs, reward, terminated, truncated, info = env.step(action)
        t0 = time.perf_counter()
        policy.prepare()                         # preparation of the next step
        preparation.append(time.perf_counter() - t0)
        steps[policy.last_info["steps"]] += 1
    print("steps that ran:", dict(steps))
    print(f"feedback median {1e3 * np.median(feedback[1:]):.3f} ms, "
          f"preparation median {1e3 * np.median(preparation[1:]):.3f} ms (this machine, now)")
    print(f"final |e_lat| {abs(info['e_lat']):.4f} m")


if __name__ == "__main__":
    main()
