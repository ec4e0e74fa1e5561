"""Shared interface of the controllers: observation batching, the return shape of ``predict`` and
the ``last_info`` schema (:class:`PolicyInfo`).

Every controller has SB3's ``predict(observation, state=None, episode_start=None,
deterministic=True)``, ``reset(index=None)`` (forget what it keeps for env ``index`` of a batch,
or for all) and ``last_info``: a :class:`PolicyInfo` after one observation, a list of them after a
batch (``{}`` before the first call).
"""

from __future__ import annotations

from typing import Any, TypedDict

import numpy as np


def as_batch(observation: Any, obs_dim: int, dtype: Any = np.float64,
             detail: str = "") -> tuple[np.ndarray, bool]:
    """``(batch (n, obs_dim), single)`` for one observation ``(obs_dim,)`` or a batch.

    Raises ValueError naming ``observation`` on any other shape (``detail`` is appended to the
    message). Values are not checked: non-finite observations are each controller's fallback.
    """
    obs = np.asarray(observation, dtype=dtype)
    single = obs.ndim == 1
    batch = obs.reshape(1, -1) if single else obs
    if batch.ndim != 2 or batch.shape[1] != obs_dim:
        raise ValueError(f"observation must have shape ({obs_dim},) or (n, {obs_dim}){detail}, "
                         f"got {np.shape(observation)}")
    return batch, single


def finish(actions: np.ndarray, infos: list[PolicyInfo], single: bool
           ) -> tuple[np.ndarray, PolicyInfo | list[PolicyInfo]]:
    """``(action, last_info)`` in the shape of the input: ``(actions[0], infos[0])`` for one
    observation, ``(actions, infos)`` for a batch."""
    if single:
        return actions[0], infos[0]
    return actions, infos


#: Keys of every controller's ``last_info`` (:class:`PolicyInfo`), in this order.
POLICY_INFO_KEYS = ("status", "success", "solve_time_s", "iterations", "fallback", "fallback_source",
                    "slack_max", "deadline_missed")


class PolicyInfo(TypedDict):
    """``last_info`` of every controller after ``predict`` (a list of these for a batch).

    Keys:
        status: what happened, in the controller's words (``"ok"``, ``"saturated"``, the solver's
            return status, ``"infeasible_initial_state"``, ``"invalid_observation"``, ...).
        success: the controller computed its action as designed (for NMPC: the main problem was
            solved, by the default solver or its IPOPT retry).
        solve_time_s: wall time of the computation (NMPC: the solver calls; RL: normalisation and
            the network's forward pass), s.
        iterations: solver iterations (0 for controllers without a solver).
        fallback: True when the action came from a documented fallback (or an IPOPT retry).
        fallback_source: which fallback (``"ipopt"``, ``"soft"``, ``"previous_plan"``,
            ``"feedforward"``, ``"zero"``), None without one.
        slack_max: largest predicted corridor slack ``max(0, |e_lat,i| - d_safe)`` of the applied
            plan, m, for the plans of soft-constrained NMPC problems; None where not applicable
            (no slack variables: RL, Kanayama, standard and hard NMPC; no plan applied).
        deadline_missed: the step overran its real-time budget (NMPC ``deadline_s``): a solver
            stopped on its time limit or a retry/fallback solve was skipped for lack of time (the
            shifted previous plan was applied), or the step took longer than the budget; always
            False for controllers without a budget.
    """

    status: str
    success: bool
    solve_time_s: float
    iterations: int
    fallback: bool
    fallback_source: str | None
    slack_max: float | None
    deadline_missed: bool


def policy_info(status: str, success: bool, solve_time_s: float, iterations: int = 0,
                fallback_source: str | None = None, slack_max: float | None = None,
                deadline_missed: bool = False) -> PolicyInfo:
    """A :class:`PolicyInfo`; ``fallback`` is ``fallback_source is not None``."""
    return {
        "status": str(status),
        "success": bool(success),
        "solve_time_s": float(solve_time_s),
        "iterations": int(iterations),
        "fallback": fallback_source is not None,
        "fallback_source": fallback_source,
        "slack_max": None if slack_max is None else float(slack_max),
        "deadline_missed": bool(deadline_missed),
    }
