"""Benchmark: PPO training throughput (steps/s) on CorridorTracking-v0 vs Pendulum-v1, side by side;
with ``--vec-envs``, training samples per CPU-second on the old path against the batched env.

    corridor-nmpc bench rl --timesteps 16384 --rounds 3 --out results/bench_rl
    corridor-nmpc bench rl --vec-envs dummy batched --algos ppo sac --robots 64 --timesteps 65536

``--vec-envs``: each round trains PPO and SAC (``--algos``; ``ppo_lagrangian`` too) with the
shipped hyperparameters on ``CorridorTrackingRandom-v0`` (training defaults) through ``dummy``
(the zoo's default: ``n_envs`` DummyVecEnv copies of the single env, each in a ``Monitor``) and
``batched`` (the batched env of ``--robots`` robots through
:class:`corridor_env.sb3_vec_env.BatchedVecEnv`, in a ``VecMonitor``), both in VecNormalize, one
torch thread, and reports the samples per CPU-second of ``learn`` (``time.process_time``, model
construction excluded). The batched runs keep the amount of data per update: PPO's rollout
(``n_steps`` per robot scaled so that ``n_steps * n_envs`` stays the shipped one) and SAC's
update-to-data ratio (``gradient_steps`` scaled by the robots per ``n_envs``); PPO-Lagrangian trains
with the batched env's ``contact_cost``, the others without (they do not read it).

Each round trains a fresh PPO (the shipped hyperparameters ``models/hyperparams/ppo.yml`` read by
``corridor_nmpc.training.zoo_hyperparams``, VecNormalize, ``--n-envs`` DummyVecEnv copies, 1 torch
thread) for ``--timesteps`` steps on each
env in turn; the order rotates between rounds so drifts of the shared machine's load hit every
env alike. Reported: median steps/s per env and the overhead ``sps(Pendulum)/sps(env) - 1``
(target: at most 10 %). Envs: ``train`` (the RL training env ``CorridorTrackingRandom-v0`` with its
defaults: log-cost reward, horizon 10, robot frame, 631-sample episodes), ``default``
(``CorridorTracking-v0`` recovery_line, horizon 20, global frame), ``Pendulum-v1`` and, as a
control, ``Pendulum-v1`` with its observation zero-padded to the training env's size (84): the
difference between the two Pendulums is the cost of a larger observation in PPO itself (network
input, VecNormalize, rollout buffer), not of the env's step. Also the raw env step rate without learning.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

TARGET_OVERHEAD = 0.10


def _padded_pendulum(dim: int) -> Any:
    import gymnasium as gym

    env = gym.make("Pendulum-v1")
    n = env.observation_space.shape[0]
    space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
    return gym.wrappers.TransformObservation(
        env, lambda o: np.concatenate([o, np.zeros(dim - n, np.float32)]), space)


def env_factories() -> dict[str, Any]:
    import gymnasium as gym

    import corridor_env  # noqa: F401

    return {
        "Pendulum-v1": lambda: gym.make("Pendulum-v1"),
        "Pendulum-v1_obs84": lambda: _padded_pendulum(84),
        "corridor_train": lambda: gym.make(corridor_env.RANDOM_ENV_ID),
        "corridor_default": lambda: gym.make(corridor_env.ENV_ID, scenario="recovery_line"),
    }


def ppo_sps(factory: Any, timesteps: int, n_envs: int, seed: int, conf_file: Path | None = None) -> float:
    """Steps/s of one PPO training run (model construction excluded)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from corridor_nmpc.training import zoo_hyperparams

    kw, norm_kwargs, _ = zoo_hyperparams("ppo", conf_file)
    venv = VecNormalize(make_vec_env(factory, n_envs=n_envs, seed=seed, vec_env_cls=DummyVecEnv),
                        gamma=kw["gamma"], **norm_kwargs)
    policy = kw.pop("policy")
    model = PPO(policy, venv, seed=seed, device="cpu", verbose=0, **kw)
    t0 = time.perf_counter()
    model.learn(total_timesteps=timesteps)
    sps = model.num_timesteps / (time.perf_counter() - t0)
    venv.close()
    return sps


def env_sps(factory: Any, steps: int, seed: int) -> float:
    """Raw env steps/s with random actions (resets included)."""
    env = factory()
    env.reset(seed=seed)
    env.action_space.seed(seed)
    actions = [env.action_space.sample() for _ in range(steps)]
    t0 = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


#: The training paths of ``--vec-envs`` and the algorithms of ``--algos``.
VEC_ENVS = ("dummy", "batched")
ALGOS = ("ppo", "sac", "ppo_lagrangian")


def training_model(algo: str, vec_env: str, robots: int, seed: int, conf_file: Path | None = None) -> Any:
    """A fresh model of ``algo`` on the training distribution through ``vec_env`` (module docstring)."""
    import gymnasium as gym
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    import corridor_env
    from controllers.ppo_lagrangian import PPOLagrangian
    from corridor_env.sb3_vec_env import make_batched_vec_env
    from corridor_env.wrappers import ContactCost
    from corridor_nmpc.training import CONTACT_COST_ALGOS, zoo_hyperparams

    kw, norm_kwargs, n_envs = zoo_hyperparams(algo, conf_file)
    if vec_env == "dummy":
        venv = make_vec_env(lambda: gym.make(corridor_env.RANDOM_ENV_ID), n_envs=n_envs, seed=seed,
                            vec_env_cls=DummyVecEnv, wrapper_class=ContactCost)
    else:
        venv = make_batched_vec_env(corridor_env.RANDOM_ENV_ID, robots, seed=seed,
                                    contact_cost=algo in CONTACT_COST_ALGOS)
        if algo == "sac":
            kw["gradient_steps"] = max(1, round(int(kw.get("gradient_steps", 1)) * robots / n_envs))
        else:
            kw["n_steps"] = max(1, int(kw["n_steps"]) * n_envs // robots)
    venv = VecNormalize(venv, gamma=kw["gamma"], **norm_kwargs)
    cls = {"ppo": PPO, "sac": SAC, "ppo_lagrangian": PPOLagrangian}[algo]
    policy = kw.pop("policy")
    return cls(policy, venv, seed=seed, device="cpu", verbose=0, **kw)


def samples_per_cpu_second(algo: str, vec_env: str, timesteps: int, robots: int, seed: int,
                           conf_file: Path | None = None) -> float:
    """Training samples per CPU-second of ``learn`` (model construction excluded)."""
    model = training_model(algo, vec_env, robots, seed, conf_file)
    t0 = time.process_time()
    model.learn(total_timesteps=timesteps)
    rate = model.num_timesteps / (time.process_time() - t0)
    model.get_env().close()
    return rate


def compare_vec_envs(args: argparse.Namespace) -> dict[str, Any]:
    """The ``--vec-envs`` comparison (module docstring) as a JSON-friendly dict."""
    runs: dict[str, dict[str, list[float]]] = {a: {v: [] for v in args.vec_envs} for a in args.algos}
    pairs = [(a, v) for a in args.algos for v in args.vec_envs]
    from tqdm import tqdm

    with tqdm(total=args.rounds * len(pairs), desc="bench", unit="run") as bar:
        for r in range(args.rounds):
            for algo, vec_env in pairs[r % len(pairs):] + pairs[:r % len(pairs)]:
                runs[algo][vec_env].append(samples_per_cpu_second(algo, vec_env, args.timesteps, args.robots,
                                                                  seed=r, conf_file=args.conf_file))
                bar.update()
    med = {a: {v: float(np.median(x)) for v, x in d.items()} for a, d in runs.items()}
    out: dict[str, Any] = {
        "command": "python " + " ".join([sys.argv[0], *sys.argv[1:]]),
        "timesteps": args.timesteps, "robots": args.robots,
        "samples_per_cpu_s": {a: {v: {"median": med[a][v], "runs": runs[a][v]} for v in d}
                              for a, d in runs.items()},
    }
    if {"dummy", "batched"} <= set(args.vec_envs):
        out["batched_over_dummy"] = {a: med[a]["batched"] / med[a]["dummy"] for a in args.algos}
    return out


def main(argv: list[str] | None = None) -> int:
    """Command line (``corridor-nmpc bench rl``); returns the exit status."""
    ap = argparse.ArgumentParser(prog="corridor-nmpc bench rl", description=__doc__.replace("``", ""),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--timesteps", type=int, default=16384, help="PPO steps per run (default: 16384)")
    ap.add_argument("--rounds", type=int, default=3, help="rounds over the envs (default: 3)")
    ap.add_argument("--n-envs", type=int, default=2, help="DummyVecEnv copies (default: 2)")
    ap.add_argument("--env-steps", type=int, default=20000,
                    help="steps of the raw env rate without learning (default: 20000)")
    ap.add_argument("--out", type=Path, default=None, help="directory for bench.json (default: none)")
    ap.add_argument("--conf-file", type=Path, default=None,
                    help="hyperparameter file (default: the shipped models/hyperparams/ALGO.yml)")
    ap.add_argument("--vec-envs", nargs="+", choices=VEC_ENVS, default=None,
                    help="compare training samples per CPU-second on these paths (dummy, batched) "
                         "instead of the Pendulum-v1 comparison")
    ap.add_argument("--algos", nargs="+", choices=ALGOS, default=["ppo", "sac"],
                    help="algorithms of --vec-envs (default: ppo sac)")
    ap.add_argument("--robots", type=int, default=64, help="robots of the batched env (default: 64)")
    args = ap.parse_args(argv)
    for flag, value in (("--timesteps", args.timesteps), ("--rounds", args.rounds), ("--n-envs", args.n_envs),
                        ("--env-steps", args.env_steps), ("--robots", args.robots)):
        if value < 1:
            ap.error(f"{flag}: must be at least 1, got {value}")
    if args.conf_file is not None and not args.conf_file.is_file():
        ap.error(f"--conf-file {args.conf_file}: is not a file")
    if args.out is not None:
        from corridor_nmpc.argtypes import out_dir

        out_dir(ap, args.out, "--out")

    import torch
    from tqdm import tqdm

    torch.set_num_threads(1)
    if args.vec_envs is not None:
        result = compare_vec_envs(args)
        text = json.dumps(result, indent=2)
        print(text)
        if args.out is not None:
            args.out.mkdir(parents=True, exist_ok=True)
            (args.out / "bench_rl_vec_envs.json").write_text(text + "\n")
        return 0
    factories = env_factories()
    names = list(factories)
    sps: dict[str, list[float]] = {n: [] for n in names}
    raw: dict[str, list[float]] = {n: [] for n in names}
    with tqdm(total=args.rounds * len(names), desc="bench", unit="run") as bar:
        for r in range(args.rounds):
            for name in names[r % len(names):] + names[:r % len(names)]:
                raw[name].append(env_sps(factories[name], args.env_steps, seed=r))
                sps[name].append(ppo_sps(factories[name], args.timesteps, args.n_envs, seed=r,
                                         conf_file=args.conf_file))
                bar.update()
    med = {n: float(np.median(v)) for n, v in sps.items()}
    ref = med["Pendulum-v1"]
    result = {
        "command": "python " + " ".join([sys.argv[0], *(argv or sys.argv[1:])]),
        "ppo_steps_per_s": {n: {"median": med[n], "runs": sps[n]} for n in names},
        "env_steps_per_s": {n: float(np.median(v)) for n, v in raw.items()},
        "overhead_vs_pendulum": {n: ref / med[n] - 1.0 for n in names if n != "Pendulum-v1"},
        "overhead_vs_pendulum_obs84": {n: med["Pendulum-v1_obs84"] / med[n] - 1.0
                                       for n in names if n.startswith("corridor")},
        "target_overhead": TARGET_OVERHEAD,
    }
    result["meets_target"] = {n: o <= TARGET_OVERHEAD for n, o in result["overhead_vs_pendulum"].items()
                              if n.startswith("corridor")}
    text = json.dumps(result, indent=2)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "bench_rl_throughput.json").write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
