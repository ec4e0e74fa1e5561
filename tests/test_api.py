"""The controllers' common interface: ``reset(index=None)`` and the ``last_info`` schema (PolicyInfo)."""

from __future__ import annotations

import typing
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import corridor_env  # noqa: F401
from controllers import KanayamaPolicy, NMPCPolicy, RLPolicy
from controllers.base import POLICY_INFO_KEYS, PolicyInfo, policy_info

MODELS = Path(__file__).resolve().parents[1] / "models"
TYPES = {"success": bool, "solve_time_s": float, "iterations": int, "fallback": bool, "detail": str,
         "steps": tuple}


def test_schema_keys_are_the_typed_dict():
    assert tuple(typing.get_type_hints(PolicyInfo)) == POLICY_INFO_KEYS
    info = policy_info("ok", True, 1e-3)
    assert tuple(info) == POLICY_INFO_KEYS
    assert info["fallback"] is False and info["fallback_source"] is None and info["slack_max"] is None
    fb = policy_info("x", False, 0.0, 3, "zero", 0.25)
    assert fb["fallback"] is True and fb["iterations"] == 3 and fb["slack_max"] == 0.25


def check(info: dict, slack: str) -> None:
    """``slack``: ``"plan"`` (soft NMPC: a float for every solved plan), ``"fallback"`` (hard NMPC:
    a float for its soft fallback's plan only) or ``"never"``."""
    assert set(info) == set(POLICY_INFO_KEYS), sorted(info)
    for key, typ in TYPES.items():
        assert type(info[key]) is typ, (key, info[key])
    assert isinstance(info["status"], str) and info["status"]  # NMPC: a str enum (controllers.status)
    assert all(isinstance(s, str) for s in info["steps"])
    assert info["fallback"] == (info["fallback_source"] is not None)
    assert info["fallback_source"] is None or isinstance(info["fallback_source"], str)
    src = info["fallback_source"]
    expected = ((slack == "plan" and src in (None, "ipopt"))
                or (slack == "fallback" and src == "soft"))
    if expected:
        assert isinstance(info["slack_max"], float) and info["slack_max"] >= 0.0, info
    else:
        assert info["slack_max"] is None, info


def controllers(env):
    kinds = {"standard": "never", "hard": "fallback", "improved": "plan", "soft_fixed": "plan"}
    out = [(f"nmpc_{v}", NMPCPolicy.from_env(env, variant=v), k) for v, k in kinds.items()]
    out.append(("kanayama", KanayamaPolicy.from_env(env), "never"))
    return out


def test_every_controller_reports_the_schema_and_resets():
    env = gym.make("CorridorTracking-v0", scenario="recovery_line", n_samples=6)
    for name, pol, slack in controllers(env):
        assert pol.last_info == {}, name
        obs, _ = env.reset(seed=0)
        for _ in range(3):
            action, _ = pol.predict(obs)
            check(pol.last_info, slack)
            obs, *_ = env.step(action)
        bad = obs.copy()
        bad[1] = np.nan
        pol.predict(bad)
        check(pol.last_info, slack)
        assert pol.last_info["fallback_source"] == "zero" and not pol.last_info["success"], name
        batch, _ = pol.predict(np.stack([obs, obs]))
        assert isinstance(pol.last_info, list) and len(pol.last_info) == 2, name
        for info in pol.last_info:
            check(info, slack)
        pol.reset(1)
        pol.reset(index=None)


def test_hard_nmpc_soft_fallback_reports_its_slack():
    """The hard variant's plan has no slack (None); its soft fallback's plan does (a float)."""
    env = gym.make("CorridorTracking-v0", scenario="recovery_line", n_samples=4)
    pol = NMPCPolicy.from_env(env, variant="hard")
    obs, _ = env.reset(options={"initial_lateral_error": 0.1})
    pol.predict(obs)
    info = pol.last_info
    assert info["fallback_source"] == "soft" and isinstance(info["slack_max"], float)
    obs, _ = env.reset(options={"initial_lateral_error": 0.0})
    pol.reset()
    pol.predict(obs)
    assert pol.last_info["success"] and pol.last_info["slack_max"] is None


@pytest.mark.parametrize("algo", ["ppo", "ppo_lagrangian", "sac"])
def test_rl_policy_reports_the_schema_and_resets(algo):
    d = MODELS / algo
    assert (d / "seed_0" / "model.zip").is_file(), f"no shipped {algo} model (declared seed 0) in {d}"
    pol = RLPolicy.load(d)
    env = pol.make_env("recovery_line", n_samples=4)
    obs, _ = env.reset(seed=0)
    pol.predict(obs)
    check(pol.last_info, "never")
    bad = obs.copy()
    bad[0] = np.nan
    pol.predict(np.stack([obs, bad]))
    for info in pol.last_info:
        check(info, "never")
    assert pol.last_info[1]["fallback_source"] == "zero"
    pol.reset(0)
    assert isinstance(pol.last_info, list)
    pol.reset()
    assert pol.last_info == {}
