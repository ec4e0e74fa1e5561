"""Reference paths (docs/formulation.md §3) behind one small interface.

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
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Any

import numpy as np

from corridor_env.dynamics import inverse_dynamics
from corridor_env.params import (
    ParameterTypeError,
    RobotParams,
    check_choice,
    check_integer,
    check_real,
    is_real,
)

#: Accepted path parameters (inclusive): any aisle a wheeled robot drives, bounded so that the
#: reference, the preview in the observation (float32) and the reward stay finite.
#: Largest reference speed, m/s.
MAX_SPEED = 20.0
#: Largest reference yaw rate |omega_ref|, rad/s.
MAX_YAW_RATE = 10.0
#: Largest |coordinate| of a start point, circle centre or waypoint, m.
MAX_COORDINATE = 1e6
#: Largest |angle| of a line direction, circle phase or start heading, rad (one full turn).
MAX_ANGLE = 2.0 * math.pi
#: Largest curvature of a :class:`CurvaturePath`, 1/m (a 5 cm turning radius).
MAX_CURVATURE = 20.0
#: Shortest segment and longest total length of a :class:`CurvaturePath`, m.
MIN_SEGMENT_LENGTH, MAX_PATH_LENGTH = 1e-3, 1e4
#: Most waypoints of a :class:`WaypointPath`.
MAX_WAYPOINTS = 10_000
#: Largest magnitude of any value ``ReferencePath.evaluate`` may return (a user path beyond it
#: would overflow the float32 observation or the reward).
MAX_REFERENCE_VALUE = 1e9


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
        if np.any(np.abs(ev) > MAX_REFERENCE_VALUE):
            raise ValueError(f"{type(self).__name__}.evaluate returned values beyond "
                             f"{MAX_REFERENCE_VALUE:g} in magnitude (samples {k}..{k + n - 1})")
        return ev[:, :5].copy(), inverse_dynamics(ev[:, 5], ev[:, 6], params)

    def reference(self, k: int, params: RobotParams) -> tuple[np.ndarray, np.ndarray]:
        """Reference state (5,) and feed-forward torque (2,) at sample ``k``."""
        states, torques = self.preview(k, 1, params)
        return states[0], torques[0]

    def replace(self, **changes: float) -> ReferencePath:
        """Copy with some parameters changed (dataclass paths)."""
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]


def _check_fields(obj: object, **ranges: tuple[float, float]) -> None:
    """Validate and store as floats the named fields of a frozen path (ranges inclusive)."""
    for name, (low, high) in ranges.items():
        object.__setattr__(obj, name, check_real(name, getattr(obj, name), low, high))


def _check_speed(obj: Any) -> None:
    value = obj.speed
    if is_real(value) and value <= 0.0:
        raise ValueError(f"speed must be positive, got {value!r}")
    object.__setattr__(obj, "speed", check_real("speed", value, 0.0, MAX_SPEED, unit="m/s", low_open=True))


_XY = (-MAX_COORDINATE, MAX_COORDINATE)
_ANGLE = (-MAX_ANGLE, MAX_ANGLE)


@dataclass(frozen=True)
class LinePath(ReferencePath):
    """Straight line [3.4]: ``x = x0 + v0 cos(alpha) t``, ``y = y0 + v0 sin(alpha) t``."""

    speed: float = 0.5
    angle: float = math.pi / 4
    x0: float = 0.0
    y0: float = 0.0

    def __post_init__(self) -> None:
        _check_speed(self)
        _check_fields(self, angle=_ANGLE, x0=_XY, y0=_XY)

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
        _check_fields(self, radius=(-math.inf, math.inf), angular_rate=(-MAX_YAW_RATE, MAX_YAW_RATE),
                      phase=_ANGLE, cx=_XY, cy=_XY)
        if self.radius <= 0.0:
            raise ValueError(f"radius must be positive, got {self.radius!r}")
        if self.angular_rate == 0.0:
            raise ValueError("angular_rate must be non-zero")
        if self.radius * abs(self.angular_rate) > MAX_SPEED:
            raise ValueError(f"radius * |angular_rate| = {self.radius * abs(self.angular_rate):g} m/s: the "
                             f"reference speed must be at most {MAX_SPEED:g} m/s")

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
        _check_speed(self)
        pts = _real_array("waypoints", self.waypoints)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 2 or not np.all(np.isfinite(pts)):
            raise ValueError("waypoints must be at least two finite (x, y) pairs")
        check_integer("number of waypoints", len(pts), 2, MAX_WAYPOINTS)
        if np.any(np.abs(pts) > MAX_COORDINATE):
            raise ValueError(f"waypoints must lie within ±{MAX_COORDINATE:g} m")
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


def _real_array(name: str, value: object) -> np.ndarray:
    """``value`` as a float array; strings, bools and other non-numbers are a ParameterTypeError."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError):
        arr = np.asarray(None)
    if arr.dtype.kind not in "iuf":
        raise ParameterTypeError(f"{name} must be real numbers, got {value!r}")
    return arr.astype(np.float64)


PATH_TYPES: dict[str, type[ReferencePath]] = {
    "line": LinePath,
    "circle": CirclePath,
    "waypoints": WaypointPath,
}


def make_path(kind: str, **params: object) -> ReferencePath:
    """Build a registered path type by name (``"line"``, ``"circle"``, ``"waypoints"``, ...)."""
    cls = PATH_TYPES[check_choice("path kind", kind, tuple(sorted(PATH_TYPES)))]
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


_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(8)


def _sum8(a: np.ndarray) -> np.ndarray:
    """Row sums of ``a`` (n, 8) in numpy's pairwise order, ((a0 + a1) + (a2 + a3)) + ((a4 + a5) +
    (a6 + a7)), written out: the same values as ``a.sum(axis=1)`` without its per-row overhead."""
    c = a.T
    return ((c[0] + c[1]) + (c[2] + c[3])) + ((c[4] + c[5]) + (c[6] + c[7]))


@dataclass(frozen=True)
class CurvaturePath(ReferencePath):
    """A curving aisle: piecewise-linear curvature in arc length, travelled at constant speed.

    ``segments`` are ``(length, kappa_start, kappa_end)`` triples (m, 1/m; left turns positive):
    equal curvatures give a straight (0) or an arc, unequal ones a clothoid. The heading is the
    exact integral of the curvature (quadratic in s on each segment); the position integrates
    ``(cos theta, sin theta)`` with 8-point Gauss-Legendre on sub-intervals of at most 5 cm,
    which is exact to rounding. ``omega = v kappa(s)`` and ``omega_dot = v² dkappa/ds`` (the
    feed-forward torque [1.16]); omega is continuous when consecutive segments share their end
    curvatures. Before s = 0 and after the last segment the path continues straight.
    """

    segments: tuple[tuple[float, float, float], ...] = ((10.0, 0.0, 0.0),)
    speed: float = 0.5
    x0: float = 0.0
    y0: float = 0.0
    heading0: float = 0.0

    def __post_init__(self) -> None:
        _check_speed(self)
        _check_fields(self, x0=_XY, y0=_XY, heading0=_ANGLE)
        seg = _real_array("segments", self.segments)
        if seg.ndim != 2 or seg.shape[1] != 3 or seg.shape[0] < 1 or not np.all(np.isfinite(seg)):
            raise ValueError("segments must be at least one finite (length, kappa_start, kappa_end) triple")
        if np.any(seg[:, 0] <= 0.0):
            raise ValueError("segments lengths must be positive")
        if np.any(seg[:, 0] < MIN_SEGMENT_LENGTH) or seg[:, 0].sum() > MAX_PATH_LENGTH:
            raise ValueError(f"segments lengths must be at least {MIN_SEGMENT_LENGTH:g} m and sum to at "
                             f"most {MAX_PATH_LENGTH:g} m, got a shortest {seg[:, 0].min():g} m and a "
                             f"total {seg[:, 0].sum():g} m")
        kappa = float(np.abs(seg[:, 1:]).max())
        if kappa > MAX_CURVATURE or self.speed * kappa > MAX_YAW_RATE:
            raise ValueError(f"segments curvatures must be at most {MAX_CURVATURE:g} 1/m with speed * "
                             f"|kappa| <= {MAX_YAW_RATE:g} rad/s, got |kappa| = {kappa:g} 1/m")
        object.__setattr__(self, "segments", tuple(tuple(r) for r in seg.tolist()))
        # Knot table: s, theta, kappa, dkappa/ds, x, y at the start of each sub-interval (n per
        # segment, at ds = length i / n); the segments' start values accumulate in order.
        lengths = seg[:, 0]
        counts = np.maximum(1, np.ceil(lengths / 0.05)).astype(np.int64)
        dks = (seg[:, 2] - seg[:, 1]) / lengths
        s0, th0 = np.empty(len(seg)), np.empty(len(seg))
        s, th = 0.0, float(self.heading0)
        for i, (length, k0, dk) in enumerate(zip(lengths.tolist(), seg[:, 1].tolist(), dks.tolist(),
                                                 strict=True)):
            s0[i], th0[i] = s, th
            s += length
            th += k0 * length + 0.5 * dk * length * length
        rep = np.repeat(np.arange(len(seg)), counts)
        step = np.arange(len(rep)) - np.repeat(np.cumsum(counts) - counts, counts)
        ds = lengths[rep] * step / counts[rep]
        k0s, dk_k = seg[rep, 1], dks[rep]
        s_k = s0[rep] + ds
        th_k = th0[rep] + k0s * ds + 0.5 * dk_k * ds * ds
        ka_k = k0s + dk_k * ds
        knots = np.array([s_k, th_k, ka_k, dk_k]).T
        ends = np.append(knots[1:, 0], s)
        dx, dy = self._integrate(knots, ends - knots[:, 0])
        xy = np.stack([self.x0 + np.concatenate([[0.0], np.cumsum(dx)]),
                       self.y0 + np.concatenate([[0.0], np.cumsum(dy)])], axis=1)
        object.__setattr__(self, "_knots", knots)
        object.__setattr__(self, "_xy", xy)
        object.__setattr__(self, "_end", (s, th))

    @staticmethod
    def _integrate(knots: np.ndarray, delta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Integral of (cos, sin) theta over [s_k, s_k + delta] for each row of ``knots``."""
        u = 0.5 * delta[:, None] * (1.0 + _GL_NODES[None, :])
        th = knots[:, 1:2] + knots[:, 2:3] * u + 0.5 * knots[:, 3:4] * u * u
        w = 0.5 * delta[:, None] * _GL_WEIGHTS[None, :]
        return _sum8(w * np.cos(th)), _sum8(w * np.sin(th))

    @property
    def max_curvature(self) -> float:
        """Largest |curvature| of the path, 1/m (zero on the straight continuations)."""
        return float(np.abs(np.asarray(self.segments)[:, 1:]).max())

    @property
    def length(self) -> float:
        """Total arc length of the segments, m."""
        return float(self._end[0])  # type: ignore[attr-defined]

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64).reshape(-1)
        knots, xy = self._knots, self._xy  # type: ignore[attr-defined]
        s_end, th_end = self._end  # type: ignore[attr-defined]
        s = self.speed * t
        out = np.zeros((t.size, 7))
        out[:, 3] = self.speed
        inside = (s >= 0.0) & (s <= s_end)
        every = bool(inside.all())
        if every or np.any(inside):
            si = s if every else s[inside]
            k = np.minimum(np.maximum(np.searchsorted(knots[:, 0], si, side="right") - 1, 0), len(knots) - 1)
            kn = knots[k]
            d = si - kn[:, 0]
            dx, dy = self._integrate(kn, d)
            rows = out if every else np.zeros((len(si), 7))
            rows[:, 0] = xy[k, 0] + dx
            rows[:, 1] = xy[k, 1] + dy
            rows[:, 2] = kn[:, 1] + kn[:, 2] * d + 0.5 * kn[:, 3] * d * d
            rows[:, 4] = self.speed * (kn[:, 2] + kn[:, 3] * d)
            rows[:, 6] = self.speed ** 2 * kn[:, 3]
            if every:
                return out
            out[inside, 0], out[inside, 1], out[inside, 2] = rows[:, 0], rows[:, 1], rows[:, 2]
            out[inside, 4], out[inside, 6] = rows[:, 4], rows[:, 6]
        before = s < 0.0
        if np.any(before):
            out[before, 0] = self.x0 + s[before] * math.cos(self.heading0)
            out[before, 1] = self.y0 + s[before] * math.sin(self.heading0)
            out[before, 2] = self.heading0
        after = s > s_end
        if np.any(after):
            out[after, 0] = xy[-1, 0] + (s[after] - s_end) * math.cos(th_end)
            out[after, 1] = xy[-1, 1] + (s[after] - s_end) * math.sin(th_end)
            out[after, 2] = th_end
        return out


PATH_TYPES["curvature"] = CurvaturePath


def all_path_parameter_names() -> tuple[str, ...]:
    """Parameter names of every registered path type (:data:`PATH_TYPES`), each once, in order."""
    names: dict[str, None] = {}
    for cls in PATH_TYPES.values():
        names.update(dict.fromkeys(f.name for f in dataclasses.fields(cls)))  # type: ignore[arg-type]
    return tuple(names)
