"""Plant effects (corridor_env.plant): each changes the plant as modelled; all off is bit-identical."""

import math

import gymnasium as gym
import numpy as np
import pytest

import corridor_env  # noqa: F401
from corridor_env import dynamics
from corridor_env.env import CorridorTrackingEnv
from corridor_env.params import RobotParams
from corridor_env.plant import GRAVITY, V_EPS, Plant, PlantEffects

P = RobotParams()


class _NominalEnv(CorridorTrackingEnv):
    """The env with the foundation's plant step, for the bit-identity check."""

    def _plant_step(self, X, tau):
        return dynamics.step(X, tau, self.params)


def _rollout(env, seed=3, n=40, action_seed=7):
    rng = np.random.default_rng(action_seed)
    obs, info = env.reset(seed=seed)
    out = [(obs, 0.0, info)]
    for _ in range(n):
        obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 2))
        out.append((obs, r, info))
    return out


def _same(a, b):
    for (oa, ra, ia), (ob, rb, ib) in zip(a, b, strict=True):
        assert np.array_equal(oa, ob)
        assert ra == rb
        assert ia.keys() == ib.keys()
        for key in ia:
            assert np.array_equal(np.asarray(ia[key]), np.asarray(ib[key])), key


@pytest.mark.parametrize("scenario", ["recovery_line", "recovery_circle", "aisle_turn"])
def test_all_off_is_bit_identical(scenario):
    kw = dict(scenario=scenario, initial_error_range=(0.1, 0.05))
    ref = _rollout(_NominalEnv(**kw))
    _same(ref, _rollout(CorridorTrackingEnv(**kw)))
    _same(ref, _rollout(CorridorTrackingEnv(plant_effects=PlantEffects(), **kw)))
    # explicit zeros and zero-width ranges (drawn, but zero) are also the nominal plant
    zeros = dict(payload_mass=0.0, rolling_resistance=(0.0, 0.0), input_delay=(0, 0), noise_position=0.0)
    _same(ref, _rollout(CorridorTrackingEnv(**zeros, **kw)))


def _one_step(tau, state=None, **effects):
    env = CorridorTrackingEnv("recovery_line", **effects).unwrapped
    env.reset(seed=0)
    if state is not None:
        env._X = np.array(state, dtype=np.float64)
    X0 = env.state
    _, _, _, _, info = env.step(np.asarray(tau) / P.torque_limit)
    return X0, env.state, info, env


def test_payload_changes_mass_and_inertia():
    tau = np.array([20.0, 5.0])
    X0, X1, _, env = _one_step(tau, payload_mass=100.0, payload_inertia=30.0)
    m, inertia = P.mass + 100.0, P.inertia + 30.0
    assert X1[3] == pytest.approx(X0[3] + P.dt * tau.sum() / (m * P.wheel_radius), rel=1e-12)
    w_dot = P.half_track * (tau[0] - tau[1]) / (inertia * P.wheel_radius)
    assert X1[4] == pytest.approx(X0[4] + P.dt * w_dot, rel=1e-12)
    # default payload inertia: spread uniformly over the footprint
    _, _, _, env = _one_step(tau, payload_mass=120.0)
    assert env.plant_values["payload_inertia"] == pytest.approx(120.0 * (1.2**2 + 1.0**2) / 12)
    assert env.params.mass == P.mass  # the controllers' nominal model is unchanged


def test_rolling_resistance_and_viscous_friction():
    state = [0.0, 0.0, 0.3, 0.5, 0.2]
    X0, X1, _, _ = _one_step([0.0, 0.0], state=state, rolling_resistance=0.02)
    v_r, v_l = 0.5 + P.half_track * 0.2, 0.5 - P.half_track * 0.2
    F = 0.02 * P.mass * GRAVITY / 2 * np.tanh(np.array([v_r, v_l]) / V_EPS)
    assert X1[3] == pytest.approx(0.5 - P.dt * F.sum() / P.mass, rel=1e-12)
    assert X1[4] == pytest.approx(0.2 - P.dt * P.half_track * (F[0] - F[1]) / P.inertia, rel=1e-9)
    X0, X1, _, _ = _one_step([0.0, 0.0], state=state, viscous_friction=40.0)
    assert X1[3] == pytest.approx(0.5 - P.dt * 2 * 40.0 * 0.5 / P.mass, rel=1e-12)
    assert X1[4] == pytest.approx(0.2 - P.dt * 2 * 40.0 * P.half_track**2 * 0.2 / P.inertia, rel=1e-12)


def test_torque_bias_and_random_disturbance():
    X0, X1, info, _ = _one_step([0.0, 0.0], torque_bias_r=3.0, torque_bias_l=-1.0)
    assert X1[3] == pytest.approx(X0[3] + P.dt * 2.0 / (P.mass * P.wheel_radius), rel=1e-12)
    assert np.allclose(info["applied_torque"], [3.0, -1.0])
    assert np.array_equal(info["torque"], [0.0, 0.0])
    env = CorridorTrackingEnv("recovery_line", torque_noise_std=2.0)
    samples = []
    for seed in (1, 1, 2):
        env.reset(seed=seed)
        samples.append(np.array([env.step(np.zeros(2))[4]["applied_torque"] for _ in range(400)]))
    assert np.array_equal(samples[0], samples[1])       # seeded
    assert not np.array_equal(samples[0], samples[2])
    assert samples[0].std() == pytest.approx(2.0, rel=0.1)
    assert abs(samples[0].mean()) < 0.3


def test_actuator_lag_first_order():
    T_a = 0.1
    tau = np.array([10.0, 10.0])
    env = CorridorTrackingEnv("recovery_line", actuator_lag=T_a).unwrapped
    env.reset(seed=0)
    v0 = env.state[3]
    info = env.step(tau / P.torque_limit)[4]
    avg = 10.0 * (1.0 - T_a / P.dt * (1.0 - math.exp(-P.dt / T_a)))
    assert np.allclose(info["applied_torque"], avg)
    assert env.state[3] == pytest.approx(v0 + P.dt * 2 * avg / (P.mass * P.wheel_radius), rel=1e-12)
    for _ in range(40):
        info = env.step(tau / P.torque_limit)[4]
    assert np.allclose(info["applied_torque"], 10.0, atol=1e-6)


@pytest.mark.parametrize("delay", [1, 3])
def test_input_delay(delay):
    env = CorridorTrackingEnv("recovery_line", input_delay=delay)
    env.reset(seed=0)
    cmds = [np.array([0.1 * (i + 1), -0.05 * (i + 1)]) for i in range(8)]
    applied = [env.step(c)[4]["applied_torque"] for c in cmds]
    for i, a in enumerate(applied):
        expected = np.zeros(2) if i < delay else cmds[i - delay] * P.torque_limit
        assert np.allclose(a, expected)


def test_measurement_noise_only_in_observation():
    clean = CorridorTrackingEnv("recovery_line")
    noisy = CorridorTrackingEnv("recovery_line", noise_position=0.01, noise_heading=0.02,
                                noise_velocity=0.03, noise_yaw_rate=0.04)
    oc, ic = clean.reset(seed=5)
    on, inn = noisy.reset(seed=5)
    dx, dth, dv, dw = [], [], [], []
    for _ in range(600):
        oc, _, _, _, ic = clean.step(np.zeros(2))
        on, _, _, _, inn = noisy.step(np.zeros(2))
        assert inn["e_lat"] == ic["e_lat"] and np.array_equal(inn["state"], ic["state"])
        dx.append(on[6] - oc[6])
        dth.append(on[8] - oc[8])
        dv.append(on[1] - oc[1])
        dw.append(on[2] - oc[2])
    for series, std in ((dx, 0.01), (dth, 0.02), (dv, 0.03), (dw, 0.04)):
        assert np.std(series) == pytest.approx(std, rel=0.15)


def test_rk4_integrates_continuous_time():
    # torque-free motion on an arc: the exact solution is known
    v, w, th = 0.5, 0.4, 0.3
    state = [0.0, 0.0, th, v, w]
    exact = np.array([v / w * (math.sin(th + w * P.dt) - math.sin(th)),
                      -v / w * (math.cos(th + w * P.dt) - math.cos(th)), th + w * P.dt])
    _, X_e, _, _ = _one_step([0.0, 0.0], state=state)
    _, X_rk, _, _ = _one_step([0.0, 0.0], state=state, integrator="rk4", substeps=4)
    err_e = np.abs(X_e[:3] - exact).max()
    err_rk = np.abs(X_rk[:3] - exact).max()
    assert err_e > 1e-5
    assert err_rk < 1e-10


def test_domain_randomisation_draws_per_episode():
    env = CorridorTrackingEnv("recovery_line", payload_mass=(0.0, 300.0), input_delay=(0, 3))
    draws = []
    for seed in range(12):
        env.reset(seed=seed)
        draws.append((env.plant_values["payload_mass"], env.plant_values["input_delay"]))
    masses = [d[0] for d in draws]
    assert all(0.0 <= m <= 300.0 for m in masses) and len(set(masses)) == 12
    assert {d[1] for d in draws} <= {0, 1, 2, 3} and len({d[1] for d in draws}) > 1
    env.reset(seed=4)
    assert (env.plant_values["payload_mass"], env.plant_values["input_delay"]) == draws[4]
    # the initial-error draws come first and are unchanged by the plant draws
    a = CorridorTrackingEnv("recovery_line", initial_error_range=(0.1, 0.05))
    b = CorridorTrackingEnv("recovery_line", initial_error_range=(0.1, 0.05), payload_mass=(0.0, 300.0))
    assert np.array_equal(a.reset(seed=9)[1]["state"], b.reset(seed=9)[1]["state"])


@pytest.mark.parametrize("kw, name", [
    ({"payload_mass": -1.0}, "payload_mass"),
    ({"rolling_resistance": float("nan")}, "rolling_resistance"),
    ({"input_delay": 1.5}, "input_delay"),
    ({"actuator_lag": (0.2, 0.1)}, "actuator_lag"),
    ({"integrator": "midpoint"}, "integrator"),
    ({"substeps": 0}, "substeps"),
    ({"noise_heading": "x"}, "noise_heading"),
])
def test_bad_effects_raise_naming_the_field(kw, name):
    with pytest.raises(ValueError, match=name):
        PlantEffects(**kw)
    with pytest.raises(ValueError, match=name):
        gym.make("CorridorTracking-v0", **kw)


def test_plant_effects_mapping_and_unknown_field():
    env = CorridorTrackingEnv("recovery_line", plant_effects={"payload_mass": 50.0}, input_delay=2)
    assert env.plant_effects.payload_mass == 50.0 and env.plant_effects.input_delay == 2
    with pytest.raises(ValueError, match="payload"):
        CorridorTrackingEnv("recovery_line", plant_effects={"payload": 50.0})


@pytest.mark.parametrize("effect, value, dynamics", [
    ("payload_mass", 100.0, True), ("payload_inertia", 5.0, True), ("rolling_resistance", (0.0, 0.02), True),
    ("viscous_friction", 1.0, True), ("torque_bias_l", -2.0, True), ("torque_noise_std", 1.0, True),
    ("actuator_lag", 0.05, True), ("input_delay", 1, True), ("integrator", "rk4", True),
    ("substeps", 2, True),
    ("noise_position", 0.01, False), ("noise_yaw_rate", (0.0, 0.01), False),
])
def test_settings_and_draws_share_one_nominal_test(effect, value, dynamics):
    """``PlantEffects.is_nominal`` and ``Plant.active``/``noisy`` come from the same helpers."""
    assert PlantEffects().is_nominal and PlantEffects(rolling_resistance=(0.0, 0.0)).is_nominal
    effects = PlantEffects(**{effect: value})
    assert not effects.is_nominal
    plant = Plant(effects, P)
    plant.reset(np.random.default_rng(1))  # ranges draw a non-zero value almost surely
    assert plant.active is dynamics and plant.noisy is (not dynamics)
