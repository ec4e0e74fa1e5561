"""The controllers' contract (:class:`Controller`), the ``last_info`` schema (:class:`PolicyInfo`) and
the plumbing they share: observation batching (:func:`as_batch`), the return shape of ``predict``
(:func:`unbatch`) and the stateless ``reset``/``last_info`` (:class:`StatelessController`)."""

from __future__ import annotations

from typing import Any, Protocol, TypedDict, runtime_checkable

import numpy as np

from corridor_env.observation import obs_size


def layout_of(size: int) -> str:
    """The env layout an observation of ``size`` entries comes from (``"a global-frame observation
    with horizon 20"``), or ``""`` when no corridor env gives that size."""
    for frame in ("global", "robot"):
        rows, rest = divmod(int(size) - obs_size(frame, 0), obs_size(frame, 1) - obs_size(frame, 0))
        if rest == 0 and rows >= 0:
            return f"a {frame}-frame observation with horizon {rows}"
    return ""


def as_batch(observation: Any, obs_dim: int, dtype: Any = np.float64,
             detail: str = "", remedy: str = "") -> tuple[np.ndarray, bool]:
    """``(batch (n, obs_dim), single)`` for one observation ``(obs_dim,)`` or a batch.

    Raises ValueError naming ``observation`` on any other shape: the message gives the layout the
    observation comes from (:func:`layout_of`), ``detail`` (what the controller expects) and
    ``remedy`` (the call that builds a controller for the env in hand, e.g.
    ``"KanayamaPolicy.from_env(env)"``). Values are not checked: non-finite observations are each
    controller's fallback.
    """
    try:
        obs = np.asarray(observation, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"observation must be an array of numbers, got {type(observation).__name__} "
                         f"{_short(observation)} ({exc})") from None
    single = obs.ndim == 1
    batch = obs.reshape(1, -1) if single else obs
    if batch.ndim != 2 or batch.shape[1] != obs_dim:
        got = np.shape(observation)
        source = layout_of(got[-1]) if len(got) in (1, 2) else ""
        fix = (f"; for the observations of another env, build the controller for it: {remedy}"
               if remedy else "")
        raise ValueError(f"observation must have shape ({obs_dim},) or (n, {obs_dim}){detail}, "
                         f"got {got}" + (f" ({source})" if source else "") + fix)
    return batch, single


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def unbatch(actions: np.ndarray, infos: list[PolicyInfo], single: bool
            ) -> tuple[np.ndarray, PolicyInfo | list[PolicyInfo]]:
    """``(action, last_info)`` in the shape of the input: ``(actions[0], infos[0])`` for one
    observation, ``(actions, infos)`` for a batch."""
    if single:
        return actions[0], infos[0]
    return actions, infos


#: Keys of every controller's ``last_info`` (:class:`PolicyInfo`), in this order.
POLICY_INFO_KEYS = ("status", "success", "solve_time_s", "iterations", "fallback", "fallback_source",
                    "slack_max", "deadline_missed", "detail", "steps")


class PolicyInfo(TypedDict):
    """``last_info`` of every controller after ``predict`` (a list of these for a batch)."""

    #: What happened: the controller's word (``"ok"``, ``"saturated"``, ``"invalid_observation"``,
    #: ...); NMPC: a :class:`controllers.status.Status` (``"solved"``, ``"not_solved"``,
    #: ``"infeasible_initial_state"``, ...), a ``str``.
    status: str
    #: The controller computed its action as designed (NMPC: the main problem was solved, by the
    #: default solver or its IPOPT retry).
    success: bool
    #: Wall time of the computation (NMPC: the solver calls; RL: normalisation and the forward pass), s.
    solve_time_s: float
    #: Solver iterations (0 for controllers without a solver, and for the generated solvers,
    #: whose C code does not report them).
    iterations: int
    #: The action came from a documented fallback (or an IPOPT retry).
    fallback: bool
    #: Which fallback (``"ipopt"``, ``"soft"``, ``"previous_plan"``, ``"feedforward"``, ``"zero"``),
    #: None without one.
    fallback_source: str | None
    #: Largest predicted corridor slack ``max(0, |e_lat,i| - d_safe)`` of the applied plan of a
    #: soft-constrained NMPC problem, m; None where not applicable (no slack variables, no plan).
    slack_max: float | None
    #: The step overran its real-time budget (NMPC ``deadline_s``): a solver stopped on its time
    #: limit, a retry or fallback was skipped for lack of time, or the step took longer; always
    #: False for controllers without a budget.
    deadline_missed: bool
    #: The controller's own words on the step (NMPC: its solvers' statuses in the order they ran,
    #: e.g. ``"RTI_Not_Converged (...); sqp: Solve_Succeeded"``); the status itself where there is
    #: nothing to add.
    detail: str
    #: The steps that ran (NMPC: ``controllers.status.STEP_NAMES``, e.g. ``("rti", "sqp")``);
    #: empty for controllers without a chain.
    steps: tuple[str, ...]


def policy_info(status: str, success: bool, solve_time_s: float, iterations: int = 0,
                fallback_source: str | None = None, slack_max: float | None = None,
                deadline_missed: bool = False, detail: str | None = None,
                steps: tuple[str, ...] = ()) -> PolicyInfo:
    """A :class:`PolicyInfo`; ``fallback`` is ``fallback_source is not None``; ``detail``
    defaults to the status. A ``str`` enum status (``controllers.status.Status``) is kept."""
    return {
        "status": status if isinstance(status, str) and type(status) is not str else str(status),
        "success": bool(success),
        "solve_time_s": float(solve_time_s),
        "iterations": int(iterations),
        "fallback": fallback_source is not None,
        "fallback_source": fallback_source,
        "slack_max": None if slack_max is None else float(slack_max),
        "deadline_missed": bool(deadline_missed),
        "detail": str(status) if detail is None else str(detail),
        "steps": tuple(steps),
    }


#: What ``last_info`` holds: one :class:`PolicyInfo`, a list of them after a batch, ``{}`` before the
#: first call or after ``reset()``.
LastInfo = PolicyInfo | list[PolicyInfo] | dict[str, Any]


@runtime_checkable
class Controller(Protocol):
    """What every registered controller is (and what ``evaluate`` runs, besides any SB3 model).

    ``predict`` has stable-baselines3's signature and returns ``(action, state)``: normalised wheel
    torques ``(2,)`` for one observation or ``(n, 2)`` for a batch; ``reset(index)`` forgets what the
    controller keeps for env ``index`` of a batch (all envs for None, which also clears
    ``last_info``); ``last_info`` is a :class:`PolicyInfo` after one observation, a list of them
    after a batch, ``{}`` before the first call. A bad observation (wrong shape, not numbers) is a
    ValueError naming ``observation``; a non-finite one is each controller's documented fallback.
    """

    last_info: LastInfo

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]: ...

    def reset(self, index: int | None = None) -> None: ...


class StatelessController:
    """``reset``/``last_info`` of a controller that keeps nothing between steps; subclasses call
    :meth:`_publish` at the end of ``predict``."""

    last_info: LastInfo

    def __init__(self) -> None:
        self.last_info = {}

    def reset(self, index: int | None = None) -> None:
        """Nothing to forget; clears ``last_info`` when ``index`` is None."""
        if index is None:
            self.last_info = {}

    def _publish(self, actions: np.ndarray, infos: list[PolicyInfo], single: bool) -> np.ndarray:
        """Store ``last_info`` and return the action(s) in the shape of the input (:func:`unbatch`)."""
        action, self.last_info = unbatch(actions, infos, single)
        return action
