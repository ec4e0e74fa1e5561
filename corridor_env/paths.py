"""Reference paths (SPEC §3) behind one small interface.

A path is a time-parameterised unicycle reference. Subclasses implement :meth:`ReferencePath.evaluate`,
returning the kinematic reference and its accelerations at given times; the base class derives
everything the env and the controllers need from it: the reference state, the feed-forward torque
[1.16] and a preview of the next samples at any step.

To add a path, subclass :class:`ReferencePath` as a frozen dataclass and implement ``evaluate``
(see :class:`WaypointPath`); pass an instance as ``gym.make("CorridorTracking-v0", path=...)``.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from corridor_env.dynamics import inverse_dynamics
from corridor_env.params import RobotParams


class ReferencePath(ABC):
    """A time-parameterised reference ``X_ref(t) = [x, y, theta, v, omega]``.

    ``theta`` is the analytic tangent heading [3.3], continuous in time (not wrapped).
    """

    @abstractmethod
    def evaluate(self, t: np.ndarray) -> np.ndarray:
        """Reference at times ``t`` (shape (n,)): array (n, 7) of x, y, theta, v, omega, v_dot, omega_dot."""

    def preview(self, k: int, n: int, params: RobotParams) -> tuple[np.ndarray, np.ndarray]:
        """Reference states (n, 5) and feed-forward torques (n, 2) at samples ``k .. k+n-1``."""
        if n < 1:
            raise ValueError(f"n must be at least 1, got {n}")
        t = (k + np.arange(n, dtype=np.float64)) * params.dt
        ev = np.asarray(self.evaluate(t), dtype=np.float64)
        if ev.shape != (n, 7) or not np.all(np.isfinite(ev)):
            raise ValueError(f"{type(self).__name__}.evaluate must return finite (n, 7), got {ev.shape}")
        return ev[:, :5].copy(), inverse_dynamics(ev[:, 5], ev[:, 6], params)

    def reference(self, k: int, params: RobotParams) -> tuple[np.ndarray, np.ndarray]:
        """Reference state (5,) and feed-forward torque (2,) at sample ``k``."""
        states, torques = self.preview(k, 1, params)
        return states[0], torques[0]

    def replace(self, **changes: float) -> ReferencePath:
        """Copy with some parameters changed (dataclass paths)."""
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]


def _check_finite(obj: object, *names: str) -> None:
    for name in names:
        value = getattr(obj, name)
        if (isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real)
                or not math.isfinite(value)):
            raise ValueError(f"{name} must be a finite number, got {value!r}")


@dataclass(frozen=True)
class LinePath(ReferencePath):
    """Straight line [3.4]: ``x = x0 + v0 cos(alpha) t``, ``y = y0 + v0 sin(alpha) t``."""

    speed: float = 0.5
    angle: float = math.pi / 4
    x0: float = 0.0
    y0: float = 0.0

    def __post_init__(self) -> None:
        _check_finite(self, "speed", "angle", "x0", "y0")
        if self.speed <= 0.0:
            raise ValueError(f"speed must be positive, got {self.speed!r}")

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        out = np.zeros((t.size, 7))
        out[:, 0] = self.x0 + self.speed * math.cos(self.angle) * t
        out[:, 1] = self.y0 + self.speed * math.sin(self.angle) * t
        out[:, 2] = self.angle
        out[:, 3] = self.speed
        return out


@dataclass(frozen=True)
class CirclePath(ReferencePath):
    """Circle [3.6]: ``x = cx + R cos(omega t + phase)``, ``y = cy + R sin(omega t + phase)``.

    ``angular_rate > 0`` is counter-clockwise (the paper's case), ``< 0`` clockwise;
    ``v_ref = R |omega|``.
    """

    radius: float = 2.0
    angular_rate: float = 0.2
    phase: float = 0.0
    cx: float = 0.0
    cy: float = 0.0

    def __post_init__(self) -> None:
        _check_finite(self, "radius", "angular_rate", "phase", "cx", "cy")
        if self.radius <= 0.0:
            raise ValueError(f"radius must be positive, got {self.radius!r}")
        if self.angular_rate == 0.0:
            raise ValueError("angular_rate must be non-zero")

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        phi = self.angular_rate * t + self.phase
        out = np.zeros((t.size, 7))
        out[:, 0] = self.cx + self.radius * np.cos(phi)
        out[:, 1] = self.cy + self.radius * np.sin(phi)
        out[:, 2] = phi + math.copysign(math.pi / 2, self.angular_rate)
        out[:, 3] = self.radius * abs(self.angular_rate)
        out[:, 4] = self.angular_rate
        return out


@dataclass(frozen=True)
class WaypointPath(ReferencePath):
    """A polyline through waypoints, travelled at constant speed (an example of a user path).

    The heading is that of the current segment (piecewise constant) and omega is zero, so the
    reference turns in place at the corners: give dense waypoints for a smooth path. Beyond the
    last waypoint the last segment is extended.
    """

    waypoints: tuple[tuple[float, float], ...] = ((0.0, 0.0), (10.0, 0.0))
    speed: float = 0.5

    def __post_init__(self) -> None:
        _check_finite(self, "speed")
        if self.speed <= 0.0:
            raise ValueError(f"speed must be positive, got {self.speed!r}")
        pts = np.asarray(self.waypoints, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2 or not np.all(np.isfinite(pts)):
            raise ValueError("waypoints must be at least two finite (x, y) pairs")
        if np.any(np.linalg.norm(np.diff(pts, axis=0), axis=1) <= 0.0):
            raise ValueError("waypoints must not repeat consecutively")
        object.__setattr__(self, "waypoints", tuple(map(tuple, pts.tolist())))

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        pts = np.asarray(self.waypoints)
        seg = np.diff(pts, axis=0)
        seg_len = np.linalg.norm(seg, axis=1)
        heading = np.unwrap(np.arctan2(seg[:, 1], seg[:, 0]))
        s_knots = np.concatenate([[0.0], np.cumsum(seg_len)])
        s = self.speed * t
        idx = np.clip(np.searchsorted(s_knots, s, side="right") - 1, 0, len(seg) - 1)
        frac = (s - s_knots[idx]) / seg_len[idx]
        out = np.zeros((t.size, 7))
        out[:, :2] = pts[idx] + frac[:, None] * seg[idx]
        out[:, 2] = heading[idx]
        out[:, 3] = self.speed
        return out


PATH_TYPES: dict[str, type[ReferencePath]] = {
    "line": LinePath,
    "circle": CirclePath,
    "waypoints": WaypointPath,
}


def make_path(kind: str, **params: object) -> ReferencePath:
    """Build a registered path type by name (``"line"``, ``"circle"``, ``"waypoints"``, ...)."""
    if kind not in PATH_TYPES:
        raise ValueError(f"path kind must be one of {sorted(PATH_TYPES)}, got {kind!r}")
    cls = PATH_TYPES[kind]
    names = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = set(params) - names
    if unknown:
        raise ValueError(f"unknown parameter(s) {sorted(unknown)} for path {kind!r}; "
                         f"valid: {sorted(names)}")
    return cls(**params)  # type: ignore[arg-type]


def path_parameter_names(path: ReferencePath) -> tuple[str, ...]:
    """Names of the parameters of a dataclass path (empty for other paths)."""
    if dataclasses.is_dataclass(path):
        return tuple(f.name for f in dataclasses.fields(path))
    return ()
