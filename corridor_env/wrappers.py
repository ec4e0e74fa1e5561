"""Training-distribution wrappers for RL on ``CorridorTracking-v0``.

:class:`RandomTrackingEnv` draws a new reference path and new initial errors every episode (seeded by
the env's ``np_random``), so a policy is not fitted to one scenario:

* lines (probability ``1 - p_circle``): angle uniform in ``line_angle``, speed uniform in ``line_speed``;
* circles: radius uniform in ``circle_radius``, speed ``R |omega|`` uniform in ``circle_speed``,
  direction (sign of ``angular_rate``) drawn with probability 1/2 each, start phase uniform in
  ``[-pi, pi)``;
* initial errors uniform in ``±initial_error_range = (m, rad)``.

The paper's simulation parameter set (weights, ±50 N·m) is used throughout; the hardware
scenarios (±5 N·m) are outside this distribution.

:class:`LogCostReward` replaces the reward by ``-log(1 + stage_cost)``, a monotone compression of
the env's stage cost (the same cost, so the same ordering of outcomes). The raw stage cost spans
about ten decades (≈0.1 on the path, ≈3·10³ at the wall, >10⁸ metres away, because of the cubic
slack term), which wrecks reward normalisation and critic targets; its logarithm stays within
about 0-20 per step. Training only: evaluation uses the env's own reward and the metrics of
docs/formulation.md §6.
"""

from __future__ import annotations

import math
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from corridor_env.env import CorridorTrackingEnv


def _interval(name: str, value: tuple[float, float], positive: bool = False) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (low, high) pair, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi or (positive and lo <= 0.0):
        raise ValueError(f"{name} must be a finite (low, high) pair with low <= high"
                         f"{' and low > 0' if positive else ''}, got {value!r}")
    return lo, hi


class RandomTrackingEnv(gym.Env):
    """``CorridorTracking-v0`` on a path and initial errors drawn anew every episode.

    ``env_kwargs`` go to every inner :class:`CorridorTrackingEnv` (``horizon``, ``obs_frame``,
    ``n_samples``, ...); path parameters and ``scenario`` are set by the draw.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        *,
        p_circle: float = 0.5,
        line_angle: tuple[float, float] = (-math.pi, math.pi),
        line_speed: tuple[float, float] = (0.2, 1.5),
        circle_radius: tuple[float, float] = (1.0, 5.0),
        circle_speed: tuple[float, float] = (0.2, 1.0),
        initial_error_range: tuple[float, float] = (0.10, 0.10),
        **env_kwargs: Any,
    ) -> None:
        if not 0.0 <= float(p_circle) <= 1.0:
            raise ValueError(f"p_circle must be in [0, 1], got {p_circle!r}")
        for key in ("scenario", "path", "initial_error_range"):
            if key in env_kwargs:
                raise ValueError(f"{key} is drawn by RandomTrackingEnv and must not be in env_kwargs")
        self.p_circle = float(p_circle)
        self.line_angle = _interval("line_angle", line_angle)
        self.line_speed = _interval("line_speed", line_speed, positive=True)
        self.circle_radius = _interval("circle_radius", circle_radius, positive=True)
        self.circle_speed = _interval("circle_speed", circle_speed, positive=True)
        lat, psi = _interval("initial_error_range", initial_error_range)
        if lat < 0.0:
            raise ValueError(f"initial_error_range must be non-negative, got {initial_error_range!r}")
        self.initial_error_range = (lat, psi)
        self.env_kwargs = dict(env_kwargs)
        self.inner: CorridorTrackingEnv = self._build(self._draw_config(np.random.default_rng(0)))
        self.observation_space = self.inner.observation_space
        self.action_space = self.inner.action_space
        self.last_config: dict[str, Any] = {}

    def _draw_config(self, rng: np.random.Generator) -> dict[str, Any]:
        if rng.uniform() < self.p_circle:
            radius = float(rng.uniform(*self.circle_radius))
            speed = float(rng.uniform(*self.circle_speed))
            sign = 1.0 if rng.uniform() < 0.5 else -1.0
            return {"scenario": "recovery_circle", "radius": radius, "angular_rate": sign * speed / radius,
                    "phase": float(rng.uniform(-math.pi, math.pi))}
        return {"scenario": "recovery_line", "angle": float(rng.uniform(*self.line_angle)),
                "speed": float(rng.uniform(*self.line_speed))}

    def _build(self, config: dict[str, Any]) -> CorridorTrackingEnv:
        return CorridorTrackingEnv(**config, initial_error_range=self.initial_error_range, **self.env_kwargs)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        self.last_config = self._draw_config(self.np_random)
        self.inner = self._build(self.last_config)
        obs, info = self.inner.reset(seed=int(self.np_random.integers(2**31 - 1)), options=options)
        info["path_config"] = dict(self.last_config)
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        return self.inner.step(action)

    @property
    def params(self) -> Any:
        """Robot parameters of the current inner env (for the runner)."""
        return self.inner.params


class LogCostReward(gym.Wrapper):
    """Reward ``-log(1 + stage_cost)`` from ``info["stage_cost"]`` (see the module docstring)."""

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, _, terminated, truncated, info = self.env.step(action)
        return obs, -math.log1p(max(float(info["stage_cost"]), 0.0)), terminated, truncated, info
