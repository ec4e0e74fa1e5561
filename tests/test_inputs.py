"""Bad input, case by case: a clear error naming the field (TypeError for a wrong type, ValueError for
a wrong value) or a documented behaviour, and never a non-finite observation or reward."""

from __future__ import annotations

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded

import corridor_env  # noqa: F401  (registers the env)
from controllers import KanayamaPolicy
from corridor_env.costs import COST_CAP, SIMULATION, SlackPenalty, get_parameter_set, quadratic
from corridor_env.env import CorridorTrackingEnv
from corridor_env.params import ROBOT_PARAM_RANGES, ParameterTypeError, RobotParams
from corridor_env.paths import CirclePath, CurvaturePath, LinePath, ReferencePath, WaypointPath, make_path
from corridor_env.plant import MAX_INPUT_DELAY, MAX_SUBSTEPS, PlantEffects
from corridor_env.scenarios import episodes_of, get_scenario


def make(**kw):
    return gym.make("CorridorTracking-v0", **kw)


def _finite_episode(env: gym.Env, actions, seed: int = 0) -> int:
    """Run ``actions`` (reset on episode end); assert every observation and reward finite (float32)."""
    obs, _ = env.reset(seed=seed)
    assert np.all(np.isfinite(obs))
    steps = 0
    for a in actions:
        obs, r, term, trunc, info = env.step(a)
        steps += 1
        assert obs.dtype == np.float32 and np.all(np.isfinite(obs)), (steps, obs)
        assert math.isfinite(r) and np.isfinite(np.float32(r)), (steps, r)
        assert math.isfinite(info["stage_cost"]) and math.isfinite(info["wall_clearance"])
        if term or trunc:
            obs, _ = env.reset()
    return steps


# ---------------------------------------------------------------- bool options
@pytest.mark.parametrize("bad", ["no", "False", "True", 0, 1, 1.0, None, [True]])
def test_terminate_on_collision_must_be_a_bool(bad):
    with pytest.raises(TypeError, match="terminate_on_collision"):
        make(terminate_on_collision=bad)


@pytest.mark.parametrize("good", [True, False, np.bool_(True), np.bool_(False)])
def test_terminate_on_collision_accepts_python_and_numpy_bools(good):
    env = make(terminate_on_collision=good)
    assert env.unwrapped.terminate_on_collision is bool(good)


# ---------------------------------------------------------------- counts: delay, sub-steps, horizon, samples
@pytest.mark.parametrize("bad", [math.inf, math.nan, -1, MAX_INPUT_DELAY + 1, 10**6, 1.5, 2.0, "2", True,
                                 (0, MAX_INPUT_DELAY + 1), (0, math.inf), (-1, 2)])
def test_input_delay_is_an_integer_within_its_bound(bad):
    """inf and NaN used to raise OverflowError / 'cannot convert float NaN to integer', 10**6 took
    320 MB per reset."""
    with pytest.raises(ValueError, match="input_delay"):
        make(input_delay=bad)


@pytest.mark.parametrize("bad", [0, -1, MAX_SUBSTEPS + 1, 10**6, 2.0, math.inf, "4", True])
def test_substeps_is_an_integer_within_its_bound(bad):
    with pytest.raises(ValueError, match="substeps"):
        make(substeps=bad)


def test_largest_delay_and_substeps_are_accepted():
    env = make(input_delay=MAX_INPUT_DELAY, substeps=MAX_SUBSTEPS, integrator="rk4")
    assert _finite_episode(env, np.ones((3, 2), np.float32)) == 3


@pytest.mark.parametrize("kwargs,name", [
    ({"horizon": 10**6}, "horizon"), ({"horizon": 1001}, "horizon"),
    ({"horizon": np.float64(20)}, "horizon"), ({"n_samples": 10**9}, "n_samples"),
    ({"n_samples": 100_001}, "n_samples"), ({"n_samples": 2.0}, "n_samples"),
])
def test_horizon_and_episode_length_are_bounded_integers(kwargs, name):
    with pytest.raises(ValueError, match=name):
        make(**kwargs)


# ---------------------------------------------------------------- every numeric env keyword
@pytest.mark.parametrize("kwargs,name,error", [
    ({"reward_scale": 1e300}, "reward_scale", ValueError),
    ({"reward_scale": -1.0}, "reward_scale", ValueError),
    ({"reward_scale": "1e-3"}, "reward_scale", TypeError),
    ({"reward_scale": True}, "reward_scale", TypeError),
    ({"scenario": ["recovery_line"]}, "scenario", TypeError),
    ({"scenario": None}, "scenario", TypeError),
    ({"parameter_set": ""}, "parameter_set", ValueError),
    ({"parameter_set": 0}, "parameter_set", TypeError),
    ({"obs_frame": None}, "obs_frame", TypeError),
    ({"heading_reference": ["chord"]}, "heading_reference", TypeError),
    ({"integrator": ["rk4"]}, "integrator", TypeError),
    ({"initial_error_range": ("0.1", 0.1)}, "initial_error_range", TypeError),
    ({"initial_error_range": (5.0, 0.1)}, "initial_error_range", ValueError),
    ({"initial_error_range": (0.1, 10.0)}, "initial_error_range", ValueError),
])
def test_env_keywords_of_the_wrong_type_or_range(kwargs, name, error):
    with pytest.raises(error, match=name):
        make(**kwargs)


def test_render_mode_of_the_wrong_type():
    """(gym.make itself fails on a non-string render_mode before the env is built.)"""
    with pytest.raises(TypeError, match="render_mode"):
        CorridorTrackingEnv(render_mode=1)


@pytest.mark.parametrize("call,name", [
    (lambda: get_parameter_set(["simulation"]), "parameter_set"), (lambda: make_path(["line"]), "path kind"),
    (lambda: episodes_of(None), "scenario"), (lambda: get_scenario(3), "scenario"),
])
def test_lookups_by_name_reject_non_strings(call, name):
    with pytest.raises(TypeError, match=name):
        call()


def test_type_errors_are_value_errors_too():
    """One ``except ValueError`` still catches every rejected input."""
    assert issubclass(ParameterTypeError, TypeError) and issubclass(ParameterTypeError, ValueError)
    with pytest.raises(ValueError, match="mass"):
        RobotParams(mass="200")


# ---------------------------------------------------------------- robot parameters: physical ranges
_TOO_SMALL = {"mass": 1e-300, "inertia": 1e-9, "wheel_radius": 1e-6, "half_track": 1e-6, "robot_width": 1e-6,
              "dt": 1e-9, "torque_limit": 1e-9, "robot_length": 1e-6}
_TOO_LARGE = {"mass": 1e6, "inertia": 1e9, "wheel_radius": 10.0, "half_track": 100.0, "robot_width": 11.0,
              "aisle_width": 1e3, "safety_margin": 11.0, "dt": 10.0, "torque_limit": 1e300,
              "robot_length": 100.0}


@pytest.mark.parametrize("field,value", sorted(_TOO_SMALL.items()) + sorted(_TOO_LARGE.items()))
def test_robot_parameter_outside_its_physical_range_raises(field, value):
    """mass=1e-300 used to overflow in the cost during step; torque_limit=1e300 gave a reward of -inf."""
    with pytest.raises(ValueError, match=field):
        RobotParams(**{field: value})
    with pytest.raises(ValueError, match=field):
        make(**{field: value})


#: Range ends no valid robot reaches: an aisle of 0.01 m would need a robot narrower than the
#: smallest robot_width, a 10 m margin an aisle wider than 20 m.
_UNREACHABLE = {("aisle_width", "low"), ("safety_margin", "high")}


@pytest.mark.parametrize("field", sorted(ROBOT_PARAM_RANGES))
def test_robot_parameter_range_ends_are_accepted(field):
    low, high = ROBOT_PARAM_RANGES[field]
    for end, value in (("low", low), ("high", high)):
        if (field, end) in _UNREACHABLE:
            continue
        kw = {field: value}
        if field == "robot_width" and end == "high":
            kw["aisle_width"] = 20.0
        assert getattr(RobotParams(**kw), field) == value


# ---------------------------------------------------------------- initial errors
@pytest.mark.parametrize("name,value", [
    ("initial_lateral_error", 1e154), ("initial_lateral_error", 1e100), ("initial_lateral_error", -1.3),
    ("initial_lateral_error", math.nan), ("initial_lateral_error", "0.1"), ("initial_lateral_error", True),
    ("initial_heading_error", 7.0), ("initial_heading_error", -1e100), ("initial_heading_error", math.inf),
    ("initial_heading_error", np.array(0.1)),
])
@pytest.mark.parametrize("where", ["kwarg", "reset_option"])
def test_initial_error_outside_the_aisle_or_a_turn_raises(name, value, where):
    """|e_lat,0| <= aisle_width (1.2 m here), |e_psi,0| <= 2 pi. 1e154 used to raise OverflowError in
    the cost during step, 1e100 gave a non-finite observation."""
    if where == "kwarg":
        with pytest.raises(ValueError, match=name):
            make(**{name: value})
    else:
        env = make()
        with pytest.raises(ValueError, match=name):
            env.reset(seed=0, options={name: value})


def test_initial_error_at_its_bounds_is_accepted_and_finite():
    env = make(initial_lateral_error=1.2, initial_heading_error=-2 * math.pi)
    assert _finite_episode(env, np.zeros((5, 2), np.float32)) == 5
    env = make(aisle_width=3.0)
    obs, info = env.reset(seed=0, options={"initial_lateral_error": -3.0})
    assert info["e_lat"] == pytest.approx(-3.0)


# ---------------------------------------------------------------- costs: overflow-safe and saturating
@pytest.mark.parametrize("S", [1e154, 1e200, 1e300, np.float64(1e250), 1.7e308])
def test_slack_penalty_never_overflows_and_saturates(S):
    for variant in ("soft_fixed", "soft_no_adaptive", "improved"):
        value = SIMULATION.penalty(variant)(S)
        assert value == COST_CAP
    assert SlackPenalty(rho_base=1e-12, gamma=0.0)(S) <= COST_CAP


def test_slack_penalty_is_the_polynomial_below_the_cap_and_monotone():
    p = SIMULATION.penalty("improved")
    for S in (0.0, 1e-3, 0.05, 0.3, 2.0, 8.0):
        assert p(S) == p.lambda_lin * S + p.rho_base * S**2 + p.rho_base * p.gamma * S**3
    values = [p(S) for S in np.logspace(-3, 300, 200)]
    assert all(a <= b for a, b in zip(values, values[1:], strict=False))
    np.testing.assert_array_equal(p(np.array([0.3, 1e200])), [p(0.3), COST_CAP])
    with pytest.raises(ValueError, match="S"):
        p(-0.1)


def test_quadratic_cost_saturates():
    assert quadratic([1e200] * 5, SIMULATION.weights.Q) == COST_CAP
    assert quadratic([1.0, 2.0], (3.0, 4.0)) == 19.0


def test_reward_is_finite_when_the_cost_saturates():
    """The largest start error and reward scale, full torque: the stage cost is capped, the reward
    stays finite (in float32 too)."""
    env = make(initial_lateral_error=1.2, reward_scale=1e6, torque_limit=1e5, mass=0.1)
    steps = _finite_episode(env, np.tile([1.0, -1.0], (50, 1)).astype(np.float32))
    assert steps == 50


# ---------------------------------------------------------------- order: step before reset
def test_step_before_reset_raises_on_the_raw_env():
    env = CorridorTrackingEnv("recovery_line")
    with pytest.raises(ResetNeeded, match="reset"):
        env.step(np.zeros(2, np.float32))


def test_step_before_reset_raises_through_gym_make():
    with pytest.raises(ResetNeeded):
        make().step(np.zeros(2, np.float32))


def test_render_before_reset_raises_on_the_raw_env():
    env = CorridorTrackingEnv("recovery_line", render_mode="rgb_array")
    with pytest.raises(ResetNeeded, match="reset"):
        env.render()


def test_step_after_a_failed_first_reset_still_needs_a_reset():
    env = CorridorTrackingEnv("recovery_line")
    with pytest.raises(ValueError):
        env.reset(seed=0, options={"initial_lateral_error": math.nan})
    with pytest.raises(ResetNeeded):
        env.step(np.zeros(2, np.float32))


def test_failed_reset_changes_nothing():
    """Arguments are checked before anything changes: RNG, state and episode stay as they were."""
    env = CorridorTrackingEnv("recovery_line", initial_error_range=(0.1, 0.05), noise_position=0.01)
    env.reset(seed=3)
    env.step(np.ones(2, np.float32))
    before = env.np_random.bit_generator.state, env.state, env.k, dict(env.plant_values)
    for seed, options in ((4, {"initial_lateral_error": math.nan}), (5, {"bogus": 1.0}), ("x", None),
                          (-1, None), (6, {"initial_heading_error": 10.0})):
        with pytest.raises(ValueError):
            env.reset(seed=seed, options=options)
        assert env.np_random.bit_generator.state == before[0]
        np.testing.assert_array_equal(env.state, before[1])
        assert (env.k, env.plant_values) == (before[2], before[3])
    env.step(np.ones(2, np.float32))   # the episode goes on


# ---------------------------------------------------------------- the passive env checker (gym.make)
@pytest.mark.parametrize("bad_reset", [
    {"options": {"initial_lateral_error": math.nan}},
    {"options": {"initial_heading_error": "x"}},
    {"options": {"bogus": 0.0}},
    {"options": [("initial_lateral_error", 0.1)]},
    {"seed": -1},
    {"seed": 1.5},
])
def test_valid_episode_after_a_rejected_first_reset_through_gym_make(bad_reset):
    """Root cause: gymnasium 1.4's PassiveEnvChecker marks its first reset as checked before calling
    the env, so a first reset that raises leaves it without the data its first-step check unpacks
    (``TypeError: cannot unpack non-iterable NoneType object``). ResetArgumentCheck, outermost in
    gym.make, rejects the arguments before the checker is called."""
    env = make()
    with pytest.raises(ValueError):
        env.reset(**bad_reset)
    obs, _ = env.reset(seed=0)
    env.action_space.seed(0)
    obs2, reward, *_ = env.step(env.action_space.sample())
    assert np.all(np.isfinite(obs2)) and math.isfinite(reward)


def test_gym_make_keeps_the_env_checker_and_a_recreatable_spec():
    env = make(scenario="recovery_circle")
    names = []
    e = env
    while isinstance(e, gym.Wrapper):
        names.append(type(e).__name__)
        e = e.env
    assert names == ["ResetArgumentCheck", "OrderEnforcing", "PassiveEnvChecker"]
    again = gym.make(env.spec)
    assert str(again) == str(env)
    assert again.unwrapped.scenario.name == "recovery_circle"


# ---------------------------------------------------------------- actions: strict dtypes
@pytest.mark.parametrize("bad", [
    np.array([1 + 0j, 0.0]), [1j, 0.0], np.array([True, False]), [True, 0.5], [np.bool_(True), 0.0],
    ["1", "0"], np.array(["1", "0"]), "10", b"10", None, [None, 0.0], object(), {"a": 1},
])
def test_bad_action_types_raise_type_error(bad):
    env = make().unwrapped
    env.reset(seed=0)
    with pytest.raises(TypeError, match="action"):
        env.step(bad)


@pytest.mark.parametrize("good", [
    np.array([1, -1], dtype=np.int8), np.array([1, -1], dtype=np.int64), np.array([1, 0], dtype=np.uint8),
    np.array([1.0, -1.0], dtype=np.float16), np.array([1.0, -1.0], dtype=np.longdouble),
    [1, -1], (1.0, -1), [np.float32(1.0), np.int16(-1)], np.array([[1.0, -1.0]]), [np.array(1.0), -1.0],
])
def test_integer_and_float_actions_of_any_precision_are_accepted(good):
    env = make().unwrapped
    ref = make().unwrapped
    env.reset(seed=0)
    ref.reset(seed=0)
    obs, r, *_ = env.step(good)
    obs_ref, r_ref, *_ = ref.step(np.array([float(x) for x in np.asarray(good, dtype=object).ravel()]))
    np.testing.assert_array_equal(obs, obs_ref)
    assert r == r_ref


# ---------------------------------------------------------------- plant effects: ranges and stability
@pytest.mark.parametrize("kw,name", [
    ({"torque_bias_r": 1e300}, "torque_bias_r"), ({"torque_bias_l": -1e6}, "torque_bias_l"),
    ({"torque_noise_std": 1e300}, "torque_noise_std"), ({"actuator_lag": 1e300}, "actuator_lag"),
    ({"noise_position": 1e300}, "noise_position"), ({"noise_heading": 4.0}, "noise_heading"),
    ({"noise_velocity": 11.0}, "noise_velocity"), ({"noise_yaw_rate": (0.0, 1e9)}, "noise_yaw_rate"),
    ({"rolling_resistance": 2.0}, "rolling_resistance"), ({"payload_mass": 1e300}, "payload_mass"),
    ({"payload_inertia": 1e9}, "payload_inertia"), ({"viscous_friction": 1e300}, "viscous_friction"),
    ({"payload_mass": True}, "payload_mass"), ({"torque_bias_r": "5"}, "torque_bias_r"),
])
def test_plant_effect_outside_its_range_raises(kw, name):
    with pytest.raises(ValueError, match=name):
        PlantEffects(**kw)
    with pytest.raises(ValueError, match=name):
        make(**kw)


@pytest.mark.parametrize("kw,name", [
    ({"payload_mass": 99_900.0}, "payload_mass"),                 # 200 kg robot + payload > 1e5 kg
    ({"payload_mass": (0.0, 99_900.0)}, "payload_mass"),          # the worst draw counts
    ({"payload_mass": 1e5 - 200.0, "inertia": 9.9e5}, "payload_mass"),  # spread inertia > 1e6 kg·m²
    ({"payload_inertia": 1e6 - 10.0}, "payload_inertia"),
    ({"viscous_friction": 4001.0}, "viscous_friction"),           # > m / dt = 4000 N·s/m: Euler diverges
    ({"viscous_friction": (0.0, 5000.0), "integrator": "rk4"}, "viscous_friction"),
])
def test_plant_effects_checked_against_the_robot(kw, name):
    with pytest.raises(ValueError, match=name):
        make(**kw)


def test_viscous_friction_at_the_stability_bound_stays_finite():
    for kw in ({"viscous_friction": 4000.0}, {"viscous_friction": 8000.0, "substeps": 2},
               {"viscous_friction": 8000.0, "substeps": 2, "integrator": "rk4"}):
        env = make(**kw)
        _finite_episode(env, np.tile([1.0, -1.0], (300, 1)).astype(np.float32))
        assert abs(env.unwrapped.state[3]) < 1.0 and abs(env.unwrapped.state[4]) < 10.0


# ---------------------------------------------------------------- paths
class _HugePath(ReferencePath):
    def evaluate(self, t):
        out = np.zeros((np.size(t), 7))
        out[:, 0] = 1e300
        return out


@pytest.mark.parametrize("factory,name", [
    (lambda: LinePath(speed=1e300), "speed"), (lambda: LinePath(speed=21.0), "speed"),
    (lambda: LinePath(angle=1e3), "angle"), (lambda: LinePath(x0=1e300), "x0"),
    (lambda: LinePath(speed="1"), "speed"),
    (lambda: CirclePath(radius=1e300), "radius"), (lambda: CirclePath(angular_rate=1e300), "angular_rate"),
    (lambda: CirclePath(phase=1e10), "phase"), (lambda: CirclePath(cy=-1e7), "cy"),
    (lambda: CurvaturePath(segments=((1e-300, 0.0, 1.0),)), "segments"),
    (lambda: CurvaturePath(segments=((1e9, 0.0, 0.0),)), "segments"),
    (lambda: CurvaturePath(segments=((1.0, 0.0, 1e6),)), "segments"),
    (lambda: CurvaturePath(segments=(("1", 0.0, 0.0),)), "segments"),
    (lambda: CurvaturePath(heading0=math.inf), "heading0"),
    (lambda: WaypointPath(waypoints=((0.0, 0.0), (1e300, 0.0))), "waypoints"),
    (lambda: WaypointPath(waypoints=(("0", "0"), ("1", "0"))), "waypoints"),
    (lambda: WaypointPath(waypoints=((True, 0.0), (1.0, 0.0))), "waypoints"),
])
def test_path_parameter_outside_its_range_raises(factory, name):
    with pytest.raises(ValueError, match=name):
        factory()


def test_env_path_overrides_are_range_checked():
    with pytest.raises(ValueError, match="speed"):
        make(scenario="recovery_line", speed=1e300)
    with pytest.raises(ValueError, match="radius"):
        make(scenario="recovery_circle", radius=1e300)


def test_user_path_with_huge_values_is_rejected_at_construction():
    with pytest.raises(ValueError, match="_HugePath.evaluate returned values beyond"):
        make(path=_HugePath())


@pytest.mark.parametrize("k,n,name", [(-1, 3, "k"), (0, 0, "n"), (1.0, 3, "k"), (0, 10**9, "n")])
def test_reference_window_arguments_are_checked(k, n, name):
    env = make().unwrapped
    with pytest.raises(ValueError, match=name):
        env.reference_window(k, n)
    with pytest.raises(ValueError, match=name):
        env.error_headings(k, n)


# ---------------------------------------------------------------- finite everywhere inside the ranges
_WORST_ROBOT = dict(mass=0.1, inertia=1e-4, wheel_radius=0.005, half_track=10.0, torque_limit=1e5, dt=1.0)
_WORST_PLANT = dict(torque_bias_r=1e5, torque_bias_l=-1e5, torque_noise_std=1e5, noise_position=1.0,
                    noise_heading=math.pi, noise_velocity=10.0, noise_yaw_rate=10.0, actuator_lag=10.0,
                    rolling_resistance=1.0, input_delay=3, integrator="rk4", substeps=3)


@pytest.mark.parametrize("scenario,frame", [("recovery_line", "global"), ("recovery_circle", "robot"),
                                            ("aisle_turn", "global")])
def test_the_extremes_of_every_range_give_finite_observations_and_rewards(scenario, frame):
    """The robot corner that accelerates most (lightest, smallest wheel, largest torque, longest
    sample), the worst plant effects, the largest start error and reward scale, full torque on both
    wheels in opposite and equal directions."""
    env = make(scenario=scenario, obs_frame=frame, initial_lateral_error=1.2, initial_heading_error=math.pi,
               reward_scale=1e6, n_samples=400, **_WORST_ROBOT, **_WORST_PLANT)
    actions = np.concatenate([np.tile([1.0, -1.0], (200, 1)), np.tile([1.0, 1.0], (200, 1))])
    actions = actions.astype(np.float32)
    assert _finite_episode(env, actions) == 400


def test_longest_episode_at_full_torque_stays_finite():
    """MAX_N_SAMPLES samples of 1 s at the largest yaw acceleration (2e11 rad/s²): yaw rate ~2e16
    rad/s, heading ~1e21 rad, all finite in the float32 observation; the cost saturates."""
    env = make(scenario="recovery_line", n_samples=100_000, horizon=1, **_WORST_ROBOT)
    env.reset(seed=0)
    base = env.unwrapped
    a = np.array([1.0, 0.9], dtype=np.float32)
    for _ in range(99_999):
        obs, r, _, trunc, _ = base.step(a)
    assert trunc
    assert np.all(np.isfinite(obs)) and math.isfinite(r) and np.isfinite(np.float32(r))
    assert abs(base.state[4]) > 1e15 and r == -base.reward_scale * COST_CAP


# ---------------------------------------------------------------- Kanayama: the whole observation
@pytest.mark.parametrize("where", ["header", "row0", "row1", "row2", "last"])
@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_kanayama_rejects_a_non_finite_entry_anywhere(where, bad):
    env = make()
    pol = KanayamaPolicy.from_env(env)
    obs, _ = env.reset(seed=0)
    index = {"header": 3, "row0": 6, "row1": 6 + 7 + 4, "row2": 6 + 14, "last": len(obs) - 1}[where]
    obs = obs.copy()
    obs[index] = bad
    action, _ = pol.predict(obs)
    np.testing.assert_array_equal(action, [0.0, 0.0])
    assert pol.last_info["status"] == "invalid_observation" and pol.last_info["fallback"]
    batch, _ = pol.predict(np.stack([obs, env.reset(seed=0)[0]]))
    assert pol.last_info[0]["status"] == "invalid_observation"
    assert pol.last_info[1]["status"] != "invalid_observation"
    np.testing.assert_array_equal(batch[0], [0.0, 0.0])
