"""Plant mismatch for the env: the controllers keep the nominal model [1.19], the plant does not.

:class:`PlantEffects` is a frozen, validated settings object (every effect off by default); the env
takes it as ``plant_effects=`` or as the same-named convenience keywords. :class:`Plant` holds the
per-episode draws and the actuator state and advances the true state one sample.

Effects (each a scalar, or a ``(low, high)`` range drawn uniformly from the env's ``np_random`` at
every reset - domain randomisation; integer fields draw integers in ``[low, high]``):

* ``payload_mass`` (kg) and ``payload_inertia`` (kg·m²) added to m and I. ``payload_inertia=None``
  takes a payload spread uniformly over the body footprint: ``m_p (L_body² + W_robot²) / 12``.
* ``rolling_resistance`` c_rr (dimensionless) and ``viscous_friction`` b (N·s/m), acting at each
  wheel on its ground speed ``v_w = v ± L ω``: resisting wheel torque
  ``r (c_rr (m_tot g / 2) tanh(v_w / v_eps) + b v_w)``, with ``v_eps = 0.01 m/s`` (a smooth sign,
  so the model stays Lipschitz) and ``g = 9.81 m/s²``.
* ``torque_bias_r`` / ``torque_bias_l`` (N·m, constant additive wheel torques, e.g. a slope or a
  dragging load) and ``torque_noise_std`` (N·m, white Gaussian per wheel, held over one sample).
* ``actuator_lag`` T_a (s): first-order motor lag ``dτ_a/dt = (τ_c − τ_a) / T_a``, integrated exactly;
  within one (sub-)step the model sees the exact average of τ_a over it.
* ``input_delay`` (samples): the command acts ``d`` samples late; the buffer starts with zero torque.
* Measurement noise, white Gaussian on the observed state only (the info, reward and metrics use
  the true state): ``noise_position`` (m, on x and y), ``noise_heading`` (rad), ``noise_velocity``
  (m/s), ``noise_yaw_rate`` (rad/s).
* ``integrator``: ``"euler"`` (the paper's step [1.19]) or ``"rk4"`` (continuous time, classic RK4),
  with ``substeps`` sub-steps per sample (torque held over the sample, zero-order hold).

The continuous model is :func:`corridor_env.dynamics.derivatives` with the plant's mass and inertia;
the Euler branch is :func:`corridor_env.dynamics.euler_step`. With every effect off (or drawn as
zero) :meth:`Plant.step` is never used by the env and the rollout is bit-identical to the nominal one.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from corridor_env import dynamics
from corridor_env.params import RobotParams, is_integer, is_real

GRAVITY = 9.81
V_EPS = 0.01
INTEGRATORS = ("euler", "rk4")

Scalar = float | tuple[float, float]
_FLOAT_FIELDS = ("payload_mass", "payload_inertia", "rolling_resistance", "viscous_friction",
                 "torque_bias_r", "torque_bias_l", "torque_noise_std", "actuator_lag",
                 "noise_position", "noise_heading", "noise_velocity", "noise_yaw_rate")
_SIGNED = ("torque_bias_r", "torque_bias_l")
_INT_FIELDS = ("input_delay",)
_NOISE = ("noise_position", "noise_heading", "noise_velocity", "noise_yaw_rate")


@dataclass(frozen=True)
class PlantEffects:
    """Plant-effect settings (all off by default); see the module docstring for the models.

    Each numeric field is a value or a ``(low, high)`` range for a uniform per-episode draw.
    Invalid values raise ``ValueError`` naming the field.
    """

    payload_mass: Scalar = 0.0
    payload_inertia: Scalar | None = None
    rolling_resistance: Scalar = 0.0
    viscous_friction: Scalar = 0.0
    torque_bias_r: Scalar = 0.0
    torque_bias_l: Scalar = 0.0
    torque_noise_std: Scalar = 0.0
    actuator_lag: Scalar = 0.0
    input_delay: int | tuple[int, int] = 0
    noise_position: Scalar = 0.0
    noise_heading: Scalar = 0.0
    noise_velocity: Scalar = 0.0
    noise_yaw_rate: Scalar = 0.0
    integrator: str = "euler"
    substeps: int = 1

    def __post_init__(self) -> None:
        for name in _FLOAT_FIELDS + _INT_FIELDS:
            value = getattr(self, name)
            if value is None and name == "payload_inertia":
                continue
            object.__setattr__(self, name, _check(name, value, integer=name in _INT_FIELDS,
                                                  signed=name in _SIGNED))
        if self.integrator not in INTEGRATORS:
            raise ValueError(f"integrator must be one of {INTEGRATORS}, got {self.integrator!r}")
        if not is_integer(self.substeps) or self.substeps < 1:
            raise ValueError(f"substeps must be a positive integer, got {self.substeps!r}")
        object.__setattr__(self, "substeps", int(self.substeps))

    @classmethod
    def from_any(cls, value: PlantEffects | Mapping[str, Any] | None, **overrides: Any) -> PlantEffects:
        """Build from an instance, a mapping or None, with keyword overrides on top."""
        if value is None:
            base: dict[str, Any] = {}
        elif isinstance(value, PlantEffects):
            base = {f.name: getattr(value, f.name) for f in dataclasses.fields(value)}
        elif isinstance(value, Mapping):
            base = dict(value)
        else:
            raise ValueError(f"plant_effects must be a PlantEffects, a mapping or None, "
                             f"got {type(value).__name__}")
        unknown = set(base) - set(PLANT_EFFECT_NAMES)
        if unknown:
            raise ValueError(f"unknown plant effect(s) {sorted(unknown)}; valid: {list(PLANT_EFFECT_NAMES)}")
        return cls(**{**base, **overrides})

    def replace(self, **changes: Any) -> PlantEffects:
        """Copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)

    def sample(self, rng: np.random.Generator | None, params: RobotParams) -> dict[str, Any]:
        """Concrete values for one episode (ranges drawn from ``rng``; fixed values consume nothing)."""
        out: dict[str, Any] = {}
        for name in _FLOAT_FIELDS + _INT_FIELDS:
            value = getattr(self, name)
            if isinstance(value, tuple):
                if rng is None:
                    raise ValueError(f"{name} is a range: a random generator is needed to draw it")
                lo, hi = value
                value = int(rng.integers(lo, hi + 1)) if name in _INT_FIELDS else float(rng.uniform(lo, hi))
            out[name] = value
        if out["payload_inertia"] is None:
            spread = params.robot_length ** 2 + params.robot_width ** 2
            out["payload_inertia"] = out["payload_mass"] * spread / 12.0
        out["integrator"] = self.integrator
        out["substeps"] = self.substeps
        return out

    @property
    def is_nominal(self) -> bool:
        """True when no effect can be active (every value zero, Euler with one step, no noise)."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return nominal_dynamics(values) and not has_noise(values)


PLANT_EFFECT_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(PlantEffects))


_DYNAMICS = tuple(n for n in _FLOAT_FIELDS + _INT_FIELDS if n not in _NOISE)


def nominal_dynamics(values: Mapping[str, Any]) -> bool:
    """True when ``values`` (settings, ranges allowed, or one episode's draws) leave the dynamics
    nominal: every dynamics effect zero (measurement noise aside), Euler with one step."""
    return (all(_zero(values[n]) for n in _DYNAMICS)
            and values["integrator"] == "euler" and values["substeps"] == 1)


def has_noise(values: Mapping[str, Any]) -> bool:
    """True when ``values`` set some measurement noise."""
    return not all(_zero(values[n]) for n in _NOISE)


def _zero(value: Any) -> bool:
    if value is None:
        return True
    if isinstance(value, tuple):
        return value[0] == 0 and value[1] == 0
    return value == 0


def _check(name: str, value: Any, integer: bool, signed: bool) -> Any:
    def one(v: Any) -> float | int:
        if not is_real(v):
            raise ValueError(f"{name} must be a number or a (low, high) pair, got {value!r}")
        if integer:
            if float(v) != int(v):
                raise ValueError(f"{name} must be an integer, got {value!r}")
            v = int(v)
        elif not math.isfinite(float(v)):
            raise ValueError(f"{name} must be finite, got {value!r}")
        else:
            v = float(v)
        if not signed and v < 0:
            raise ValueError(f"{name} must be non-negative, got {value!r}")
        return v

    if isinstance(value, (tuple, list)):
        if len(value) != 2:
            raise ValueError(f"{name} range must be a (low, high) pair, got {value!r}")
        lo, hi = one(value[0]), one(value[1])
        if lo > hi:
            raise ValueError(f"{name} range must have low <= high, got {value!r}")
        return (lo, hi)
    return one(value)


class Plant:
    """The true plant of one env: per-episode effect values, actuator lag and delay state."""

    def __init__(self, effects: PlantEffects, params: RobotParams) -> None:
        self.effects = effects
        self.nominal_params = params
        self.values: dict[str, Any] = {}
        self.active = False
        self.noisy = False
        self.applied_torque = np.zeros(2)
        if not _has_range(effects):
            self.reset(None)

    # ------------------------------------------------------------------ episode
    def reset(self, rng: np.random.Generator | None) -> dict[str, Any]:
        """Draw this episode's values (only ranges consume ``rng``) and clear the actuator state."""
        self._rng = rng
        if _has_range(self.effects) or not self.values:
            self.values = self.effects.sample(rng, self.nominal_params)
        v = self.values
        p = self.nominal_params
        self.params = p.replace(mass=p.mass + v["payload_mass"], inertia=p.inertia + v["payload_inertia"])
        self._sub_params = self.params.replace(dt=self.params.dt / v["substeps"])
        self.active = not nominal_dynamics(v)
        self.noisy = has_noise(v)
        self._buffer = [np.zeros(2) for _ in range(v["input_delay"])]
        self._lag_state = np.zeros(2)
        self.applied_torque = np.zeros(2)
        return dict(v)

    # ------------------------------------------------------------------ dynamics
    def _resistance(self, X: list[float]) -> tuple[float, float]:
        """Resisting wheel torques (right, left) at state X (rolling resistance + viscous friction)."""
        v = self.values
        p = self.params
        c_rr, b = v["rolling_resistance"], v["viscous_friction"]
        if c_rr == 0 and b == 0:
            return 0.0, 0.0
        normal = 0.5 * p.mass * GRAVITY
        out = []
        for vw in (X[3] + p.half_track * X[4], X[3] - p.half_track * X[4]):
            out.append(-p.wheel_radius * (c_rr * normal * math.tanh(vw / V_EPS) + b * vw))
        return out[0], out[1]

    def _f(self, X: list[float], tau: tuple[float, float]) -> list[float]:
        fr, fl = self._resistance(X)
        return dynamics.derivatives(X, (tau[0] + fr, tau[1] + fl), self.params, math.cos, math.sin)

    def step(self, X: np.ndarray, tau_cmd: np.ndarray) -> np.ndarray:
        """Advance the true state one sample under the commanded torque ``tau_cmd`` (N·m)."""
        v = self.values
        tau = np.asarray(tau_cmd, dtype=np.float64)
        if self._buffer:
            self._buffer.append(tau.copy())
            tau = self._buffer.pop(0)
        dist = np.array([v["torque_bias_r"], v["torque_bias_l"]])
        if v["torque_noise_std"] > 0:
            dist = dist + self._rng_normal(v["torque_noise_std"], 2)
        n = v["substeps"]
        h = self.params.dt / n
        T_a = v["actuator_lag"]
        Xl = [float(x) for x in X]
        applied = np.zeros(2)
        for _ in range(n):
            if T_a > 0:
                a = math.exp(-h / T_a)
                avg = tau + (self._lag_state - tau) * (T_a / h) * (1.0 - a)
                self._lag_state = tau + (self._lag_state - tau) * a
                motor = avg
            else:
                motor = tau
            applied += motor / n
            u = (float(motor[0] + dist[0]), float(motor[1] + dist[1]))
            Xl = self._integrate(Xl, u, h)
        self.applied_torque = applied + dist
        return np.array(Xl, dtype=np.float64)

    def _integrate(self, X: list[float], u: tuple[float, float], h: float) -> list[float]:
        if self.values["integrator"] == "euler":
            fr, fl = self._resistance(X)
            return dynamics.euler_step(X, (u[0] + fr, u[1] + fl), self._sub_params, math.cos, math.sin)
        k1 = self._f(X, u)
        k2 = self._f([x + 0.5 * h * d for x, d in zip(X, k1, strict=True)], u)
        k3 = self._f([x + 0.5 * h * d for x, d in zip(X, k2, strict=True)], u)
        k4 = self._f([x + h * d for x, d in zip(X, k3, strict=True)], u)
        return [x + h / 6.0 * (a + 2.0 * b + 2.0 * c + d)
                for x, a, b, c, d in zip(X, k1, k2, k3, k4, strict=True)]

    # ------------------------------------------------------------------ sensing
    def measure(self, X: np.ndarray) -> np.ndarray:
        """The observed state: X plus white Gaussian noise (X itself when no noise is set)."""
        if not self.noisy:
            return X
        v = self.values
        std = np.array([v["noise_position"], v["noise_position"], v["noise_heading"],
                        v["noise_velocity"], v["noise_yaw_rate"]])
        return X + std * self._rng_normal(1.0, 5)

    def _rng_normal(self, std: float, n: int) -> np.ndarray:
        if self._rng is None:
            raise ValueError("a random generator is needed for noise; reset the plant with one")
        return std * self._rng.standard_normal(n)


def _has_range(effects: PlantEffects) -> bool:
    return any(isinstance(getattr(effects, n), tuple) for n in _FLOAT_FIELDS + _INT_FIELDS)
