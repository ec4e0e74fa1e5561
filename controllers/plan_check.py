"""The safety check of a predicted input sequence against the NMPC's own problem.

In the style of Hose, Köhler, Zeilinger, Trimpe (2023), "Approximate non-linear MPC with
safety-augmented neural networks": a candidate sequence ``U = tau_0..tau_{N-1}`` (N = N_p of the
NMPC) is simulated from the measured state with the nominal model [1.19]
(:func:`corridor_env.dynamics.euler_step`, the one definition of the model) and accepted when all
of these hold, in this order (the first that fails is the verdict's ``reason``):

* ``non_finite``: every entry is finite;
* ``torque_limit``: every torque lies within the NMPC's torque bounds; an entry beyond a bound by at
  most ``torque_tolerance`` times the torque limit is clipped to it (``clipped``) and the clipped
  sequence is the one checked and applied, an entry farther out fails;
* ``corridor``: with the predicted corridor excess ``S_i = max(0, |e_lat,i| - d_safe)`` of the
  NMPC's corridor rows i = 0..N-1 (e_lat against the chord of the reference, as the NMPC), the
  excess never grows from one row to the next where the inputs act: ``S_i <= S_{i-1} +
  slack_tolerance`` for i = 2..N-1. Rows 0 and 1 are fixed by the measured state (no input moves
  x, y before i = 2), so they are not checked. Inside the corridor this is the hard corridor
  ``|e_lat,i| <= d_safe``; outside it says the plan brings the centre back monotonically, never
  farther out (the soft corridor's slack the NMPC would plan can only shrink);
* ``cost``: the NMPC's objective [2.3] + the slack penalty at the smallest slack, ``J(U) =
  sum_i (|X_i - X_ref,i|_Q^2 + |tau_i - tau_ref,i|_R^2) + |X_N - X_ref,N|_{Q_T}^2 + sum_i
  penalty(S_i)`` (the NLP's cost minimised over its slacks for these inputs), is at most
  ``reference_cost``, the cost of the shifted previous plan at the same state (Hose's cost
  condition); without a reference cost this condition is not tested.

There is no terminal set (the NMPC has none). The parameters are those of the NMPC's NLP from a
global-frame observation (:func:`plan_parameters`), so ``J`` equals ``NLPProblem.cost`` (a test
checks it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from corridor_env.dynamics import ACTION_DIM, STATE_DIM, euler_step
from corridor_env.geometry import chord_heading, lateral_error
from corridor_env.observation import ROW_SIZE, decode_global
from corridor_env.params import check_real

__all__ = ["CHECK_REASONS", "PlanCheck", "PlanChecker", "plan_parameters", "shift_plan"]

#: The verdicts of :meth:`PlanChecker.check`, in the order they are tested.
CHECK_REASONS = ("ok", "non_finite", "torque_limit", "corridor", "cost")
#: First corridor row the inputs move (rows 0 and 1 are fixed by the measured state).
FIRST_FREE_ROW = 2


def plan_parameters(obs: np.ndarray, horizon: int) -> np.ndarray:
    """The NMPC's parameter vector ``P = [X_0, rows 0..N of the reference]`` of one global-frame
    observation, as :class:`controllers.nmpc.NMPCPolicy` builds it without an input delay:
    ``X_0 = [0, 0, theta, v, omega]``, the preview rows with theta added to their dtheta."""
    theta, v, omega, rows = decode_global(np.asarray(obs, dtype=np.float64), horizon + 1)
    P = np.empty(STATE_DIM + (horizon + 1) * ROW_SIZE)
    P[:STATE_DIM] = (0.0, 0.0, theta, v, omega)
    P[STATE_DIM:] = rows.ravel()
    P[STATE_DIM + 2::ROW_SIZE] += theta
    return P


@dataclass(frozen=True)
class PlanCheck:
    """The verdict on one input sequence: ``ok``, the first failed condition (``reason``, one of
    :data:`CHECK_REASONS`), the cost ``J`` (nan when not computed), the corridor excess ``S_i`` per
    row, the sequence checked (after clipping, N·m) and whether clipping changed it."""

    ok: bool
    reason: str
    cost: float
    slack: np.ndarray
    inputs: np.ndarray
    clipped: bool

    @property
    def slack_max(self) -> float:
        """Largest predicted corridor excess of the sequence, m (nan when not simulated)."""
        return float(np.max(self.slack)) if self.slack.size else math.nan


class PlanChecker:
    """Simulates input sequences with the nominal model and checks them (module doc) for the NMPC
    of ``settings`` (:class:`controllers.nmpc_settings.NMPCSettings`: model parameters, weights,
    penalty, horizon, corridor heading) with torque bounds ``lower``/``upper`` (N·m per wheel)."""

    def __init__(self, settings: Any, lower: Any = None, upper: Any = None, *,
                 torque_tolerance: float = 0.01, slack_tolerance: float = 1e-6) -> None:
        self.settings = settings
        self.params = p = settings.params
        self.horizon = N = int(settings.prediction_horizon)
        self.torque_tolerance = check_real("torque_tolerance", torque_tolerance, 0.0, 1.0)
        self.slack_tolerance = check_real("slack_tolerance", slack_tolerance, 0.0, 1.0, unit="m")
        lo = np.full(ACTION_DIM, -p.torque_limit) if lower is None else np.asarray(lower, float).reshape(-1)
        hi = np.full(ACTION_DIM, p.torque_limit) if upper is None else np.asarray(upper, float).reshape(-1)
        if lo.shape != (ACTION_DIM,) or hi.shape != (ACTION_DIM,) or not np.all(lo < hi):
            raise ValueError(f"lower and upper must be {ACTION_DIM} torque bounds with lower < upper, got "
                             f"{lo}, {hi}")
        self.lower, self.upper = lo, hi
        self._torque_room = self.torque_tolerance * p.torque_limit
        w = settings.weights
        self._Q, self._R, self._Q_T = (np.asarray(v, dtype=np.float64) for v in (w.Q, w.R, w.Q_T))
        self.penalty = settings.penalty
        self.chord = settings.heading_reference == "chord"
        self.d_safe = float(p.d_safe)
        self.n_p = STATE_DIM + (N + 1) * ROW_SIZE

    @classmethod
    def from_nmpc(cls, nmpc: Any, **options: Any) -> PlanChecker:
        """The checker of a :class:`controllers.nmpc.NMPCPolicy` (its settings and current torque
        bounds)."""
        lo, hi = nmpc.problem.torque_bounds()
        return cls(nmpc.settings, lo, hi, **options)

    def parameters(self, obs: np.ndarray) -> np.ndarray:
        """:func:`plan_parameters` with this checker's horizon."""
        return plan_parameters(obs, self.horizon)

    def _check_P(self, P: np.ndarray) -> np.ndarray:
        P = np.asarray(P, dtype=np.float64).reshape(-1)
        if P.shape != (self.n_p,):
            raise ValueError(f"P must have {self.n_p} entries (state and {self.horizon + 1} reference rows), "
                             f"got {P.shape}")
        return P

    def _check_U(self, U: Any) -> np.ndarray:
        U = np.asarray(U, dtype=np.float64)
        if U.shape != (self.horizon, ACTION_DIM):
            raise ValueError(f"U must have shape ({self.horizon}, {ACTION_DIM}), got {U.shape}")
        return U

    def rollout(self, P: np.ndarray, U: np.ndarray) -> np.ndarray:
        """Predicted states ``X_0..X_N`` ``(N + 1, 5)`` of ``U`` from ``P``'s ``X_0``."""
        P, U = self._check_P(P), self._check_U(U)
        X = np.empty((self.horizon + 1, STATE_DIM))
        x = P[:STATE_DIM].tolist()
        X[0] = x
        p = self.params
        for i, tau in enumerate(U.tolist()):
            x = euler_step(x, tau, p, math.cos, math.sin)
            X[i + 1] = x
        return X

    def lateral_errors(self, P: np.ndarray, X: np.ndarray) -> np.ndarray:
        """e_lat,i of the predicted states, i = 0..N-1, against the reference chord i -> i+1 (or
        the reference heading, as the NMPC's ``heading_reference``)."""
        N = self.horizon
        ref = self._check_P(P)[STATE_DIM:].reshape(N + 1, ROW_SIZE)
        if self.chord:
            heading = chord_heading(ref[1:, 0] - ref[:-1, 0], ref[1:, 1] - ref[:-1, 1])
        else:
            heading = ref[:N, 2]
        return lateral_error(X[:N, 0] - ref[:N, 0], X[:N, 1] - ref[:N, 1], heading)

    def slack(self, e_lat: np.ndarray) -> np.ndarray:
        """Corridor excess ``max(0, |e_lat,i| - d_safe)``."""
        return np.maximum(np.abs(e_lat) - self.d_safe, 0.0)

    def cost(self, P: np.ndarray, U: np.ndarray) -> float:
        """The NMPC's cost of ``U`` (module doc) with the smallest slack ``S_i``."""
        P, U = self._check_P(P), self._check_U(U)
        X = self.rollout(P, U)
        return self._cost(P, U, X, self.slack(self.lateral_errors(P, X)))

    def _cost(self, P: np.ndarray, U: np.ndarray, X: np.ndarray, S: np.ndarray) -> float:
        N = self.horizon
        ref = P[STATE_DIM:].reshape(N + 1, ROW_SIZE)
        dx = X - ref[:, :STATE_DIM]
        du = U - ref[:N, STATE_DIM:]
        J = float(np.sum(dx[:N] ** 2 @ self._Q) + np.sum(du ** 2 @ self._R) + dx[N] ** 2 @ self._Q_T)
        if self.penalty is not None:
            J += float(np.sum(self.penalty(S)))
        return J

    def check(self, P: np.ndarray, U: Any, reference_cost: float | None = None) -> PlanCheck:
        """The verdict on ``U`` ``(N, 2)`` (N·m) at ``P`` (module doc); ``reference_cost``: the
        shifted previous plan's cost, None to skip the cost condition."""
        P = self._check_P(P)
        U = self._check_U(U)
        empty = np.zeros(0)
        if not np.all(np.isfinite(U)):
            return PlanCheck(False, "non_finite", math.nan, empty, U, False)
        lo, hi = self.lower, self.upper
        if np.any(U < lo - self._torque_room) or np.any(U > hi + self._torque_room):
            return PlanCheck(False, "torque_limit", math.nan, empty, U, False)
        clipped_U = np.clip(U, lo, hi)
        clipped = bool(np.any(clipped_U != U))
        X = self.rollout(P, clipped_U)
        S = self.slack(self.lateral_errors(P, X))
        cost = self._cost(P, clipped_U, X, S)
        if np.any(S[FIRST_FREE_ROW:] > S[FIRST_FREE_ROW - 1:-1] + self.slack_tolerance):
            return PlanCheck(False, "corridor", cost, S, clipped_U, clipped)
        if reference_cost is not None and not cost <= reference_cost:
            return PlanCheck(False, "cost", cost, S, clipped_U, clipped)
        return PlanCheck(True, "ok", cost, S, clipped_U, clipped)


def shift_plan(U: np.ndarray) -> np.ndarray:
    """A plan shifted one step along time, the last input repeated (as the NMPC's warm start)."""
    U = np.asarray(U, dtype=np.float64)
    return np.concatenate([U[1:], U[-1:]], axis=0)
