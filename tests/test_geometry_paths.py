"""Error geometry [2.6-2.7], the reference paths of docs/formulation.md §3, the scenarios' initial errors.

Initial errors at reset: the initial state is built from the analytic tangent heading
(docs/formulation.md §3: the
reference point shifted along the left normal of theta_ref(0), heading theta_ref(0) + e_psi,0), while
``info`` measures the errors against the chord heading [2.6]. On a line both headings coincide, so
the errors are exact. On a circle the chord is rotated by omega*T_s/2 from the tangent, so the
measured e_lat is e_lat,0*cos(omega*T_s/2) (within ~1e-4 of e_lat,0; 1.25e-6 for the paper's
circle) and the measured e_psi is exactly e_psi,0 - omega*T_s/2. With ``heading_reference="tangent"``
both are exact.
"""

from __future__ import annotations

import math

import casadi as ca
import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import corridor_env  # noqa: F401
from corridor_env.geometry import (
    chord_headings,
    lateral_error,
    longitudinal_error,
    tracking_errors,
    tracking_errors_scalar,
    wrap_angle,
    wrap_angle_scalar,
)
from corridor_env.params import RobotParams
from corridor_env.paths import CirclePath, LinePath, ReferencePath, WaypointPath, make_path
from corridor_env.scenarios import MULTI_IC_PAIRS, SCENARIOS, get_scenario

SETTINGS = settings(max_examples=80, deadline=None)
coord = st.floats(-100, 100)
heading = st.floats(-10, 10)
offset = st.floats(-5, 5)


# ---------------------------------------------------------------- error geometry
@SETTINGS
@given(coord, coord, heading, offset, offset)
def test_errors_are_coordinates_in_the_path_frame(xr, yr, h, along, left):
    """A point ``along`` ahead and ``left`` to the left of the reference has e_lon=along, e_lat=left."""
    x = xr + along * math.cos(h) - left * math.sin(h)
    y = yr + along * math.sin(h) + left * math.cos(h)
    e_lat, e_lon, e_psi = tracking_errors_scalar(x, y, h + 0.3, xr, yr, h)
    assert e_lat == pytest.approx(left, abs=1e-9)
    assert e_lon == pytest.approx(along, abs=1e-9)
    assert e_psi == pytest.approx(0.3, abs=1e-9)
    arr = tracking_errors(np.array([[x, y, h + 0.3]]), np.array([[xr, yr]]), np.array([h]))
    np.testing.assert_allclose([a[0] for a in arr], [e_lat, e_lon, e_psi], rtol=1e-12, atol=1e-12)


def test_left_of_travel_is_positive():
    # heading east: north is left; heading north: west is left
    assert lateral_error(0.0, 0.1, 0.0) == pytest.approx(0.1)
    assert lateral_error(0.0, -0.1, 0.0) == pytest.approx(-0.1)
    assert lateral_error(-0.1, 0.0, math.pi / 2) == pytest.approx(0.1)
    assert lateral_error(0.1, 0.0, math.pi / 2) == pytest.approx(-0.1)
    assert longitudinal_error(0.1, 0.0, 0.0) == pytest.approx(0.1)


def test_error_formulas_work_on_casadi_symbols():
    dx, dy, h = ca.SX.sym("dx"), ca.SX.sym("dy"), ca.SX.sym("h")
    f = ca.Function("e", [dx, dy, h], [lateral_error(dx, dy, h, ca.cos, ca.sin),
                                       longitudinal_error(dx, dy, h, ca.cos, ca.sin)])
    lat, lon = f(0.3, -0.2, 0.7)
    assert float(lat) == pytest.approx(lateral_error(0.3, -0.2, 0.7), abs=1e-15)
    assert float(lon) == pytest.approx(longitudinal_error(0.3, -0.2, 0.7), abs=1e-15)


@SETTINGS
@given(st.floats(-1e4, 1e4))
def test_wrap_angle_range_and_congruence(a):
    for w in (wrap_angle(a), wrap_angle_scalar(a)):
        assert -math.pi < w <= math.pi
        assert math.cos(w) == pytest.approx(math.cos(a), abs=1e-9)
        assert math.sin(w) == pytest.approx(math.sin(a), abs=1e-9)
    assert wrap_angle(a) == pytest.approx(wrap_angle_scalar(a), abs=1e-9)


def test_wrap_angle_edges():
    for a in (math.pi, -math.pi, 3 * math.pi, -3 * math.pi):
        assert wrap_angle(a) == pytest.approx(math.pi) and wrap_angle_scalar(a) == pytest.approx(math.pi)
    # just above pi: numpy's mod rounds the tiny negative argument up to 2*pi (regression)
    near = np.array([np.nextafter(np.pi, 4.0), np.nextafter(-np.pi, -4.0), np.pi + 4e-16])
    for w in list(wrap_angle(near)) + [wrap_angle_scalar(float(a)) for a in near]:
        assert -math.pi < w <= math.pi
    assert wrap_angle(np.array([0.0, 2 * np.pi])).shape == (2,)


# ---------------------------------------------------------------- paths
def test_line_path_matches_eq_3_4():
    p = RobotParams()
    path = LinePath(speed=1.5, angle=math.pi / 4)
    states, torques = path.preview(10, 5, p)
    t = (10 + np.arange(5)) * p.dt
    np.testing.assert_allclose(states[:, 0], 1.5 * math.cos(math.pi / 4) * t, rtol=1e-14)
    np.testing.assert_allclose(states[:, 1], 1.5 * math.sin(math.pi / 4) * t, rtol=1e-14)
    np.testing.assert_allclose(states[:, 2:], np.tile([math.pi / 4, 1.5, 0.0], (5, 1)))
    np.testing.assert_array_equal(torques, np.zeros((5, 2)))
    np.testing.assert_allclose(chord_headings(states[:, :2]), math.pi / 4, rtol=1e-12)


@pytest.mark.parametrize("rate", [0.2, -0.2, 0.04])
def test_circle_path_matches_eq_3_6(rate):
    p = RobotParams()
    path = CirclePath(radius=2.0, angular_rate=rate)
    states, torques = path.preview(0, 50, p)
    np.testing.assert_allclose(np.hypot(states[:, 0], states[:, 1]), 2.0, rtol=1e-14)
    t = np.arange(50) * p.dt
    np.testing.assert_allclose(states[:, 0], 2.0 * np.cos(rate * t), atol=1e-14)
    np.testing.assert_allclose(states[:, 1], 2.0 * np.sin(rate * t), atol=1e-14)
    np.testing.assert_allclose(states[:, 3], 2.0 * abs(rate))     # v_ref = R |omega|
    np.testing.assert_allclose(states[:, 4], rate)
    np.testing.assert_array_equal(torques, np.zeros((50, 2)))     # v_dot = omega_dot = 0
    # theta_ref is the analytic tangent: the velocity direction, continuous in time
    vel = np.stack([-rate * states[:, 1], rate * states[:, 0]], axis=1)
    np.testing.assert_allclose(wrap_angle(np.arctan2(vel[:, 1], vel[:, 0]) - states[:, 2]), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.diff(states[:, 2]), rate * p.dt, rtol=1e-10)


@pytest.mark.parametrize("rate", [0.2, -0.2, 0.04, 1.0])
def test_chord_and_tangent_differ_by_half_omega_dt(rate):
    p = RobotParams()
    states, _ = CirclePath(radius=2.0, angular_rate=rate).preview(0, 30, p)
    chord = chord_headings(states[:, :2])
    np.testing.assert_allclose(wrap_angle(chord - states[:-1, 2]), rate * p.dt / 2, rtol=1e-9, atol=1e-13)


def test_positive_lateral_error_is_toward_the_centre_on_the_ccw_circle():
    p = RobotParams()
    states, _ = CirclePath(radius=2.0, angular_rate=0.2).preview(0, 40, p)
    for i in (0, 17, 38):
        x, y, th = states[i, :3]
        for d in (0.04, -0.1):
            # a point at radius R - d on the same ray from the centre
            px, py = (2.0 - d) / 2.0 * x, (2.0 - d) / 2.0 * y
            e_lat, _, _ = tracking_errors_scalar(px, py, th, x, y, th)
            assert e_lat == pytest.approx(d, abs=1e-12)
    # and on a clockwise circle positive e_lat points away from the centre
    states, _ = CirclePath(radius=2.0, angular_rate=-0.2).preview(0, 5, p)
    x, y, th = states[2, :3]
    e_lat, _, _ = tracking_errors_scalar(0.98 * x, 0.98 * y, th, x, y, th)
    assert e_lat == pytest.approx(-0.04, abs=1e-12)


def test_preview_and_reference_agree_with_evaluate():
    p = RobotParams()
    path = CirclePath(radius=3.0, angular_rate=0.3, phase=0.5, cx=1.0, cy=-2.0)
    states, torques = path.preview(7, 4, p)
    ev = path.evaluate((7 + np.arange(4)) * p.dt)
    np.testing.assert_array_equal(states, ev[:, :5])
    s, t = path.reference(8, p)
    np.testing.assert_array_equal(s, states[1])
    np.testing.assert_array_equal(t, torques[1])
    with pytest.raises(ValueError, match="n"):
        path.preview(0, 0, p)


class _AcceleratingLine(ReferencePath):
    """A user path (not a dataclass): accelerating, turning at a constant rate of change."""

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=np.float64)
        out = np.zeros((t.size, 7))
        out[:, 0] = 0.5 * 0.1 * t**2
        out[:, 3] = 0.1 * t
        out[:, 5] = 0.1      # v_dot
        out[:, 6] = 0.02     # omega_dot (inconsistent geometry is fine for the torque check)
        return out


def test_feed_forward_torque_uses_inverse_dynamics():
    p = RobotParams()
    _, torques = _AcceleratingLine().preview(0, 3, p)
    lin, rot = p.mass * 0.1, p.inertia / p.half_track * 0.02
    np.testing.assert_allclose(torques, np.tile([0.5 * p.wheel_radius * (lin + rot),
                                                 0.5 * p.wheel_radius * (lin - rot)], (3, 1)))


def test_user_paths_plug_into_the_env_without_touching_it():
    wp = WaypointPath(waypoints=((0.0, 0.0), (5.0, 0.0), (5.0, 5.0)), speed=0.5)
    env = gym.make("CorridorTracking-v0", scenario="recovery_line", path=wp, n_samples=30)
    obs, info = env.reset(seed=0)
    assert info["e_lat"] == pytest.approx(0.10)
    np.testing.assert_allclose(info["reference"], [0.0, 0.0, 0.0, 0.5, 0.0])
    env.step(np.zeros(2))
    # a path parameter override is applied to the user's path too
    env2 = gym.make("CorridorTracking-v0", scenario="recovery_line", path=wp, speed=1.0)
    assert env2.unwrapped.path.speed == 1.0
    env3 = gym.make("CorridorTracking-v0", path=_AcceleratingLine(), n_samples=10)
    _, info = env3.reset(seed=0)
    np.testing.assert_allclose(env3.unwrapped.reference_window(0, 1)[1][0],
                               _AcceleratingLine().reference(0, env3.unwrapped.params)[1])
    assert make_path("waypoints", waypoints=((0, 0), (1, 1))).speed == 0.5


def test_waypoint_path_is_piecewise_linear_at_constant_speed():
    p = RobotParams()
    wp = WaypointPath(waypoints=((0.0, 0.0), (1.0, 0.0), (1.0, 1.0)), speed=1.0)
    ev = wp.evaluate(np.array([0.0, 0.5, 1.5, 2.5]))
    np.testing.assert_allclose(ev[:, :2], [[0, 0], [0.5, 0], [1, 0.5], [1, 1.5]], atol=1e-12)
    np.testing.assert_allclose(ev[:, 2], [0, 0, math.pi / 2, math.pi / 2])
    assert wp.reference(0, p)[0][3] == 1.0


# ---------------------------------------------------------------- scenarios
def test_scenarios_are_the_spec_table():
    expected = {
        "nominal_line": ("line", {"speed": 1.5, "angle": math.pi / 4}, 0.04, 631, 50.0),
        "nominal_circle": ("circle", {"radius": 2.0, "angular_rate": 0.2}, 0.04, 631, 50.0),
        "recovery_line": ("line", {"speed": 0.5, "angle": math.pi / 4}, 0.10, 631, 50.0),
        "recovery_circle": ("circle", {"radius": 2.0, "angular_rate": 0.2}, 0.10, 631, 50.0),
        "hardware_line": ("line", {"speed": 0.08, "angle": 0.0}, -0.08, 1280, 5.0),
        "hardware_circle": ("circle", {"radius": 2.0, "angular_rate": 0.04}, -0.08, 1280, 5.0),
    }
    assert set(expected) <= set(SCENARIOS)   # other (non-paper) scenarios may be added
    for name, (kind, pp, e0, n, tau_max) in expected.items():
        s = get_scenario(name)
        assert (s.path_kind, dict(s.path_params), s.initial_lateral_error, s.initial_heading_error,
                s.n_samples) == (kind, pp, e0, 0.0, n)
        env = gym.make("CorridorTracking-v0", scenario=name)
        assert env.unwrapped.params.torque_limit == tau_max
        expected_set = "hardware" if name.startswith("hardware") else "simulation"
        assert env.unwrapped.parameter_set.name == expected_set
    assert len(MULTI_IC_PAIRS) == 10


@pytest.mark.parametrize("name", ["nominal_line", "recovery_line", "hardware_line"])
def test_line_scenarios_initial_errors_exact(name):
    env = gym.make("CorridorTracking-v0", scenario=name)
    _, info = env.reset(seed=0)
    s = get_scenario(name)
    assert info["e_lat"] == pytest.approx(s.initial_lateral_error, abs=1e-12)
    assert info["e_lon"] == pytest.approx(0.0, abs=1e-12)
    assert info["e_psi"] == pytest.approx(0.0, abs=1e-12)
    X, ref = info["state"], info["reference"]
    np.testing.assert_allclose(X[2:], ref[2:])       # heading, v, omega of the reference at t = 0


@pytest.mark.parametrize("name", ["nominal_circle", "recovery_circle", "hardware_circle"])
def test_circle_scenarios_initial_errors(name):
    env = gym.make("CorridorTracking-v0", scenario=name)
    _, info = env.reset(seed=0)
    s = get_scenario(name)
    half = s.path_params["angular_rate"] * env.unwrapped.params.dt / 2   # chord vs tangent
    assert info["e_lat"] == pytest.approx(s.initial_lateral_error, abs=1e-4)
    assert info["e_lat"] == pytest.approx(s.initial_lateral_error * math.cos(half), abs=1e-12)
    assert info["e_psi"] == pytest.approx(-half, abs=1e-12)
    # positive e_lat,0 is toward the centre on the CCW circle
    X = info["state"]
    assert math.hypot(X[0], X[1]) == pytest.approx(2.0 - s.initial_lateral_error, abs=1e-12)
    tangent = gym.make("CorridorTracking-v0", scenario=name, heading_reference="tangent")
    _, info = tangent.reset(seed=0)
    assert info["e_lat"] == pytest.approx(s.initial_lateral_error, abs=1e-12)
    assert info["e_psi"] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("name,angle", [("recovery_line", None), ("recovery_line", 0.0),
                                        ("recovery_circle", None)])
def test_multi_ic_pairs_through_reset_options(name, angle):
    kw = {} if angle is None else {"angle": angle}
    env = gym.make("CorridorTracking-v0", scenario=name, heading_reference="tangent", **kw)
    for e_lat0, e_psi0 in MULTI_IC_PAIRS:
        _, info = env.reset(seed=0, options={"initial_lateral_error": e_lat0,
                                             "initial_heading_error": e_psi0})
        assert info["e_lat"] == pytest.approx(e_lat0, abs=1e-12)
        assert info["e_psi"] == pytest.approx(e_psi0, abs=1e-12)
        assert info["violation"] == (abs(e_lat0) > 0.05)


def test_initial_error_overrides():
    env = gym.make("CorridorTracking-v0", scenario="recovery_line", initial_lateral_error=-0.03,
                   initial_heading_error=0.02)
    _, info = env.reset(seed=0)
    assert info["e_lat"] == pytest.approx(-0.03, abs=1e-12)
    assert info["e_psi"] == pytest.approx(0.02, abs=1e-12)
    # reset options take priority over the constructor's values
    _, info = env.reset(options={"initial_lateral_error": 0.01})
    assert info["e_lat"] == pytest.approx(0.01, abs=1e-12)
    assert info["e_psi"] == pytest.approx(0.02, abs=1e-12)
