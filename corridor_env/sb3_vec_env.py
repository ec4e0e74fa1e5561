"""stable-baselines3's ``VecEnv`` interface over the batched env (:mod:`corridor_env.vector_env`).

SB3 does not take a gymnasium ``VectorEnv``; :class:`BatchedVecEnv` gives it one: ``reset`` returns
the observations only, ``dones = terminated | truncated``, one info dict per robot with
``terminal_observation`` and ``TimeLimit.truncated`` on an episode's end, the robot reset in the
same step (the batched env's ``autoreset_mode="same_step"``). :func:`make_batched_vec_env` builds
it as ``stable_baselines3.common.env_util.make_vec_env`` builds a ``DummyVecEnv`` (seeds
``seed + i``; a ``monitor_dir`` adds SB3's ``VecMonitor`` for the episode statistics). Importing
this module imports stable-baselines3 (and torch); ``corridor_env`` itself does not.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env import VecEnv, VecMonitor
from stable_baselines3.common.vec_env.base_vec_env import VecEnvIndices, VecEnvObs, VecEnvStepReturn

from corridor_env.vector_env import TrackingVectorEnv


class BatchedVecEnv(VecEnv):
    """SB3 ``VecEnv`` of a batched env with ``autoreset_mode="same_step"`` (module docstring).

    ``get_attr``, ``env_method`` and ``set_attr`` reach the batched env itself (one object for every
    index): ``env_method("config")`` is the training distribution's keywords, ``get_attr("spec")``
    its spec. Per robot, ``infos[i]`` holds the batched env's info keys (``info_keys``) as floats,
    bools or arrays."""

    def __init__(self, env: TrackingVectorEnv) -> None:
        if not isinstance(env, TrackingVectorEnv):
            raise ValueError(f"env must be a batched corridor env (corridor_env.vector_env), got "
                             f"{type(env).__name__}")
        if env.autoreset_mode != AutoresetMode.SAME_STEP:
            raise ValueError("env: stable-baselines3 needs autoreset_mode='same_step', got "
                             f"{env.autoreset_mode}")
        self.env = env
        self.spec = env.spec          # SB3's VecMonitor names the env by it
        super().__init__(env.num_envs, env.single_observation_space, env.single_action_space)
        self._actions: np.ndarray | None = None

    def reset(self) -> VecEnvObs:
        seeds = None if all(s is None for s in self._seeds) else list(self._seeds)
        options = self._options[0] if self._options and self._options[0] else None
        obs, info = self.env.reset(seed=seeds, options=options)
        self.reset_infos = _per_robot(info, self.num_envs)
        self._reset_seeds()
        self._reset_options()
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = actions

    def step_wait(self) -> VecEnvStepReturn:
        if self._actions is None:
            raise ValueError("step_async must come before step_wait")
        arrays = self.env.step_arrays(np.asarray(self._actions).reshape(self.num_envs, -1))
        self._actions = None
        dones = arrays.terminated | arrays.truncated
        infos = _per_robot(arrays.step_info or arrays.info, self.num_envs)
        for info, timeout in zip(infos, (arrays.truncated & ~arrays.terminated).tolist(), strict=True):
            info["TimeLimit.truncated"] = timeout
        for i in np.flatnonzero(dones).tolist():
            assert arrays.final_obs is not None
            infos[i]["terminal_observation"] = arrays.final_obs[i]
        if arrays.reset_info is not None:
            for i, reset in zip(np.flatnonzero(dones).tolist(), _per_robot(arrays.reset_info, self.num_envs,
                                                                         np.flatnonzero(dones)), strict=True):
                self.reset_infos[i] = reset
        return arrays.obs, arrays.reward.astype(np.float32), dones, infos

    def close(self) -> None:
        self.env.close()

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return [getattr(self.env, attr_name) for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.env, attr_name, value)

    def env_method(self, method_name: str, *method_args: Any, indices: VecEnvIndices = None,
                   **method_kwargs: Any) -> list[Any]:
        method = getattr(self.env, method_name)
        return [method(*method_args, **method_kwargs) for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]

    def _indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices


def _per_robot(info: dict[str, Any], n: int, robots: Iterable[int] | None = None) -> list[dict[str, Any]]:
    """gymnasium's vector info (arrays and ``_key`` masks) as one dict per robot (of ``robots``)."""
    keys = [k for k in info if not k.startswith("_") and k not in ("final_obs", "final_info")]
    values = {k: info[k].tolist() if isinstance(info[k], np.ndarray) and info[k].ndim == 1
              and info[k].dtype != object else info[k] for k in keys}
    masks = {k: info.get(f"_{k}") for k in keys}
    out = []
    for i in (range(n) if robots is None else robots):
        out.append({k: values[k][i] for k in keys if masks[k] is None or masks[k][i]})
    return out


def make_batched_vec_env(env_id: str, n_envs: int = 1, seed: int | None = None,
                         env_kwargs: dict[str, Any] | None = None, monitor_dir: str | Path | None = None,
                         contact_cost: bool = False, info_keys: Sequence[str] | str | None = None
                         ) -> VecEnv:
    """The batched env of ``env_id`` (``CorridorTracking-v0`` or ``CorridorTrackingRandom-v0``) for
    ``n_envs`` robots as an SB3 ``VecEnv`` (robot ``i`` seeded ``seed + i`` at the first reset),
    inside a ``VecMonitor`` (writing ``monitor.csv`` to ``monitor_dir`` when given)."""
    import corridor_env  # noqa: F401  (registers the ids)

    env = gym.make_vec(env_id, num_envs=n_envs, vectorization_mode="vector_entry_point",
                       autoreset_mode="same_step", contact_cost=contact_cost, info_keys=info_keys,
                       **(env_kwargs or {}))
    venv: VecEnv = BatchedVecEnv(env)  # type: ignore[arg-type]
    if seed is not None:
        venv.seed(seed)
    filename = None
    if monitor_dir is not None:
        Path(monitor_dir).mkdir(parents=True, exist_ok=True)
        filename = str(monitor_dir)
    return VecMonitor(venv, filename=filename)
