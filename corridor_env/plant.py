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
* ``torque_quantisation`` q (N·m): the drive realises the command (after the input delay) in steps
  of q, ``q round(tau / q)`` (a digital torque set-point, e.g. a CiA 402 drive's target torque in
  per mille of the rated torque); 0 is off.
* ``sensing_delay`` (samples): the observed pose (x, y, theta) is that of ``n`` samples ago (a
  localisation pipeline's latency); the observed velocities v, omega are current (wheel
  odometry). The buffer starts with the initial pose. Measurement noise is added after the delay.
* Measurement noise, white Gaussian on the observed state only (the info, reward and metrics use
  the true state): ``noise_position`` (m, on x and y), ``noise_heading`` (rad), ``noise_velocity``
  (m/s), ``noise_yaw_rate`` (rad/s).
* ``integrator``: ``"euler"`` (the paper's step [1.19]) or ``"rk4"`` (continuous time, classic RK4),
  with ``substeps`` sub-steps per sample (torque held over the sample, zero-order hold).

Presets (:data:`PLANT_PRESETS`, the env's ``plant_preset=``): ``"hardware"``, the effects a robot
like the paper's has, each value's reason and source in docs/hardware.md (:func:`preset`).

The continuous model is :func:`corridor_env.dynamics.derivatives` with the plant's mass and inertia;
the Euler branch is :func:`corridor_env.dynamics.euler_step`. With every effect off (or drawn as
zero) :meth:`Plant.step` is never used by the env and the rollout is bit-identical to the nominal one.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from corridor_env import dynamics
from corridor_env.backends import SCALAR, Backend
from corridor_env.params import (
    ROBOT_PARAM_RANGES,
    RobotParams,
    check_choice,
    check_integer,
    check_real,
)

GRAVITY = 9.81
V_EPS = 0.01
INTEGRATORS = ("euler", "rk4")
#: Longest input delay accepted, samples (2.5 s at the paper's T_s).
MAX_INPUT_DELAY = 50
#: Most sub-steps per sample accepted.
MAX_SUBSTEPS = 100

Scalar = float | tuple[float, float]
#: Accepted range of each numeric effect (inclusive): physical values with ample room, bounded so
#: that no accepted setting can drive the state, observation or reward to inf.
EFFECT_RANGES: Mapping[str, tuple[float, float, str]] = MappingProxyType({
    "payload_mass": (0.0, 1e5, "kg"),
    "payload_inertia": (0.0, 1e6, "kg·m²"),
    "rolling_resistance": (0.0, 1.0, ""),
    "viscous_friction": (0.0, 1e5, "N·s/m"),
    "torque_bias_r": (-1e5, 1e5, "N·m"),
    "torque_bias_l": (-1e5, 1e5, "N·m"),
    "torque_noise_std": (0.0, 1e5, "N·m"),
    "actuator_lag": (0.0, 10.0, "s"),
    "input_delay": (0, MAX_INPUT_DELAY, "samples"),
    "torque_quantisation": (0.0, 1e5, "N·m"),
    "sensing_delay": (0, MAX_INPUT_DELAY, "samples"),
    "noise_position": (0.0, 1.0, "m"),
    "noise_heading": (0.0, math.pi, "rad"),
    "noise_velocity": (0.0, 10.0, "m/s"),
    "noise_yaw_rate": (0.0, 10.0, "rad/s"),
})
_FLOAT_FIELDS = ("payload_mass", "payload_inertia", "rolling_resistance", "viscous_friction",
                 "torque_bias_r", "torque_bias_l", "torque_noise_std", "actuator_lag",
                 "noise_position", "noise_heading", "noise_velocity", "noise_yaw_rate",
                 "torque_quantisation")
_INT_FIELDS = ("input_delay", "sensing_delay")
_NOISE = ("noise_position", "noise_heading", "noise_velocity", "noise_yaw_rate")
#: Effects on the observation only (the dynamics stay nominal).
_OBSERVATION = _NOISE + ("sensing_delay",)


@dataclass(frozen=True)
class PlantEffects:
    """Plant-effect settings (all off by default); see the module docstring for the models.

    Each numeric field is a value or a ``(low, high)`` range for a uniform per-episode draw.
    Invalid values raise ``ValueError`` naming the field (:class:`~corridor_env.params.ParameterTypeError`
    for a wrong type). Accepted values (:data:`EFFECT_RANGES`, inclusive): payload_mass 0-1e5 kg,
    payload_inertia 0-1e6 kg·m², rolling_resistance 0-1, viscous_friction 0-1e5 N·s/m,
    torque_bias_r/l ±1e5 N·m, torque_noise_std 0-1e5 N·m, actuator_lag 0-10 s, input_delay an
    integer 0-50 samples, torque_quantisation 0-1e5 N·m, sensing_delay an integer 0-50 samples,
    noise_position 0-1 m, noise_heading 0-π rad, noise_velocity 0-10 m/s,
    noise_yaw_rate 0-10 rad/s, substeps an integer 1-100. With the robot's parameters
    (:class:`Plant`) the payload must keep mass and inertia within their ranges, and the viscous
    friction must keep the explicit integration stable (see :func:`check_effects`).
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
    torque_quantisation: Scalar = 0.0
    sensing_delay: int | tuple[int, int] = 0

    def __post_init__(self) -> None:
        for name in _FLOAT_FIELDS + _INT_FIELDS:
            value = getattr(self, name)
            if value is None and name == "payload_inertia":
                continue
            object.__setattr__(self, name, _check(name, value))
        check_choice("integrator", self.integrator, INTEGRATORS)
        object.__setattr__(self, "substeps", check_integer("substeps", self.substeps, 1, MAX_SUBSTEPS))

    @classmethod
    def from_any(cls, value: PlantEffects | Mapping[str, Any] | None, preset: str | None = None,
                 **overrides: Any) -> PlantEffects:
        """Build from an instance, a mapping or None, with keyword overrides on top. With a
        ``preset`` (:data:`PLANT_PRESETS`) its values are the base, and ``value`` (a mapping or
        None) and the keywords override them."""
        if preset is not None:
            if isinstance(value, PlantEffects):
                raise ValueError("plant_effects: with plant_preset give a mapping of the effects to "
                                 "override (or keywords), not a PlantEffects")
            base_preset = PLANT_PRESETS[check_choice("plant_preset", preset, tuple(PLANT_PRESETS))]
            return cls.from_any(base_preset, **{**dict(value or {}), **overrides})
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
        """True when no effect can be active (every value zero, Euler with one step, no noise, no
        sensing delay)."""
        values = {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}
        return nominal_dynamics(values) and not alters_observation(values)


PLANT_EFFECT_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(PlantEffects))


_DYNAMICS = tuple(n for n in _FLOAT_FIELDS + _INT_FIELDS if n not in _OBSERVATION)


def nominal_dynamics(values: Mapping[str, Any]) -> bool:
    """True when ``values`` (settings, ranges allowed, or one episode's draws) leave the dynamics
    nominal: every dynamics effect zero (measurement noise and sensing delay aside), Euler with
    one step."""
    return (all(_zero(values[n]) for n in _DYNAMICS)
            and values["integrator"] == "euler" and values["substeps"] == 1)


def has_noise(values: Mapping[str, Any]) -> bool:
    """True when ``values`` set some measurement noise."""
    return not all(_zero(values[n]) for n in _NOISE)


def alters_observation(values: Mapping[str, Any]) -> bool:
    """True when ``values`` make the observed state differ from the true one (measurement noise
    or a sensing delay)."""
    return not all(_zero(values[n]) for n in _OBSERVATION)


def _zero(value: Any) -> bool:
    if value is None:
        return True
    if isinstance(value, tuple):
        return value[0] == 0 and value[1] == 0
    return value == 0


def _check(name: str, value: Any) -> Any:
    """A validated value or ``(low, high)`` range of the effect ``name`` (:data:`EFFECT_RANGES`)."""
    lo_ok, hi_ok, unit = EFFECT_RANGES[name]

    def one(v: Any) -> float | int:
        if name in _INT_FIELDS:
            return check_integer(name, v, int(lo_ok), int(hi_ok), unit=unit)
        return check_real(name, v, lo_ok, hi_ok, unit=unit)

    if isinstance(value, (tuple, list)):
        if len(value) != 2:
            raise ValueError(f"{name} range must be a (low, high) pair, got {value!r}")
        lo, hi = one(value[0]), one(value[1])
        if lo > hi:
            raise ValueError(f"{name} range must have low <= high, got {value!r}")
        return (lo, hi)
    return one(value)


def _upper(value: Any) -> Any:
    return value[1] if isinstance(value, tuple) else value


def check_effects(effects: PlantEffects, params: RobotParams) -> None:
    """Checks of the effects against the robot (ValueError naming the effect), for the worst draw
    of every range:

    * the loaded mass and inertia stay within :data:`~corridor_env.params.ROBOT_PARAM_RANGES`;
    * the viscous friction keeps the explicit integration stable. On both wheels together it adds
      the linear decay rates ``2 b / m`` (v) and ``2 b L² / I`` (omega); Euler and RK4 with
      sub-step ``h = dt / substeps`` stay bounded for ``h * rate <= 2``, i.e.
      ``b <= min(m, I / L²) / h`` (4000 N·s/m for the paper's robot at 0.05 s). Beyond it the
      simulated robot would oscillate with growing amplitude to inf; more ``substeps`` raise the
      bound. (Rolling resistance is bounded, c_rr g, and cannot diverge.)
    """
    m_max, i_max = ROBOT_PARAM_RANGES["mass"][1], ROBOT_PARAM_RANGES["inertia"][1]
    payload = _upper(effects.payload_mass)
    if params.mass + payload > m_max:
        raise ValueError(f"payload_mass: mass + payload_mass = {params.mass + payload:g} kg exceeds "
                         f"the largest mass {m_max:g} kg")
    p_inertia = effects.payload_inertia
    name = "payload_inertia"
    if p_inertia is None:
        spread = params.robot_length ** 2 + params.robot_width ** 2
        p_inertia, name = payload * spread / 12.0, "payload_mass"
    if params.inertia + _upper(p_inertia) > i_max:
        raise ValueError(f"{name}: inertia + payload inertia = {params.inertia + _upper(p_inertia):g} "
                         f"kg·m² exceeds the largest inertia {i_max:g} kg·m²")
    h = params.dt / effects.substeps
    b_max = min(params.mass, params.inertia / params.half_track ** 2) / h
    if _upper(effects.viscous_friction) > b_max:
        raise ValueError(f"viscous_friction {_upper(effects.viscous_friction):g} N·s/m makes the "
                         f"integration unstable at sub-step {h:g} s: it must be at most "
                         f"min(mass, inertia / half_track²) * substeps / dt = {b_max:.4g} N·s/m "
                         f"(raise substeps for more)")


# ------------------------------------------------------------------------------------ formulas
# Written once for one robot (floats and 2-vectors) and for many (arrays of one row per robot) on a
# backend of corridor_env.backends; Plant below and the batched env (corridor_env.batch_plant) call them.
def resistance(v: Any, omega: Any, c_rr: Any, b: Any, mass: Any, params: RobotParams,
               be: Backend) -> tuple[Any, Any]:
    """Resisting wheel torques (right, left) at speed ``v`` and yaw rate ``omega``: rolling
    resistance ``c_rr`` on the wheel load ``mass g / 2`` through the smooth sign ``tanh(v_w / V_EPS)``
    and viscous friction ``b`` (module docstring)."""
    normal = 0.5 * mass * GRAVITY
    out = []
    for vw in (v + params.half_track * omega, v - params.half_track * omega):
        out.append(-params.wheel_radius * (c_rr * normal * be.tanh(vw / V_EPS) + b * vw))
    return out[0], out[1]


def lag_constants(actuator_lag: float, h: float) -> tuple[float, float]:
    """``(exp(-h / T_a), T_a / h)`` of a first-order lag over a sub-step ``h``; ``(0, 0)`` without lag."""
    if actuator_lag > 0:
        return math.exp(-h / actuator_lag), actuator_lag / h
    return 0.0, 0.0


def lag_substep(tau: Any, state: Any, lagged: Any, decay: Any, ratio: Any, be: Backend) -> tuple[Any, Any]:
    """One sub-step of the actuator lag: the exact average of the lagged torque over the sub-step
    (what the model sees) and the lag state at its end; the command itself where ``lagged`` is
    false. ``decay``, ``ratio`` from :func:`lag_constants`."""
    average = tau + (state - tau) * ratio * (1.0 - decay)
    return be.where(lagged, average, tau), be.where(lagged, tau + (state - tau) * decay, state)


def quantise(tau: Any, q: Any, be: Backend) -> Any:
    """The drive's torque set-point ``q round(tau / q)``; ``tau`` itself where ``q`` is 0."""
    on = q > 0
    return be.where(on, q * np.round(tau / be.where(on, q, 1.0)), tau)


def derivatives(X: Sequence[Any], u: tuple[Any, Any], c_rr: Any, b: Any, params: Any,
                be: Backend) -> list[Any]:
    """The continuous model with resistance at state ``X`` under wheel torques ``u`` (``params``:
    the loaded robot, any object with its fields)."""
    fr, fl = resistance(X[3], X[4], c_rr, b, params.mass, params, be)
    return dynamics.derivatives(X, (u[0] + fr, u[1] + fl), params, be.cos, be.sin)


def integrate(X: Sequence[Any], u: tuple[Any, Any], h: float, rk4: bool, c_rr: Any, b: Any,
              params: Any, be: Backend) -> list[Any]:
    """One sub-step ``h`` of the plant: Euler [1.19] with the sub-step (``params.dt`` must be ``h``)
    or classic RK4, torque held."""
    if not rk4:
        fr, fl = resistance(X[3], X[4], c_rr, b, params.mass, params, be)
        return dynamics.euler_step(X, (u[0] + fr, u[1] + fl), params, be.cos, be.sin)
    k1 = derivatives(X, u, c_rr, b, params, be)
    k2 = derivatives([x + 0.5 * h * d for x, d in zip(X, k1, strict=True)], u, c_rr, b, params, be)
    k3 = derivatives([x + 0.5 * h * d for x, d in zip(X, k2, strict=True)], u, c_rr, b, params, be)
    k4 = derivatives([x + h * d for x, d in zip(X, k3, strict=True)], u, c_rr, b, params, be)
    return [x + h / 6.0 * (a + 2.0 * b_ + 2.0 * c + d)
            for x, a, b_, c, d in zip(X, k1, k2, k3, k4, strict=True)]


def drive(X: Sequence[Any], tau: Any, dist: Any, lag: Any, n: int, h: float, rk4: bool, lagged: Any,
          decay: Any, ratio: Any, c_rr: Any, b: Any, params: Any, be: Backend) -> tuple[list[Any], Any, Any]:
    """``n`` sub-steps under the realised command ``tau`` (..., 2) and the disturbance ``dist``:
    the state after them, the lag state and the mean torque the wheels got before friction."""
    applied = 0.0
    for _ in range(n):
        motor, lag = lag_substep(tau, lag, lagged, decay, ratio, be)
        applied = applied + motor / n
        u = (motor[..., 0] + dist[..., 0], motor[..., 1] + dist[..., 1])
        X = integrate(X, u, h, rk4, c_rr, b, params, be)
    return list(X), lag, applied + dist


def measurement_std(values: Mapping[str, Any]) -> Any:
    """Standard deviations of the measured x, y, theta, v, omega (floats or per-robot arrays)."""
    return np.stack(np.broadcast_arrays(values["noise_position"], values["noise_position"],
                                        values["noise_heading"], values["noise_velocity"],
                                        values["noise_yaw_rate"]), axis=-1)


class Plant:
    """The true plant of one env: per-episode effect values, actuator lag and delay state."""

    def __init__(self, effects: PlantEffects, params: RobotParams) -> None:
        check_effects(effects, params)
        self.effects = effects
        self.nominal_params = params
        self.values: dict[str, Any] = {}
        self.active = False
        self.noisy = False
        self.observes = False  # the observation differs from the true state (noise, sensing delay)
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
        self._sub_params = self.params.with_substep(v["substeps"])
        self._h = self.params.dt / v["substeps"]
        self._lag = lag_constants(v["actuator_lag"], self._h)
        self._std = measurement_std(v)
        self.active = not nominal_dynamics(v)
        self.noisy = has_noise(v)
        self.observes = alters_observation(v)
        self._buffer = [np.zeros(2) for _ in range(v["input_delay"])]
        self._poses: list[np.ndarray] | None = None  # sensing delay: the last n + 1 true poses
        self._lag_state = np.zeros(2)
        self.applied_torque = np.zeros(2)
        return dict(v)

    # ------------------------------------------------------------------ dynamics
    def step(self, X: np.ndarray, tau_cmd: np.ndarray) -> np.ndarray:
        """Advance the true state one sample under the commanded torque ``tau_cmd`` (N·m)."""
        v = self.values
        tau = np.asarray(tau_cmd, dtype=np.float64)
        if self._buffer:
            self._buffer.append(tau.copy())
            tau = self._buffer.pop(0)
        tau = quantise(tau, v["torque_quantisation"], SCALAR)
        dist = np.array([v["torque_bias_r"], v["torque_bias_l"]])
        if v["torque_noise_std"] > 0:
            dist = dist + self._rng_normal(v["torque_noise_std"], 2)
        decay, ratio = self._lag
        Xl, self._lag_state, self.applied_torque = drive(
            [float(x) for x in X], tau, dist, self._lag_state, v["substeps"], self._h,
            v["integrator"] == "rk4", v["actuator_lag"] > 0, decay, ratio, v["rolling_resistance"],
            v["viscous_friction"], self._sub_params, SCALAR)
        return np.array(Xl, dtype=np.float64)

    # ------------------------------------------------------------------ sensing
    def measure(self, X: np.ndarray) -> np.ndarray:
        """The observed state of the true state X: the pose of ``sensing_delay`` samples ago, then
        white Gaussian noise (X itself when neither is set). Call it once per sample (the env does,
        at reset and after every step): it advances the sensing-delay buffer."""
        n = self.values["sensing_delay"]
        if n > 0:
            if self._poses is None:
                self._poses = [X[:3].copy() for _ in range(n)]
            self._poses.append(X[:3].copy())
            X = np.concatenate([self._poses.pop(0), X[3:]])
        if not self.noisy:
            return X
        return X + self._std * self._rng_normal(1.0, 5)

    def _rng_normal(self, std: float, n: int) -> np.ndarray:
        if self._rng is None:
            raise ValueError("a random generator is needed for noise; reset the plant with one")
        return std * self._rng.standard_normal(n)


#: Plant presets of the env's ``plant_preset`` keyword. ``"hardware"``: the effects a robot like the
#: paper's has (CAN-bus drives behind ROS 2, lidar localisation, wheel odometry); each value's
#: reason and its source or "assumption" are in docs/hardware.md. Not fitted to the paper's
#: hardware results.
PLANT_PRESETS: Mapping[str, PlantEffects] = MappingProxyType({
    "hardware": PlantEffects(
        noise_position=0.01,        # m, lidar localisation
        noise_heading=0.01,         # rad, lidar localisation
        sensing_delay=2,            # samples, localisation latency 0.1 s
        noise_velocity=0.002,       # m/s, wheel odometry (encoder quantisation at 20 Hz)
        noise_yaw_rate=0.005,       # rad/s, wheel odometry / gyro
        input_delay=1,              # sample, computation + ROS 2 + CAN transport
        actuator_lag=0.01,          # s, drive set-point filter and CAN cycle
        torque_quantisation=0.01,   # N·m, 1 per mille of a 10 N·m rated wheel torque
        torque_noise_std=0.1,       # N·m, torque ripple (2 % of the 5 N·m limit)
        rolling_resistance=0.01,    # polyurethane tread on smooth concrete
        viscous_friction=10.0,      # N·s/m per wheel, bearings and gearbox
        integrator="rk4", substeps=4,  # continuous-time plant
    ),
})
PLANT_PRESET_NAMES: tuple[str, ...] = tuple(PLANT_PRESETS)


def preset(name: str) -> PlantEffects:
    """The :class:`PlantEffects` of a preset name (:data:`PLANT_PRESETS`); ValueError naming
    ``plant_preset`` otherwise."""
    return PLANT_PRESETS[check_choice("plant_preset", name, PLANT_PRESET_NAMES)]


def _has_range(effects: PlantEffects) -> bool:
    return any(isinstance(getattr(effects, n), tuple) for n in _FLOAT_FIELDS + _INT_FIELDS)
