"""Body-footprint geometry: the rectangular body (``robot_length`` x ``robot_width``, centred on the
axle midpoint, aligned with the heading) against the aisle walls, written once.

:func:`aisle_offset` is the controllers' model (CasADi-friendly: the wall at one reference point
as its osculating circle); :class:`AisleClearance` is the env's truth (closed forms on lines and
circles, a dense polyline elsewhere; the formulas, shared with the batched env, are in
:mod:`corridor_env.tube`). Clearance is the smallest distance from the body to either wall,
negative when the body is through a wall. The models and their accuracy:
docs/design-notes.md; the paper bounds the centre only (docs/formulation.md §7).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from corridor_env.backends import SCALAR
from corridor_env.geometry import lateral_error
from corridor_env.params import RobotParams
from corridor_env.paths import CirclePath, LinePath, ReferencePath
from corridor_env.tube import (  # noqa: F401  (polyline_signed_distance: importable from here too)
    TubeGrid,
    circle_clearance,
    outline_points,
    polyline_signed_distance,
    straight_clearance,
    window_clearance,
)

#: Corner signs (forward, left) in the body frame: front-left, front-right, rear-right, rear-left.
CORNER_SIGNS: tuple[tuple[float, float], ...] = ((1.0, 1.0), (1.0, -1.0), (-1.0, -1.0), (-1.0, 1.0))


def body_points(x: Any, y: Any, theta: Any, length: float, width: float,
                cos: Callable = np.cos, sin: Callable = np.sin, per_edge: int = 0) -> list[tuple[Any, Any]]:
    """Global points of the body outline: the four corners (``CORNER_SIGNS`` order), then
    ``per_edge`` evenly spaced interior points on each edge. Works on floats and CasADi symbols."""
    c, s = cos(theta), sin(theta)
    local = [(0.5 * length * a, 0.5 * width * b) for a, b in CORNER_SIGNS]
    for i in range(4):
        (a0, b0), (a1, b1) = local[i], local[(i + 1) % 4]
        for j in range(1, per_edge + 1):
            f = j / (per_edge + 1)
            local.append((a0 + f * (a1 - a0), b0 + f * (b1 - b0)))
    return [(x + a * c - b * s, y + a * s + b * c) for a, b in local[:4 + 4 * per_edge]]


def aisle_offset(dx: Any, dy: Any, heading: Any, kappa: Any, cos: Callable = np.cos,
                 sin: Callable = np.sin, sqrt: Callable = np.sqrt) -> Any:
    """Signed offset (left positive) of a point from the centreline, osculating-circle walls.

    ``(dx, dy)`` = point - reference point, ``heading`` = reference heading, ``kappa`` = signed
    curvature (left turn positive). With a = lateral error [2.7] of the point and b = |d|², the
    offset ``rho - sign(rho) |d - rho n|`` (``rho = 1/kappa``) is written without division by kappa as
    ``(2a - kappa b) / (1 + sqrt(1 - 2 kappa a + kappa² b))``; at ``kappa = 0`` it is ``a``.
    """
    a = lateral_error(dx, dy, heading, cos, sin)
    b = dx * dx + dy * dy
    return (2.0 * a - kappa * b) / (1.0 + sqrt(1.0 - 2.0 * kappa * a + kappa * kappa * b))


def straight_wall_clearance(state: np.ndarray, ref_xy: np.ndarray, heading: float,
                            params: RobotParams) -> float:
    """Clearance of the body to straight walls at ``±W_aisle/2`` from the line through ``ref_xy``
    with direction ``heading``: ``W_aisle/2 - max_corner |e_lat,corner|``
    (:func:`corridor_env.tube.straight_clearance`).

    Closed form of the corner maximum: a corner at (a, b) in the body frame has
    e_lat = e_lat,centre + a sin(theta - heading) + b cos(theta - heading), so the maximum over
    a = ±length/2, b = ±width/2 is |e_lat,centre| + length/2 |sin| + width/2 |cos|.
    """
    return straight_clearance(float(state[0]), float(state[1]), float(state[2]), float(ref_xy[0]),
                              float(ref_xy[1]), float(heading), params, SCALAR)


def circle_wall_clearance(state: np.ndarray, centre: tuple[float, float], radius: float,
                          params: RobotParams) -> float:
    """Clearance of the body in a circular aisle (centreline radius ``radius`` about ``centre``):
    the outer wall against the farthest corner, the inner wall against the nearest edge point
    (:func:`corridor_env.tube.circle_clearance`). Assumes the centre of curvature is not inside
    the body."""
    return circle_clearance(float(state[0]), float(state[1]), float(state[2]), float(centre[0]),
                            float(centre[1]), float(radius), params, SCALAR)


#: Path kinds of the wall clearance: closed forms on lines and circles, the tube elsewhere.
CLEARANCE_KINDS = ("line", "circle", "tube")


def clearance_kind(path: ReferencePath) -> str:
    """Which wall clearance a path takes (:data:`CLEARANCE_KINDS`)."""
    if isinstance(path, LinePath):
        return "line"
    if isinstance(path, CirclePath):
        return "circle"
    return "tube"


def outline_local(params: RobotParams, edge_spacing: float = 0.1) -> np.ndarray:
    """Body-frame outline points (corners first, ``CORNER_SIGNS`` order) at most ``edge_spacing``
    apart, of the ``robot_length`` x ``robot_width`` body."""
    if edge_spacing <= 0:
        raise ValueError(f"edge_spacing must be positive, got {edge_spacing!r}")
    per_edge_long = max(math.ceil(params.robot_length / edge_spacing) - 1, 0)
    per_edge_short = max(math.ceil(params.robot_width / edge_spacing) - 1, 0)
    return _outline(params.robot_length, params.robot_width, per_edge_long, per_edge_short)


def body_reach(params: RobotParams) -> float:
    """Half the body's diagonal plus half the aisle: how far of the centreline one clearance looks
    at beyond the errors (:func:`corridor_env.tube.window_bounds`)."""
    return 0.5 * math.hypot(params.robot_length, params.robot_width) + 0.5 * params.aisle_width


class AisleClearance:
    """Tube wall clearance of the body along a reference path (the env's ``wall_clearance``).

    Lines and circles take exact closed forms; other paths the tube of :mod:`corridor_env.tube`:
    the path sampled once on a uniform time grid (extended on demand, also before t = 0) with
    spacing ``<= spacing`` metres at the reference speed of t = 0, each call using the samples
    within the body's reach of the reference time, the outline sampled with points
    ``<= edge_spacing`` apart. Errors: exact on straight walls (corners); on a wall of radius
    ``R_w`` at most about ``edge_spacing² / (8 R_w) + spacing² / (8 R)`` (< 1 mm for the aisles here).
    """

    def __init__(self, path: ReferencePath, params: RobotParams, spacing: float = 0.02,
                 edge_spacing: float = 0.1) -> None:
        if spacing <= 0 or edge_spacing <= 0:
            raise ValueError("spacing and edge_spacing must be positive")
        self.path = path
        self.params = params
        self.kind = clearance_kind(path)
        self._local = outline_local(params, edge_spacing)
        self._reach = body_reach(params)
        self._grid = TubeGrid(path, params, spacing) if self.kind == "tube" else None
        if self.kind == "line":
            self._line = (path.x0, path.y0, path.angle)  # type: ignore[attr-defined]
        elif self.kind == "circle":
            self._circle = (path.cx, path.cy, path.radius)  # type: ignore[attr-defined]

    def centreline(self, t: float, v_ref: float, e_lon: float, e_lat: float) -> np.ndarray:
        """Centreline points (n, 2) around reference time ``t`` covering the body's reach."""
        grid = self._grid if self._grid is not None else TubeGrid(self.path, self.params)
        a, b = grid.window(t, v_ref, e_lon, e_lat, self._reach)
        return grid.xy[a - grid.i0:b - grid.i0 + 1]

    def outline(self, state: np.ndarray) -> np.ndarray:
        """Global outline points (corners first, ``CORNER_SIGNS`` order) of the body at ``state``."""
        return self._outline_of(float(state[0]), float(state[1]), float(state[2]))

    def _outline_of(self, x: float, y: float, theta: float) -> np.ndarray:
        px, py = outline_points(np.array([x]), np.array([y]), np.array([theta]), self._local)
        return np.stack([px[0], py[0]], axis=1)

    def clearance(self, state: np.ndarray, t: float, v_ref: float, e_lon: float, e_lat: float) -> float:
        """Smallest distance from the body outline to either wall (negative when through one).

        Lines and circles take exact closed forms (corners against straight walls; corners
        against the outer and edges against the inner circular wall); other paths the tube."""
        return self.clearance_of(float(state[0]), float(state[1]), float(state[2]), t, v_ref, e_lon, e_lat)

    def clearance_of(self, x: float, y: float, theta: float, t: float, v_ref: float, e_lon: float,
                     e_lat: float) -> float:
        """:meth:`clearance` of the pose ``(x, y, theta)`` given as floats."""
        if self.kind == "line":
            x0, y0, angle = self._line
            return straight_clearance(x, y, theta, x0, y0, angle, self.params, SCALAR)
        if self.kind == "circle":
            cx, cy, radius = self._circle
            return circle_clearance(x, y, theta, cx, cy, radius, self.params, SCALAR)
        assert self._grid is not None
        grid = self._grid
        a, b = grid.window(t, v_ref, e_lon, e_lat, self._reach)
        return window_clearance(self._outline_of(x, y, theta), grid.xy[a - grid.i0:b - grid.i0 + 1],
                                self.params.aisle_width)


def _outline(length: float, width: float, n_long: int, n_short: int) -> np.ndarray:
    """Body-frame outline: :func:`body_points` corners at the origin, then n_short / n_long points
    on the short / long edges."""
    corners = [(float(a), float(b)) for a, b in body_points(0.0, 0.0, 0.0, length, width, math.cos, math.sin)]
    pts = list(corners)
    for i in range(4):
        (a0, b0), (a1, b1) = corners[i], corners[(i + 1) % 4]
        n = n_short if i % 2 == 0 else n_long      # FL->FR and RR->RL are the short edges
        pts += [(a0 + f * (a1 - a0), b0 + f * (b1 - b0)) for f in np.arange(1, n + 1) / (n + 1)]
    return np.array(pts, dtype=np.float64)
