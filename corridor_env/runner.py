"""Run one episode of any policy with an SB3-style ``predict`` and collect its log and metrics."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from corridor_env.metrics import compute_metrics


class Policy(Protocol):
    """Anything with stable-baselines3's ``predict`` signature."""

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]: ...


@dataclass
class EpisodeLog:
    """Per-sample series of one episode (N_s samples, N_s - 1 actions)."""

    t: np.ndarray
    state: np.ndarray
    reference: np.ndarray
    e_lat: np.ndarray
    e_lon: np.ndarray
    e_psi: np.ndarray
    action: np.ndarray
    torque: np.ndarray
    reward: np.ndarray
    predict_time_s: np.ndarray
    policy_info: list[dict[str, Any]] = field(default_factory=list)
    terminated: bool = False
    wall_clearance: np.ndarray | None = None

    def solve_times_s(self) -> np.ndarray:
        """Per-step solve times: the policy's ``solve_time_s`` where it reports one, else the
        wall time of ``predict``."""
        if self.policy_info and all("solve_time_s" in i for i in self.policy_info):
            return np.array([i["solve_time_s"] for i in self.policy_info], dtype=np.float64)
        return self.predict_time_s


@dataclass
class EpisodeResult:
    """Log and metrics of one episode."""

    log: EpisodeLog
    metrics: dict[str, float | None]


def run_episode(
    env: gym.Env,
    policy: Policy,
    *,
    seed: int | None = None,
    options: dict[str, Any] | None = None,
    deterministic: bool = True,
) -> EpisodeResult:
    """Run ``policy`` on ``env`` until the episode ends; returns the log and the metrics
    (docs/formulation.md §6).

    ``policy.predict`` is called with ``episode_start=[True]`` on the first step; if the policy has
    a ``last_info`` attribute (a dict, or a one-element list for batch policies) it is logged.
    """
    obs, info = env.reset(seed=seed, options=options)
    infos = [info]
    actions, rewards, times, pinfo = [], [], [], []
    state = None
    start = True
    terminated = truncated = False
    while not (terminated or truncated):
        t0 = time.perf_counter()
        action, state = policy.predict(obs, state=state, episode_start=np.array([start]),
                                       deterministic=deterministic)
        times.append(time.perf_counter() - t0)
        start = False
        last = getattr(policy, "last_info", None)
        if isinstance(last, list):
            last = last[0] if last else None
        if isinstance(last, dict):
            pinfo.append(dict(last))
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        actions.append(action)
        obs, reward, terminated, truncated, info = env.step(action)
        rewards.append(float(reward))
        infos.append(info)
    base = env.unwrapped
    params = base.params  # type: ignore[attr-defined]
    log = EpisodeLog(
        t=np.array([i["t"] for i in infos]),
        state=np.array([i["state"] for i in infos]),
        reference=np.array([i["reference"] for i in infos]),
        e_lat=np.array([i["e_lat"] for i in infos]),
        e_lon=np.array([i["e_lon"] for i in infos]),
        e_psi=np.array([i["e_psi"] for i in infos]),
        action=np.array(actions).reshape(-1, 2),
        torque=np.array([i["torque"] for i in infos[1:]]).reshape(-1, 2),
        reward=np.array(rewards),
        predict_time_s=np.array(times),
        policy_info=pinfo if len(pinfo) == len(actions) else [],
        terminated=bool(terminated),
        wall_clearance=(np.array([i["wall_clearance"] for i in infos])
                        if all("wall_clearance" in i for i in infos) else None),
    )
    metrics = compute_metrics(log.e_lat, log.e_lon, log.e_psi, params.d_safe, params.dt,
                              log.solve_times_s(), wall_clearance=log.wall_clearance,
                              centre_clearance=params.wall_clearance)
    return EpisodeResult(log=log, metrics=metrics)
