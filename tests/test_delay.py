"""Dead-time compensation of the NMPC (``compensated_delay``): validation, the pending-input memory,
and the closed loop on a delayed plant against the delay-free one."""

import numpy as np
import pytest

import corridor_env  # noqa: F401
from controllers import NMPCPolicy
from corridor_env.env import CorridorTrackingEnv
from corridor_env.runner import run_episode

START = {"initial_lateral_error": 0.09, "initial_heading_error": -0.03}  # outside the corridor


class ZeroThen:
    """``d`` zero-torque steps (what a delay-d plant applies first), then ``policy``."""

    def __init__(self, policy: NMPCPolicy, d: int) -> None:
        self.policy, self.d, self.k = policy, d, 0

    def predict(self, obs, state=None, episode_start=None, deterministic=True):
        if episode_start is not None and np.any(episode_start):
            self.k = 0
            self.policy.reset()
        self.k += 1
        if self.k <= self.d:
            return np.zeros(2, dtype=np.float32), state
        return self.policy.predict(obs, state, None, deterministic)


@pytest.mark.parametrize("scenario", ["recovery_line", "aisle_turn"])
def test_delay_aware_closed_loop_equals_the_delay_free_one_shifted(scenario):
    """No noise, nominal plant but for a 3-sample delay: the compensated NMPC's command at k is
    the delay-free NMPC's at k + 3 (started after the 3 zero-torque samples the delayed plant
    applies first), and the two closed loops coincide; without compensation they do not."""
    d = 3
    env_d = CorridorTrackingEnv(scenario, n_samples=80, input_delay=d, horizon=20 + d)
    env_0 = CorridorTrackingEnv(scenario, n_samples=80)
    aware = NMPCPolicy.from_env(env_d, variant="improved", compensated_delay=d)
    assert aware.settings.prediction_horizon == 20 and aware.compensated_delay == d
    a = run_episode(env_d, aware, options=START)
    b = run_episode(env_0, ZeroThen(NMPCPolicy.from_env(env_0, variant="improved"), d), options=START)
    # the observation is float32: the predicted state differs from the true one by rounding only
    assert np.max(np.abs(a.log.torque[:-d] - b.log.torque[d:])) < 1e-3          # N·m, of ±50
    assert np.max(np.abs(a.log.state - b.log.state)) < 1e-5
    assert all(i["success"] for i in a.log.policy_info)
    plain = run_episode(env_d, NMPCPolicy.from_env(env_d, variant="improved"), options=START)
    assert np.max(np.abs(plain.log.state[:, :2] - b.log.state[:, :2])) > 1e-2


def test_pending_inputs_are_the_last_commands_and_reset():
    env = CorridorTrackingEnv("recovery_line", n_samples=30, input_delay=2, horizon=22)
    pol = NMPCPolicy.from_env(env, variant="standard", compensated_delay="env")
    assert pol.compensated_delay == 2
    obs, _ = env.reset(options=START)
    assert np.array_equal(pol.pending_inputs(), np.zeros((2, 2)))
    sent = []
    for k in range(4):
        action, _ = pol.predict(obs, episode_start=np.array([k == 0]))
        sent.append(action.astype(np.float64) * env.params.torque_limit)
        obs, *_ , info = env.step(action)
        if k >= 1:  # the plant applies the command sent two steps earlier
            assert np.allclose(info["applied_torque"], sent[k - 2] if k >= 2 else 0.0)
    assert np.array_equal(pol.pending_inputs(), np.array(sent[-2:]))
    pol.predict(obs, episode_start=np.array([True]))  # a new episode: the buffer restarts empty
    assert np.array_equal(pol.pending_inputs()[0], np.zeros(2))
    pol.reset(0)
    assert np.array_equal(pol.pending_inputs(), np.zeros((2, 2)))
    # a batch keeps one buffer per env index
    batch = np.stack([obs, obs])
    pol.predict(batch, episode_start=np.array([True, True]))
    pol.reset(1)
    assert np.any(pol.pending_inputs(0) != 0) and np.array_equal(pol.pending_inputs(1), np.zeros((2, 2)))


def test_zero_delay_is_the_plain_controller():
    env = CorridorTrackingEnv("recovery_line", n_samples=20)
    a = run_episode(env, NMPCPolicy.from_env(env, variant="improved", compensated_delay=0), options=START)
    b = run_episode(env, NMPCPolicy.from_env(env, variant="improved"), options=START)
    assert np.array_equal(a.log.action, b.log.action)


@pytest.mark.parametrize("bad", [-1, 1.5, 2.0, True, False, None, "2", "plant"])
def test_bad_compensated_delay_is_a_value_error_naming_it(bad):
    env = CorridorTrackingEnv("recovery_line", n_samples=10, horizon=23)
    with pytest.raises(ValueError, match="compensated_delay"):
        NMPCPolicy.from_env(env, variant="improved", compensated_delay=bad)


def test_compensated_delay_too_large_for_the_preview():
    env = CorridorTrackingEnv("recovery_line", n_samples=10)            # preview horizon 20
    with pytest.raises(ValueError, match="compensated_delay"):
        NMPCPolicy.from_env(env, variant="improved", compensated_delay=19)    # would leave N_p = 1
    with pytest.raises(ValueError, match="compensated_delay"):
        NMPCPolicy.from_env(env, variant="improved", compensated_delay=1, prediction_horizon=20)
    assert NMPCPolicy.from_env(env, variant="improved", compensated_delay=3).settings.prediction_horizon == 17
    from controllers.nmpc_settings import settings_from_env

    with pytest.raises(ValueError, match="compensated_delay"):
        NMPCPolicy(settings_from_env(env, "improved"), obs_horizon=20, compensated_delay=1)


def test_compensated_delay_from_the_env():
    env = CorridorTrackingEnv("recovery_line", n_samples=10, input_delay=3, horizon=23)
    assert NMPCPolicy.from_env(env, compensated_delay="env").compensated_delay == 3
    assert NMPCPolicy.from_env(env).compensated_delay == 0                    # opt-in: the default is none
    assert NMPCPolicy.from_env(CorridorTrackingEnv("recovery_line", n_samples=10),
                               compensated_delay="env").compensated_delay == 0
    ranged = CorridorTrackingEnv("recovery_line", n_samples=10, input_delay=(1, 3), horizon=23)
    with pytest.raises(ValueError, match="fixed input_delay"):
        NMPCPolicy.from_env(ranged, compensated_delay="env")


def test_delay_study_document_and_tables():
    from corridor_env.report import delay_markdown
    from corridor_nmpc.experiments import delay_study

    cells = (("improved", 0, 0), ("improved", 2, 2), ("improved", 0, 2))
    doc = delay_study([0, 1], n_samples=12, n_jobs=1, scenarios=["aisle_turn"], cells=cells,
                      progress=False)
    assert [(c["variant"], c["assumed"], c["true"]) for c in doc["cells"]] == list(cells)
    for c in doc["cells"]:
        assert c["seeds"] == [0, 1] and len(c["episodes"]) == 2
        assert {"latP95", "viol_pct", "clearance_min", "fallback_pct"} <= set(c["episodes"][0])
    # paired: the same seeds give the same starts; the delay changes the closed loop
    free, comp, plain = (c["episodes"] for c in doc["cells"])
    def exact(e):
        return {k: v for k, v in e.items() if k != "t_ms"}

    assert exact(free[0]) != exact(plain[0])
    md = delay_markdown(doc)
    assert "## aisle_turn" in md and md.count("| improved |") == 3 and "[" in md
