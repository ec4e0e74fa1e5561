"""Trained stable-baselines3 policies (PPO, SAC) behind the controllers' ``predict()`` API.

A model directory holds ``model.zip``, ``env_kwargs.json`` (the ``CorridorTracking-v0`` keyword
arguments the policy was trained with: ``horizon``, ``obs_frame``, ...), ``algo.json`` and, when
VecNormalize was used, ``vecnormalize.pkl``. :meth:`RLPolicy.make_env` builds an evaluation env
with the matching observation layout; observation normalisation happens inside ``predict``.
"""

from __future__ import annotations

import json
import pickle
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from controllers._api import PolicyInfo, as_batch, finish, policy_info
from corridor_env.dynamics import ACTION_DIM

ALGOS = ("ppo", "sac")
MODEL_FILE = "model.zip"
VECNORM_FILE = "vecnormalize.pkl"
ENV_KWARGS_FILE = "env_kwargs.json"
ALGO_FILE = "algo.json"


def is_model_dir(path: str | Path) -> bool:
    """True for a directory holding a saved model (``model.zip``)."""
    return (Path(path) / MODEL_FILE).is_file()


def _algo_class(algo: str) -> type:
    from stable_baselines3 import PPO, SAC

    if algo not in ALGOS:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    return {"ppo": PPO, "sac": SAC}[algo]


class RLPolicy:
    """A trained SB3 policy with the NMPC policies' ``predict`` API and ``last_info`` timing.

    ``last_info["solve_time_s"]`` is the inference time (normalisation + network forward pass).
    Actions are deterministic by default and clipped to the action box ``[-1, 1]``; a non-finite
    observation gives zero torque with status ``invalid_observation`` (as NMPC and Kanayama).
    """

    def __init__(self, model: Any, env_kwargs: dict[str, Any], algo: str,
                 vecnormalize: Any | None = None) -> None:
        if algo not in ALGOS:
            raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
        self.model = model
        self.algo = algo
        self.env_kwargs = dict(env_kwargs)
        self.vecnormalize = vecnormalize
        self.obs_dim = int(np.prod(model.observation_space.shape))
        self.last_info: PolicyInfo | list[PolicyInfo] | dict[str, Any] = {}

    # ------------------------------------------------------------------ persistence
    @classmethod
    def load(cls, directory: str | Path, device: str = "cpu") -> RLPolicy:
        """Load a model directory written by :meth:`save` (``scripts/train_rl.py``)."""
        d = Path(directory)
        if not (d / MODEL_FILE).is_file():
            raise ValueError(f"directory must contain {MODEL_FILE}, got {str(d)!r}")
        algo = json.loads((d / ALGO_FILE).read_text())["algo"]
        env_kwargs = json.loads((d / ENV_KWARGS_FILE).read_text())
        model = _algo_class(algo).load(d / MODEL_FILE, device=device)
        vecnorm = None
        if (d / VECNORM_FILE).is_file():
            with open(d / VECNORM_FILE, "rb") as f:
                vecnorm = pickle.load(f)  # a VecNormalize without its venv: only its statistics
            vecnorm.training = False
            vecnorm.norm_reward = False
            # attributes VecNormalize.__getstate__ expects, so the statistics can be saved again
            vecnorm.venv, vecnorm.class_attributes, vecnorm.returns = None, {}, np.zeros(1)
        return cls(model, env_kwargs, algo, vecnorm)

    def save(self, directory: str | Path) -> Path:
        """Write ``model.zip``, ``env_kwargs.json``, ``algo.json`` and ``vecnormalize.pkl``."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        self.model.save(d / MODEL_FILE)
        (d / ENV_KWARGS_FILE).write_text(json.dumps(self.env_kwargs, indent=2) + "\n")
        (d / ALGO_FILE).write_text(json.dumps({"algo": self.algo}) + "\n")
        if self.vecnormalize is not None:
            self.vecnormalize.save(str(d / VECNORM_FILE))
        return d

    # ------------------------------------------------------------------ envs
    def make_env(self, scenario: str = "recovery_line", **overrides: Any) -> gym.Env:
        """``CorridorTracking-v0`` for ``scenario`` with the training observation layout."""
        import corridor_env  # noqa: F401  (registers the env id)

        return gym.make("CorridorTracking-v0", scenario=scenario, **{**self.env_kwargs, **overrides})

    # ------------------------------------------------------------------ control
    def reset(self, index: int | None = None) -> None:
        """Stateless policy: nothing to forget (the controllers' common ``reset``); clears
        ``last_info`` when ``index`` is None."""
        if index is None:
            self.last_info = {}

    def _normalize(self, obs: np.ndarray) -> np.ndarray:
        if self.vecnormalize is None:
            return obs
        return np.asarray(self.vecnormalize.normalize_obs(obs), dtype=np.float32)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Action(s) in the env's normalised units for one observation (dim,) or a batch (n, dim).

        Like the other controllers, a non-finite observation gives zero torque with status
        ``invalid_observation`` (``success`` False, ``fallback_source="zero"``) instead of an exception;
        the finite rows of a batch go through the network as usual. A wrong shape raises
        ValueError."""
        t0 = time.perf_counter()
        batch, single = as_batch(observation, self.obs_dim, np.float32,
                                 f" (env built with {self.env_kwargs})")
        n = len(batch)
        finite = np.isfinite(batch).all(axis=1)
        action = np.zeros((n, ACTION_DIM), dtype=np.float32)
        if finite.any():
            good = batch if finite.all() else batch[finite]
            out, _ = self.model.predict(self._normalize(good), deterministic=deterministic)
            action[finite] = np.clip(np.asarray(out, dtype=np.float32).reshape(len(good), -1),
                                     -1.0, 1.0)
        elapsed = time.perf_counter() - t0
        per = elapsed / n
        infos = [policy_info("ok", True, per) if ok else
                 policy_info("invalid_observation", False, per, 0, "zero") for ok in finite]
        action, self.last_info = finish(action, infos, single)
        return action, state
