"""Curving aisles: the curvature-parameterised path and the s_curve / aisle_turn / lane_change scenarios."""

import math

import numpy as np
import pytest

import corridor_env  # noqa: F401
from corridor_env.env import CorridorTrackingEnv
from corridor_env.paths import CurvaturePath, make_path
from corridor_env.scenarios import AISLE_SCENARIOS, get_scenario


def test_arc_and_line_are_exact():
    R = 2.0
    p = CurvaturePath(segments=((1.0, 0.0, 0.0), (math.pi / 2 * R, 1 / R, 1 / R), (1.0, 0.0, 0.0)), speed=0.5)
    end_arc = p.evaluate(np.array([(1.0 + math.pi) / 0.5]))[0]
    assert np.allclose(end_arc[:3], [1.0 + R, R, math.pi / 2], atol=1e-12)
    mid = p.evaluate(np.array([(1.0 + math.pi / 2) / 0.5]))[0]
    assert np.allclose(mid[:2], [1.0 + R * math.sin(math.pi / 4), R - R * math.cos(math.pi / 4)], atol=1e-12)
    assert mid[4] == pytest.approx(0.5 / R) and mid[6] == 0.0
    # straight extensions before 0 and after the end
    before, after = p.evaluate(np.array([-2.0, p.length / 0.5 + 2.0]))
    assert np.allclose(before[:3], [-1.0, 0.0, 0.0])
    assert np.allclose(after[:3], [1.0 + R, R + 2.0, math.pi / 2])


def test_clothoid_matches_fine_numerical_integration():
    k1, L = 0.8, 2.0
    p = CurvaturePath(segments=((L, 0.0, k1),), speed=1.0, x0=0.5, y0=-0.2, heading0=0.3)
    s = np.linspace(0.0, L, 200001)
    th = 0.3 + 0.5 * k1 / L * s**2
    x = 0.5 + np.concatenate([[0.0], np.cumsum(0.5 * (np.cos(th[1:]) + np.cos(th[:-1])) * np.diff(s))])
    y = -0.2 + np.concatenate([[0.0], np.cumsum(0.5 * (np.sin(th[1:]) + np.sin(th[:-1])) * np.diff(s))])
    ev = p.evaluate(np.array([0.7, 1.3, L]))
    for row, si in zip(ev, (0.7, 1.3, L), strict=True):
        i = int(round(si / L * 200000))
        assert row[0] == pytest.approx(x[i], abs=1e-9) and row[1] == pytest.approx(y[i], abs=1e-9)
        assert row[2] == pytest.approx(th[i], abs=1e-12)
        assert row[4] == pytest.approx(k1 / L * si)              # omega = v kappa(s)
        assert row[6] == pytest.approx(k1 / L)                   # omega_dot = v^2 dkappa/ds


@pytest.mark.parametrize("scenario", [s.name for s in AISLE_SCENARIOS])
def test_aisle_references_are_smooth_and_consistent(scenario):
    sc = get_scenario(scenario)
    path = sc.make_path()
    dt = 0.05
    t = np.arange(sc.n_samples + 40) * dt
    ev = path.evaluate(t)
    # heading and omega continuous (clothoid transitions), omega = d theta / dt
    assert np.max(np.abs(np.diff(ev[:, 2]))) < 0.05
    assert np.max(np.abs(np.diff(ev[:, 4]))) < 0.01
    # omega is piecewise linear in t: the trapezoid rule integrates it to the heading increments
    assert np.allclose(np.diff(ev[:, 2]), 0.5 * dt * (ev[1:, 4] + ev[:-1, 4]), atol=1e-4)
    # omega_dot is piecewise constant: each omega increment lies between its end values
    rate = np.diff(ev[:, 4]) / dt
    lo = np.minimum(ev[1:, 6], ev[:-1, 6]) - 1e-9
    hi = np.maximum(ev[1:, 6], ev[:-1, 6]) + 1e-9
    assert np.all((rate >= lo) & (rate <= hi))
    # the analytic heading is the direction of motion
    v = np.gradient(ev[:, :2], dt, axis=0)
    assert np.allclose(np.arctan2(v[1:-1, 1], v[1:-1, 0]), ev[1:-1, 2], atol=1e-3)
    assert np.allclose(np.hypot(v[1:-1, 0], v[1:-1, 1]), ev[1:-1, 3], rtol=1e-3)


def test_aisle_geometry():
    turn = get_scenario("aisle_turn").make_path()
    assert turn.evaluate(np.array([1e6]))[0, 2] == pytest.approx(math.pi / 2)
    s = get_scenario("s_curve").make_path()
    ev = s.evaluate(np.linspace(0, s.length / s.speed, 500))
    assert ev[-1, 2] == pytest.approx(0.0, abs=1e-12) and ev[:, 4].max() > 0 > ev[:, 4].min()
    lane = get_scenario("lane_change").make_path()
    end = lane.evaluate(np.array([lane.length / lane.speed]))[0]
    assert end[2] == pytest.approx(0.0, abs=1e-12) and end[1] == pytest.approx(1.108, abs=0.01)


@pytest.mark.parametrize("scenario", [s.name for s in AISLE_SCENARIOS])
def test_corridor_follows_the_path(scenario):
    """Feed-forward on the nominal plant from zero error: the errors, measured against the local
    reference heading, stay at the Euler discretisation level, and the body stays off the walls."""
    env = CorridorTrackingEnv(scenario)
    env.reset(options={"initial_lateral_error": 0.0})
    lat, clear = [], []
    for _ in range(env.n_samples - 1):
        info = env.step(env.reference_window(env.k, 1)[1][0] / env.params.torque_limit)[4]
        lat.append(info["e_lat"])
        clear.append(info["wall_clearance"])
    assert np.max(np.abs(lat)) < 0.03
    assert min(clear) > 0.0


def test_make_path_and_validation():
    p = make_path("curvature", segments=((1.0, 0.0, 0.5),), speed=0.3)
    assert isinstance(p, CurvaturePath) and p.length == 1.0
    for bad in (((0.0, 0.0, 0.0),), ((1.0, float("nan"), 0.0),), ((1.0, 0.0),), ()):
        with pytest.raises(ValueError, match="segments"):
            CurvaturePath(segments=bad)
    with pytest.raises(ValueError, match="speed"):
        CurvaturePath(speed=0.0)
