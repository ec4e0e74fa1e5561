"""Tracking-error geometry of docs/formulation.md §2, written once for numpy and CasADi.

Reference heading for the errors [2.6] is the chord between consecutive reference samples by
default (``heading_reference="chord"``); ``"tangent"`` uses the analytic path tangent [3.3]
instead. On a circle the two differ by omega*T_s/2.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from corridor_env.backends import SCALAR, Backend

HEADING_REFERENCES = ("chord", "tangent")


def lateral_error(dx: Any, dy: Any, heading: Any, cos: Callable = np.cos,
                  sin: Callable = np.sin) -> Any:
    """e_lat [2.7] = -(x - x_ref) sin(theta_ref) + (y - y_ref) cos(theta_ref); left is positive.

    ``dx = x - x_ref``, ``dy = y - y_ref``. Works on floats, arrays and CasADi symbols.
    """
    return -dx * sin(heading) + dy * cos(heading)


def longitudinal_error(dx: Any, dy: Any, heading: Any, cos: Callable = np.cos,
                       sin: Callable = np.sin) -> Any:
    """e_lon = (x - x_ref) cos(theta_ref) + (y - y_ref) sin(theta_ref); ahead is positive."""
    return dx * cos(heading) + dy * sin(heading)


def wrap_angle(angle: Any) -> Any:
    """Wrap an angle (scalar or array) into (-pi, pi]."""
    wrapped = np.pi - np.mod(np.pi - np.asarray(angle, dtype=np.float64), 2.0 * np.pi)
    # np.mod rounds a tiny negative argument up to 2*pi, which would give -pi: map it to pi.
    wrapped = np.where(wrapped <= -np.pi, wrapped + 2.0 * np.pi, wrapped)
    return float(wrapped) if np.ndim(wrapped) == 0 else wrapped


def chord_heading(dx: Any, dy: Any, atan2: Callable = np.arctan2) -> Any:
    """Chord heading [2.6] theta_ref,i = atan2(y_{i+1} - y_i, x_{i+1} - x_i) from the chord
    ``dx = x_{i+1} - x_i``, ``dy = y_{i+1} - y_i``. ``atan2`` picks the backend (numpy arrays by
    default, ``math.atan2`` for floats, ``casadi.atan2`` for symbols)."""
    return atan2(dy, dx)


def chord_headings(xy: np.ndarray) -> np.ndarray:
    """theta_ref,i = atan2(y_{i+1} - y_i, x_{i+1} - x_i) for an (n, 2) array; returns (n - 1,)."""
    d = np.diff(np.asarray(xy, dtype=np.float64), axis=0)
    return chord_heading(d[:, 0], d[:, 1])


def tracking_errors(state: np.ndarray, ref_xy: np.ndarray, heading: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(e_lat, e_lon, e_psi) for states (..., >=3), reference points (..., 2), reference headings."""
    state = np.asarray(state, dtype=np.float64)
    ref_xy = np.asarray(ref_xy, dtype=np.float64)
    dx = state[..., 0] - ref_xy[..., 0]
    dy = state[..., 1] - ref_xy[..., 1]
    e_lat = lateral_error(dx, dy, heading)
    e_lon = longitudinal_error(dx, dy, heading)
    e_psi = wrap_angle(state[..., 2] - heading)
    return e_lat, e_lon, e_psi


def tracking_errors_of(x: Any, y: Any, theta: Any, x_ref: Any, y_ref: Any, heading: Any,
           be: Backend = SCALAR) -> tuple[Any, Any, Any]:
    """(e_lat, e_lon, e_psi) [2.6-2.7] on a backend (:mod:`corridor_env.backends`): floats for one
    robot, arrays for many; the one definition both envs evaluate. e_psi is wrapped with
    :func:`wrap_angle_of`."""
    dx = x - x_ref
    dy = y - y_ref
    c = be.cos(heading)
    s = be.sin(heading)
    return -dx * s + dy * c, dx * c + dy * s, wrap_angle_of(theta - heading, be)


def wrap_angle_of(angle: Any, be: Backend = SCALAR) -> Any:
    """Wrap an angle into (-pi, pi] on a backend, with ``fmod`` (the envs' wrap; :func:`wrap_angle`
    is numpy's ``mod`` form of the same map)."""
    wrapped = math.pi - be.fmod(math.pi - angle, 2.0 * math.pi)
    wrapped = be.where(wrapped > math.pi, wrapped - 2.0 * math.pi, wrapped)
    return be.where(wrapped <= -math.pi, wrapped + 2.0 * math.pi, wrapped)


def tracking_errors_scalar(x: float, y: float, theta: float, x_ref: float, y_ref: float,
                           heading: float) -> tuple[float, float, float]:
    """:func:`tracking_errors_of` of one robot (plain floats)."""
    return tracking_errors_of(x, y, theta, x_ref, y_ref, heading)


def wrap_angle_scalar(angle: float) -> float:
    """:func:`wrap_angle_of` of one float into (-pi, pi]."""
    return wrap_angle_of(angle)


def offset_curve(states: np.ndarray, heading: np.ndarray, offset: float) -> np.ndarray:
    """Points (n, 2) of the reference ``states`` (n, >=2) shifted by ``offset`` along the left
    normal of ``heading`` (n,): the corridor band (``±d_safe``) and the aisle walls
    (``±W_aisle/2``) for plots."""
    states = np.asarray(states, dtype=np.float64)
    heading = np.asarray(heading, dtype=np.float64)
    return np.stack([states[:, 0] - offset * np.sin(heading),
                     states[:, 1] + offset * np.cos(heading)], axis=1)
