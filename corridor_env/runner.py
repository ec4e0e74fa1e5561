"""Run one episode of any policy with an SB3-style ``predict`` and collect its log and metrics.

The policy's side of the contract (:data:`PREDICT_CONTRACT`) is checked as the episode runs: a
missing ``predict``, one that does not take stable-baselines3's arguments, or a return value that is
not ``(action, state)`` with an action of two numbers is a :class:`PolicyContractError` saying what
was expected and what the call returned.
"""

from __future__ import annotations

import inspect
import time
from dataclasses import dataclass, field
from typing import Any, Protocol

import gymnasium as gym
import numpy as np

from corridor_env.dynamics import ACTION_DIM
from corridor_env.metrics import compute_metrics

#: What ``run_episode`` (and so ``evaluate``) expects of a policy, as its errors quote it.
PREDICT_CONTRACT = ("predict(observation, state=None, episode_start=None, deterministic=True) -> "
                    f"(action, state), as stable-baselines3's, with action the normalised wheel torques "
                    f"[tau_r, tau_l] / torque_limit of shape ({ACTION_DIM},)")


class PolicyContractError(TypeError, ValueError):
    """A policy broke :data:`PREDICT_CONTRACT`: the message says what was expected and what it gave.
    A ``TypeError`` and a ``ValueError`` (bad input either way)."""


def describe(value: Any) -> str:
    """A short account of a value's type and shape, for the contract's errors."""
    if isinstance(value, np.ndarray):
        return f"ndarray of shape {value.shape} and dtype {value.dtype}"
    if isinstance(value, (tuple, list)):
        inner = ", ".join(describe(v) for v in value[:3]) + (", ..." if len(value) > 3 else "")
        return f"{type(value).__name__} of length {len(value)} ({inner})"
    if value is None or isinstance(value, (bool, int, float, complex, np.generic)):
        return f"{type(value).__name__} {value!r}"
    return type(value).__name__


def _name(policy: Any) -> str:
    """The policy's class name (a wrapper of ``evaluate`` gives its policy's, ``_contract_name``)."""
    return getattr(policy, "_contract_name", None) or type(policy).__name__


def check_policy(policy: Any) -> None:
    """:class:`PolicyContractError` unless ``policy.predict`` exists and takes the contract's
    arguments (:data:`PREDICT_CONTRACT`)."""
    name = _name(policy)
    predict = getattr(policy, "predict", None)
    if not callable(predict):
        raise PolicyContractError(f"a policy needs {PREDICT_CONTRACT}; got {describe(policy)}, which has no "
                                  "predict method")
    try:
        signature = inspect.signature(predict)
    except (TypeError, ValueError):  # no signature to read (a builtin): the call will tell
        return
    try:
        signature.bind(None, state=None, episode_start=None, deterministic=True)
    except TypeError as exc:
        raise PolicyContractError(f"{name}.predict{signature} does not take stable-baselines3's arguments "
                                  f"({exc}); a policy needs {PREDICT_CONTRACT}") from None


def action_of(out: Any, policy: Any, step: int) -> tuple[np.ndarray, Any]:
    """``(action (2,), state)`` of what ``policy.predict`` returned at ``step``, or a
    :class:`PolicyContractError` saying what it returned instead."""
    name = f"{_name(policy)}.predict"
    pair = isinstance(out, (tuple, list)) and len(out) == 2
    two_numbers = pair and all(isinstance(v, (int, float, np.number)) and not isinstance(v, bool)
                               for v in out)
    if not pair or two_numbers:
        alone = two_numbers or (isinstance(out, np.ndarray) and out.size == ACTION_DIM)
        hint = " (the action alone? return it with the state: `return action, state`)" if alone else ""
        raise PolicyContractError(f"{name} must return (action, state): {PREDICT_CONTRACT}; at step {step} "
                                  f"it returned {describe(out)}{hint}")
    action = out[0]
    try:
        arr = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.size != ACTION_DIM or (arr.ndim == 2 and arr.shape[0] != 1) or arr.ndim > 2:
        raise PolicyContractError(f"{name} returned (action, state) with an action of {describe(action)} at "
                                  f"step {step}; the action must be {ACTION_DIM} numbers, shape "
                                  f"({ACTION_DIM},) (or (1, {ACTION_DIM}) for a one-env batch): "
                                  f"{PREDICT_CONTRACT}")
    return arr.reshape(-1), out[1]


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
    a ``last_info`` attribute (a dict, or a one-element list for batch policies) it is logged. A
    policy that breaks :data:`PREDICT_CONTRACT` is a :class:`PolicyContractError`.
    """
    check_policy(policy)
    obs, info = env.reset(seed=seed, options=options)
    infos = [info]
    actions, rewards, times, pinfo = [], [], [], []
    state = None
    start = True
    terminated = truncated = False
    while not (terminated or truncated):
        t0 = time.perf_counter()
        out = policy.predict(obs, state=state, episode_start=np.array([start]), deterministic=deterministic)
        times.append(time.perf_counter() - t0)
        action, state = action_of(out, policy, len(actions))
        start = False
        last = getattr(policy, "last_info", None)
        if isinstance(last, list):
            last = last[0] if last else None
        if isinstance(last, dict):
            pinfo.append(dict(last))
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
