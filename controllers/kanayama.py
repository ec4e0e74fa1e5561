"""Classic baseline: the Kanayama et al. (1990) kinematic tracking law with an inverse-dynamics
velocity loop, acting on the global observation alone.

Outer loop: ``v_c = v_r cos θ_e + K_x x_e``, ``ω_c = ω_r + v_r (K_y y_e + K_θ sin θ_e)`` on the
posture error in the robot frame. Gains (``gains=``): ``"kanayama1990"`` (the published values) or
``"torque_limited"`` (the same structure and damping rule, lateral frequency set from the torque
limit). Inner loop: the accelerations that reach the commands in ``inner_time_constant`` (default
T_s, deadbeat) plus the feed-forward, through the inverse dynamics [1.16], saturated at the torque
limit with the ratio kept. Derivation and what the published gains do on this robot:
docs/design-notes.md.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from controllers.base import StatelessController, as_batch, policy_info
from corridor_env.dynamics import inverse_dynamics
from corridor_env.observation import decode_global, obs_size
from corridor_env.params import MAX_HORIZON, RobotParams, check_integer, is_real

#: Kanayama et al. (1990) gains: K_x [1/s], K_y [1/m²], K_θ [1/m].
KANAYAMA_GAINS = {"k_x": 10.0, "k_y": 64.0, "k_theta": 16.0}
GAIN_RULES = ("kanayama1990", "torque_limited")
_MIN_SPEED = 0.05
#: Keyword overrides accepted by :meth:`KanayamaPolicy.from_env`.
OVERRIDES = ("k_x", "k_y", "k_theta", "gains", "inner_time_constant")


class KanayamaPolicy(StatelessController):
    """Kanayama kinematic tracking + inverse-dynamics inner loop, with SB3's ``predict`` API."""

    def __init__(self, params: RobotParams, horizon: int, *, k_x: float = KANAYAMA_GAINS["k_x"],
                 k_y: float = KANAYAMA_GAINS["k_y"], k_theta: float = KANAYAMA_GAINS["k_theta"],
                 gains: str = "kanayama1990", inner_time_constant: float | None = None) -> None:
        if gains not in GAIN_RULES:
            raise ValueError(f"gains must be one of {GAIN_RULES}, got {gains!r}")
        for name, value in (("k_x", k_x), ("k_y", k_y), ("k_theta", k_theta)):
            if not is_real(value) or not math.isfinite(value) or value < 0.0:
                raise ValueError(f"{name} must be a finite non-negative number, got {value!r}")
        horizon = check_integer("horizon", horizon, 1, MAX_HORIZON, unit="steps")
        if inner_time_constant is not None and (not is_real(inner_time_constant)
                                                or not math.isfinite(inner_time_constant)
                                                or inner_time_constant <= 0.0):
            raise ValueError(f"inner_time_constant must be a positive finite number, "
                             f"got {inner_time_constant!r}")
        t_i = params.dt if inner_time_constant is None else float(inner_time_constant)
        self.params = params
        self.horizon = int(horizon)
        self.k_x, self.k_y, self.k_theta = float(k_x), float(k_y), float(k_theta)
        self.gains = gains
        self.yaw_accel_max = 2.0 * params.half_track * params.torque_limit / (params.inertia
                                                                               * params.wheel_radius)
        self.inner_time_constant = t_i
        self.obs_dim = obs_size("global", self.horizon)
        super().__init__()

    @classmethod
    def from_env(cls, env: Any, **overrides: Any) -> KanayamaPolicy:
        """Build from a ``CorridorTracking-v0`` env (its robot parameters and preview length).

        Overrides (names in :data:`OVERRIDES`): ``k_x``, ``k_y``, ``k_theta``, ``gains``,
        ``inner_time_constant``; any other keyword raises ValueError.
        """
        base = env.unwrapped
        if getattr(base, "obs_frame", "global") != "global":
            raise ValueError(f"env must use obs_frame='global', got {base.obs_frame!r}")
        unknown = sorted(set(overrides) - set(OVERRIDES))
        if unknown:
            raise ValueError(f"unknown override(s) {unknown}; valid overrides: {list(OVERRIDES)}")
        return cls(base.params, base.horizon, **overrides)

    def lateral_gains(self, v_r: float) -> tuple[float, float]:
        """(K_y, K_θ) at reference speed ``v_r`` under the gain rule."""
        if self.gains == "kanayama1990":
            return self.k_y, self.k_theta
        vr = max(abs(v_r), _MIN_SPEED)
        w_n = (self.yaw_accel_max * vr / (2.0 * self.params.wall_clearance)) ** (1.0 / 3.0)
        return w_n**2 / vr**2, 2.0 * w_n / vr

    def commands(self, obs: np.ndarray) -> tuple[float, float]:
        """Kanayama velocity commands (v_c, ω_c) for one global-frame observation."""
        theta, _, _, rows = decode_global(obs, 1)
        dx, dy, dth, v_r, w_r = (float(x) for x in rows[0, :5])
        c, s = math.cos(theta), math.sin(theta)
        x_e = c * dx + s * dy
        y_e = -s * dx + c * dy
        k_y, k_theta = self.lateral_gains(v_r)
        v_c = v_r * math.cos(dth) + self.k_x * x_e
        w_c = w_r + v_r * (k_y * y_e + k_theta * math.sin(dth))
        return v_c, w_c

    def _torque(self, obs: np.ndarray) -> tuple[np.ndarray, bool]:
        _, v, w, rows = decode_global(obs, 2)
        v_c, w_c = self.commands(obs)
        row0, row1 = rows[0], rows[1]
        dt = self.params.dt
        v_dot_r = (float(row1[3]) - float(row0[3])) / dt
        w_dot_r = (float(row1[4]) - float(row0[4])) / dt
        tau = inverse_dynamics(v_dot_r + (v_c - v) / self.inner_time_constant,
                               w_dot_r + (w_c - w) / self.inner_time_constant, self.params)
        peak = float(np.max(np.abs(tau)))
        limit = self.params.torque_limit
        saturated = peak > limit
        if saturated:
            tau = tau * (limit / peak)
        return tau / limit, saturated

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Normalised wheel torques for one observation (dim,) or a batch (n, dim).

        ``last_info`` (:class:`controllers.base.PolicyInfo`): status ``saturated`` when the torque
        limit scaled the demand, else ``ok``. An observation with a non-finite entry anywhere (the
        law reads only the header and preview rows 0 and 1, but a NaN later in the preview still
        means a broken observation, as the NMPC policies treat it) gives zero torque with status
        ``invalid_observation`` (``fallback_source="zero"``)."""
        batch, single = as_batch(observation, self.obs_dim, detail=f" (horizon {self.horizon}, global frame)",
                                 remedy="KanayamaPolicy.from_env(env)")
        actions = np.zeros((len(batch), 2), dtype=np.float32)
        infos = []
        for i, o in enumerate(batch):
            t0 = time.perf_counter()
            if np.all(np.isfinite(o)):  # the whole observation, as NMPC: a NaN anywhere is a bad sensor
                a, sat = self._torque(o)
                status, source = ("saturated" if sat else "ok"), None
            else:  # documented fallback: zero torque, never NaN
                a, status, source = np.zeros(2), "invalid_observation", "zero"
            actions[i] = np.clip(a, -1.0, 1.0)
            infos.append(policy_info(status, source is None, time.perf_counter() - t0, 0, source))
        return self._publish(actions, infos, single), state
