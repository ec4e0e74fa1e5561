#!/usr/bin/env python
"""Train a PPO or SAC baseline on CorridorTracking-v0 (issue 4).

    python scripts/train_rl.py --algo ppo --timesteps 1000000 --seed 0 --out runs/ppo --n-envs 2

Training distribution: :class:`corridor_env.wrappers.RandomTrackingEnv` (lines of any angle at
0.2-1.5 m/s, circles R = 1-5 m at 0.2-1.0 m/s in both directions, initial errors within ±0.10 m
and ±0.10 rad, drawn per episode from the seeded env RNG) with the reward ``-log(1 + stage cost)``
(:class:`~corridor_env.wrappers.LogCostReward`). Observations: ``obs_frame="robot"``, preview
``--horizon`` steps (default 10), episodes of ``--n-samples`` samples (default 201 = 10 s).

Hyperparameters start from rl-zoo3's conventions for continuous control (see ``HYPERPARAMS``);
everything used is written to ``DIR/hyperparams.json`` together with the exact command.

Outputs in ``DIR``: ``model.zip``, ``vecnormalize.pkl``, ``env_kwargs.json``, ``algo.json``,
``hyperparams.json``, ``curve.csv``, ``curve.png`` and SB3's ``evaluations.npz``.
"""

from __future__ import annotations

import argparse
import csv
import json
import platform
import shlex
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

import corridor_env  # noqa: F401
from controllers.rl import ALGO_FILE, ENV_KWARGS_FILE, VECNORM_FILE, RLPolicy
from corridor_env.runner import run_episode
from corridor_env.wrappers import LogCostReward, RandomTrackingEnv

EVAL_SCENARIOS = ("recovery_line", "recovery_circle")

#: rl-zoo3-style starting points. PPO: the zoo's Pendulum/BipedalWalker conventions (VecNormalize on
#: observations and rewards, n_epochs 10, gae_lambda 0.95, clip 0.2, batch 64) with gamma 0.99
#: and a smaller initial action std (log_std_init -1, as the zoo's MuJoCo entries use -2) because
#: full-scale random torques throw the robot metres off the path. SAC: SB3/zoo defaults
#: (lr 3e-4, batch 256, tau 0.005, gamma 0.99, auto entropy, [256, 256]) with the zoo's
#: learning_starts 10000; observations normalised, rewards not.
HYPERPARAMS: dict[str, dict[str, Any]] = {
    "ppo": {
        "normalize": {"norm_obs": True, "norm_reward": True, "clip_obs": 10.0},
        "model": {"policy": "MlpPolicy", "n_steps": 1024, "batch_size": 64, "gamma": 0.99,
                  "gae_lambda": 0.95, "n_epochs": 10, "learning_rate": 3e-4, "clip_range": 0.2,
                  "ent_coef": 0.0, "vf_coef": 0.5, "max_grad_norm": 0.5, "use_sde": False,
                  "policy_kwargs": {"log_std_init": -1.0, "net_arch": {"pi": [64, 64], "vf": [64, 64]}}},
    },
    "sac": {
        "normalize": {"norm_obs": True, "norm_reward": False, "clip_obs": 10.0},
        "model": {"policy": "MlpPolicy", "learning_rate": 3e-4, "buffer_size": 300_000,
                  "learning_starts": 10_000, "batch_size": 256, "tau": 0.005, "gamma": 0.99,
                  "train_freq": 1, "gradient_steps": 1, "ent_coef": "auto", "use_sde": False,
                  "policy_kwargs": {"net_arch": [256, 256]}},
    },
}


def env_kwargs_for(horizon: int, n_samples: int) -> tuple[dict[str, Any], dict[str, Any]]:
    """(eval env kwargs saved beside the model, training-only kwargs)."""
    return {"horizon": horizon, "obs_frame": "robot"}, {"n_samples": n_samples}


def make_train_env(env_kwargs: dict[str, Any], train_kwargs: dict[str, Any]) -> Any:
    """One training env: random path + initial errors, log-cost reward."""
    return LogCostReward(RandomTrackingEnv(**env_kwargs, **train_kwargs))


def build_vec_env(env_kwargs: dict[str, Any], train_kwargs: dict[str, Any], n_envs: int, seed: int,
                  vec_env: str) -> Any:
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    cls = SubprocVecEnv if vec_env == "subproc" and n_envs > 1 else DummyVecEnv
    kw = {"start_method": "fork"} if cls is SubprocVecEnv and sys.platform != "win32" else {}
    return make_vec_env(make_train_env, n_envs=n_envs, seed=seed, vec_env_cls=cls,
                        env_kwargs={"env_kwargs": env_kwargs, "train_kwargs": train_kwargs},
                        vec_env_kwargs=kw)


def build_eval_env(env_kwargs: dict[str, Any]) -> Any:
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    def factory(name: str) -> Any:
        return lambda: Monitor(LogCostReward(gym.make("CorridorTracking-v0", scenario=name, **env_kwargs)))

    return DummyVecEnv([factory(n) for n in EVAL_SCENARIOS])


def _make_callbacks(args: argparse.Namespace, env_kwargs: dict[str, Any], out: Path, t_start: float,
                    rows: list[dict[str, Any]]) -> Any:
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList, EvalCallback
    from stable_baselines3.common.vec_env import VecNormalize

    class MetricsAfterEval(BaseCallback):
        """After each EvalCallback run: metrics (docs/formulation.md §6) on the recovery scenarios,
        one CSV row."""

        def _on_step(self) -> bool:
            venv = self.model.get_env()
            norm = venv if isinstance(venv, VecNormalize) else None
            policy = RLPolicy(self.model, env_kwargs, args.algo, norm)
            row: dict[str, Any] = {
                "timesteps": self.num_timesteps, "wall_s": round(time.time() - t_start, 1),
                "train_ep_reward": _mean_ep_reward(self.model),
                "eval_reward": float(self.parent.last_mean_reward)}
            for name in EVAL_SCENARIOS:
                env = policy.make_env(name)
                m = run_episode(env, policy, seed=0).metrics
                for key in ("latP95", "latMax", "viol_pct"):
                    row[f"{name}_{key}"] = m[key]
            rows.append(row)
            _write_csv(out / "curve.csv", rows)
            return True

    class WallClockLimit(BaseCallback):
        """Stop training after ``max_minutes`` of wall time (the machine is shared)."""

        def _on_step(self) -> bool:
            return args.max_minutes is None or time.time() - t_start < 60.0 * args.max_minutes

    eval_env = VecNormalize(build_eval_env(env_kwargs), training=False, norm_reward=False)
    eval_cb = EvalCallback(eval_env, n_eval_episodes=len(EVAL_SCENARIOS),
                           eval_freq=max(args.eval_freq // args.n_envs, 1), log_path=str(out),
                           deterministic=True, verbose=0, callback_after_eval=MetricsAfterEval())
    return CallbackList([eval_cb, WallClockLimit()])


def _mean_ep_reward(model: Any) -> float | None:
    buf = getattr(model, "ep_info_buffer", None)
    return float(np.mean([e["r"] for e in buf])) if buf else None


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    keys = list(rows[0])
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys)
        w.writeheader()
        w.writerows(rows)


def plot_curve(csv_path: Path, png_path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with open(csv_path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        return

    def col(key: str) -> np.ndarray:
        return np.array([float(r[key]) if r[key] not in ("", "None") else np.nan for r in rows])

    ts = col("timesteps")
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    axes[0].plot(ts, col("train_ep_reward"), label="train (random paths, 10 s)")
    axes[0].plot(ts, col("eval_reward"), label="eval (recovery, 31.5 s)")
    axes[0].set_ylabel("episode reward  -Σ log(1+cost)")
    axes[0].set_yscale("symlog", linthresh=10.0)
    for name in EVAL_SCENARIOS:
        axes[1].plot(ts, col(f"{name}_latP95"), label=name)
        axes[2].plot(ts, col(f"{name}_viol_pct"), label=name)
    axes[1].axhline(0.05, color="k", ls="--", lw=0.8, label="d_safe")
    axes[1].set_ylabel("latP95 [m]")
    axes[1].set_yscale("log")
    axes[2].set_ylabel("viol %")
    for ax in axes:
        ax.set_xlabel("timesteps")
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algo", choices=("ppo", "sac"), required=True)
    ap.add_argument("--timesteps", type=int, required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--n-envs", type=int, default=2)
    ap.add_argument("--vec-env", choices=("subproc", "dummy"), default="subproc")
    ap.add_argument("--horizon", type=int, default=10)
    ap.add_argument("--n-samples", type=int, default=201, help="training episode length in samples")
    ap.add_argument("--eval-freq", type=int, default=20_000, help="timesteps between evaluations")
    ap.add_argument("--max-minutes", type=float, default=None, help="wall-clock stop (shared machine)")
    ap.add_argument("--torch-threads", type=int, default=1)
    ap.add_argument("--hp", action="append", default=[], metavar="KEY=JSON",
                    help="override a model hyperparameter, e.g. --hp learning_starts=100 (recorded)")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument("--replot", action="store_true", help="only redraw DIR/curve.png from DIR/curve.csv")
    args = ap.parse_args(argv)
    if args.replot:
        rec = json.loads((args.out / "hyperparams.json").read_text())
        plot_curve(args.out / "curve.csv", args.out / "curve.png",
                   f"{rec['algo'].upper()} on CorridorTracking-v0 (seed {rec['seed']}, "
                   f"{rec['timesteps_done']} steps, {rec['wall_s'] / 60:.1f} min)")
        return 0
    if args.timesteps < 1 or args.n_envs < 1 or args.horizon < 1 or args.n_samples < 2:
        ap.error("timesteps, n-envs, horizon must be positive and n-samples >= 2")

    import stable_baselines3 as sb3
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(args.torch_threads)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    hp = json.loads(json.dumps(HYPERPARAMS[args.algo]))
    for item in args.hp:
        key, sep, value = item.partition("=")
        if not sep or key not in hp["model"]:
            ap.error(f"--hp must be KEY=JSON with KEY one of {sorted(hp['model'])}, got {item!r}")
        try:
            hp["model"][key] = json.loads(value)
        except json.JSONDecodeError:
            hp["model"][key] = value
    env_kwargs, train_kwargs = env_kwargs_for(args.horizon, args.n_samples)
    venv = build_vec_env(env_kwargs, train_kwargs, args.n_envs, args.seed, args.vec_env)
    venv = VecNormalize(venv, gamma=hp["model"]["gamma"], **hp["normalize"])
    model_kw = dict(hp["model"])
    policy = model_kw.pop("policy")
    cls = PPO if args.algo == "ppo" else SAC
    if args.algo == "ppo" and model_kw["n_steps"] * args.n_envs < model_kw["batch_size"]:
        model_kw["batch_size"] = model_kw["n_steps"] * args.n_envs
    model = cls(policy, venv, seed=args.seed, verbose=0, device="cpu", **model_kw)

    rows: list[dict[str, Any]] = []
    t_start = time.time()
    callbacks = _make_callbacks(args, env_kwargs, out, t_start, rows)
    model.learn(total_timesteps=args.timesteps, callback=callbacks, progress_bar=not args.no_progress)
    wall = time.time() - t_start

    policy_obj = RLPolicy(model, env_kwargs, args.algo, venv)
    policy_obj.save(out)
    for name in (VECNORM_FILE, ENV_KWARGS_FILE, ALGO_FILE):
        assert (out / name).is_file(), name
    final = {}
    for name in EVAL_SCENARIOS:
        final[name] = run_episode(policy_obj.make_env(name), policy_obj, seed=0).metrics
    record = {
        "command": "python " + " ".join(shlex.quote(a) for a in [sys.argv[0], *(argv or sys.argv[1:])]),
        "algo": args.algo, "seed": args.seed, "n_envs": args.n_envs, "vec_env": args.vec_env,
        "timesteps_requested": args.timesteps, "timesteps_done": int(model.num_timesteps),
        "max_minutes": args.max_minutes, "wall_s": round(wall, 1),
        "steps_per_s": round(model.num_timesteps / wall, 1), "torch_threads": args.torch_threads,
        "hyperparams": hp, "env_kwargs": env_kwargs, "train_env": {
            "wrapper": "corridor_env.wrappers.RandomTrackingEnv + LogCostReward", **train_kwargs,
            **{k: getattr(RandomTrackingEnv(**env_kwargs, **train_kwargs), k)
               for k in ("p_circle", "line_angle", "line_speed", "circle_radius", "circle_speed",
                         "initial_error_range")}},
        "eval_scenarios": list(EVAL_SCENARIOS), "final_eval": final,
        "versions": {"python": platform.python_version(), "stable_baselines3": sb3.__version__,
                     "torch": torch.__version__, "numpy": np.__version__},
    }
    (out / "hyperparams.json").write_text(json.dumps(record, indent=2) + "\n")
    if rows:
        plot_curve(out / "curve.csv", out / "curve.png",
                   f"{args.algo.upper()} on CorridorTracking-v0 (seed {args.seed}, "
                   f"{model.num_timesteps} steps, {wall / 60:.1f} min)")
    summary = {"timesteps": model.num_timesteps, "wall_s": round(wall, 1), "final_eval": final}
    print(json.dumps(summary, indent=2))
    venv.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
