"""DAgger's data: experts that label visited states, the β-mixture that acts, one round's samples.

A round runs episodes of the training distribution (``CorridorTrackingRandom-v0``'s draws, in
the global frame the NMPC needs) until it holds ``n_samples`` labelled samples. At every visited
state the expert labels the state with its whole planned input sequence; the action applied is
the expert's with probability β and the learner's otherwise (β = 1: behaviour cloning on expert
rollouts). A sample is the robot-frame observation the network (and the RL models) take,
converted from the global one, and the expert's plan divided by the torque limit.

The NMPC expert (:class:`NMPCExpert`) is called at every visited state in order, so it keeps its
warm start along the trajectory actually flown, the learner's included: the NMPC is an optimiser,
and its warm start (the previous step's solution, shifted) is only a first guess. A state the
expert does not solve (``last_info["success"]`` False, e.g. the shifted-plan fallback) is visited
but not labelled (``RoundData.unlabelled``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from corridor_env.observation import convert_observations, obs_size

logger = logging.getLogger(__name__)

__all__ = ["Expert", "Learner", "NMPCExpert", "RoundData", "collect_round", "episode_seed"]


class Expert(Protocol):
    """Labels states: ``plan_steps`` inputs per label, torques over ``torque_limit`` (N·m); both
    are known after the first :meth:`prepare`."""

    plan_steps: int
    torque_limit: float

    def prepare(self, env: Any) -> None:
        """Called once per episode with the episode's env, before ``reset``."""

    def reset(self) -> None:
        """Forget the warm start (a new episode)."""

    def label(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """``(action (2,), plan (plan_steps, 2) or None)`` of one global-frame observation, both
        normalised by the torque limit; None when the expert did not solve."""


#: A learner: robot-frame observations ``(n, dim)`` -> normalised actions ``(n, 2)``.
Learner = Callable[[np.ndarray], np.ndarray]


def _env_key(env: Any) -> tuple[str, ...]:
    base = env.unwrapped
    inner = getattr(base, "inner", base)
    return (repr(inner.params), inner.parameter_set.name, str(inner.horizon),
            str(getattr(inner, "heading_reference", "chord")))


class NMPCExpert:
    """A registered NMPC (``nmpc_improved`` by default) as a DAgger expert (module doc). It is
    built once and rebuilt only when an episode's env needs other settings (robot parameters,
    parameter set, horizon, heading reference). It labels every visited state in order, so its
    warm start follows the trajectory flown, the learner's included (it is an optimiser; the
    warm start is only its first guess), and is reset at the start of every episode."""

    def __init__(self, name: str = "nmpc_improved") -> None:
        self.name = name
        self.policy: Any = None
        self._key: tuple[str, ...] | None = None
        self.plan_steps = 0
        self.torque_limit = 0.0

    def prepare(self, env: Any) -> None:
        key = _env_key(env)
        if key != self._key:
            from controllers.registry import make_controller

            inner = getattr(env.unwrapped, "inner", env.unwrapped)
            self.policy = make_controller(self.name, inner)
            self._key = key
            self.plan_steps = int(self.policy.settings.prediction_horizon)
            self.torque_limit = float(self.policy.settings.params.torque_limit)

    def reset(self) -> None:
        if self.policy is not None:
            self.policy.reset()

    def label(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        action, _ = self.policy.predict(obs)
        info = self.policy.last_info
        plan = self.policy.predicted_inputs()
        if not info.get("success", False) or plan is None:
            return np.asarray(action, dtype=np.float64), None
        return np.asarray(action, dtype=np.float64), plan / self.torque_limit


@dataclass
class RoundData:
    """The labelled samples of one round: robot-frame observations ``obs`` (n, dim), labels
    ``labels`` (n, 2 plan_steps) (the expert's plan over the torque limit, time-major), whether the
    expert's action was applied at that state (``expert_acted``), the episode and step of each
    sample, and the visited states the expert did not label (``unlabelled``)."""

    obs: np.ndarray
    labels: np.ndarray
    expert_acted: np.ndarray
    episode: np.ndarray
    step: np.ndarray
    unlabelled: int = 0
    episodes: int = 0

    def arrays(self) -> dict[str, np.ndarray]:
        """The arrays to store (``np.savez``)."""
        return {"obs": self.obs, "labels": self.labels, "expert_acted": self.expert_acted,
                "episode": self.episode, "step": self.step,
                "counters": np.array([self.unlabelled, self.episodes], dtype=np.int64)}

    @classmethod
    def from_arrays(cls, z: dict[str, np.ndarray]) -> RoundData:
        """The inverse of :meth:`arrays`; ValueError on missing or inconsistent arrays."""
        try:
            obs, labels = np.asarray(z["obs"], np.float32), np.asarray(z["labels"], np.float32)
            acted, episode, step = (np.asarray(z[k]) for k in ("expert_acted", "episode", "step"))
            counters = np.asarray(z["counters"]).reshape(-1)
        except KeyError as exc:
            raise ValueError(f"round data lacks {exc}") from None
        n = len(obs)
        if obs.ndim != 2 or labels.ndim != 2 or any(len(a) != n for a in (labels, acted, episode, step)) \
                or counters.shape != (2,):
            raise ValueError("round data arrays are inconsistent")
        return cls(obs, labels, acted.astype(bool), episode.astype(np.int32), step.astype(np.int32),
                   int(counters[0]), int(counters[1]))

    def __len__(self) -> int:
        return len(self.obs)


def episode_seed(seed: int, round_index: int, episode: int) -> int:
    """The reset seed of episode ``episode`` of round ``round_index`` of a run seeded ``seed``."""
    return int(np.random.SeedSequence([seed, round_index, 0, episode]).generate_state(1)[0])


def collect_round(env: Any, expert: Expert, learner: Learner | None, beta: float, n_samples: int,
                  seed: int, round_index: int, progress: bool = False) -> RoundData:
    """``n_samples`` labelled samples of round ``round_index`` (module doc) on ``env`` (a
    :class:`corridor_env.training_distribution.RandomTrackingEnv` in the global frame): episode
    ``e`` is reset with :func:`episode_seed`, the β-mixture draws from its own generator seeded
    with ``(seed, round_index, 1)``; ``learner`` may be None only with ``beta`` = 1."""
    if learner is None and beta < 1.0:
        raise ValueError(f"beta must be 1 without a learner, got {beta!r}")
    base = env.unwrapped
    frame, horizon = base.env_kwargs["obs_frame"], int(base.env_kwargs["horizon"])
    if frame != "global":
        raise ValueError(f"env must use obs_frame='global' (the NMPC's), got {frame!r}")
    mix = np.random.default_rng([seed, round_index, 1])
    dim = obs_size("robot", horizon)
    obs_out = np.empty((n_samples, dim), np.float32)
    labels: np.ndarray | None = None
    acted = np.empty(n_samples, bool)
    episodes = np.empty(n_samples, np.int32)
    steps = np.empty(n_samples, np.int32)
    n = unlabelled = e = 0
    bar = _bar(n_samples, f"round {round_index} samples", progress)
    try:
        while n < n_samples:
            obs, _ = env.reset(seed=episode_seed(seed, round_index, e))
            expert.prepare(env)
            expert.reset()
            limit = float(base.params.torque_limit)
            k, done = 0, False
            while not done and n < n_samples:
                robot = convert_observations(obs[None], "global", horizon, "robot", horizon, limit)
                a_expert, plan = expert.label(obs)
                use_expert = bool(mix.uniform() < beta) if beta < 1.0 else True
                if use_expert:
                    action = a_expert
                else:
                    assert learner is not None
                    action = np.clip(np.asarray(learner(robot), dtype=np.float64).reshape(-1)[:2], -1.0, 1.0)
                if plan is None:
                    unlabelled += 1
                    if unlabelled > 10 * n_samples + 10_000:
                        raise RuntimeError(f"the expert left {unlabelled} visited states unlabelled "
                                           f"for {n} labelled ones")
                else:
                    if labels is None:
                        labels = np.empty((n_samples, plan.size), np.float32)
                    obs_out[n] = robot[0]
                    labels[n] = plan.reshape(-1)
                    acted[n], episodes[n], steps[n] = use_expert, e, k
                    n += 1
                    bar.update(1)
                obs, _, terminated, truncated, _ = env.step(np.asarray(action, dtype=np.float32))
                done = terminated or truncated
                k += 1
            e += 1
    finally:
        bar.close()
    assert labels is not None
    if unlabelled:
        logger.info("round %d: %d visited states not labelled (the expert did not solve)",
                    round_index, unlabelled)
    return RoundData(obs_out, labels, acted, episodes, steps, unlabelled, e)


def _bar(total: int, desc: str, enabled: bool) -> Any:
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=desc, disable=not enabled, leave=False, mininterval=1.0)
