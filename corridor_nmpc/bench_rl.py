"""PPO training throughput (steps/s) on the corridor envs vs Pendulum-v1, side by side in one run.

    corridor-nmpc bench rl --timesteps 16384 --rounds 3 --out results/bench_rl

Each round trains a fresh PPO with the shipped PPO hyperparameters (``models/hyperparams/ppo.yml``:
VecNormalize, network, batch; constant learning rate here, the schedule does not change the cost per
step), ``--n-envs`` DummyVecEnv copies and 1 torch thread, for ``--timesteps`` steps on each env in
turn; the order rotates between rounds so drifts of the shared machine's load hit every env alike.
Reported: median steps/s per env and the overhead ``sps(Pendulum) / sps(env) - 1`` (target: at most
10 %). Envs: ``corridor_train`` (``CorridorTrackingRandom-v0``, the RL training distribution with its
training reward and observation), ``corridor_default`` (``CorridorTracking-v0`` recovery_line,
horizon 20, global frame), ``Pendulum-v1`` and, as a control, ``Pendulum-v1`` with its observation
zero-padded to the training env's size: the difference between the two Pendulums is the cost of a
larger observation in PPO itself (network input, VecNormalize, rollout buffer), not of the env's
step. Also the raw env step rate without learning.
"""

from __future__ import annotations

import argparse
import ast
import json
import logging
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

logger = logging.getLogger(__name__)
TARGET_OVERHEAD = 0.10
TRAIN_ENV_ID = "CorridorTrackingRandom-v0"


def _padded_pendulum(dim: int) -> Any:
    import gymnasium as gym

    env = gym.make("Pendulum-v1")
    n = env.observation_space.shape[0]
    space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
    return gym.wrappers.TransformObservation(
        env, lambda o: np.concatenate([o, np.zeros(dim - n, np.float32)]), space)


def ppo_hyperparams() -> tuple[dict[str, Any], dict[str, Any]]:
    """(PPO keywords, VecNormalize keywords) of the shipped zoo entry for the training env."""
    import yaml

    from corridor_nmpc import models_dir

    entry = yaml.safe_load((models_dir() / "hyperparams" / "ppo.yml").read_text())[TRAIN_ENV_ID]
    keep = ("n_steps", "batch_size", "gamma", "gae_lambda", "n_epochs", "target_kl", "clip_range",
            "ent_coef", "vf_coef", "max_grad_norm")
    kw: dict[str, Any] = {k: entry[k] for k in keep if k in entry}
    lr = entry.get("learning_rate", 3e-4)
    kw["learning_rate"] = float(str(lr).removeprefix("lin_"))
    if "policy_kwargs" in entry:
        kw["policy_kwargs"] = eval(entry["policy_kwargs"], {"dict": dict})  # noqa: S307 - zoo syntax
    norm = entry.get("normalize", False)
    normalize = ast.literal_eval(norm) if isinstance(norm, str) else ({} if norm else None)
    return kw, normalize or {}


def env_factories() -> dict[str, Any]:
    import gymnasium as gym

    import corridor_env  # noqa: F401  (registers the env ids)

    dim = int(gym.make(TRAIN_ENV_ID).observation_space.shape[0])
    return {
        "Pendulum-v1": lambda: gym.make("Pendulum-v1"),
        f"Pendulum-v1_obs{dim}": lambda: _padded_pendulum(dim),
        "corridor_train": lambda: gym.make(TRAIN_ENV_ID),
        "corridor_default": lambda: gym.make("CorridorTracking-v0", scenario="recovery_line"),
    }


def ppo_sps(factory: Any, timesteps: int, n_envs: int, seed: int) -> float:
    """Steps/s of one PPO training run (model construction excluded)."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    kw, normalize = ppo_hyperparams()
    venv = make_vec_env(factory, n_envs=n_envs, seed=seed, vec_env_cls=DummyVecEnv)
    if normalize:
        venv = VecNormalize(venv, gamma=kw.get("gamma", 0.99), **normalize)
    model = PPO("MlpPolicy", venv, seed=seed, device="cpu", verbose=0, **kw)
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


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="corridor-nmpc bench rl", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--timesteps", type=_positive, default=16384, help="PPO steps per run (default 16384)")
    ap.add_argument("--rounds", type=_positive, default=3, help="rounds over all envs (default 3)")
    ap.add_argument("--n-envs", type=_positive, default=2, help="DummyVecEnv copies (default 2)")
    ap.add_argument("--env-steps", type=_positive, default=20000,
                    help="random-action steps for the raw env rate (default 20000)")
    ap.add_argument("--out", type=Path, default=None, help="directory for bench_rl_throughput.json")
    args = ap.parse_args(argv)
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        ap.error(f"--out {args.out}: exists and is not a directory")

    import torch
    from tqdm import tqdm

    torch.set_num_threads(1)
    factories = env_factories()
    names = list(factories)
    padded = names[1]
    sps: dict[str, list[float]] = {n: [] for n in names}
    raw: dict[str, list[float]] = {n: [] for n in names}
    with tqdm(total=args.rounds * len(names), desc="bench", unit="run") as bar:
        for r in range(args.rounds):
            for name in names[r % len(names):] + names[:r % len(names)]:
                raw[name].append(env_sps(factories[name], args.env_steps, seed=r))
                sps[name].append(ppo_sps(factories[name], args.timesteps, args.n_envs, seed=r))
                bar.update()
    med = {n: float(np.median(v)) for n, v in sps.items()}
    ref = med["Pendulum-v1"]
    result = {
        "command": "corridor-nmpc bench rl " + " ".join(argv if argv is not None else sys.argv[1:]),
        "ppo_steps_per_s": {n: {"median": med[n], "runs": sps[n]} for n in names},
        "env_steps_per_s": {n: float(np.median(v)) for n, v in raw.items()},
        "overhead_vs_pendulum": {n: ref / med[n] - 1.0 for n in names if n != "Pendulum-v1"},
        f"overhead_vs_{padded}": {n: med[padded] / med[n] - 1.0 for n in names if n.startswith("corridor")},
        "target_overhead": TARGET_OVERHEAD,
    }
    result["meets_target"] = {n: o <= TARGET_OVERHEAD for n, o in result["overhead_vs_pendulum"].items()
                              if n.startswith("corridor")}
    text = json.dumps(result, indent=2)
    sys.stdout.write(text + "\n")
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "bench_rl_throughput.json").write_text(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
