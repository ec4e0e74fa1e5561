"""The recipes of CONTRIBUTING.md, shown by toy examples: a new constraint block (a class and the
variant record that lists it) and a new solver mode (a class and its entry in
``controllers.modes.MODES``) need no other file."""

from __future__ import annotations

import dataclasses

import casadi as ca
import gymnasium as gym
import numpy as np
import pytest

import corridor_env  # noqa: F401
from controllers import modes
from controllers.constraints import ConstraintBlock
from controllers.nlp import NLPProblem
from controllers.nmpc import NMPCPolicy
from controllers.nmpc_settings import settings_from_env
from controllers.variants import VARIANTS

HORIZON = 6
V_MAX = 0.45  # m/s: below the recovery line's 0.5 m/s, so the cap binds


class SpeedCap(ConstraintBlock):
    """A toy block: the predicted speed v_i <= V_MAX + S_v,i, its own slack with a quadratic
    penalty (a constant bound: no runtime parameter)."""

    name = "speed_cap"
    rows_per_step = 1
    slack = "S_v"
    owns_slack = True

    def rows(self, ocp, i):
        return [ocp.X[i + 1][3] - ocp.slacks["S_v"][i]]

    def bounds(self, ocp):
        return [-np.inf], [V_MAX], [-np.inf], [ca.DM(V_MAX)]

    def penalty(self, ocp, S):
        return 1e3 * S**2

    def guess(self, ocp, w, P, theta, numeric):
        w[ocp.w_layout.slice("S_v")] = 0.0


def test_a_new_constraint_block_is_a_class_and_a_record():
    capped = dataclasses.replace(VARIANTS["improved"], name="improved_capped", paper=False,
                                 blocks=(SpeedCap,))
    env = gym.make("CorridorTracking-v0", scenario="recovery_line")
    base = NLPProblem(settings_from_env(env, "improved", prediction_horizon=HORIZON, compiled=False))
    prob = NLPProblem(settings_from_env(env, capped, prediction_horizon=HORIZON, compiled=False))
    f = prob.formulation
    assert [b.name for b in f.blocks] == ["centre_soft", "speed_cap"]
    assert prob.n_w == base.n_w + HORIZON and prob.n_g == base.n_g + HORIZON
    assert [b.name for b in f.w_layout.blocks] == ["tau", "S", "S_v"]
    # per step: the centre's two rows, then the cap's (time-major: one shift for all)
    assert list(prob.ubg[:3]) == [0.05, 0.05, V_MAX] and f.g_layout.block("corridor").dim == 3
    pol = NMPCPolicy.from_env(env, variant=capped, prediction_horizon=HORIZON, compiled=False)
    obs, _ = env.reset(seed=0)
    for _ in range(30):
        obs, *_ = env.step(pol.predict(obs)[0])
        assert pol.last_info["success"]
    slack = pol.last_solution()[f.w_layout.slice("S_v")]
    assert np.all(slack >= 0.0) and slack.max() < 0.05
    # the cap holds the robot below the reference's 0.5 m/s, where the plain variant tracks it
    assert env.unwrapped.state[3] < 0.5 - 0.02, env.unwrapped.state


class CappedSQP(modes.SQPMode):
    """A toy solver mode: sqpmethod with at most two iterations, then the IPOPT retry."""

    name = "sqp_capped"
    default_max_iter = 2
    chain = ("solve", "ipopt_retry")


def test_a_new_solver_mode_is_a_class_and_its_entry(monkeypatch):
    monkeypatch.setitem(modes.MODES, CappedSQP.name, CappedSQP())
    env = gym.make("CorridorTracking-v0", scenario="recovery_line")
    pol = NMPCPolicy.from_env(env, solver="sqp_capped", prediction_horizon=HORIZON, compiled=False)
    assert pol.mode.name == "sqp_capped" and pol.settings.solver.max_iter == 2
    assert pol.settings.solver.casadi_options()["max_iter"] == 2
    obs, _ = env.reset(seed=0)
    chains = []
    for _ in range(20):
        obs, *_ = env.step(pol.predict(obs)[0])
        chains.append(pol.last_info["steps"])
    assert chains[0] == ("ipopt_cold_start",)
    assert ("sqp_capped",) in chains[1:]
    assert all(c[0] == "sqp_capped" and set(c[1:]) <= {"ipopt_retry"} for c in chains[1:])
    with pytest.raises(ValueError, match="solver must be one of"):
        NMPCPolicy.from_env(env, solver="no_such_mode")
