"""Observation layout of ``CorridorTracking-v0``: its names, sizes, encoding and decoding.

One observation is a header followed by ``horizon + 1`` preview rows ``i = 0 .. horizon`` (the
NMPC needs ``X_ref,0 .. X_ref,N_p``), flattened, float32.

* ``obs_frame="global"`` (:data:`GLOBAL_HEADER`, 6 entries): theta (wrapped into (-pi, pi]), v,
  omega, e_lat, e_lon, e_psi; each preview row (:data:`PREVIEW_COLUMNS`) holds
  ``x_ref - x, y_ref - y, theta_ref - theta`` (unwrapped), ``v_ref, omega_ref`` and the
  feed-forward torques ``tau_r,ref, tau_l,ref`` (N·m). The dynamics are translation invariant, so
  a controller acting on this observation alone solves the problem of the global state
  (:func:`decode_global` gives it back).
* ``obs_frame="robot"`` (:data:`ROBOT_HEADER`, 7 entries, for RL): cos theta, sin theta, v, omega,
  e_lat, e_lon, e_psi; each preview row holds dx, dy rotated into the body frame,
  ``wrap(theta_ref - theta)``, v_ref, omega_ref and the torques divided by the torque limit.

The env (:class:`corridor_env.env.CorridorTrackingEnv`) builds its observations with
:class:`ObservationEncoder`; the NMPC and Kanayama controllers read them with
:func:`decode_global`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np

from corridor_env.backends import ARRAY
from corridor_env.geometry import wrap_angle_of, wrap_angle_scalar

#: Entries of the observation header, before the preview rows (``obs_frame="global"``).
GLOBAL_HEADER = ("theta", "v", "omega", "e_lat", "e_lon", "e_psi")
#: Entries of the observation header for ``obs_frame="robot"``.
ROBOT_HEADER = ("cos_theta", "sin_theta", "v", "omega", "e_lat", "e_lon", "e_psi")
#: Columns of one preview row (``obs_frame="global"``; ``"robot"`` rotates dx, dy into the body
#: frame, wraps dtheta and divides the torques by the torque limit).
PREVIEW_COLUMNS = ("dx_ref", "dy_ref", "dtheta_ref", "v_ref", "omega_ref", "tau_r_ref", "tau_l_ref")
OBS_FRAMES = ("global", "robot")
#: Length of one preview row.
ROW_SIZE = len(PREVIEW_COLUMNS)
#: Length of the global observation header.
GLOBAL_HEADER_SIZE = len(GLOBAL_HEADER)


def _check_frame(obs_frame: str) -> None:
    if obs_frame not in OBS_FRAMES:
        raise ValueError(f"obs_frame must be one of {OBS_FRAMES}, got {obs_frame!r}")


def header_names(obs_frame: str) -> tuple[str, ...]:
    """The header entries of ``obs_frame`` (:data:`GLOBAL_HEADER` or :data:`ROBOT_HEADER`)."""
    _check_frame(obs_frame)
    return GLOBAL_HEADER if obs_frame == "global" else ROBOT_HEADER


def header_size(obs_frame: str) -> int:
    """Number of header entries of ``obs_frame``."""
    return len(header_names(obs_frame))


def obs_size(obs_frame: str, horizon: int) -> int:
    """Length of one observation: header plus ``horizon + 1`` preview rows."""
    return header_size(obs_frame) + (int(horizon) + 1) * ROW_SIZE


class GlobalObservation(NamedTuple):
    """A decoded global-frame observation; ``rows`` is a view (n, 7) of the preview rows."""

    theta: float
    v: float
    omega: float
    rows: np.ndarray


def decode_global(obs: np.ndarray, n_rows: int | None = None) -> GlobalObservation:
    """(theta, v, omega, preview rows) of one global-frame observation ``(dim,)``.

    ``rows`` are the first ``n_rows`` preview rows (default: all), a view into ``obs`` with the
    columns of :data:`PREVIEW_COLUMNS`; ``rows[i, :3] + (0, 0, theta)`` is the reference sample
    i relative to the robot's position, in the global frame.
    """
    n = (len(obs) - GLOBAL_HEADER_SIZE) // ROW_SIZE if n_rows is None else int(n_rows)
    rows = obs[GLOBAL_HEADER_SIZE:GLOBAL_HEADER_SIZE + n * ROW_SIZE].reshape(n, ROW_SIZE)
    return GlobalObservation(float(obs[0]), float(obs[1]), float(obs[2]), rows)


class ObservationEncoder:
    """Builds observations of one frame and horizon into preallocated float64 buffers.

    Per call only in-place ufuncs run on the buffers, then one cast to float32 (the arithmetic
    of the straightforward row-wise version, without per-step temporaries).
    """

    def __init__(self, obs_frame: str, horizon: int, torque_limit: float) -> None:
        self.obs_frame = obs_frame
        self.horizon = int(horizon)
        self.torque_limit = float(torque_limit)
        self.header_size = header_size(obs_frame)
        self.size = obs_size(obs_frame, self.horizon)
        n = self.horizon + 1
        self._full = np.empty(self.size)
        self._head = self._full[:self.header_size]
        self._rows = self._full[self.header_size:].reshape(n, ROW_SIZE)
        self._cols = (self._rows[:, 0], self._rows[:, 1], self._rows[:, 2], np.empty(n), np.empty(n))

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle and deep-copy through the constructor: the buffers' views would not survive
        (a copied view is an array of its own), and their contents are scratch."""
        return (type(self), (self.obs_frame, self.horizon, self.torque_limit))

    def prepare_rows(self, ref_rows: np.ndarray) -> np.ndarray:
        """Global reference rows ``(n, 7)`` ``[x, y, theta, v, omega, tau_r, tau_l]_ref`` as
        :meth:`encode` takes them (a copy; ``"robot"``: torques divided by the torque limit).
        Independent of the state, so a caller can prepare a whole reference once."""
        rows = np.array(ref_rows, dtype=np.float64)
        if self.obs_frame == "robot":
            rows[:, 5:] /= self.torque_limit
        return rows

    def encode(self, state: Sequence[float], errors: Sequence[float], rows: np.ndarray
               ) -> np.ndarray:
        """The observation (float32) of ``state`` = (x, y, theta, v, omega) with tracking
        ``errors`` = (e_lat, e_lon, e_psi) and the reference rows ``(horizon + 1, 7)`` of samples
        k .. k + horizon, prepared by :meth:`prepare_rows`."""
        x, y, th, v, w = state
        e_lat, e_lon, e_psi = errors
        self._rows[:] = rows
        dx, dy, dth, t0, t1 = self._cols
        dx -= x
        dy -= y
        dth -= th
        if self.obs_frame == "global":
            self._head[:] = (wrap_angle_scalar(th), v, w, e_lat, e_lon, e_psi)
        else:
            c, s = math.cos(th), math.sin(th)
            to_robot_frame(dx, dy, dth, t0, t1, c, s)
            self._head[:] = (c, s, v, w, e_lat, e_lon, e_psi)
        return self._full.astype(np.float32)

    def encode_batch(self, state: Sequence[np.ndarray], errors: Sequence[np.ndarray], rows: np.ndarray
                     ) -> np.ndarray:
        """:meth:`encode` of many robots at once (the same arithmetic): ``state`` five arrays (n,),
        ``errors`` three, ``rows`` ``(n, horizon + 1, 7)`` prepared rows (overwritten); returns
        ``(n, size)`` float32."""
        x, y, th, v, w = state
        out = np.empty((len(x), self.size))
        head, body = out[:, :self.header_size], out[:, self.header_size:].reshape(rows.shape)
        np.subtract(rows[:, :, 0], x[:, None], out=rows[:, :, 0])
        np.subtract(rows[:, :, 1], y[:, None], out=rows[:, :, 1])
        np.subtract(rows[:, :, 2], th[:, None], out=rows[:, :, 2])
        if self.obs_frame == "global":
            head[:, 0] = wrap_angle_of(th, ARRAY)
            head[:, 1], head[:, 2] = v, w
            head[:, 3], head[:, 4], head[:, 5] = errors
        else:
            c, s = np.cos(th), np.sin(th)
            dx, dy, dth = rows[:, :, 0], rows[:, :, 1], rows[:, :, 2]
            t0, t1 = np.empty(dx.shape), np.empty(dx.shape)
            to_robot_frame(dx, dy, dth, t0, t1, c[:, None], s[:, None])
            head[:, 0], head[:, 1], head[:, 2], head[:, 3] = c, s, v, w
            head[:, 4], head[:, 5], head[:, 6] = errors
        body[:] = rows
        return out.astype(np.float32)


def to_robot_frame(dx: np.ndarray, dy: np.ndarray, dth: np.ndarray, t0: np.ndarray, t1: np.ndarray,
                   c: Any, s: Any) -> None:
    """In place: rotate the preview offsets ``(dx, dy)`` into the body frame of heading
    ``(cos, sin) = (c, s)`` and wrap ``dth`` into (-pi, pi] (``t0``, ``t1``: scratch of dx's shape)."""
    np.multiply(dx, c, out=t0)
    np.multiply(dx, -s, out=t1)
    np.multiply(dy, s, out=dx)
    dx += t0                                  # c dx + s dy
    dy *= c
    dy += t1                                  # -s dx + c dy
    np.subtract(np.pi, dth, out=dth)          # wrap into (-pi, pi]
    np.mod(dth, 2.0 * np.pi, out=dth)
    np.subtract(np.pi, dth, out=dth)


def encode_observation(obs_frame: str, state: Sequence[float], errors: Sequence[float],
                       ref_rows: Any, torque_limit: float) -> np.ndarray:
    """One observation (float32) of ``obs_frame`` from the global state, the tracking errors and
    the global reference rows ``(n, 7)`` (horizon ``n - 1``); see :class:`ObservationEncoder`."""
    rows = np.asarray(ref_rows, dtype=np.float64)
    if rows.ndim != 2 or rows.shape[1] != ROW_SIZE or len(rows) < 1:
        raise ValueError(f"ref_rows must have shape (n, {ROW_SIZE}) with n >= 1, got {rows.shape}")
    enc = ObservationEncoder(obs_frame, len(rows) - 1, torque_limit)
    return enc.encode([float(s) for s in state], [float(e) for e in errors], enc.prepare_rows(rows))


def convert_observations(batch: np.ndarray, src_frame: str, src_horizon: int, dst_frame: str,
                         dst_horizon: int, torque_limit: float) -> np.ndarray:
    """Observations ``(n, obs_size(src_frame, src_horizon))`` re-expressed in ``dst_frame`` with the
    first ``dst_horizon + 1`` preview rows, float32 (as the env would have built them, up to
    float32 round-off of the source).

    Supported: global -> robot, global -> global and robot -> robot (fewer rows). Robot -> global
    raises ValueError: the robot frame wraps the heading differences, the global frame does not.
    Non-finite entries propagate (the controllers' own fallback handles them)."""
    _check_frame(src_frame)
    _check_frame(dst_frame)
    if dst_horizon > src_horizon:
        raise ValueError(f"dst_horizon {dst_horizon} exceeds the source's {src_horizon}")
    if src_frame == "robot" and dst_frame == "global":
        raise ValueError("cannot convert robot-frame observations to the global frame")
    b = np.asarray(batch, dtype=np.float64)
    n = len(b)
    hs = header_size(src_frame)
    rows = b[:, hs:].reshape(n, src_horizon + 1, ROW_SIZE)[:, :dst_horizon + 1].copy()
    if src_frame == dst_frame:
        head = b[:, :hs]
        out = np.concatenate([head, rows.reshape(n, -1)], axis=1)
        return out.astype(np.float32)
    theta, v, w = b[:, 0], b[:, 1], b[:, 2]
    errors = b[:, 3:6]
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    dx, dy = rows[:, :, 0].copy(), rows[:, :, 1].copy()
    rows[:, :, 0] = c * dx + s * dy
    rows[:, :, 1] = -s * dx + c * dy
    rows[:, :, 2] = np.pi - np.mod(np.pi - rows[:, :, 2], 2.0 * np.pi)
    rows[:, :, 5:] /= float(torque_limit)
    head = np.column_stack([c[:, 0], s[:, 0], v, w, errors])
    return np.concatenate([head, rows.reshape(n, -1)], axis=1).astype(np.float32)
