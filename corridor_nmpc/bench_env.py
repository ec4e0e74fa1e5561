"""Benchmark: env.step of CorridorTracking-v0 (through gym.make) against Pendulum-v1, and the batched
env against gymnasium's SyncVectorEnv of the single env.

Both parts time their envs in the same run, in interleaved repeats, so that the ratios are
meaningful on a busy machine.

* Single env: the median steps/s of Pendulum-v1 and of CorridorTracking-v0 in both observation
  frames, and their ratios (target >= 0.5).
* Vector envs: ``CorridorTrackingRandom-v0`` with its training defaults (lines, circles and curving
  aisles, plant randomisation on half the episodes, robot frame), ``--robots`` robots, same-step
  autoreset (what stable-baselines3 trains with), the batched env
  (``gym.make_vec(..., vectorization_mode="vector_entry_point")``) against ``SyncVectorEnv`` of the
  single env, in robot-steps per second (target >= 10x), with and without the contact cost (PPO-
  Lagrangian's ``ContactCost``: the wall clearance of every robot each step) and for two action
  streams: ``tracking`` (a proportional tracking law with exploration noise, episodes as long as
  a trained policy's; :func:`tracking_actions`) and ``random`` (uniform in the action box: most
  episodes end within a few seconds, so resets dominate). The resets per 1000 samples are printed.

    corridor-nmpc bench env --steps 3000 --repeats 15 --scenario recovery_circle --robots 64
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

import corridor_env  # noqa: F401  (registers CorridorTracking-v0)
from corridor_env.env_ids import ENV_ID, RANDOM_ENV_ID
from corridor_env.observation import PREVIEW_COLUMNS, ROBOT_HEADER
from corridor_env.scenarios import SCENARIOS
from corridor_nmpc.argtypes import positive_int

#: Target ratios: the single env against Pendulum-v1, the batched env against the sync vector env.
SINGLE_TARGET, VECTOR_TARGET = 0.5, 10.0
#: Gains of :func:`tracking_actions` (normalised torque per unit of error): speed (s/m), along-track
#: position (1/m), yaw rate (s/rad), lateral position (1/m), heading (1/rad).
TRACKING_GAINS = (0.8, 0.5, 0.3, 3.0, 1.5)
#: Standard deviation of the exploration noise of :func:`tracking_actions` (normalised torque).
TRACKING_NOISE = 0.3
ACTION_STREAMS = ("tracking", "random")


def steps_per_second(env: gym.Env, actions: np.ndarray) -> float:
    """Steps per second of ``env.step`` over the given actions (resetting on episode end)."""
    env.reset(seed=0)
    step = env.step
    reset = env.reset
    t0 = time.perf_counter()
    for a in actions:
        _, _, terminated, truncated, _ = step(a)
        if terminated or truncated:
            reset()
    return len(actions) / (time.perf_counter() - t0)


_positive = positive_int


def tracking_actions(obs: np.ndarray, rng: np.random.Generator, noise: float = TRACKING_NOISE) -> np.ndarray:
    """Actions (n, 2) of a proportional tracking law from robot-frame observations (n, dim): the
    preview's feed-forward torques of sample 0 plus corrections of the speed, along-track,
    yaw-rate, lateral and heading errors (:data:`TRACKING_GAINS`), plus white noise of ``noise``."""
    h = len(ROBOT_HEADER)
    col = {name: h + i for i, name in enumerate(PREVIEW_COLUMNS)}
    head = {name: i for i, name in enumerate(ROBOT_HEADER)}
    kv, kl, kw, klat, kpsi = TRACKING_GAINS
    uv = kv * (obs[:, col["v_ref"]] - obs[:, head["v"]]) - kl * obs[:, head["e_lon"]]
    uw = (kw * (obs[:, col["omega_ref"]] - obs[:, head["omega"]]) - klat * obs[:, head["e_lat"]]
          - kpsi * obs[:, head["e_psi"]])
    a = np.stack([obs[:, col["tau_r_ref"]] + uv + uw, obs[:, col["tau_l_ref"]] + uv - uw], axis=1)
    return (a + noise * rng.standard_normal(a.shape)).astype(np.float32)


def vector_rate(env: Any, steps: int, stream: str, seed: int = 0) -> tuple[float, float]:
    """Robot-steps per second of ``env.step`` (a vector env) over ``steps`` steps of the action
    ``stream`` (after a warm-up of 10 steps), and the episode ends per 1000 robot-steps."""
    n = env.num_envs
    rng = np.random.default_rng(seed)
    obs, _ = env.reset(seed=seed)
    policy: Callable[[np.ndarray], np.ndarray]
    if stream == "tracking":
        def policy(o: np.ndarray) -> np.ndarray:
            return tracking_actions(o, rng)
    else:
        def policy(o: np.ndarray) -> np.ndarray:
            return rng.uniform(-1.0, 1.0, (n, 2)).astype(np.float32)
    for _ in range(10):
        obs = env.step(policy(obs))[0]
    ends = 0
    t0 = time.perf_counter()
    for _ in range(steps):
        obs, _, terminated, truncated, _ = env.step(policy(obs))
        ends += int(np.count_nonzero(terminated | truncated))
    elapsed = time.perf_counter() - t0
    return steps * n / elapsed, 1000.0 * ends / (steps * n)


def make_vector_envs(robots: int, contact_cost: bool) -> dict[str, Any]:
    """The batched env and the sync vector env of the training distribution (same-step autoreset)."""
    from gymnasium.vector import AutoresetMode

    from corridor_env.wrappers import ContactCost

    return {
        "batched": gym.make_vec(RANDOM_ENV_ID, num_envs=robots, vectorization_mode="vector_entry_point",
                                autoreset_mode="same_step", contact_cost=contact_cost),
        "sync": gym.make_vec(RANDOM_ENV_ID, num_envs=robots, vectorization_mode="sync",
                             vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP},
                             wrappers=[ContactCost] if contact_cost else []),
    }


def bench_vector(robots: int, steps: int, repeats: int) -> list[dict[str, Any]]:
    """Rows of the vector-env comparison (module docstring), medians over interleaved repeats."""
    rows = []
    for contact_cost in (False, True):
        envs = make_vector_envs(robots, contact_cost)
        for stream in ACTION_STREAMS:
            rates: dict[str, list[float]] = {name: [] for name in envs}
            resets: list[float] = []
            for r in range(repeats):
                for name in (list(envs) if r % 2 == 0 else list(envs)[::-1]):
                    rate, ends = vector_rate(envs[name], steps, stream, seed=r)
                    rates[name].append(rate)
                    resets.append(ends)
            med = {name: statistics.median(v) for name, v in rates.items()}
            rows.append({"contact_cost": contact_cost, "actions": stream, "batched": med["batched"],
                         "sync": med["sync"], "ratio": med["batched"] / med["sync"],
                         "resets_per_1000": statistics.median(resets)})
        for env in envs.values():
            env.close()
    return rows


def main(argv: list[str] | None = None) -> int:
    """Command line (``corridor-nmpc bench env``); returns the exit status."""
    parser = argparse.ArgumentParser(prog="corridor-nmpc bench env", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=_positive, default=3000,
                        help="steps per timed repeat of the single envs (default: 3000)")
    parser.add_argument("--repeats", type=_positive, default=15,
                        help="interleaved repeats per env (default: 15; the vector envs take a third)")
    parser.add_argument("--scenario", default="recovery_circle", choices=tuple(SCENARIOS),
                        help="scenario of the corridor env (default: recovery_circle)")
    parser.add_argument("--robots", type=_positive, default=64,
                        help="robots of the vector envs (default: 64)")
    parser.add_argument("--vec-steps", type=_positive, default=None,
                        help="steps per timed repeat of the vector envs (default: steps / 15, 10 to 200)")
    args = parser.parse_args(argv)

    rng = np.random.default_rng(0)
    envs = {
        "Pendulum-v1": gym.make("Pendulum-v1"),
        "CorridorTracking-v0 (global)": gym.make(ENV_ID, scenario=args.scenario, obs_frame="global"),
        "CorridorTracking-v0 (robot)": gym.make(ENV_ID, scenario=args.scenario, obs_frame="robot"),
    }
    actions = {name: rng.uniform(env.action_space.low, env.action_space.high,
                                 size=(args.steps, *env.action_space.shape)).astype(np.float32)
               for name, env in envs.items()}
    for name, env in envs.items():  # warm-up (also passes the env checker's first-step checks)
        steps_per_second(env, actions[name][:200])
    rates: dict[str, list[float]] = {name: [] for name in envs}
    order = list(envs)
    for r in range(args.repeats):
        # interleave, alternating the order, so that load changes hit every env alike
        for name in (order if r % 2 == 0 else order[::-1]):
            rates[name].append(steps_per_second(envs[name], actions[name]))
    med = {name: statistics.median(r) for name, r in rates.items()}
    print(f"steps per repeat: {args.steps}, repeats: {args.repeats}, scenario: {args.scenario}")
    for name, rate in med.items():
        print(f"{name:30s} median {rate:9.0f} steps/s  (min {min(rates[name]):.0f}, "
              f"max {max(rates[name]):.0f})")
    pend = rates["Pendulum-v1"]
    for name in order[1:]:
        ratio = med[name] / med["Pendulum-v1"]
        paired = statistics.median(a / b for a, b in zip(rates[name], pend, strict=True))
        verdict = "meets" if ratio >= SINGLE_TARGET else "MISSES"
        print(f"ratio {name} / Pendulum-v1: {ratio:.2f} of medians, {paired:.2f} median of "
              f"per-repeat ratios ({verdict} the >= {SINGLE_TARGET} target)")
    for env in envs.values():
        env.close()

    vec_steps = args.vec_steps or min(200, max(10, args.steps // 15))
    vec_repeats = max(1, args.repeats // 3)
    print(f"\n{RANDOM_ENV_ID} (training defaults), {args.robots} robots, same-step autoreset, "
          f"{vec_steps} steps per repeat, {vec_repeats} repeats: robot-steps/s")
    print(f"{'contact cost':12s} {'actions':8s} {'batched':>10s} {'sync':>10s} {'ratio':>7s} "
          f"{'resets/1000':>11s}")
    for row in bench_vector(args.robots, vec_steps, vec_repeats):
        verdict = "meets" if row["ratio"] >= VECTOR_TARGET else "MISSES"
        print(f"{'on' if row['contact_cost'] else 'off':12s} {row['actions']:8s} {row['batched']:10.0f} "
              f"{row['sync']:10.0f} {row['ratio']:6.1f}x {row['resets_per_1000']:11.2f}  "
              f"({verdict} the >= {VECTOR_TARGET:g}x target)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
