"""Many robots at once.

The vector entry point steps N robots in numpy; it equals Gymnasium's ``SyncVectorEnv`` of the
single env. One NMPC serves the whole batch (one warm start per env index); the script checks the
batched env against ``SyncVectorEnv`` on the same actions.
"""

import gymnasium as gym
import numpy as np

import corridor_env  # noqa: F401  (registers CorridorTracking-v0)
from controllers import NMPCPolicy

N = 4
KW = {"scenario": "recovery_line", "initial_error_range": (0.1, 0.05), "n_samples": 100}


def main() -> None:
    batched = gym.make_vec("CorridorTracking-v0", num_envs=N, vectorization_mode="vector_entry_point", **KW)
    sync = gym.make_vec("CorridorTracking-v0", num_envs=N, vectorization_mode="sync", **KW)
    policy = NMPCPolicy.from_env(gym.make("CorridorTracking-v0", **KW), variant="improved")
    obs, _ = batched.reset(seed=0)
    obs_sync, _ = sync.reset(seed=0)
    start = np.ones(N, dtype=bool)
    worst = 0.0
    for _ in range(50):
        actions, _ = policy.predict(obs, episode_start=start)
        start[:] = False
        obs, reward, terminated, truncated, info = batched.step(actions)
        obs_sync, *_ = sync.step(actions)
        worst = max(worst, float(np.max(np.abs(obs - obs_sync))))
    print("e_lat of the", N, "robots after 50 steps:", np.round(obs[:, 3], 4))  # e_lat: obs index 3
    print("statuses:", [str(i["status"]) for i in policy.last_info])
    print(f"largest difference from SyncVectorEnv: {worst:.1e}")


if __name__ == "__main__":
    main()
