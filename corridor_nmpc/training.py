"""RL training through rl-zoo3: the project's algorithm registration, callbacks and curves.

rl-zoo3 is the training path (hyperparameter files ``models/hyperparams/{ppo,sac,ppo_lagrangian}.yml``
keyed by ``CorridorTrackingRandom-v0``). This module adds only what the zoo lacks:

* :func:`register_algos`: ``ppo_lagrangian`` (:class:`corridor_nmpc.ppo_lagrangian.PPOLagrangian`)
  in the zoo's ``ALGOS``; :func:`main` (``python -m corridor_nmpc.training ...``, the arguments of
  ``python -m rl_zoo3.train``) registers it, then runs the zoo's ``train``;
* ``--vec-env batched`` (:data:`BATCHED_VEC_ENV`): the zoo's training env becomes the batched env
  (:mod:`corridor_env.vector_env`, through :mod:`corridor_env.sb3_vec_env`), ``n_envs`` robots
  stepped at once; the hyperparameter files' ``ContactCost`` wrapper becomes its ``contact_cost``
  keyword for the algorithms that read it (:func:`batched_wrapper_keywords`);
* :class:`ValidationCallback` (named in the hyperparameter files' ``callback:``): every
  ``eval_freq`` steps the deterministic policy runs the fixed validation draws of the training
  distribution (``validation_episodes`` random paths from a separate seed, never a test scenario)
  and the project's metrics are computed; it writes ``curve.csv``, ``evaluations.npz`` (SB3's
  format) and, on a new best mean validation return (:func:`validation_score`), ``best_model.zip``
  and ``ENV_ID/best_vecnormalize.pkl``
  into the zoo's run directory; it also logs the training episodes' return and cost;
* :class:`WallClockLimit`: stops training after ``max_minutes`` of wall time (shared machine);
* :func:`plot_curves`: one figure per run (return, cost, validation latP95 against steps and
  wall time), ``python -m corridor_nmpc.training plot RUN_DIR``;
* :func:`export_run`: a run's best or final model into a shipped-model directory,
  ``python -m corridor_nmpc.training export RUN_DIR models/ppo``.
"""

from __future__ import annotations

import csv
import logging
import math
import sys
import time
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback

from corridor_env.env_ids import RANDOM_ENV_ID
from corridor_env.metrics import METRICS
from corridor_env.params import check_real

logger = logging.getLogger(__name__)

#: Algorithms this module adds to rl-zoo3's ``ALGOS``.
EXTRA_ALGOS = ("ppo_lagrangian",)
CURVE_FILE = "curve.csv"
CURVE_FIGURE = "curve.png"
BEST_VECNORM_FILE = "best_vecnormalize.pkl"


def register_algos() -> None:
    """Add ``ppo_lagrangian`` to rl-zoo3's algorithm table (idempotent)."""
    from rl_zoo3.utils import ALGOS

    from controllers.ppo_lagrangian import PPOLagrangian

    ALGOS.setdefault("ppo_lagrangian", PPOLagrangian)


def hyperparams_dir() -> Path:
    """Directory of the shipped rl-zoo3 hyperparameter files."""
    from controllers.rl import models_dir

    return models_dir() / "hyperparams"


def zoo_hyperparams(algo: str, conf_file: str | Path | None = None, env_id: str = RANDOM_ENV_ID
                    ) -> tuple[dict[str, Any], dict[str, Any], int]:
    """``(model kwargs, VecNormalize kwargs, n_envs)`` of a zoo hyperparameter entry, for using the
    shipped hyperparameters outside the zoo (benchmarks). Callbacks and ``n_timesteps`` are dropped;
    ``lin_X`` learning rates become the zoo's linear schedule, string ``policy_kwargs`` and
    ``normalize`` are evaluated as the zoo does."""
    import ast

    import yaml
    from rl_zoo3.utils import linear_schedule
    from torch import nn  # noqa: F401  (names policy_kwargs strings may use)

    path = Path(conf_file) if conf_file is not None else hyperparams_dir() / f"{algo}.yml"
    try:
        entry = dict(yaml.safe_load(path.read_text())[env_id])
    except (OSError, yaml.YAMLError, KeyError, TypeError) as exc:
        raise ValueError(f"no {env_id} entry readable in {str(path)!r}: {exc}") from None
    n_envs = int(entry.pop("n_envs", 1))
    for key in ("n_timesteps", "callback", "env_wrapper"):
        entry.pop(key, None)
    normalize = entry.pop("normalize", False)
    norm_kwargs = ast.literal_eval(normalize) if isinstance(normalize, str) else ({} if normalize else None)
    if isinstance(entry.get("policy_kwargs"), str):
        entry["policy_kwargs"] = eval(entry["policy_kwargs"], {"dict": dict, "nn": nn})  # noqa: S307 (zoo syntax)
    for key in ("learning_rate", "clip_range"):
        if isinstance(entry.get(key), str) and entry[key].startswith("lin_"):
            entry[key] = linear_schedule(float(entry[key][4:]))
    return entry, norm_kwargs or {}, n_envs


# ---------------------------------------------------------------------------------------- callbacks
class WallClockLimit(BaseCallback):
    """Stop training after ``max_minutes`` of wall time, counted from the start of ``learn``."""

    def __init__(self, max_minutes: float, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.max_minutes = check_real("max_minutes", max_minutes, 0.0, low_open=True, unit="min")
        self._t0 = 0.0

    def _on_training_start(self) -> None:
        self._t0 = time.time()

    def _on_step(self) -> bool:
        if time.time() - self._t0 < 60.0 * self.max_minutes:
            return True
        logger.info("wall-clock limit of %.1f min reached at %d steps", self.max_minutes,
                    self.num_timesteps)
        return False


class ComputeBudget(BaseCallback):
    """Stop training after ``cpu_minutes`` of the process's CPU time spent on training.

    CPU time (``time.process_time``, all threads of the process; the zoo's ``--num-threads 1``
    keeps torch on one) instead of wall time, so that runs started beside other jobs on a shared
    machine get the same compute; the time :class:`ValidationCallback` spends validating is not
    counted. The samples reached are logged as ``budget/timesteps``."""

    def __init__(self, cpu_minutes: float, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.cpu_minutes = check_real("cpu_minutes", cpu_minutes, 0.0, low_open=True, unit="min")
        self._t0 = 0.0

    def _on_training_start(self) -> None:
        self._t0 = time.process_time()

    def used_minutes(self) -> float:
        """Training CPU minutes so far (validation excluded)."""
        spent = time.process_time() - self._t0 - float(getattr(self.model, "validation_cpu_s", 0.0))
        return spent / 60.0

    def _on_step(self) -> bool:
        if self.used_minutes() < self.cpu_minutes:
            return True
        logger.info("CPU budget of %.1f min reached at %d steps", self.cpu_minutes, self.num_timesteps)
        self.logger.record("budget/timesteps", self.num_timesteps)
        return False


def episode_contact_cost(log: Any, params: Any) -> float:
    """Samples after the start with wall or body contact (the training cost of
    :class:`corridor_env.wrappers.ContactCost`, for an episode that was not ended early)."""
    from corridor_env.params import LENGTH_TOL

    centre = np.abs(log.e_lat[1:]) > params.wall_clearance + LENGTH_TOL
    body = (log.wall_clearance[1:] < -LENGTH_TOL) if log.wall_clearance is not None else False
    return float(np.count_nonzero(centre | body))


def _run_dir(venv: Any) -> Path | None:
    """The zoo's run directory: where the training env's ``Monitor`` (DummyVecEnv) or
    ``VecMonitor`` (the batched env) writes."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecEnvWrapper, VecMonitor

    node = venv
    while isinstance(node, VecEnvWrapper):
        if isinstance(node, VecMonitor) and getattr(node, "results_writer", None) is not None:
            return Path(node.results_writer.file_handler.name).parent
        node = node.venv
    if not isinstance(node, DummyVecEnv):
        return None
    env = node.envs[0]
    while env is not None:
        if isinstance(env, Monitor) and getattr(env, "results_writer", None) is not None:
            return Path(env.results_writer.file_handler.name).parent
        env = getattr(env, "env", None)
    return None


def validation_score(returns: list[float], costs: list[float] | None = None,
                     cost_limit: float | None = None) -> tuple[float, float]:
    """Score of one validation run, lower is better, compared as a tuple.

    Without a ``cost_limit`` (PPO, SAC): ``(0, -mean return)``, SB3's EvalCallback criterion.
    With one (PPO-Lagrangian), feasibility first: a run whose mean validation episode cost is
    within the budget scores ``(0, -mean return)``, one above it ``(1, mean cost)``; so a feasible
    checkpoint always beats an infeasible one, feasible ones are ranked by return and infeasible
    ones by cost."""
    ret = -float(np.mean(returns))
    if cost_limit is None:
        return (0.0, ret)
    mean_cost = float(np.mean(costs if costs is not None else [0.0]))
    return (0.0, ret) if mean_cost <= cost_limit else (1.0, mean_cost)


#: Metrics of the validation rows (``curve.csv``), names from ``corridor_env.metrics.METRICS``: the
#: tracking metric's mean and max, then the mean of each of the others.
TRACKING_METRIC = METRICS["latP95"].name
VALIDATION_MEANS: tuple[str, ...] = tuple(METRICS[k].name for k in ("viol_pct", "collision_pct",
                                                                   "body_collision_pct"))


class ValidationCallback(BaseCallback):
    """Validation on fixed draws of the training distribution, curves and best-model saving.

    :param eval_freq: timesteps between validations (total over all training envs).
    :param n_episodes: number of validation draws (``validation_episodes`` of the validation env).
    Checkpoints are ranked by :func:`validation_score`: feasibility first (mean validation contact
    cost within the model's ``cost_limit``) for a model that has one, return otherwise.
    :param validation_seed: seed of the validation draws (default: the env's ``VALIDATION_SEED``).
    :param log_dir: output directory; default the zoo's run directory (found from the ``Monitor``).
    """

    def __init__(self, eval_freq: int = 100_000, n_episodes: int = 50, validation_seed: int | None = None,
                 log_dir: str | None = None, verbose: int = 0) -> None:
        super().__init__(verbose)
        for name, value in (("eval_freq", eval_freq), ("n_episodes", n_episodes)):
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be a positive integer, got {value!r}")
        self.eval_freq = eval_freq
        self.n_episodes = n_episodes
        self.validation_seed = validation_seed
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.rows: list[dict[str, Any]] = []
        self.best: tuple[float, float] | None = None
        self._env_contact: Any = None
        self._next = eval_freq
        self._t0 = 0.0
        self._ep_cost: np.ndarray = np.zeros(1)
        self._train_returns: deque[float] = deque(maxlen=50)
        self._train_costs: deque[float] = deque(maxlen=50)
        self._evals: dict[str, list[Any]] = {"timesteps": [], "results": [], "ep_lengths": []}
        self._env: Any = None
        self._env_kwargs: dict[str, Any] = {}
        self._env_id = RANDOM_ENV_ID

    def _on_training_start(self) -> None:
        from corridor_env.training_distribution import RandomTrackingEnv

        self._t0 = time.time()
        self._ep_cost = np.zeros(self.training_env.num_envs)
        config = self.training_env.env_method("config", indices=[0])[0]
        config["validation_episodes"] = self.n_episodes
        config["terminate_lateral"] = None  # validation episodes run to the end, as the evaluation
        if self.validation_seed is not None:
            config["validation_seed"] = self.validation_seed
        self._env = RandomTrackingEnv(**config)
        self._env_kwargs = self._env.eval_env_kwargs()
        spec = self.training_env.get_attr("spec", indices=[0])[0]
        if spec is not None:
            self._env_id = spec.id
        if self.log_dir is None:
            self.log_dir = _run_dir(self.training_env) or Path(self.logger.get_dir() or ".")
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._next = self.eval_freq

    def _on_step(self) -> bool:
        infos = self.locals.get("infos", [])
        dones = self.locals.get("dones", np.zeros(len(infos), dtype=bool))
        for j, info in enumerate(infos):
            self._ep_cost[j] += float(info.get("cost", 0.0))
            if dones[j]:
                if "episode" in info:
                    self._train_returns.append(float(info["episode"]["r"]))
                self._train_costs.append(float(self._ep_cost[j]))
                self._ep_cost[j] = 0.0
        if self.num_timesteps >= self._next:
            self._next += self.eval_freq
            self.validate()
        return True

    def _on_training_end(self) -> None:
        if not self.rows or self.rows[-1]["timesteps"] != self.num_timesteps:
            self.validate()

    def validate(self) -> dict[str, Any]:
        """Run the validation episodes now; append one row to ``curve.csv``."""
        from controllers.rl import RLPolicy
        from corridor_env.runner import run_episode
        cpu0 = time.process_time()
        vecnorm = self.model.get_vec_normalize_env()
        algo = _algo_name(self.model)
        policy = RLPolicy(self.model, self._env_kwargs, algo, vecnorm)
        episodes, returns, lengths, costs, contacts = [], [], [], [], []
        for i in range(self.n_episodes):
            result = run_episode(self._env, policy, options={"validation_index": i})
            episodes.append(result.metrics)
            returns.append(float(result.log.reward.sum()))
            lengths.append(len(result.log.reward))
            costs.append(float(np.count_nonzero(np.abs(result.log.e_lat[1:]) > self._env.params.d_safe)))
            contacts.append(episode_contact_cost(result.log, self._env.params))
        cost_limit = getattr(self.model, "cost_limit", None)
        score = validation_score(returns, contacts, cost_limit)
        row = {
            "timesteps": int(self.num_timesteps), "wall_s": round(time.time() - self._t0, 1),
            "train_return": float(np.mean(self._train_returns)) if self._train_returns else math.nan,
            "train_cost": float(np.mean(self._train_costs)) if self._train_costs else math.nan,
            "val_return": float(np.mean(returns)), "val_cost": float(np.mean(costs)),
            "val_contact_cost": float(np.mean(contacts)),
            f"val_{TRACKING_METRIC}_mean": float(np.mean([m[TRACKING_METRIC] for m in episodes])),
            f"val_{TRACKING_METRIC}_max": float(np.max([m[TRACKING_METRIC] for m in episodes])),
            **{f"val_{k}": float(np.mean([m[k] for m in episodes])) for k in VALIDATION_MEANS},
            "lagrange": float(getattr(self.model, "lagrange", math.nan)),
            "best": int(self.best is None or score < self.best),
        }
        self.rows.append(row)
        for key, value in row.items():
            if key.startswith(("val_", "train_")):
                self.logger.record(f"validation/{key}" if key.startswith("val_") else f"rollout/{key}",
                                   value)
        assert self.log_dir is not None
        write_csv(self.log_dir / CURVE_FILE, self.rows)
        self._evals["timesteps"].append(row["timesteps"])
        self._evals["results"].append(returns)
        self._evals["ep_lengths"].append(lengths)
        np.savez(self.log_dir / "evaluations.npz", **{k: np.array(v) for k, v in self._evals.items()})
        if row["best"]:
            self.best = score
            self.model.save(self.log_dir / "best_model.zip")
            if vecnorm is not None:
                params_dir = self.log_dir / self._env_id
                params_dir.mkdir(exist_ok=True)
                vecnorm.save(str(params_dir / BEST_VECNORM_FILE))
        if self.verbose:
            logger.info("validation at %d steps: %s", self.num_timesteps, row)
        self.model.validation_cpu_s = float(getattr(self.model, "validation_cpu_s", 0.0)) \
            + time.process_time() - cpu0
        return row


def _algo_name(model: Any) -> str:
    from controllers.ppo_lagrangian import PPOLagrangian

    if isinstance(model, PPOLagrangian):
        return "ppo_lagrangian"
    return type(model).__name__.lower()


# ---------------------------------------------------------------------------------------- curves
def write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    """Write ``rows`` (dicts with the keys of the first row) to ``path``."""
    keys = list(rows[0])
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def read_curve(path: str | Path) -> dict[str, np.ndarray]:
    """Columns of a ``curve.csv`` as float arrays (ValueError naming the file if unreadable)."""
    p = Path(path)
    try:
        with open(p) as f:
            rows = list(csv.DictReader(f))
    except OSError as exc:
        raise ValueError(f"cannot read curve file {str(p)!r}: {exc}") from None
    if not rows:
        raise ValueError(f"curve file {str(p)!r} has no rows")
    try:
        return {k: np.array([float(r[k]) if r[k] not in ("", "None") else math.nan for r in rows])
                for k in rows[0]}
    except (TypeError, ValueError) as exc:
        raise ValueError(f"curve file {str(p)!r} has a non-numeric entry: {exc}") from None


def plot_curves(run_dir: str | Path, title: str | None = None, out: str | Path | None = None) -> Path:
    """Figure of one run's ``curve.csv``: training return, episode cost (and the multiplier, if any)
    and validation latP95, against timesteps (top) and wall time (bottom). Returns the PNG path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    d = Path(run_dir)
    c = read_curve(d / CURVE_FILE)
    out_path = Path(out) if out is not None else d / CURVE_FIGURE
    fig, axes = plt.subplots(2, 3, figsize=(14, 7))
    for row, (xkey, xlabel) in enumerate((("timesteps", "timesteps"), ("wall_s", "wall time [min]"))):
        x = c[xkey] / (60.0 if xkey == "wall_s" else 1.0)
        ax = axes[row, 0]
        ax.plot(x, c["train_return"], label="training episodes (mean of last 50)")
        ax.plot(x, c["val_return"], label="validation draws")
        ax.set_ylabel("episode return  -Σ log(1+cost)")
        ax.set_yscale("symlog", linthresh=100.0)
        ax = axes[row, 1]
        ax.plot(x, c["train_cost"], label="training episodes")
        ax.plot(x, c["val_cost"], label="validation draws")
        ax.set_ylabel("episode cost (samples outside ±d_safe)")
        ax.set_yscale("symlog", linthresh=10.0)
        if np.isfinite(c["lagrange"]).any():
            twin = ax.twinx()
            twin.plot(x, c["lagrange"], color="k", ls=":", label="λ")
            twin.set_ylabel("Lagrange multiplier λ")
            twin.legend(loc="upper center", fontsize=7)
        ax = axes[row, 2]
        ax.plot(x, c["val_latP95_mean"], label="validation mean")
        ax.plot(x, c["val_latP95_max"], label="validation max", alpha=0.6)
        ax.axhline(0.05, color="k", ls="--", lw=0.8, label="d_safe")
        ax.set_ylabel(f"{TRACKING_METRIC} [{METRICS[TRACKING_METRIC].unit}]")
        ax.set_yscale("log")
        for ax in axes[row]:
            ax.set_xlabel(xlabel)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.suptitle(title or f"{d.parent.name} on {d.name}")
    fig.tight_layout()
    fig.savefig(out_path, dpi=100)
    plt.close(fig)
    return out_path


# ---------------------------------------------------------------------------------------- export
#: Files of a zoo run copied beside an exported model (provenance and curves).
EXPORT_FILES = (CURVE_FILE, CURVE_FIGURE, "evaluations.npz")
EXPORT_PARAMS_FILES = ("config.yml", "args.yml", "command.txt")


def export_run(run_dir: str | Path, out_dir: str | Path, which: str = "best") -> Path:
    """Copy a zoo run's ``which`` model (``"best"`` by validation or ``"final"``) into ``out_dir`` in
    the project layout (:meth:`controllers.RLPolicy.save`: model, statistics, ``algo.json``,
    ``env_kwargs.json``; no replay buffer), with the run's curves, ``config.yml``, ``args.yml``,
    ``command.txt`` and a ``training.json`` summary (steps, wall time, which model)."""
    import json
    import shutil

    from controllers.rl import RLPolicy

    run = Path(run_dir)
    policy = RLPolicy.load(run, which=which)
    out = policy.save(out_dir)
    for name in EXPORT_FILES:
        if (run / name).is_file():
            shutil.copy2(run / name, out / name)
    params = next(p.parent for p in run.glob("*/args.yml"))
    for name in EXPORT_PARAMS_FILES:
        if (params / name).is_file():
            shutil.copy2(params / name, out / name)
    curve = read_curve(run / CURVE_FILE)
    summary: dict[str, Any] = {
        "algo": policy.algo, "env_id": params.name, "model": which, "run_dir": str(run),
        "timesteps": int(curve["timesteps"][-1]), "wall_min": round(float(curve["wall_s"][-1]) / 60.0, 1),
        "env_kwargs": policy.env_kwargs,
    }
    if which == "best":
        if "best" in curve:
            i = int(np.flatnonzero(curve["best"] == 1)[-1])
        else:  # runs before the "best" column: the first smallest (collision %, mean latP95)
            score = list(zip(curve["val_collision_pct"], curve["val_latP95_mean"], strict=True))
            i = min(range(len(score)), key=score.__getitem__)
        summary["best_at_timesteps"] = int(curve["timesteps"][i])
    if np.isfinite(curve["lagrange"]).any():
        summary["final_lagrange"] = float(curve["lagrange"][-1])
    (out / "training.json").write_text(json.dumps(summary, indent=2) + "\n")
    return out


# ---------------------------------------------------------------------------------------- campaign
#: The declared campaign (docs/rl.md): seeds per algorithm, run in this interleaved order so that a
#: partial campaign still covers every algorithm.
CAMPAIGN_SEEDS = {"ppo": (0, 1, 2, 3, 4), "ppo_lagrangian": (0, 1, 2, 3, 4), "sac": (0, 1, 2)}


def campaign_order(seeds: dict[str, tuple[int, ...]] | None = None) -> list[tuple[str, int]]:
    """(algo, seed) pairs of the campaign, seed-major (every algorithm's seed 0 first)."""
    seeds = CAMPAIGN_SEEDS if seeds is None else seeds
    top = max((max(v) for v in seeds.values() if v), default=-1)
    return [(a, k) for k in range(top + 1) for a in seeds if k in seeds[a]]


def campaign(out: str | Path, jobs: int = 2, seeds: dict[str, tuple[int, ...]] | None = None,
             conf_dir: str | Path | None = None) -> list[Path]:
    """Run the training campaign: one zoo run per (algo, seed) in ``out/ALGO_sK``, ``jobs`` at a time.

    Resumable: a run with ``done.json`` is skipped; an unfinished one is started again from scratch.
    ``done.json`` names the zoo run directory relative to the run's own, so a campaign directory
    can be moved or copied.
    Each run's command and output go to ``out/ALGO_sK/command.txt`` and ``train.log``."""
    import json
    import os
    import shutil
    import subprocess
    from concurrent.futures import ThreadPoolExecutor

    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    conf = Path(conf_dir) if conf_dir is not None else hyperparams_dir()

    def run(algo: str, seed: int) -> Path:
        d = root / f"{algo}_s{seed}"
        if (d / "done.json").is_file():
            return d
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
        cmd = [sys.executable, "-m", "corridor_nmpc.training", "--algo", algo, "--env",
               RANDOM_ENV_ID, "--gym-packages", "corridor_env", "--conf-file",
               str(conf / f"{algo}.yml"), "--seed", str(seed), "--eval-freq", "-1", "--num-threads", "1",
               "--device", "cpu", "-f", str(d / "logs")]
        (d / "command.txt").write_text(" ".join(cmd) + "\n")
        t0 = time.time()
        with open(d / "train.log", "w") as log:
            rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT,
                                env={**os.environ, "OMP_NUM_THREADS": "1"}).returncode
        if rc == 0:
            run_dir = next((d / "logs" / algo).glob("CorridorTrackingRandom-v0_*"))
            (d / "done.json").write_text(json.dumps({"algo": algo, "seed": seed,
                                                     "run_dir": str(run_dir.relative_to(d)),
                                                     "wall_min": round((time.time() - t0) / 60, 2)}) + "\n")
        logger.info("%s seed %d finished with exit code %d", algo, seed, rc)
        return d

    with ThreadPoolExecutor(max_workers=jobs) as pool:
        return list(pool.map(lambda p: run(*p), campaign_order(seeds)))


# ---------------------------------------------------------------------------------------- batched env
#: ``--vec-env`` value of the project's entry point that trains on the batched env
#: (:mod:`corridor_env.vector_env` through :class:`corridor_env.sb3_vec_env.BatchedVecEnv`).
BATCHED_VEC_ENV = "batched"
#: Training wrappers of the hyperparameter files and the batched env's keyword that replaces each.
BATCHED_WRAPPERS = {"corridor_env.wrappers.ContactCost": "contact_cost"}
#: Algorithms that read ``info["contact_cost"]`` (the others train without computing it).
CONTACT_COST_ALGOS = ("ppo_lagrangian",)


def batched_wrapper_keywords(env_wrapper: Any, algo: str) -> dict[str, Any]:
    """The batched env's keywords for a zoo ``env_wrapper`` entry (a name, a list of names or
    one-key dicts of names and arguments): ``ContactCost`` becomes ``contact_cost=True`` for an
    algorithm that reads it (:data:`CONTACT_COST_ALGOS`); any other wrapper is a ValueError naming
    ``env_wrapper`` (the batched env takes no wrappers)."""
    names = env_wrapper if isinstance(env_wrapper, list) else ([] if env_wrapper is None else [env_wrapper])
    keywords: dict[str, Any] = {}
    for entry in names:
        name = next(iter(entry)) if isinstance(entry, dict) else entry
        if name not in BATCHED_WRAPPERS:
            raise ValueError(f"env_wrapper: {name!r} has no batched equivalent (--vec-env {BATCHED_VEC_ENV} "
                             f"takes {sorted(BATCHED_WRAPPERS)})")
        if BATCHED_WRAPPERS[name] == "contact_cost" and algo in CONTACT_COST_ALGOS:
            keywords["contact_cost"] = True
    return keywords


def batched_experiment_manager() -> type:
    """rl-zoo3's ``ExperimentManager`` whose training env is the batched env (the evaluation env
    of ``--eval-freq`` stays the zoo's)."""
    from rl_zoo3.exp_manager import ExperimentManager

    from corridor_env.sb3_vec_env import make_batched_vec_env

    class BatchedExperimentManager(ExperimentManager):
        def _preprocess_hyperparams(self, hyperparams: dict[str, Any]) -> Any:
            self._batched_keywords = batched_wrapper_keywords(hyperparams.get("env_wrapper"), self.algo)
            return super()._preprocess_hyperparams(hyperparams)

        def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> Any:
            if eval_env:
                return super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
            env = make_batched_vec_env(self.env_name.gym_id, n_envs, seed=self.seed,
                                       env_kwargs=self.env_kwargs,
                                       monitor_dir=None if no_log else self.save_path,
                                       **getattr(self, "_batched_keywords", {}))
            if self.vec_env_wrapper is not None:
                env = self.vec_env_wrapper(env)
            return self._maybe_normalize(env, eval_env)

    return BatchedExperimentManager


# ---------------------------------------------------------------------------------------- entry point
def main(argv: list[str] | None = None) -> int:
    """``python -m rl_zoo3.train`` with ``ppo_lagrangian`` registered; ``plot RUN_DIR [TITLE]``
    redraws a run's curve figure; ``export RUN_DIR OUT_DIR [best|final]`` is :func:`export_run`.
    ``--gym-packages corridor_env`` is added when missing, and ``--conf-file`` defaults
    to the shipped ``hyperparams/ALGO.yml``."""
    args = list(sys.argv[1:] if argv is None else argv)
    if args and args[0] == "campaign":
        if len(args) not in (2, 3):
            raise ValueError("usage: campaign OUT_DIR [JOBS]")
        logging.basicConfig(level=logging.INFO)
        campaign(args[1], int(args[2]) if len(args) == 3 else 2)
        return 0
    if args and args[0] == "plot":
        if len(args) not in (2, 3):
            raise ValueError("usage: plot RUN_DIR [TITLE]")
        logger.info("wrote %s", plot_curves(args[1], *args[2:]))
        return 0
    if args and args[0] == "export":
        if len(args) not in (3, 4):
            raise ValueError("usage: export RUN_DIR OUT_DIR [best|final]")
        logger.info("wrote %s", export_run(args[1], args[2], *args[3:]))
        return 0
    register_algos()
    if "--gym-packages" not in args:
        args += ["--gym-packages", "corridor_env"]
    if not {"--conf-file", "-conf", "--conf"} & set(args):
        algo = args[args.index("--algo") + 1] if "--algo" in args[:-1] else "ppo"
        args += ["--conf-file", str(hyperparams_dir() / f"{algo}.yml")]
    batched = "--vec-env" in args[:-1] and args[args.index("--vec-env") + 1] == BATCHED_VEC_ENV
    if batched:
        args[args.index("--vec-env") + 1] = "dummy"      # what the zoo's parser knows; replaced below
    import rl_zoo3.train as zoo_train

    old, manager = sys.argv, zoo_train.ExperimentManager
    sys.argv = ["rl_zoo3.train", *args]
    if batched:
        zoo_train.ExperimentManager = batched_experiment_manager()
    try:
        zoo_train.train()
    finally:
        sys.argv = old
        zoo_train.ExperimentManager = manager
    return 0


if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO)
    raise SystemExit(main())
