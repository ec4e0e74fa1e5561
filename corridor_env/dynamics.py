"""The discrete torque-level model of docs/formulation.md §1 [1.19], written once.

``euler_step`` is the single definition of the model. It is evaluated symbolically by CasADi
(:func:`casadi_dynamics`, used by the controllers) and numerically in plain floats
(:func:`step`, the env's fast path). Tests prove both equal on random states and inputs.

State ``X = [x, y, theta, v, omega]``, input ``tau = [tau_r, tau_l]`` (right wheel first).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import casadi as ca
import numpy as np

from corridor_env.params import RobotParams

STATE_DIM = 5
ACTION_DIM = 2
STATE_NAMES = ("x", "y", "theta", "v", "omega")
TORQUE_NAMES = ("tau_r", "tau_l")


def derivatives(
    X: Sequence[Any],
    tau: Sequence[Any],
    p: RobotParams,
    cos: Callable[[Any], Any],
    sin: Callable[[Any], Any],
) -> list[Any]:
    """Continuous-time model [1.1-1.3], [1.14-1.15] on any backend (floats or CasADi symbols).

    Returns ``[x_dot, y_dot, theta_dot, v_dot, omega_dot]``.
    """
    th, v, w = X[2], X[3], X[4]
    tau_r, tau_l = tau[0], tau[1]
    return [
        v * cos(th),
        v * sin(th),
        w,
        (tau_r + tau_l) / (p.mass * p.wheel_radius),
        p.half_track * (tau_r - tau_l) / (p.inertia * p.wheel_radius),
    ]


def euler_step(
    X: Sequence[Any],
    tau: Sequence[Any],
    p: RobotParams,
    cos: Callable[[Any], Any],
    sin: Callable[[Any], Any],
) -> list[Any]:
    """Forward-Euler step [1.19], ``X + T_s * f(X, tau)``, on any backend.

    Returns the next state as a list of five entries.
    """
    dt = p.dt
    return [X[i] + dt * d for i, d in enumerate(derivatives(X, tau, p, cos, sin))]


def casadi_dynamics(p: RobotParams, symbolic: type = ca.SX) -> ca.Function:
    """CasADi function ``f(X, tau) -> X_next`` of the discrete model."""
    X = symbolic.sym("X", STATE_DIM)
    tau = symbolic.sym("tau", ACTION_DIM)
    X_next = ca.vertcat(*euler_step([X[i] for i in range(STATE_DIM)], [tau[0], tau[1]], p,
                                    ca.cos, ca.sin))
    return ca.Function("corridor_dynamics", [X, tau], [X_next], ["X", "tau"], ["X_next"])


def step(X: np.ndarray, tau: np.ndarray, p: RobotParams) -> np.ndarray:
    """Numpy fast path of :func:`euler_step` for one state (shape (5,)) and input (shape (2,))."""
    Xl = X.tolist()
    tl = tau.tolist()
    return np.array(euler_step(Xl, tl, p, math.cos, math.sin), dtype=np.float64)


def inverse_dynamics(v_dot: np.ndarray, omega_dot: np.ndarray, p: RobotParams) -> np.ndarray:
    """Feed-forward torques [1.16] for the accelerations; returns shape (..., 2) as [tau_r, tau_l]."""
    v_dot = np.asarray(v_dot, dtype=np.float64)
    omega_dot = np.asarray(omega_dot, dtype=np.float64)
    lin = p.mass * v_dot
    rot = (p.inertia / p.half_track) * omega_dot
    return 0.5 * p.wheel_radius * np.stack([lin + rot, lin - rot], axis=-1)
