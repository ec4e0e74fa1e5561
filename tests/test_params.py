"""RobotParams validation (docs/formulation.md §1–§2), ValueError on every bad env / path / reset argument."""

from __future__ import annotations

import dataclasses
import math

import gymnasium as gym
import numpy as np
import pytest

import corridor_env  # noqa: F401  (registers the env)
from corridor_env.params import ROBOT_PARAM_NAMES, RobotParams
from corridor_env.paths import CirclePath, LinePath, WaypointPath, make_path

BAD_POSITIVE = [0.0, -1.0, math.nan, math.inf, -math.inf]


def test_defaults_are_the_papers_values():
    p = RobotParams()
    assert (p.mass, p.inertia, p.wheel_radius, p.half_track) == (200.0, 59.33, 0.1, 0.4)
    assert (p.robot_width, p.aisle_width, p.safety_margin, p.dt) == (1.0, 1.2, 0.05, 0.05)
    assert p.torque_limit == 50.0
    # [2.5]: d_safe = W_aisle/2 - W_robot/2 - d_margin = 0.05 m; wall clearance 0.10 m
    assert p.d_safe == 0.05          # exactly: derived lengths are rounded to 1e-12 m
    assert p.wall_clearance == 0.10


@pytest.mark.parametrize("field", ["mass", "inertia", "wheel_radius", "dt", "half_track",
                                   "torque_limit", "robot_width", "aisle_width", "robot_length"])
@pytest.mark.parametrize("value", BAD_POSITIVE)
def test_non_positive_or_non_finite_raises_naming_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        RobotParams(**{field: value})


@pytest.mark.parametrize("value", ["200", None, True, [200.0], 1 + 2j])
def test_non_real_values_raise(value):
    with pytest.raises(ValueError, match="mass"):
        RobotParams(mass=value)


def test_numpy_scalars_are_accepted_and_stored_as_float():
    p = RobotParams(mass=np.float32(150.0), inertia=np.int64(40), dt=np.float64(0.02))
    assert p.mass == 150.0 and type(p.mass) is float
    assert p.inertia == 40.0 and type(p.inertia) is float


@pytest.mark.parametrize("width", [1.2, 1.3, 5.0])
def test_robot_as_wide_as_the_aisle_or_wider_raises(width):
    with pytest.raises(ValueError, match=r"robot_width .* must be smaller than aisle_width"):
        RobotParams(robot_width=width)
    with pytest.raises(ValueError, match=r"robot_width .* must be smaller than aisle_width"):
        RobotParams(robot_width=width, safety_margin=0.0)


@pytest.mark.parametrize("margin", [0.1, 0.2])
def test_non_positive_d_safe_raises(margin):
    with pytest.raises(ValueError, match="d_safe"):
        RobotParams(safety_margin=margin)


def test_negative_safety_margin_raises():
    with pytest.raises(ValueError, match="safety_margin"):
        RobotParams(safety_margin=-0.01)


def test_frozen_and_replace_validates():
    p = RobotParams()
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.mass = 1.0  # type: ignore[misc]
    q = p.replace(mass=100.0)
    assert q.mass == 100.0 and p.mass == 200.0
    with pytest.raises(ValueError, match="mass"):
        p.replace(mass=-1.0)
    assert set(ROBOT_PARAM_NAMES) == {f.name for f in dataclasses.fields(RobotParams)}


# ---------------------------------------------------------------- env keyword arguments
@pytest.mark.parametrize("field,value", [("mass", 0.0), ("inertia", math.nan), ("wheel_radius", -0.1),
                                         ("dt", math.inf), ("robot_width", 1.2),
                                         ("safety_margin", 0.2)])
def test_env_rejects_bad_robot_overrides(field, value):
    with pytest.raises(ValueError, match=field if field != "safety_margin" else "d_safe"):
        gym.make("CorridorTracking-v0", **{field: value})


def test_env_robot_overrides_apply():
    env = gym.make("CorridorTracking-v0", scenario="recovery_line", mass=150.0, dt=0.02)
    assert env.unwrapped.params.mass == 150.0
    assert env.unwrapped.params.dt == 0.02


@pytest.mark.parametrize("kwargs,name", [
    ({"bogus": 1}, "bogus"),
    ({"radius": 1.0}, "radius"),            # a circle parameter on a line scenario
    ({"speed": 1.0, "colour": "red"}, "colour"),
])
def test_env_rejects_unknown_kwargs_naming_them(kwargs, name):
    with pytest.raises(ValueError, match=name):
        gym.make("CorridorTracking-v0", scenario="recovery_line", **kwargs)


@pytest.mark.parametrize("kwargs,name", [
    ({"scenario": "nope"}, "scenario"),
    ({"horizon": 0}, "horizon"),
    ({"horizon": 2.5}, "horizon"),
    ({"horizon": True}, "horizon"),
    ({"obs_frame": "body"}, "obs_frame"),
    ({"heading_reference": "secant"}, "heading_reference"),
    ({"parameter_set": "lab"}, "parameter_set"),
    ({"reward_scale": 0.0}, "reward_scale"),
    ({"reward_scale": math.nan}, "reward_scale"),
    ({"reward_scale": "big"}, "reward_scale"),
    ({"render_mode": "ansi"}, "render_mode"),
    ({"n_samples": 1}, "n_samples"),
    ({"n_samples": 10.5}, "n_samples"),
    ({"n_samples": "631"}, "n_samples"),
    ({"initial_lateral_error": math.nan}, "initial_lateral_error"),
    ({"initial_heading_error": "x"}, "initial_heading_error"),
    ({"initial_error_range": (0.1,)}, "initial_error_range"),
    ({"initial_error_range": 0.1}, "initial_error_range"),
    ({"initial_error_range": (-0.1, 0.0)}, "initial_error_range"),
    ({"initial_error_range": (0.1, math.inf)}, "initial_error_range"),
    ({"path": "line"}, "path"),
])
@pytest.mark.filterwarnings("ignore:.*render_mode.*:UserWarning")
def test_env_rejects_bad_arguments(kwargs, name):
    with pytest.raises(ValueError, match=name):
        gym.make("CorridorTracking-v0", **kwargs)


@pytest.mark.parametrize("kwargs,name", [
    ({"speed": 0.0}, "speed"), ({"speed": -0.5}, "speed"), ({"speed": math.nan}, "speed"),
    ({"angle": math.inf}, "angle"), ({"x0": "a"}, "x0"),
])
def test_env_rejects_bad_line_params(kwargs, name):
    with pytest.raises(ValueError, match=name):
        gym.make("CorridorTracking-v0", scenario="recovery_line", **kwargs)


@pytest.mark.parametrize("kwargs,name", [
    ({"radius": 0.0}, "radius"), ({"radius": -2.0}, "radius"), ({"radius": math.nan}, "radius"),
    ({"angular_rate": 0.0}, "angular_rate"), ({"phase": math.inf}, "phase"),
])
def test_env_rejects_bad_circle_params(kwargs, name):
    with pytest.raises(ValueError, match=name):
        gym.make("CorridorTracking-v0", scenario="recovery_circle", **kwargs)


def test_path_classes_validate():
    with pytest.raises(ValueError, match="speed"):
        LinePath(speed=0.0)
    with pytest.raises(ValueError, match="radius"):
        CirclePath(radius=-1.0)
    with pytest.raises(ValueError, match="angular_rate"):
        CirclePath(angular_rate=0.0)
    with pytest.raises(ValueError, match="waypoints"):
        WaypointPath(waypoints=((0.0, 0.0),))
    with pytest.raises(ValueError, match="waypoints"):
        WaypointPath(waypoints=((0.0, 0.0), (0.0, 0.0), (1.0, 0.0)))
    with pytest.raises(ValueError, match="waypoints"):
        WaypointPath(waypoints=((0.0, 0.0), (math.nan, 1.0)))
    with pytest.raises(ValueError, match="kind"):
        make_path("spiral")
    with pytest.raises(ValueError, match="wobble"):
        make_path("line", wobble=1.0)


# ---------------------------------------------------------------- reset options
@pytest.mark.parametrize("options,name", [
    ({"bogus": 1.0}, "bogus"),
    ({"initial_lateral_error": math.nan}, "initial_lateral_error"),
    ({"initial_lateral_error": "x"}, "initial_lateral_error"),
    ({"initial_heading_error": math.inf}, "initial_heading_error"),
    ([("initial_lateral_error", 0.1)], "options"),
])
def test_reset_rejects_bad_options(options, name):
    env = gym.make("CorridorTracking-v0").unwrapped
    with pytest.raises(ValueError, match=name):
        env.reset(seed=0, options=options)


def test_bad_reset_has_no_side_effects():
    env = gym.make("CorridorTracking-v0", initial_error_range=(0.1, 0.05)).unwrapped
    env.reset(seed=3)
    X = env.state
    with pytest.raises(ValueError):
        env.reset(seed=4, options={"bogus": 1})
    np.testing.assert_array_equal(env.state, X)


@pytest.mark.parametrize("field", ["rho_base", "gamma", "lambda_lin"])
@pytest.mark.parametrize("bad", [True, "1", float("nan"), -1.0])
def test_slack_penalty_rejects_bools_strings_nan_and_negatives(field, bad):
    from corridor_env.costs import SlackPenalty

    with pytest.raises(ValueError, match=field):
        SlackPenalty(**{field: bad})
    assert SlackPenalty(**{field: np.int64(3)})(1.0) >= 0.0  # numpy scalars are numbers
