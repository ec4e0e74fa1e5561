"""The discrete model [1.19]: CasADi function == numpy fast path, the step by hand, [1.16] vs [1.14-1.15]."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from corridor_env import dynamics
from corridor_env.params import RobotParams

finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)
angle = st.floats(min_value=-20.0, max_value=20.0, allow_nan=False)
states = st.tuples(finite, finite, angle, st.floats(-5, 5), st.floats(-5, 5)).map(np.array)
torques = st.tuples(st.floats(-100, 100), st.floats(-100, 100)).map(np.array)
params = st.builds(
    RobotParams,
    mass=st.floats(1.0, 1e3), inertia=st.floats(0.1, 500.0), wheel_radius=st.floats(0.01, 1.0),
    half_track=st.floats(0.05, 2.0), dt=st.floats(1e-3, 0.5), torque_limit=st.floats(0.1, 100.0),
)
SETTINGS = settings(max_examples=60, deadline=None)

# One function per parameter set is enough; building it is the slow part.
_F_CACHE: dict[RobotParams, ca.Function] = {}


def _casadi_step(X: np.ndarray, tau: np.ndarray, p: RobotParams) -> np.ndarray:
    if p not in _F_CACHE:
        _F_CACHE[p] = dynamics.casadi_dynamics(p)
    return np.asarray(_F_CACHE[p](X, tau)).reshape(-1)


def _by_hand(X: np.ndarray, tau: np.ndarray, p: RobotParams) -> np.ndarray:
    """[1.19] typed in from the paper (docs/formulation.md §1), independently of corridor_env.dynamics."""
    x, y, th, v, w = X
    tr, tl = tau
    T, m, I, r, L = p.dt, p.mass, p.inertia, p.wheel_radius, p.half_track
    return np.array([
        x + T * v * math.cos(th),
        y + T * v * math.sin(th),
        th + T * w,
        v + T * (tr + tl) / (m * r),
        w + T * L * (tr - tl) / (I * r),
    ])


@SETTINGS
@given(states, torques)
def test_casadi_equals_numpy_default_params(X, tau):
    p = RobotParams()
    np.testing.assert_allclose(_casadi_step(X, tau, p), dynamics.step(X, tau, p), rtol=1e-13, atol=1e-12)


@settings(max_examples=15, deadline=None)
@given(states, torques, params)
def test_casadi_equals_numpy_random_params(X, tau, p):
    np.testing.assert_allclose(_casadi_step(X, tau, p), dynamics.step(X, tau, p), rtol=1e-13, atol=1e-12)


def test_casadi_mx_and_symbolic_graph():
    p = RobotParams()
    f_mx = dynamics.casadi_dynamics(p, symbolic=ca.MX)
    X, tau = np.array([1.0, -2.0, 0.7, 0.4, -0.1]), np.array([3.0, -1.0])
    np.testing.assert_allclose(np.asarray(f_mx(X, tau)).reshape(-1), dynamics.step(X, tau, p), rtol=1e-14)
    f = dynamics.casadi_dynamics(p)
    assert f.size_in(0) == (5, 1) and f.size_in(1) == (2, 1) and f.size_out(0) == (5, 1)
    # the model is affine in tau: the Jacobian wrt tau is constant [0, 0, 0, B]
    Xs, taus = ca.MX.sym("X", 5), ca.MX.sym("tau", 2)
    J = ca.Function("J", [Xs, taus], [ca.jacobian(f(Xs, taus), taus)])
    B = np.asarray(J(X, tau))
    T, m, I, r, L = p.dt, p.mass, p.inertia, p.wheel_radius, p.half_track
    np.testing.assert_allclose(B, [[0, 0], [0, 0], [0, 0], [T / (m * r)] * 2,
                                   [T * L / (I * r), -T * L / (I * r)]], rtol=1e-14)


@SETTINGS
@given(states, torques, params)
def test_step_matches_eq_1_19_by_hand(X, tau, p):
    np.testing.assert_allclose(dynamics.step(X, tau, p), _by_hand(X, tau, p), rtol=1e-13, atol=1e-12)


def test_step_numbers_by_hand():
    """One step with the paper's parameters, worked out on paper."""
    p = RobotParams()
    X = np.array([1.0, 2.0, math.pi / 2, 0.5, 0.2])
    tau = np.array([10.0, 6.0])
    # x: 1 + 0.05*0.5*cos(pi/2) = 1; y: 2 + 0.05*0.5 = 2.025; theta: pi/2 + 0.01
    # v: 0.5 + 0.05*16/(200*0.1) = 0.54; omega: 0.2 + 0.05*0.4*4/(59.33*0.1) = 0.2 + 0.08/5.933
    expected = [1.0, 2.025, math.pi / 2 + 0.01, 0.54, 0.2 + 0.08 / 5.933]
    np.testing.assert_allclose(dynamics.step(X, tau, p), expected, rtol=1e-12, atol=1e-15)


def test_step_does_not_mutate_inputs_and_returns_float64():
    p = RobotParams()
    X = np.array([0.0, 0.0, 0.3, 1.0, 0.1])
    tau = np.array([1.0, 2.0])
    X0, t0 = X.copy(), tau.copy()
    out = dynamics.step(X, tau, p)
    np.testing.assert_array_equal(X, X0)
    np.testing.assert_array_equal(tau, t0)
    assert out.shape == (5,) and out.dtype == np.float64


@SETTINGS
@given(st.floats(-5, 5), st.floats(-5, 5), params)
def test_inverse_dynamics_inverts_forward_dynamics(v_dot, w_dot, p):
    tau = dynamics.inverse_dynamics(v_dot, w_dot, p)
    assert tau.shape == (2,)
    # tau_r +- tau_l cancel when one term dominates: round-off scales with both terms
    lin, rot = p.mass * abs(v_dot), p.inertia / p.half_track * abs(w_dot)
    tol_tau = 1e-14 * p.wheel_radius * (lin + rot) + 1e-300
    # [1.14-1.15]: m v_dot = (tau_r + tau_l)/r, I w_dot = L (tau_r - tau_l)/r
    assert abs(p.mass * v_dot - (tau[0] + tau[1]) / p.wheel_radius) <= 4 * tol_tau / p.wheel_radius
    assert abs(p.inertia * w_dot - p.half_track * (tau[0] - tau[1]) / p.wheel_radius) <= (
        4 * tol_tau * p.half_track / p.wheel_radius)
    # through the discrete model: (v+ - v)/T_s = v_dot, (w+ - w)/T_s = w_dot
    d = dynamics.derivatives([0.0, 0.0, 0.0, 0.0, 0.0], tau, p, math.cos, math.sin)
    assert abs(d[3] - v_dot) <= 4 * tol_tau / (p.mass * p.wheel_radius)
    assert abs(d[4] - w_dot) <= 4 * tol_tau * p.half_track / (p.inertia * p.wheel_radius)


def test_inverse_dynamics_by_hand_and_vectorised():
    p = RobotParams()
    # [1.16]: tau_r = r/2 (m v_dot + I/L w_dot), tau_l = r/2 (m v_dot - I/L w_dot)
    tau = dynamics.inverse_dynamics(0.5, 0.1, p)
    np.testing.assert_allclose(tau, [0.05 * (100.0 + 59.33 / 4.0), 0.05 * (100.0 - 59.33 / 4.0)], rtol=1e-14)
    many = dynamics.inverse_dynamics(np.array([0.5, 0.0, -1.0]), np.array([0.1, 0.0, 2.0]), p)
    assert many.shape == (3, 2)
    np.testing.assert_allclose(many[0], tau)
    np.testing.assert_array_equal(many[1], [0.0, 0.0])
