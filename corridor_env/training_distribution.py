"""The RL training distribution ``CorridorTrackingRandom-v0`` and the training reward.

:class:`RandomTrackingEnv` (registered as ``CorridorTrackingRandom-v0``) draws a new reference
path, new initial errors and (with ``p_plant > 0``) a new plant every episode from the env's seeded
``np_random``, so a policy is not fitted to one scenario. The distribution (defaults, declared in
docs/rl.md with the validation draws and the frozen test family):

* lines (probability ``1 - p_circle`` = 0.5): heading angle uniform in ``line_angle`` = [-pi, pi),
  speed uniform in ``line_speed`` = 0.1-2.0 m/s (the test speeds 0.5 and 1.5 m/s are inside, not
  at an edge);
* circles: radius uniform in ``circle_radius`` = 1-5 m, speed ``R |omega|`` uniform in
  ``circle_speed`` = 0.1-1.0 m/s, direction (sign of ``angular_rate``) with probability 1/2 each,
  start phase uniform in [-pi, pi);
* curving aisles (probability ``p_curve``, default 1/3): a straight of 0.5-3 m, then turns
  (a clothoid of 0.5-2 m to a curvature uniform in ``±curve_kappa`` = ±0.5 1/m, an arc of 0-3 m,
  a clothoid of 0.5-2 m back to straight, a straight of 0-3 m) until the path covers the episode,
  at a speed uniform in ``curve_speed`` = 0.2-1.2 m/s, start heading uniform in [-pi, pi); the
  lines and circles share the rest with the proportions above. These are random curves, not the
  ``s_curve``, ``aisle_turn`` and ``lane_change`` test aisles;
* initial errors uniform in ``±initial_error_range`` = ±0.10 m, ±0.10 rad;
* plant randomisation (probability ``p_plant``, default 1/2; otherwise the nominal plant): every
  effect of :data:`TRAINING_PLANT_RANGES` drawn uniformly in its range (payload, rolling
  resistance, viscous friction, torque bias per wheel, torque noise, actuator lag, input delay,
  measurement noise), ``plant_ranges=`` replaces the table;
* episodes of ``n_samples`` = 631 samples (31.5 s, as the paper's simulation scenarios), ended
  early only when the robot's centre is more than ``terminate_lateral`` = 0.25 m off the path
  (2.5 times the 0.10 m wall clearance: the robot has crashed into the aisle wall; see "Early
  termination").

The paper's simulation parameter set (weights, ±50 N·m) is used throughout; the hardware
scenarios (±5 N·m) and the curving aisles are outside this distribution.

Rewards (``reward=``):

* ``"log_cost"`` (default, for training): ``-log(1 + stage_cost)``, a monotone compression of the
  env's stage cost (the same cost, so the same ordering of outcomes). The raw stage cost spans about
  ten decades (≈0.1 on the path, ≈3·10³ at the wall, >10⁸ metres away, because of the cubic slack
  term), which wrecks reward normalisation and critic targets; its logarithm stays within about
  0-20 per step.
* ``"env"``: the env's own reward ``-reward_scale * stage_cost``.

Early termination (training only, ``terminate_lateral=None`` switches it off): a robot 0.25 m off
the path has crashed into the wall, and the rest of such an episode teaches nothing (a random
policy spends most of a 631-sample episode metres away, which also stretches the observation
normalisation over metres and hides centimetre errors). The episode then ends with
``terminated=True`` and, so that ending is never better than staying: the reward of that step plus
its discounted tail ``r (gamma + ... + gamma^m) `` for the ``m`` remaining steps (the return of staying at
that cost until the end, ``gamma`` = 0.99 as the agents'), and ``info["cost"]`` = 1 + ``m`` (every
remaining sample counted as outside the corridor, so the episode cost of a safe-RL agent cannot be
lowered by leaving). Validation and evaluation episodes never end early.

Observation defaults for RL: ``obs_frame="robot"`` (heading as cos/sin, preview rotated into the
body frame, torques divided by the limit: no angle wrap and no dependence on the global pose) and
``horizon=20`` (1 s of preview, the NMPC's N_p); any :class:`~corridor_env.env.CorridorTrackingEnv` keyword
(except the drawn ones) goes through ``**env_kwargs``.

Validation (``validation_episodes=N > 0``): instead of fresh draws, episode ``i`` replays draw
``i mod N`` of a separate generator seeded with ``(validation_seed, i mod N)``; ``reset(options=
{"validation_index": i})`` picks one directly. These are random paths of the same distribution,
not the test scenarios (``nominal_*``, ``recovery_*``, the multi-IC studies and the curving aisles),
so model selection during training never sees a test scenario.

Evaluation uses ``CorridorTracking-v0`` with the env's own reward and the metrics of
``corridor_env.metrics`` (see :meth:`RandomTrackingEnv.eval_env_kwargs`).

Batched: ``gym.make_vec("CorridorTrackingRandom-v0", num_envs=N, vectorization_mode=
"vector_entry_point")`` (:class:`corridor_env.vector_env.RandomTrackingVectorEnv`) draws every
robot's episodes from its own generators as this env does (:meth:`RandomTrackingEnv.draw_config`),
with the reward, the early termination and, with ``contact_cost=True``, the training cost built in.
"""

from __future__ import annotations

import math
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np

from corridor_env.env import CorridorTrackingEnv
from corridor_env.env_ids import RANDOM_ENV_ID  # noqa: F401  (re-exported: the registered id)
from corridor_env.params import check_real, is_integer
from corridor_env.plant import PlantEffects

REWARDS = ("log_cost", "env")
#: Default seed of the validation draws (a generator separate from the training stream).
VALIDATION_SEED = 20_260_000
#: Plant effects drawn per episode when the plant is randomised (``p_plant``): each uniform in
#: ``(low, high)``, integers for ``input_delay``. Inside the env's accepted ranges
#: (:data:`corridor_env.plant.EFFECT_RANGES`); the values are those of a loaded, worn robot of the
#: paper's kind (a 100 kg payload is half the robot's mass, 3 N·m is 6 % of the torque limit).
TRAINING_PLANT_RANGES: dict[str, tuple[float, float]] = {
    "payload_mass": (0.0, 100.0),
    "rolling_resistance": (0.0, 0.02),
    "viscous_friction": (0.0, 20.0),
    "torque_bias_r": (-3.0, 3.0),
    "torque_bias_l": (-3.0, 3.0),
    "torque_noise_std": (0.0, 1.0),
    "actuator_lag": (0.0, 0.05),
    "input_delay": (0, 2),
    "noise_position": (0.0, 0.005),
    "noise_heading": (0.0, 0.005),
    "noise_velocity": (0.0, 0.01),
    "noise_yaw_rate": (0.0, 0.01),
}
#: Keywords of the inner env that are training-only (not part of the evaluation env).
_TRAINING_ONLY = ("n_samples",)
_DRAWN = ("scenario", "path", "initial_error_range", "speed", "angle", "radius", "angular_rate",
          "segments", "heading0", "phase", "initial_lateral_error", "initial_heading_error",
          "plant_effects")


def _check_not_drawn(kwargs: dict[str, Any]) -> None:
    """ValueError naming the first keyword of ``kwargs`` that the training distribution draws."""
    for key in _DRAWN:
        if key in kwargs:
            raise ValueError(f"{key} is drawn by RandomTrackingEnv and must not be given")


def _interval(name: str, value: tuple[float, float], positive: bool = False) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (low, high) pair, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi or (positive and lo <= 0.0):
        raise ValueError(f"{name} must be a finite (low, high) pair with low <= high"
                         f"{' and low > 0' if positive else ''}, got {value!r}")
    return lo, hi


def log_cost_reward(stage_cost: float) -> float:
    """The training reward ``-log(1 + stage_cost)`` (see the module docstring)."""
    return -math.log1p(max(float(stage_cost), 0.0))


class RandomTrackingEnv(gym.Env):
    """``CorridorTracking-v0`` on a path and initial errors drawn anew every episode.

    See the module docstring for the distribution, the rewards and the validation mode.
    ``env_kwargs`` go to every inner :class:`CorridorTrackingEnv` (``n_samples``,
    ``heading_reference``, robot parameters, ...); path parameters and the scenario are drawn.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        *,
        p_circle: float = 0.5,
        line_angle: tuple[float, float] = (-math.pi, math.pi),
        line_speed: tuple[float, float] = (0.1, 2.0),
        circle_radius: tuple[float, float] = (1.0, 5.0),
        circle_speed: tuple[float, float] = (0.1, 1.0),
        initial_error_range: tuple[float, float] = (0.10, 0.10),
        reward: str = "log_cost",
        horizon: int = 20,
        obs_frame: str = "robot",
        n_samples: int = 631,
        validation_episodes: int = 0,
        validation_seed: int = VALIDATION_SEED,
        terminate_lateral: float | None = 0.25,
        p_curve: float = 1.0 / 3.0,
        curve_speed: tuple[float, float] = (0.2, 1.2),
        curve_kappa: float = 0.5,
        gamma: float = 0.99,
        p_plant: float = 0.5,
        plant_ranges: dict[str, Any] | None = None,
        **env_kwargs: Any,
    ) -> None:
        try:
            p = float(p_circle)
        except (TypeError, ValueError):
            raise ValueError(f"p_circle must be a number in [0, 1], got {p_circle!r}") from None
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"p_circle must be in [0, 1], got {p_circle!r}")
        _check_not_drawn(env_kwargs)
        if reward not in REWARDS:
            raise ValueError(f"reward must be one of {REWARDS}, got {reward!r}")
        if not is_integer(validation_episodes) or validation_episodes < 0:
            raise ValueError("validation_episodes must be a non-negative integer, "
                             f"got {validation_episodes!r}")
        if not is_integer(validation_seed) or validation_seed < 0:
            raise ValueError(f"validation_seed must be a non-negative integer, got {validation_seed!r}")
        if terminate_lateral is not None and (
                isinstance(terminate_lateral, bool) or not isinstance(terminate_lateral, (int, float))
                or not math.isfinite(terminate_lateral) or terminate_lateral <= 0):
            raise ValueError(f"terminate_lateral must be a positive number or None, "
                             f"got {terminate_lateral!r}")
        if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must be a number in [0, 1), got {gamma!r}")
        self.terminate_lateral = None if terminate_lateral is None else float(terminate_lateral)
        self.gamma = float(gamma)
        self.p_circle = p
        try:
            self.p_curve = float(p_curve)
            self.curve_kappa = float(curve_kappa)
        except (TypeError, ValueError):
            raise ValueError(f"p_curve and curve_kappa must be numbers, got {p_curve!r}, "
                             f"{curve_kappa!r}") from None
        if not 0.0 <= self.p_curve <= 1.0:
            raise ValueError(f"p_curve must be in [0, 1], got {p_curve!r}")
        if not (math.isfinite(self.curve_kappa) and self.curve_kappa > 0.0):
            raise ValueError(f"curve_kappa must be positive and finite, got {curve_kappa!r}")
        self.p_plant = check_real("p_plant", p_plant, 0.0, 1.0)
        ranges = dict(TRAINING_PLANT_RANGES if plant_ranges is None else plant_ranges)
        for key in ranges:
            if key in env_kwargs:
                raise ValueError(f"{key} is drawn by RandomTrackingEnv (plant_ranges) and must not be given")
        # validated once here: the env rejects an unknown effect or a range outside its own
        PlantEffects.from_any({k: tuple(v) if isinstance(v, (list, tuple)) else v for k, v in ranges.items()})
        self.plant_ranges = {k: (list(v) if isinstance(v, (list, tuple)) else v) for k, v in ranges.items()}
        self.curve_speed = _interval("curve_speed", curve_speed, positive=True)
        self.line_angle = _interval("line_angle", line_angle)
        self.line_speed = _interval("line_speed", line_speed, positive=True)
        self.circle_radius = _interval("circle_radius", circle_radius, positive=True)
        self.circle_speed = _interval("circle_speed", circle_speed, positive=True)
        lat, psi = _interval("initial_error_range", initial_error_range)
        if lat < 0.0 or psi < 0.0:
            raise ValueError(f"initial_error_range must be non-negative, got {initial_error_range!r}")
        self.initial_error_range = (lat, psi)
        self.reward = reward
        self.validation_episodes = int(validation_episodes)
        self.validation_seed = int(validation_seed)
        self.env_kwargs: dict[str, Any] = {"horizon": horizon, "obs_frame": obs_frame,
                                           "n_samples": n_samples, **env_kwargs}
        self._log_cost = reward == "log_cost"
        self._episode = 0
        # builds (and so validates) one inner env with the given keywords
        self.inner: CorridorTrackingEnv = self._build(self.draw_config(np.random.default_rng(0)))
        self.observation_space = self.inner.observation_space
        self.action_space = self.inner.action_space
        self.last_config: dict[str, Any] = {}

    # ------------------------------------------------------------------ configuration
    def config(self) -> dict[str, Any]:
        """The constructor keywords of this env (JSON-friendly), e.g. to build a validation copy."""
        return {"p_circle": self.p_circle, "line_angle": list(self.line_angle),
                "line_speed": list(self.line_speed), "circle_radius": list(self.circle_radius),
                "circle_speed": list(self.circle_speed),
                "initial_error_range": list(self.initial_error_range), "reward": self.reward,
                "validation_episodes": self.validation_episodes,
                "validation_seed": self.validation_seed, "terminate_lateral": self.terminate_lateral,
                "gamma": self.gamma, "p_curve": self.p_curve,
                "curve_speed": list(self.curve_speed), "curve_kappa": self.curve_kappa,
                "p_plant": self.p_plant, "plant_ranges": dict(self.plant_ranges), **self.env_kwargs}

    def validation_case(self, index: int, **env_overrides: Any) -> tuple[CorridorTrackingEnv, int]:
        """The ``index``-th validation draw as a standalone env and its reset seed: the path, plant
        and start of ``reset(options={"validation_index": index})``, with ``env_overrides`` (for
        example ``obs_frame="global"`` for the model-based controllers) replacing this env's keywords."""
        if not is_integer(index) or index < 0 or self.validation_episodes == 0:
            raise ValueError("index must be a non-negative integer and needs validation_episodes > 0, "
                             f"got {index!r}")
        _check_not_drawn(env_overrides)
        rng = self.validation_rng(int(index))
        env = self._build(self.draw_config(rng), **env_overrides)
        return env, int(rng.integers(2**31 - 1))

    def eval_env_kwargs(self) -> dict[str, Any]:
        """Keywords for ``CorridorTracking-v0`` with this env's observation layout and robot
        (the training-only ``n_samples`` left out: evaluation uses the scenario's length)."""
        return {k: v for k, v in self.env_kwargs.items() if k not in _TRAINING_ONLY}

    def _draw_curve(self, rng: np.random.Generator) -> dict[str, Any]:
        speed = float(rng.uniform(*self.curve_speed))
        needed = speed * 0.05 * (int(self.env_kwargs["n_samples"]) + int(self.env_kwargs["horizon"]) + 2)
        segments = [(float(rng.uniform(0.5, 3.0)), 0.0, 0.0)]
        total = segments[0][0]
        while total < needed:
            kappa = float(rng.uniform(-self.curve_kappa, self.curve_kappa))
            turn = [(float(rng.uniform(0.5, 2.0)), 0.0, kappa),
                    (float(rng.uniform(0.0, 3.0)) + 1e-3, kappa, kappa),
                    (float(rng.uniform(0.5, 2.0)), kappa, 0.0),
                    (float(rng.uniform(0.0, 3.0)) + 1e-3, 0.0, 0.0)]
            segments += turn
            total += sum(t[0] for t in turn)
        return {"scenario": "s_curve", "segments": tuple(segments), "speed": speed,
                "heading0": float(rng.uniform(-math.pi, math.pi))}

    def draw_config(self, rng: np.random.Generator) -> dict[str, Any]:
        """One episode's draw from ``rng``: the scenario and path keywords, and ``plant_effects``
        (the ranges) when the plant is randomised; always in the same order of draws."""
        config = self._draw_path(rng)
        if self.p_plant > 0.0 and rng.uniform() < self.p_plant:
            # the draw itself happens in the inner env's reset (its seed comes from this rng)
            config["plant_effects"] = {k: tuple(v) if isinstance(v, list) else v
                                       for k, v in self.plant_ranges.items()}
        return config

    def _draw_path(self, rng: np.random.Generator) -> dict[str, Any]:
        if self.p_curve > 0.0 and rng.uniform() < self.p_curve:
            return self._draw_curve(rng)
        if rng.uniform() < self.p_circle:
            radius = float(rng.uniform(*self.circle_radius))
            speed = float(rng.uniform(*self.circle_speed))
            sign = 1.0 if rng.uniform() < 0.5 else -1.0
            return {"scenario": "recovery_circle", "radius": radius, "angular_rate": sign * speed / radius,
                    "phase": float(rng.uniform(-math.pi, math.pi))}
        return {"scenario": "recovery_line", "angle": float(rng.uniform(*self.line_angle)),
                "speed": float(rng.uniform(*self.line_speed))}

    def _build(self, config: dict[str, Any], **env_overrides: Any) -> CorridorTrackingEnv:
        return CorridorTrackingEnv(**config, initial_error_range=self.initial_error_range,
                                   **{**self.env_kwargs, **env_overrides})

    def validation_rng(self, index: int) -> np.random.Generator:
        """The generator of validation draw ``index`` (modulo ``validation_episodes``)."""
        return np.random.default_rng([self.validation_seed, index % self.validation_episodes])

    # ------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        """New draw (training) or the next / the ``options["validation_index"]``-th validation draw;
        other ``options`` go to the inner env."""
        super().reset(seed=seed)
        options = dict(options or {})
        index = options.pop("validation_index", None)
        if index is not None and (not is_integer(index) or index < 0 or self.validation_episodes == 0):
            raise ValueError("validation_index must be a non-negative integer and needs "
                             f"validation_episodes > 0, got {index!r}")
        if self.validation_episodes > 0:
            i = (self._episode if index is None else int(index)) % self.validation_episodes
            rng = self.validation_rng(i)
            info_extra = {"validation_index": i}
        else:
            rng = self.np_random
            info_extra = {}
        self._episode += 1
        self.last_config = self.draw_config(rng)
        self.inner = self._build(self.last_config)
        obs, info = self.inner.reset(seed=int(rng.integers(2**31 - 1)), options=options or None)
        info["path_config"] = {k: v for k, v in self.last_config.items() if k != "plant_effects"}
        info["plant"] = dict(self.inner.plant_values)
        info.update(info_extra)
        return obs, info

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.inner.step(action)
        if self._log_cost:
            reward = log_cost_reward(info["stage_cost"])
        if self.terminate_lateral is not None and not (terminated or truncated) \
                and abs(info["e_lat"]) > self.terminate_lateral:
            remaining = self.inner.n_samples - 1 - self.inner.k
            g = self.gamma
            reward = float(reward) * (1.0 + (g * (1.0 - g**remaining) / (1.0 - g) if g > 0 else 0.0))
            info["cost"] = float(info["cost"]) + remaining
            info["terminated_off_path"] = True
            info["remaining_samples"] = int(remaining)
            terminated = True
        return obs, reward, terminated, truncated, info

    @property
    def params(self) -> Any:
        """Robot parameters of the current inner env (for the runner)."""
        return self.inner.params
