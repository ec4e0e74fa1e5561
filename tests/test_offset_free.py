"""Offset-free NMPC (controllers.offset_free): the registry's names, the estimate in last_info and
its reset, per env index, the composition with dead-time compensation, and the targets on fixed
seeds (short episodes; the full-length numbers are scripts/offset_free_targets.py's)."""

import math

import numpy as np
import pytest

import corridor_env  # noqa: F401
from controllers import NMPCPolicy, make_controller
from controllers.offset_free import OffsetFreeNMPCPolicy
from controllers.registry import CONTROLLERS
from corridor_env.env import CorridorTrackingEnv
from corridor_env.runner import run_episode

BIAS = {"torque_bias_r": 3.0, "torque_bias_l": -3.0}
#: The bias case: a line at 0.6 m/s started on the path, 30 ms lag and a 60 kg payload.
LINE = {"speed": 0.6, "initial_lateral_error": 0.0, "actuator_lag": 0.03, "payload_mass": 60.0}


def _run(name, scenario, n_samples, seed=0, **kw):
    env = CorridorTrackingEnv(scenario, n_samples=n_samples, **kw)
    return run_episode(env, make_controller(name, env), seed=seed)


def test_registered_names_and_the_offset_free_keyword():
    assert {"nmpc_improved_of", "nmpc_standard_of"} <= set(CONTROLLERS)
    env = CorridorTrackingEnv("recovery_line", n_samples=10)
    for pol, variant in ((make_controller("nmpc_improved_of", env), "improved"),
                         (make_controller("nmpc_standard_of", env), "standard"),
                         (make_controller("nmpc_improved", env, offset_free=True), "improved"),
                         (make_controller("nmpc_improved_of", env, offset_free=True), "improved"),
                         (NMPCPolicy.from_env(env, variant="hard", offset_free=True), "hard")):
        assert isinstance(pol, OffsetFreeNMPCPolicy) and pol.variant == variant
    assert not isinstance(make_controller("nmpc_improved", env), OffsetFreeNMPCPolicy)
    pol = NMPCPolicy.from_env(env, offset_free=True, estimator={"disturbance_walk_std": 0.1})
    assert pol.estimator.settings.disturbance_walk_std == 0.1
    with pytest.raises(ValueError, match="estimator"):
        NMPCPolicy.from_env(env, estimator={"disturbance_walk_std": 0.1})
    with pytest.raises(ValueError, match="offset_free"):
        NMPCPolicy.from_env(env, offset_free="yes")
    with pytest.raises(ValueError, match="saturation"):
        NMPCPolicy.from_env(env, offset_free=True, estimator={"saturation": 2.0})


def test_offset_removed_on_the_biased_line():
    """The paper's NMPC keeps a steady offset of about d_safe under the bias (outside the corridor
    most of the time); the offset-free one does not, and its estimate is the bias."""
    plain = _run("nmpc_improved", "recovery_line", 160, **LINE, **BIAS)
    of = _run("nmpc_improved_of", "recovery_line", 160, **LINE, **BIAS)
    assert plain.metrics["viol_pct"] > 50.0
    assert of.metrics["latP95"] <= 0.02 and of.metrics["viol_pct"] <= 5.0
    assert of.metrics["collision_pct"] == 0.0
    d = np.array([i["disturbance"] for i in of.log.policy_info])
    assert np.array_equal(d[0], [0.0, 0.0])
    assert np.allclose(d[-1], [3.0, -3.0], atol=0.05)
    assert all(np.all(np.abs(t) <= 50.0) for t in of.log.torque)


@pytest.mark.parametrize("scenario", ["recovery_line", "recovery_circle"])
def test_rolling_resistance_targets(scenario):
    of = _run("nmpc_improved_of", scenario, 320, rolling_resistance=0.02)  # the 0.5 s recovery < 5 %
    assert of.metrics["latP95"] <= 0.02 and of.metrics["viol_pct"] <= 5.0
    assert of.metrics["collision_pct"] == 0.0
    d = of.log.policy_info[-1]["disturbance"]
    assert d[0] < -1.0 and d[1] < -1.0  # the resistance, about -1.96 N·m per wheel


@pytest.mark.parametrize("scenario", ["recovery_line", "recovery_circle"])
def test_nominal_plant_within_two_millimetres_of_improved(scenario):
    plain = _run("nmpc_improved", scenario, 200)
    of = _run("nmpc_improved_of", scenario, 200)
    assert abs(of.metrics["latP95"] - plain.metrics["latP95"]) <= 0.002
    assert abs(of.metrics["viol_pct"] - plain.metrics["viol_pct"]) <= 1.0


class _BiasStep:
    """Runs a policy and switches the plant's wheel-torque bias on at sample ``k_step``."""

    def __init__(self, env, policy, k_step, bias):
        self.env, self.policy, self.k_step, self.bias, self.k = env, policy, k_step, bias, 0

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        if self.k == self.k_step:  # the plant's constant bias, from this sample on
            plant = self.env.plant
            plant.values.update(torque_bias_r=self.bias[0], torque_bias_l=self.bias[1])
            plant.active = True
        self.k += 1
        out = self.policy.predict(obs, state, episode_start, deterministic)
        self.last_info = self.policy.last_info
        return out


def test_bias_step_mid_episode_error_back_below_5_mm_within_2_s():
    env = CorridorTrackingEnv("recovery_line", n_samples=200, speed=0.6, initial_lateral_error=0.0)
    k_step = 80
    res = run_episode(env, _BiasStep(env, make_controller("nmpc_improved_of", env), k_step, (3.0, -3.0)))
    e = np.abs(res.log.e_lat)
    back = k_step + int(round(2.0 / env.params.dt))
    assert np.max(e[:k_step + 1]) < 1e-6          # on the path before the step
    assert np.max(e[k_step:]) > 0.001             # the step does push the robot off
    assert np.max(e[back:]) < 0.005, np.max(e[back:])
    assert e[-1] < 0.001                          # and the offset goes away
    plain = run_episode(env, _BiasStep(env, make_controller("nmpc_improved", env), k_step, (3.0, -3.0)))
    assert np.min(np.abs(plain.log.e_lat[back:])) > 0.02  # without the estimate: a steady offset


def test_estimate_resets_with_the_episode_and_is_per_index():
    env_a = CorridorTrackingEnv("recovery_line", n_samples=60, **BIAS)
    env_b = CorridorTrackingEnv("recovery_line", n_samples=60, torque_bias_r=-2.0, torque_bias_l=-2.0)
    pol = make_controller("nmpc_improved_of", env_a)
    obs_a, _ = env_a.reset(seed=0)
    obs_b, _ = env_b.reset(seed=0)
    lim = env_a.params.torque_limit
    for k in range(40):
        act, _ = pol.predict(np.stack([obs_a, obs_b]), episode_start=np.array([k == 0, k == 0]))
        obs_a, *_ = env_a.step(act[0])
        obs_b, *_ = env_b.step(act[1])
    assert np.allclose(pol.disturbance(0), [3.0, -3.0], atol=0.1)
    assert np.allclose(pol.disturbance(1), [-2.0, -2.0], atol=0.1)
    assert [len(i["disturbance"]) for i in pol.last_info] == [2, 2]
    # a new episode on index 1 only: its estimate starts again from zero, index 0 keeps its own
    obs_b, _ = env_b.reset(seed=1)
    pol.predict(np.stack([obs_a, obs_b]), episode_start=np.array([False, True]))
    assert pol.last_info[1]["disturbance"] == [0.0, 0.0]
    assert np.allclose(pol.last_info[0]["disturbance"], [3.0, -3.0], atol=0.1)
    pol.reset()
    assert np.array_equal(pol.disturbance(0), [0.0, 0.0])
    assert math.isfinite(lim)


def test_composes_with_dead_time_compensation():
    """Bias and a 2-sample input delay: the compensated offset-free NMPC removes the offset; the
    estimator is fed the torque leaving the delay buffer."""
    kw = {**LINE, **BIAS, "input_delay": 2, "horizon": 22}
    env = CorridorTrackingEnv("recovery_line", n_samples=160, **kw)
    pol = NMPCPolicy.from_env(env, variant="improved", compensated_delay="env", offset_free=True)
    assert pol.compensated_delay == 2 and pol.settings.prediction_horizon == 20
    res = run_episode(env, pol, seed=0)
    assert res.metrics["latP95"] <= 0.02 and res.metrics["viol_pct"] <= 5.0
    assert np.allclose(res.log.policy_info[-1]["disturbance"], [3.0, -3.0], atol=0.05)
    plain = run_episode(env, NMPCPolicy.from_env(env, variant="improved", compensated_delay="env"), seed=0)
    assert plain.metrics["viol_pct"] > 50.0


def test_the_sweep_runs_the_offset_free_variants_on_the_new_disturbance_levels():
    from corridor_env import sweep
    from corridor_nmpc import experiments

    conds = [c for c in sweep.conditions(axes=["disturbance", "delay"])
             if c.label in ("bias ±3 N·m", "rolling 0.02", "2 samples")]
    assert len(conds) == 3
    names = {"nmpc_improved_of": "nmpc_improved_of", "nmpc_improved_of_dc": "nmpc_improved_of_dc"}
    result = experiments.run_sweep(conds, names, seeds=[0], n_samples=12, n_jobs=1, progress=False)
    results, _ = sweep.aggregate(result, conds)
    cells = {(r["condition"], r["controller"]) for r in results}
    assert ("disturbance=bias ±3 N·m", "nmpc_improved_of") in cells
    assert ("delay=2 samples", "nmpc_improved_of_dc") in cells       # compensated on the delay axis only
    assert ("disturbance=rolling 0.02", "nmpc_improved_of_dc") not in cells
