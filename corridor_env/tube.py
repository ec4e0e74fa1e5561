"""Wall clearance of the body in an aisle of any shape (the "tube"), vectorised over robots.

The centreline is a dense polyline: the path sampled on a uniform time grid (:class:`TubeGrid`).
Each outline point takes its nearest polyline vertex within the window of samples around the
reference time, then the exact distance to the vertex's two adjacent segments
(:func:`adjacent_segment_distance`); the clearance is ``W_aisle/2 - max |d|``. That is the
definition; :func:`tube_clearance` computes it for many robots at once without scanning every
vertex of every window:

* the nearest vertex is searched near each point's foot on the path (Newton steps in the grid
  index, then the ``2 m + 1`` vertices around it), and
* certified: on a path whose curvature is at most ``K`` (a :class:`~corridor_env.paths.CurvaturePath`),
  the tangent turns at most ``K |sigma|`` over an arc ``sigma``, so in the frame of the candidate
  vertex every vertex at arc offset ``sigma`` (``K |sigma| <= pi/2``) lies beyond
  ``x >= sin(K sigma)/K`` and within ``|y| <= 2 sin²(K sigma/2)/K``; from the squared distance this
  allows, non-decreasing in ``|sigma|`` once past the foot, no vertex outside the searched ones can
  be nearer (with a margin far above round-off).

A robot whose search cannot be certified (a point beyond the centre of curvature, a window longer
than the quarter turn, a path without a curvature bound) takes the scan of every vertex of its
window (:func:`polyline_signed_distance`), so the result is the definition's either way.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from corridor_env.backends import ARRAY, SCALAR, Backend
from corridor_env.params import RobotParams
from corridor_env.paths import CurvaturePath, ReferencePath

#: Newton steps of the candidate index, then at most MAX_DESCENT steps to a neighbour.
NEWTON_STEPS = 2
MAX_DESCENT = 8
#: Largest window half-width in samples (the window's definition, as the single env has it).
MAX_WINDOW = 5000
#: Relative and absolute margins (m²) of the certificate against round-off.
_REL_MARGIN, _ABS_MARGIN = 1e-9, 1e-12


def _segments(px: np.ndarray, py: np.ndarray, vx: np.ndarray, vy: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
    """Squared distances and cross products of points to the segments ``v[0] -> v[1]`` and
    ``v[2] -> v[3]`` (their coordinates along the first axis of ``vx``, ``vy``)."""
    sx, sy = vx[1::2] - vx[0::2], vy[1::2] - vy[0::2]
    rx, ry = px - vx[0::2], py - vy[0::2]
    L2 = np.maximum(sx ** 2 + sy ** 2, 1e-300)
    u = np.clip((rx * sx + ry * sy) / L2, 0.0, 1.0)
    ex, ey = rx - u * sx, ry - u * sy
    return ex * ex + ey * ey, sx * ry - sy * rx


def adjacent_segment_distance(px: np.ndarray, py: np.ndarray, vx: np.ndarray, vy: np.ndarray) -> np.ndarray:
    """Signed distance (left positive) of points ``(px, py)`` to the nearer of two polyline
    segments, ``v[0] -> v[1]`` and ``v[2] -> v[3]``, the first on a tie: ``vx``, ``vy`` hold the
    four vertices' coordinates along their first axis (broadcast against the points)."""
    dist2, cross = _segments(px, py, vx, vy)
    second = dist2[1] < dist2[0]
    best = np.where(second, dist2[1], dist2[0])
    sign = np.where(np.where(second, cross[1], cross[0]) >= 0.0, 1.0, -1.0)
    return np.sqrt(best) * sign


def adjacent_segment_distance2(px: np.ndarray, py: np.ndarray, vx: np.ndarray, vy: np.ndarray) -> np.ndarray:
    """The square of :func:`adjacent_segment_distance` (the same nearer segment, no sign)."""
    dist2 = _segments(px, py, vx, vy)[0]
    return np.minimum(dist2[0], dist2[1])


def polyline_signed_distance(points: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Signed distance (left of the polyline's direction positive) of points (m, 2) to a dense
    polyline (n >= 2, 2): the nearest vertex, then an exact projection onto its two adjacent
    segments (exact whenever the nearest segment touches the nearest vertex, e.g. for a polyline
    whose spacing is small against its radius of curvature and the distance)."""
    points = np.asarray(points, dtype=np.float64)
    px, py = points[:, 0:1], points[:, 1:2]
    d2 = (px - poly[None, :, 0]) ** 2 + (py - poly[None, :, 1]) ** 2
    j = np.argmin(d2, axis=1)
    s1, s2 = np.maximum(j - 1, 0), np.minimum(j, poly.shape[0] - 2)
    idx = np.stack([s1, s1 + 1, s2, s2 + 1])
    return adjacent_segment_distance(points[:, 0], points[:, 1], poly[idx, 0], poly[idx, 1])


def _grid_step(path: ReferencePath, params: RobotParams, spacing: float) -> float:
    """The grid's time step: ``dt`` divided so that samples are at most ``spacing`` apart at the
    reference speed of t = 0."""
    if isinstance(path, CurvaturePath):
        v0 = abs(path.speed)           # its evaluate's speed column, without evaluating
    else:
        v0 = float(abs(np.asarray(path.evaluate(np.zeros(1)))[0, 3]))
    return params.dt / max(1, math.ceil(max(v0, 1e-3) * params.dt / spacing))


class TubeGrid:
    """The dense centreline of one path: samples ``i`` at times ``i h`` (also before t = 0),
    computed on demand and kept (positions, unit tangents)."""

    def __init__(self, path: ReferencePath, params: RobotParams, spacing: float = 0.02) -> None:
        if spacing <= 0:
            raise ValueError(f"spacing must be positive, got {spacing!r}")
        self.path = path
        self.h = _grid_step(path, params, spacing)
        if isinstance(path, CurvaturePath):
            #: Largest |curvature| (1/m) and arc length per sample (m): the certificate's data.
            self.curvature: float = path.max_curvature
            self.arc_step: float = path.speed * self.h
        else:
            self.curvature, self.arc_step = math.inf, math.nan
        self.i0 = 0
        self.xy = np.zeros((0, 2))
        self.tangent = np.zeros((0, 3))       # cos, sin of the heading; curvature

    @property
    def stop(self) -> int:
        """One past the last sample index held."""
        return self.i0 + len(self.xy)

    def ensure(self, i_lo: int, i_hi: int) -> bool:
        """Hold samples ``i_lo .. i_hi - 1`` (growing ahead geometrically); True if anything was
        added. Each sample is the same whenever it is computed."""
        if len(self.xy) and i_lo >= self.i0 and i_hi <= self.stop:
            return False
        if not len(self.xy):
            lo, hi = i_lo - (i_hi - i_lo) // 4, i_hi + (i_hi - i_lo) // 2
            self.i0, self.xy, self.tangent = lo, *self._samples(lo, hi)
            return True
        lo = min(i_lo, self.i0 - len(self.xy) // 2) if i_lo < self.i0 else self.i0
        hi = max(i_hi, self.stop + len(self.xy)) if i_hi > self.stop else self.stop
        parts = [(self.xy, self.tangent)]
        if lo < self.i0:
            parts.insert(0, self._samples(lo, self.i0))
        if hi > self.stop:
            parts.append(self._samples(self.stop, hi))
        self.i0 = lo
        self.xy = np.concatenate([p[0] for p in parts])
        self.tangent = np.concatenate([p[1] for p in parts])
        return True

    def _samples(self, lo: int, hi: int) -> tuple[np.ndarray, np.ndarray]:
        """Positions (n, 2) and unit tangents with curvature ``(cos, sin, kappa)`` (n, 3)."""
        ev = np.asarray(self.path.evaluate(np.arange(lo, hi, dtype=np.float64) * self.h), dtype=np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            kappa = np.where(ev[:, 3] != 0.0, ev[:, 4] / ev[:, 3], 0.0)
        return ev[:, :2].copy(), np.stack([np.cos(ev[:, 2]), np.sin(ev[:, 2]), kappa], axis=1)

    def window(self, t: float, v_ref: float, e_lon: float, e_lat: float, reach: float) -> tuple[int, int]:
        """Sample range ``[a, b]`` (inclusive) around reference time ``t`` covering the body's reach
        (extended by the errors; at most :data:`MAX_WINDOW` samples either side); held on return."""
        a, b = window_bounds(t, v_ref, e_lon, e_lat, reach, self.h, SCALAR)
        self.ensure(a, b + 1)
        return a, b


def window_bounds(t: Any, v_ref: Any, e_lon: Any, e_lat: Any, reach: float, h: Any,
                  be: Backend = ARRAY) -> tuple[Any, Any]:
    """The window ``[ic - w, ic + w]`` of grid samples (per robot on the array backend): ``ic`` the
    sample of time ``t``, ``w`` covering ``reach + |e_lon| + |e_lat| + 0.2`` m at the reference
    speed (at most :data:`MAX_WINDOW`)."""
    span = reach + abs(e_lon) + abs(e_lat) + 0.2
    w = be.minimum(be.ceil_int(span / (be.maximum(abs(v_ref), 1e-3) * h)), MAX_WINDOW)
    ic = be.round_int(t / h)
    return ic - w, ic + w


class TubeStack:
    """Several :class:`TubeGrid` stacked into padded arrays for vectorised gathers: row ``r`` holds
    sample ``i`` of its grid at column ``i - i0[r]`` of ``z`` (the points as complex numbers
    ``x + iy``) and ``tangent`` (the unit tangents), each ``(rows, capacity)``; with the
    certificate's tables of each row's path (:func:`certificate_tables`)."""

    def __init__(self, n: int) -> None:
        self.grids: list[TubeGrid | None] = [None] * n
        self.capacity = 1
        self.z = np.zeros((n, 1), dtype=complex)
        self.tangent = np.zeros((n, 1), dtype=complex)
        self.kappa = np.zeros((n, 1))
        self.i0 = np.zeros(n, dtype=np.int64)
        self.stop = np.zeros(n, dtype=np.int64)
        self.h = np.ones(n)
        self.certifiable = np.zeros(n, dtype=bool)
        self.quarter = np.zeros(n, dtype=np.int64)
        self.curvature = np.full(n, 1e-12)
        self.inv_arc_step = np.zeros(n)
        self.tables = np.zeros((n, 3, TABLE_WIDTH))

    def set(self, r: int, grid: TubeGrid | None) -> None:
        """Row ``r`` holds ``grid`` (None: unused)."""
        self.grids[r] = grid
        if grid is not None:
            self.h[r] = grid.h
            ok, K, quarter, tables = certificate_tables(grid.curvature, grid.arc_step)
            self.certifiable[r], self.curvature[r], self.quarter[r] = ok, K, quarter
            self.inv_arc_step[r] = 1.0 / grid.arc_step if ok else 0.0
            self.tables[r] = tables
            self._copy(r)

    def rows_xy(self, r: int, lo: int, hi: int) -> np.ndarray:
        """Samples ``lo .. hi - 1`` (indices of the grid) of row ``r`` as (n, 2) points."""
        a, b = lo - int(self.i0[r]), hi - int(self.i0[r])
        return np.stack([self.z[r, a:b].real, self.z[r, a:b].imag], axis=1)

    def _copy(self, r: int) -> None:
        grid = self.grids[r]
        assert grid is not None
        n = len(grid.xy)
        if n > self.capacity:
            self.capacity = max(n, 2 * self.capacity)
            for name in ("z", "tangent", "kappa"):
                old = getattr(self, name)
                new = np.zeros((old.shape[0], self.capacity), dtype=old.dtype)
                new[:, :old.shape[1]] = old
                setattr(self, name, new)
        self.z[r, :n].real, self.z[r, :n].imag = grid.xy[:, 0], grid.xy[:, 1]
        self.tangent[r, :n].real, self.tangent[r, :n].imag = grid.tangent[:, 0], grid.tangent[:, 1]
        self.kappa[r, :n] = grid.tangent[:, 2]
        self.i0[r] = grid.i0
        self.stop[r] = grid.stop

    def ensure(self, rows: np.ndarray, a: np.ndarray, b: np.ndarray) -> None:
        """Every row of ``rows`` holds its samples ``a .. b`` (Python per row only where a grid grows)."""
        for j in np.flatnonzero((a < self.i0[rows]) | (b + 1 > self.stop[rows])).tolist():
            r = int(rows[j])
            grid = self.grids[r]
            assert grid is not None
            grid.ensure(int(a[j]), int(b[j]) + 1)
            self._copy(r)


#: Columns of the certificate's tables: arc offsets of 0, 1, 2 samples.
TABLE_WIDTH = 3


def certificate_tables(curvature: float, arc_step: float) -> tuple[bool, float, int, np.ndarray]:
    """The certificate's data of one path (module docstring): whether it applies, the curvature
    bound ``K`` (at least 1e-12), the samples within a quarter turn, and per arc offset of ``n``
    samples the comparison curve's ``sin(K sigma)/K``, ``2 sin²(K sigma/2)/K`` and
    ``tan(min(K sigma, pi/2))`` (3, :data:`TABLE_WIDTH`)."""
    tables = np.zeros((3, TABLE_WIDTH))
    if not (math.isfinite(curvature) and math.isfinite(arc_step) and arc_step > 0):
        return False, 1e-12, 0, tables
    K = max(curvature, 1e-12)
    quarter = int(min(math.floor(0.5 * math.pi / (K * arc_step)), 2 * MAX_WINDOW + 1))
    u = (K * arc_step) * np.arange(TABLE_WIDTH)
    tables[0] = np.sin(u) / K
    tables[1] = 2.0 * np.sin(0.5 * u) ** 2 / K
    tables[2] = np.tan(np.minimum(u, 0.5 * math.pi))
    return True, K, quarter, tables


def outline_points(x: np.ndarray, y: np.ndarray, theta: np.ndarray, local: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
    """Global outline points ``(R, P)`` x and y of bodies at ``(x, y, theta)`` (R,), from the
    body-frame outline ``local`` (P, 2)."""
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    return (x[:, None] + local[None, :, 0] * c - local[None, :, 1] * s,
            y[:, None] + local[None, :, 0] * s + local[None, :, 1] * c)


def window_clearance(points: np.ndarray, grid_xy: np.ndarray, aisle_width: float) -> float:
    """The definition on one window: ``W_aisle/2 - max |d|`` of the outline ``points`` (P, 2) to
    the window's polyline ``grid_xy`` (n, 2) (:func:`polyline_signed_distance`), every vertex
    scanned."""
    points = np.asarray(points, dtype=np.float64)
    px, py = points[:, 0:1], points[:, 1:2]
    d2 = (px - grid_xy[None, :, 0]) ** 2 + (py - grid_xy[None, :, 1]) ** 2
    j = np.argmin(d2, axis=1)
    s1, s2 = np.maximum(j - 1, 0), np.minimum(j, grid_xy.shape[0] - 2)
    idx = np.stack([s1, s1 + 1, s2, s2 + 1])
    best = adjacent_segment_distance2(points[:, 0], points[:, 1], grid_xy[idx, 0], grid_xy[idx, 1])
    return float(0.5 * aisle_width - math.sqrt(best.max()))


def tube_clearance(stack: TubeStack, rows: np.ndarray, x: np.ndarray, y: np.ndarray, theta: np.ndarray,
                   t: np.ndarray, v_ref: np.ndarray, e_lon: np.ndarray, e_lat: np.ndarray,
                   local: np.ndarray, reach: float, aisle_width: float) -> np.ndarray:
    """Clearance ``W_aisle/2 - max |d|`` (R,) of the bodies of robots ``rows`` of ``stack`` (module
    docstring); the other arguments are per robot (R,), ``local`` the body-frame outline (P, 2)."""
    rows = np.asarray(rows, dtype=np.int64)
    h = stack.h[rows]
    a, b = window_bounds(t, v_ref, e_lon, e_lat, reach, h)
    stack.ensure(rows, a, b)
    px, py = outline_points(x, y, theta, local)
    d2, ok = _certified_search(stack, rows, a, b, px, py, t, h, e_lon)
    out = 0.5 * aisle_width - np.sqrt(d2.max(axis=1))
    for j in np.flatnonzero(~ok).tolist():          # not certified: every vertex of the window
        r = int(rows[j])
        out[j] = window_clearance(np.stack([px[j], py[j]], axis=1),
                                  stack.rows_xy(r, int(a[j]), int(b[j]) + 1), aisle_width)
    return out


def _certified_search(stack: TubeStack, rows: np.ndarray, a: np.ndarray, b: np.ndarray, px: np.ndarray,
                      py: np.ndarray, t: np.ndarray, h: np.ndarray, e_lon: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Squared distances (R, P) to the segments of the nearest vertices, and per robot whether
    every point's vertex is certified (module docstring)."""
    j, ok = nearest_vertices(stack, rows, a, b, px, py, t, h, e_lon)
    Z = stack.z.reshape(-1)
    base = (rows * stack.capacity - stack.i0[rows])[:, None]
    lo, hi = a[:, None] + base, b[:, None] + base
    j = j + base
    s1, s2 = np.maximum(j - 1, lo), np.minimum(j, hi - 1)
    v = Z.take(np.stack([s1, s1 + 1, s2, s2 + 1]))
    return adjacent_segment_distance2(px, py, v.real, v.imag), ok


def nearest_vertices(stack: TubeStack, rows: np.ndarray, a: np.ndarray, b: np.ndarray, px: np.ndarray,
                     py: np.ndarray, t: np.ndarray, h: np.ndarray, e_lon: np.ndarray | None = None
                     ) -> tuple[np.ndarray, np.ndarray]:
    """Per outline point ``(px, py)`` (R, P) of robots ``rows`` the grid index of its nearest
    vertex in the window ``a .. b`` (the first on a tie), and per robot whether every one is
    certified (module docstring; where not, the indices are a local minimum only). The search
    starts at the reference sample of time ``t`` moved by the robot's along-track error ``e_lon``."""
    Z, T, kappa = stack.z.reshape(-1), stack.tangent.reshape(-1), stack.kappa.reshape(-1)
    base = rows * stack.capacity - stack.i0[rows]
    lo, hi = (a + base)[:, None], (b + base)[:, None]      # the window, as flat indices of the stack
    certifiable = stack.certifiable[rows]
    K = stack.curvature[rows][:, None]
    quarter = stack.quarter[rows][:, None]
    pz = np.empty(px.shape, dtype=complex)
    pz.real, pz.imag = px, py
    # candidate: Newton steps to the foot on the path (the squared distance's second derivative
    # 1 - kappa y in the tangent frame, floored), from the reference sample
    inv_step = stack.inv_arc_step[rows][:, None]
    start = np.rint(t / h) + (0.0 if e_lon is None else np.rint(e_lon * inv_step[:, 0]))
    j = np.minimum(np.maximum(start.astype(np.int64) + base, lo[:, 0]), hi[:, 0])[:, None]
    for _ in range(NEWTON_STEPS):
        q = (pz - Z.take(j)) * T.take(j).conj()
        move = q.real / np.maximum(1.0 - kappa.take(j) * q.imag, 0.2)
        j = np.minimum(np.maximum(j + np.rint(move * inv_step).astype(np.int64), lo), hi)
    # descent to the nearest of each vertex and its two neighbours, until none moves
    j = np.broadcast_to(j, px.shape)
    step3 = np.array([-1, 0, 1])[:, None, None]
    for _ in range(MAX_DESCENT):
        idx = np.minimum(np.maximum(j + step3, lo), hi)
        dz = pz - Z.take(idx)
        d2 = dz.real ** 2 + dz.imag ** 2
        pick = d2.argmin(axis=0)                  # the first nearest: the lower index on a tie
        nearest = np.where(pick == 0, idx[0], np.where(pick == 2, idx[2], j))
        moved = nearest != j
        j = nearest
        if not moved.any():
            break
    settled = ~moved.any(axis=1)                  # robots whose points all stopped at a minimum
    f = d2[1]
    q = dz[1] * T.take(j).conj()                  # the points in the candidates' tangent frames
    ok = certifiable & settled & _certify(q.real, np.abs(q.imag), j, lo, hi, f, K, quarter,
                                          stack.tables[rows])
    ok &= _far_vertices_clear(Z, pz, j, lo, hi, quarter, f, ok)
    return j - base[:, None], ok


def _certify(xp: np.ndarray, yp: np.ndarray, j: np.ndarray, lo: np.ndarray, hi: np.ndarray, f: np.ndarray,
             K: np.ndarray, quarter: np.ndarray, tables: np.ndarray) -> np.ndarray:
    """Per robot: no vertex within a quarter turn of a point's candidate ``j`` (``quarter``
    samples) and in the window but for the candidate's neighbours is nearer to the point than
    ``f``; ``(xp, yp)`` the points in the candidates' tangent frames (``yp >= 0``), ``K`` the
    curvature bound, ``tables`` the rows' :func:`certificate_tables`."""
    bound = 1.0 - K * yp
    along, sag, tan = tables[:, 0, 2:3], tables[:, 1, 2:3], tables[:, 2, 2:3]    # two samples on
    side = np.stack([xp, -xp])                  # ahead of the candidate, and behind it mirrored
    outside = np.stack([j + 2 <= hi, j - 2 >= lo]) & (quarter >= 2)
    lower = np.maximum(along - side, 0.0) ** 2 + np.maximum(yp - sag, 0.0) ** 2
    # past the foot: u >= atan2(K x, 1 - K |y|), i.e. K x <= (1 - K |y|) tan(u)
    clear = (K * side <= bound * tan) & (along >= side) & (lower > f * (1.0 + _REL_MARGIN) + _ABS_MARGIN)
    return ((bound > 0.0) & (clear | ~outside).all(axis=0)).all(axis=1)


def _far_vertices_clear(Z: np.ndarray, pz: np.ndarray, j: np.ndarray, lo: np.ndarray, hi: np.ndarray,
                        quarter: np.ndarray, f: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """Per robot: no vertex of the window more than a quarter turn from some point's candidate is
    nearer to any point than that point's candidate (True where there is none). Bound: a vertex
    at distance D from the centre of the points' bounding circle (radius rho) is at least
    D - rho from each point."""
    out = np.ones(len(j), dtype=bool)
    if (quarter[:, 0] >= hi[:, 0] - lo[:, 0]).all():
        return out                              # every window within a quarter turn of any vertex
    far_hi = (j + quarter).min(axis=1)          # beyond, some point's quarter turn ends
    far_lo = (j - quarter).max(axis=1)
    has_far = ok & ((far_hi < hi[:, 0]) | (far_lo > lo[:, 0]))
    if not has_far.any():
        return out
    rs = np.flatnonzero(has_far)
    p = pz[rs]
    centre = (0.5 * (p.real.max(axis=1) + p.real.min(axis=1))
              + 0.5j * (p.imag.max(axis=1) + p.imag.min(axis=1)))
    rho = np.abs(p - centre[:, None]).max(axis=1)
    a, b = lo[rs, 0], hi[rs, 0]
    idx = a[:, None] + np.arange(int((b - a).max()) + 1)
    inside = (idx <= b[:, None]) & ((idx > far_hi[rs, None]) | (idx < far_lo[rs, None]))
    D = np.where(inside, np.abs(Z.take(np.minimum(idx, b[:, None])) - centre[:, None]), np.inf)
    reach = np.sqrt(f[rs].max(axis=1)) * (1.0 + _REL_MARGIN) + _ABS_MARGIN + rho * (1.0 + _REL_MARGIN)
    out[rs] = D.min(axis=1) > reach
    return out


def straight_clearance(x: Any, y: Any, theta: Any, x0: Any, y0: Any, heading: Any, params: RobotParams,
                       be: Any) -> Any:
    """Clearance of the body to straight walls at ``±W_aisle/2`` from the line through ``(x0, y0)``
    with direction ``heading`` (floats or arrays on backend ``be``): ``W_aisle/2`` minus the
    corners' largest |lateral offset|, ``|e_lat| + L/2 |sin(theta - heading)| + W/2 |cos(...)|``."""
    e = -(x - x0) * be.sin(heading) + (y - y0) * be.cos(heading)
    d = theta - heading
    reach = abs(e) + 0.5 * params.robot_length * abs(be.sin(d)) + 0.5 * params.robot_width * abs(be.cos(d))
    return 0.5 * params.aisle_width - reach


def circle_clearance(x: Any, y: Any, theta: Any, cx: Any, cy: Any, radius: Any, params: RobotParams,
                     be: Any) -> Any:
    """Clearance of the body in a circular aisle of centreline radius ``radius`` about ``(cx, cy)``
    (floats or arrays on backend ``be``): the outer wall against the farthest corner, the inner
    wall against the nearest edge point; assumes the centre of curvature is not inside the body.

    In the body frame, where the centre of curvature is at (u, w), the farthest corner is at
    squared distance u² + w² + (l² + W²)/4 + l|u| + W|w| (l = length, W = width) and the nearest
    edge point at the distance from (u, w) to the rectangle's boundary."""
    c, s = be.cos(theta), be.sin(theta)
    qx, qy = cx - x, cy - y
    u, w = qx * c + qy * s, -qx * s + qy * c
    hl, hw = 0.5 * params.robot_length, 0.5 * params.robot_width
    au, aw = abs(u), abs(w)
    far = be.sqrt(u * u + w * w + hl * hl + hw * hw + 2.0 * (hl * au + hw * aw))
    inside = (au <= hl) & (aw <= hw)
    near = be.where(inside, be.minimum(hl - au, hw - aw),
                    be.hypot(be.maximum(au - hl, 0.0), be.maximum(aw - hw, 0.0)))
    half = 0.5 * params.aisle_width
    return be.minimum(radius + half - far, near - (radius - half))
