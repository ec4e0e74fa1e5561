"""The corridor's constraint blocks of the NMPC's NLP: each block owns its rows, their bounds
(numbers, and the runtime parameters ``theta`` they are read from), its slack and its penalty,
and its part of the cold-start guess.

A variant's record (:mod:`controllers.variants`) says which blocks its NLP has
(:func:`corridor_blocks`); :class:`controllers.formulation.Formulation` declares their slacks in
the decision vector, adds their penalties to the cost and assembles their rows time-major (per
step the rows of every block, in the blocks' order). A new kind of row is a new block: a subclass
of :class:`ConstraintBlock` returned by :func:`corridor_blocks` for the records that ask for it
(CONTRIBUTING.md, "Add a constraint block").

Blocks: :class:`CentreHard` ``|e_lat,i| <= d_safe`` [2.5] for i = 2..N-1 (rows 0 and 1 are fixed
by the measured state and checked before solving); :class:`CentreSoft` ``|e_lat,i| <= d_safe +
S_i`` [2.10] with the slack penalty [2.11-2.13]; :class:`BodyRows` the body's points against the
walls (beyond the paper, docs/formulation.md §7), with their own exact-penalty slack or sharing
``S_i``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import casadi as ca
import numpy as np

from controllers.variants import CentreRows, Variant
from corridor_env.footprint import aisle_offset, body_points

if TYPE_CHECKING:  # pragma: no cover
    from controllers.formulation import Formulation

__all__ = ["ConstraintBlock", "CentreHard", "CentreSoft", "BodyRows", "corridor_blocks",
           "FOOTPRINT_SMOOTHING"]

#: m, smooth maximum over the body points of the body rows (conservative by at most this much
#: per nesting, :meth:`BodyRows.rows`).
FOOTPRINT_SMOOTHING = 1e-3


class ConstraintBlock:
    """One block of corridor rows. Subclasses set ``name``, ``rows_per_step``, ``first_step``
    (the first step that has rows), ``slack`` (the name of the slack block its rows use, None
    without one) and ``owns_slack`` (True: the block declares that slack, with its penalty and
    guess), and implement :meth:`rows`, :meth:`bounds`; :meth:`penalty` and :meth:`guess` where
    it owns a slack. ``theta_slots`` names the runtime parameters its bounds and penalty read."""

    name = "block"
    rows_per_step = 0
    first_step = 0
    slack: str | None = None
    owns_slack = False
    theta_slots: tuple[str, ...] = ()

    def rows(self, ocp: Formulation, i: int) -> list[Any]:
        """The block's rows at step ``i`` (expressions in ``w`` and ``P``)."""
        raise NotImplementedError

    def bounds(self, ocp: Formulation) -> tuple[list[float], list[float], list[Any], list[Any]]:
        """Per row of a step: the lower and upper bounds as numbers (the settings' values), then
        as expressions in ``theta`` (the runtime parameters the compiled artifact reads)."""
        raise NotImplementedError

    def penalty(self, ocp: Formulation, S: Any) -> Any:
        """The cost of the block's own slack ``S`` at one step (only with ``owns_slack``)."""
        raise NotImplementedError

    def guess(self, ocp: Formulation, w: np.ndarray, P: np.ndarray, theta: np.ndarray,
              numeric: dict[str, Any]) -> None:
        """Write the block's own slacks of the cold-start guess into ``w`` (its torques and
        states are already there): the smallest that make its rows feasible at the runtime
        parameters ``theta`` (``numeric``: the problem's numeric functions, e.g. ``body_excess``)."""


def slack_penalty(ocp: Formulation, S: Any, lambda_lin: Any) -> Any:
    """The improved penalty [2.11-2.13] ``lambda_lin S + rho S^2 + rho gamma S^3`` with ``rho`` and
    ``gamma`` the runtime parameters (the soft variants' constants are theta values)."""
    th = ocp.theta_sym
    rho, gamma = th[ocp.THETA.index("rho_base")], th[ocp.THETA.index("gamma")]
    return lambda_lin * S + rho * S**2 + rho * gamma * S**3


class CentreHard(ConstraintBlock):
    """``-d_safe <= e_lat,i <= d_safe`` [2.5], i = 2..N-1 (all of 0..N-1 with ``fixed_rows``,
    tests only): rows 0 and 1 are fixed by the measured state (no input moves x, y before i = 2;
    checked before solving, ``controllers.nmpc``) and would be constant rows in single shooting."""

    name = "centre_hard"
    rows_per_step = 1
    theta_slots = ("d_safe",)

    def __init__(self, fixed_rows: bool = False) -> None:
        self.first_step = 0 if fixed_rows else 2

    def rows(self, ocp: Formulation, i: int) -> list[Any]:
        return [ocp.e_lat[i]]

    def bounds(self, ocp: Formulation) -> tuple[list[float], list[float], list[Any], list[Any]]:
        d, d_sym = ocp.settings.params.d_safe, ocp.theta_sym[ocp.THETA.index("d_safe")]
        return [-d], [d], [-d_sym], [d_sym]


class CentreSoft(ConstraintBlock):
    """``|e_lat,i| <= d_safe + S_i`` [2.10] as two rows per step, i = 0..N-1, with the slack
    ``S_i >= 0`` and the variant's penalty (runtime constants ``lambda_lin``, ``rho_base``,
    ``gamma``)."""

    name = "centre_soft"
    rows_per_step = 2
    slack = "S"
    owns_slack = True
    theta_slots = ("d_safe", "lambda_lin", "rho_base", "gamma")

    def rows(self, ocp: Formulation, i: int) -> list[Any]:
        S = ocp.slacks["S"]
        return [ocp.e_lat[i] - S[i], -ocp.e_lat[i] - S[i]]

    def bounds(self, ocp: Formulation) -> tuple[list[float], list[float], list[Any], list[Any]]:
        d, d_sym = ocp.settings.params.d_safe, ocp.theta_sym[ocp.THETA.index("d_safe")]
        return [-np.inf, -np.inf], [d, d], [-np.inf, -np.inf], [d_sym, d_sym]

    def penalty(self, ocp: Formulation, S: Any) -> Any:
        return slack_penalty(ocp, S, ocp.theta_sym[ocp.THETA.index("lambda_lin")])

    def guess(self, ocp: Formulation, w: np.ndarray, P: np.ndarray, theta: np.ndarray,
              numeric: dict[str, Any]) -> None:
        e = ocp.lateral(w, P).full().ravel()
        w[ocp.w_layout.slice("S")] = np.maximum(np.abs(e) - theta[ocp.THETA.index("d_safe")], 0.0)


class BodyRows(ConstraintBlock):
    """Per step two smooth rows, the body's left points towards the left wall and its right points
    towards the right wall (the walls osculating circles at reference i), bounded by
    ``W_aisle/2 - margin`` (the runtime ``wall_bound``) plus a slack: its own ``S_body,i`` with the
    improved penalty at the record's linear weight (an exact penalty), or ``S_i`` shared with the
    variant's penalty (then the variant has no centre rows)."""

    name = "body"
    rows_per_step = 2

    def __init__(self, variant: Variant) -> None:
        body = variant.body
        assert body is not None
        self.spec = body
        self.owns_slack = True
        self.slack = "S_body" if body.own_slack else "S"
        self.theta_slots = ("wall_bound", "rho_base", "gamma") + (() if body.own_slack else ("lambda_lin",))
        self._rows: list[Any] | None = None

    def _all_rows(self, ocp: Formulation) -> list[Any]:
        if self._rows is None:
            self._rows = body_rows(ocp, self.spec.edge_points)
            if self.spec.own_slack:
                ocp.body_excess_expr = ca.vertcat(*self._rows) - ocp.theta_sym[ocp.THETA.index("wall_bound")]
        return self._rows

    def rows(self, ocp: Formulation, i: int) -> list[Any]:
        body, S = self._all_rows(ocp), ocp.slacks[self.slack]
        return [body[2 * i] - S[i], body[2 * i + 1] - S[i]]

    def bounds(self, ocp: Formulation) -> tuple[list[float], list[float], list[Any], list[Any]]:
        from controllers.layout import THETA

        bound = wall_bound(ocp.settings.params, ocp.settings.variant)
        wall = ocp.theta_sym[THETA.index("wall_bound")]
        return [-np.inf, -np.inf], [bound, bound], [-np.inf, -np.inf], [wall, wall]

    def penalty(self, ocp: Formulation, S: Any) -> Any:
        if self.spec.own_slack:
            return slack_penalty(ocp, S, self.spec.lambda_lin)
        return slack_penalty(ocp, S, ocp.theta_sym[ocp.THETA.index("lambda_lin")])

    def guess(self, ocp: Formulation, w: np.ndarray, P: np.ndarray, theta: np.ndarray,
              numeric: dict[str, Any]) -> None:
        if self.spec.own_slack:  # S_body,i = max(0, rows - bound)
            r = numeric["body_excess"](w, P).full().ravel().reshape(ocp.N, 2).max(axis=1)
            w[ocp.w_layout.slice("S_body")] = np.maximum(r, 0.0)
        else:  # the shared slack from the centre's lateral error (the guess's only use: a start)
            e = ocp.lateral(w, P).full().ravel()
            w[ocp.w_layout.slice("S")] = np.maximum(np.abs(e) - theta[ocp.THETA.index("d_safe")], 0.0)


def wall_bound(params: Any, variant: Variant) -> float:
    """The body rows' bound W_aisle/2 - margin of a variant record (0.0 without body rows)."""
    if variant.body is None:
        return 0.0
    margin = params.safety_margin if variant.body.margin is None else variant.body.margin
    return 0.5 * params.aisle_width - margin


def body_rows(ocp: Formulation, edge_points: int) -> list[Any]:
    """Per step i, two smooth rows: the largest offset of the body's left points towards the
    left wall and of its right points towards the right wall (osculating-circle walls at
    reference i, corridor_env.footprint.aisle_offset); points: the corners, plus ``edge_points``
    along each long edge. For |e_psi| < 90 deg only the left points can reach the left wall (and
    the right ones the right wall). The maximum is smooth and nested, max(a, b) <= (a + b)/2 +
    sqrt(((a - b)/2)^2 + eps^2) <= max + eps, so there are two rows per step as for the centre line
    (eight corner rows made degenerate QPs for sqpmethod/qrqp); eps = :data:`FOOTPRINT_SMOOTHING`,
    conservative by <= eps per nesting."""
    p, N, X, ref = ocp.settings.params, ocp.N, ocp.X, ocp.ref
    eps2 = FOOTPRINT_SMOOTHING ** 2
    rows: list[Any] = []
    for i in range(N):
        v_r, w_r = ref[i][3], ref[i][4]
        kappa = w_r * v_r / (v_r * v_r + 1e-9)  # omega_ref / v_ref, safe at v_ref = 0
        off = [aisle_offset(cx - ref[i][0], cy - ref[i][1], ocp.headings[i], kappa, ca.cos, ca.sin, ca.sqrt)
               for cx, cy in body_points(X[i][0], X[i][1], X[i][2], p.robot_length, p.robot_width,
                                         ca.cos, ca.sin, per_edge=edge_points)]
        left = [off[0], off[3]]                # front-left, rear-left (CORNER_SIGNS order)
        right = [-off[1], -off[2]]             # front-right, rear-right, towards the right
        # body_points' edge points: edge 1 (front-right -> rear-right) and 3 (rear-left -> front-left)
        right += [-off[4 + edge_points + j] for j in range(edge_points)]
        left += [off[4 + 3 * edge_points + j] for j in range(edge_points)]
        for side in (left, right):
            m = side[0]
            for c in side[1:]:
                m = 0.5 * (m + c) + ca.sqrt(0.25 * (m - c) ** 2 + eps2)
            rows.append(m)
    return rows


def corridor_blocks(variant: Variant, fixed_rows: bool = False) -> list[ConstraintBlock]:
    """The constraint blocks of a variant record, in the order their rows (and slacks) appear."""
    blocks: list[ConstraintBlock] = []
    if variant.centre is CentreRows.HARD:
        blocks.append(CentreHard(fixed_rows))
    elif variant.centre is CentreRows.SOFT:
        blocks.append(CentreSoft())
    if variant.body is not None:
        blocks.append(BodyRows(variant))
    blocks += [make() for make in variant.blocks]
    for block in blocks:
        if not isinstance(block, ConstraintBlock):
            raise ValueError(f"blocks: {block!r} is not a ConstraintBlock")
    return blocks
