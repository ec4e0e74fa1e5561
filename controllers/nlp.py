"""The NMPC optimal-control problem [2.2-2.15] as one CasADi NLP, built once per controller.

Parameter vector ``P = [X_0 (5), rows i = 0..N_p of [x, y, theta, v, omega, tau_r, tau_l]_ref]``
(the reference rows are the observation's preview rows, :data:`corridor_env.observation.PREVIEW_COLUMNS`).
Decision vector ``w = [tau_0..tau_{N-1} (2 each), S_0..S_{N-1} (soft only), X_1..X_N (5 each,
multiple shooting only)]``, time-major; constraints ``g = [model defects (multiple shooting),
corridor rows]``. The corridor rows are built by one method per variant
(:meth:`NLPProblem._corridor_hard`, :meth:`~NLPProblem._corridor_soft`,
:meth:`~NLPProblem._corridor_footprint`; ``standard`` has none). The policy around it (warm start,
fallback chain, SB3 API) is :class:`controllers.nmpc.NMPCPolicy`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from controllers.nmpc_settings import NMPCSettings
from corridor_env.costs import quadratic
from corridor_env.dynamics import ACTION_DIM, STATE_DIM, euler_step, step
from corridor_env.footprint import aisle_offset, body_points
from corridor_env.geometry import chord_heading, lateral_error
from corridor_env.observation import ROW_SIZE

ROW = ROW_SIZE  # one reference sample in P and in the observation: state, then torque
if ROW != STATE_DIM + ACTION_DIM:  # P's reference rows are the observation's preview rows
    raise RuntimeError(f"PREVIEW_COLUMNS ({ROW}) must be the state and the input "
                       f"({STATE_DIM} + {ACTION_DIM})")
FOOTPRINT_SMOOTHING = 1e-3  # m, smooth corner maximum of the ``footprint`` variant


def _shift_index(blocks: list[tuple[int, int, int]], n: int) -> np.ndarray:
    """Index array that shifts time-major blocks ``(offset, steps, dim)`` one step, last repeated."""
    idx = np.arange(n)
    for off, steps, dim in blocks:
        for t in range(steps):
            src = off + dim * min(t + 1, steps - 1)
            idx[off + dim * t: off + dim * (t + 1)] = np.arange(src, src + dim)
    return idx


@dataclass
class _Corridor:
    """Corridor rows of one variant: expressions, bounds and their time-major block in ``g``
    (``(rows per step, steps)``; None without rows)."""

    g: list[Any] = field(default_factory=list)
    lbg: list[float] = field(default_factory=list)
    ubg: list[float] = field(default_factory=list)
    block: tuple[int, int] | None = None


class NLPProblem:
    """One NMPC optimal-control problem [2.2-2.15], built once from :class:`NMPCSettings`.

    Layout of ``P``, ``w`` and ``g`` in the module doc. Attributes used by the policy: ``n_p``,
    ``n_w``, ``n_g``, the bounds ``lbw``/``ubw``/``lbg``/``ubg``, ``shift_w``/``shift_g`` (index
    arrays that shift a solution one step along the time axis, last step repeated),
    ``state_offset`` (index of X_1 in ``w``, multiple shooting only), and the CasADi functions
    ``solver``, ``step`` (one solve and max |e_lat,i| of its solution in one call), ``lateral``,
    ``cost``, ``constraints`` and ``fixed_lateral``.

    ``fixed_rows=True`` (tests only) keeps the hard variant's rows i = 0 and 1, which the
    measured state fixes, in the NLP (by default they are the policy's pre-check,
    :meth:`fixed_lateral_errors`).
    """

    def __init__(self, settings: NMPCSettings, fixed_rows: bool = False) -> None:
        self.settings = s = settings
        self.fixed_rows = bool(fixed_rows)
        self.N = s.horizon
        self.n_p = STATE_DIM + (self.N + 1) * ROW
        self._variables()
        self._predict_states()
        J = self._cost()
        self._lateral_errors()
        if s.variant == "hard":
            cor = self._corridor_hard()
        elif s.variant == "footprint":
            cor = self._corridor_footprint()
        elif s.soft:
            cor = self._corridor_soft()
        else:  # standard: no corridor
            cor = _Corridor()
        self._build(J, cor)

    # ------------------------------------------------------------------ formulation
    def _variables(self) -> None:
        """Parameters P, inputs tau_i in [-tau_max, tau_max], slacks S_i >= 0 (soft variants)."""
        s, p, N = self.settings, self.settings.params, self.N
        self._P = P = ca.SX.sym("P", self.n_p)
        self._X0 = [P[j] for j in range(STATE_DIM)]
        self._ref = [[P[STATE_DIM + ROW * i + j] for j in range(ROW)] for i in range(N + 1)]
        self._U = U = ca.SX.sym("tau", ACTION_DIM * N)
        self._u = [[U[ACTION_DIM * i + j] for j in range(ACTION_DIM)] for i in range(N)]
        self._parts: list[Any] = [U]
        self._blocks = [(0, N, ACTION_DIM)]
        self._lbw = [np.full(ACTION_DIM * N, -p.torque_limit)]
        self._ubw = [np.full(ACTION_DIM * N, p.torque_limit)]
        off = ACTION_DIM * N
        self._S = None
        if s.soft:
            self._S = ca.SX.sym("S", N)
            self._parts.append(self._S)
            self._blocks.append((off, N, 1))
            self._lbw.append(np.zeros(N))
            self._ubw.append(np.full(N, np.inf))
            off += N
        self._off = off
        self.state_offset = off if s.shooting == "multiple" else None

    def _predict_states(self) -> None:
        """Predicted states X_0 (measured) .. X_N from the discrete model [1.19]: eliminated
        (single shooting) or decision variables with the model as equality rows (multiple)."""
        s, p, N, u = self.settings, self.settings.params, self.N, self._u
        self._g_dyn: list[Any] = []
        X = [self._X0]
        if s.shooting == "multiple":
            off = self._off
            Xs = ca.SX.sym("X", STATE_DIM * N)
            self._parts.append(Xs)
            self._blocks.append((off, N, STATE_DIM))
            self._lbw.append(np.full(STATE_DIM * N, -np.inf))
            self._ubw.append(np.full(STATE_DIM * N, np.inf))
            for i in range(N):
                Xi = [Xs[STATE_DIM * i + j] for j in range(STATE_DIM)]
                nxt = euler_step(X[i], u[i], p, ca.cos, ca.sin)
                self._g_dyn += [Xi[j] - nxt[j] for j in range(STATE_DIM)]
                X.append(Xi)
        else:
            for i in range(N):
                X.append(euler_step(X[i], u[i], p, ca.cos, ca.sin))
        self._X = X

    def _cost(self) -> Any:
        """Cost [2.3] in the global frame, component by component, plus the slack penalty."""
        s, N, X, u, ref = self.settings, self.N, self._X, self._u, self._ref
        W = s.weights
        J: Any = 0
        for i in range(N):
            J += quadratic([X[i][j] - ref[i][j] for j in range(STATE_DIM)], W.Q)
            J += quadratic([u[i][j] - ref[i][STATE_DIM + j] for j in range(ACTION_DIM)], W.R)
        J += quadratic([X[N][j] - ref[N][j] for j in range(STATE_DIM)], W.Q_T)
        if self._S is not None:
            for i in range(N):
                J += s.penalty(self._S[i])
        return J

    def _lateral_errors(self) -> None:
        """e_lat,i, i = 0..N-1 [2.7], against the chord i -> i+1 [2.6] (or the tangent), and the
        rows i = 0, 1 fixed by the measured state (:attr:`fixed_lateral`)."""
        s, p, N, ref, X0 = self.settings, self.settings.params, self.N, self._ref, self._X0
        self._headings = headings = [
            chord_heading(ref[i + 1][0] - ref[i][0], ref[i + 1][1] - ref[i][1], ca.atan2)
            if s.corridor_heading == "chord" else ref[i][2] for i in range(N)]

        def lat(i: int, Xi: list[Any]) -> Any:
            return lateral_error(Xi[0] - ref[i][0], Xi[1] - ref[i][1], headings[i], ca.cos, ca.sin)

        self._e_lat = [lat(i, self._X[i]) for i in range(N)]
        # e_lat,0 and e_lat,1 of the model's own prediction X_1 = f(X_0, tau_0) (single-shooting
        # form, also for multiple shooting): fixed by the measured state, checked symbolically.
        fixed = ca.vertcat(lat(0, X0), lat(1, euler_step(X0, self._u[0], p, ca.cos, ca.sin)))
        if ca.depends_on(fixed, self._U):
            raise RuntimeError("e_lat,0 and e_lat,1 must not depend on the inputs")
        self.fixed_lateral = ca.Function("e_lat_fixed", [self._P], [fixed])

    def _corridor_hard(self) -> _Corridor:
        """``hard`` [2.5]: |e_lat,i| <= d_safe for i = 2..N-1 (i = 0..N-1 with ``fixed_rows``)."""
        # Rows i = 0, 1 are fixed by the measured state (no input moves x, y before i = 2):
        # checked before solving (see controllers.nmpc) and left out of the NLP, where they would
        # be constant rows (zero Jacobian) in single shooting.
        N, d = self.N, self.settings.params.d_safe
        first = 0 if self.fixed_rows else 2
        return _Corridor(self._e_lat[first:], [-d] * (N - first), [d] * (N - first), (1, N - first))

    def _corridor_soft(self) -> _Corridor:
        """Soft variants [2.10]: |e_lat,i| <= d_safe + S_i, two rows per step."""
        N, d, S, e_lat = self.N, self.settings.params.d_safe, self._S, self._e_lat
        assert S is not None
        g: list[Any] = []
        for i in range(N):
            g += [e_lat[i] - S[i], -e_lat[i] - S[i]]
        return _Corridor(g, [-np.inf] * (2 * N), [d] * (2 * N), (2, N))

    def _corridor_footprint(self) -> _Corridor:
        """``footprint`` (beyond the paper): the body corners within W_aisle/2 - d_margin + S_i."""
        # The body corners' offsets from the centreline (osculating-circle walls at reference i,
        # corridor_env.footprint.aisle_offset) within W_aisle/2 - d_margin + S_i, one slack per
        # step, the improved penalty. For |e_psi| < 90 deg only the two left corners can reach the
        # left wall (and the right ones the right wall); their maximum is taken smoothly,
        # max(a, b) <= (a + b)/2 + sqrt(((a - b)/2)^2 + eps^2) <= max + eps, so there are two
        # smooth rows per step, as for the centre line (eight corner rows made degenerate QPs for
        # sqpmethod/qrqp). eps = 1 mm makes the rows conservative by <= 1 mm.
        p, N, X, ref, S = self.settings.params, self.N, self._X, self._ref, self._S
        assert S is not None
        bound = 0.5 * p.aisle_width - p.safety_margin
        eps2 = FOOTPRINT_SMOOTHING ** 2
        g: list[Any] = []
        for i in range(N):
            v_r, w_r = ref[i][3], ref[i][4]
            kappa = w_r * v_r / (v_r * v_r + 1e-9)  # omega_ref / v_ref, safe at v_ref = 0
            off = [aisle_offset(cx - ref[i][0], cy - ref[i][1], self._headings[i], kappa,
                                ca.cos, ca.sin, ca.sqrt)
                   for cx, cy in body_points(X[i][0], X[i][1], X[i][2], p.robot_length,
                                             p.robot_width, ca.cos, ca.sin)]
            left = (off[0], off[3])                # front-left, rear-left (CORNER_SIGNS order)
            right = (-off[1], -off[2])             # front-right, rear-right, towards the right
            for a, b in (left, right):
                g.append(0.5 * (a + b) + ca.sqrt(0.25 * (a - b) ** 2 + eps2) - S[i])
        return _Corridor(g, [-np.inf] * (2 * N), [bound] * (2 * N), (2, N))

    # ------------------------------------------------------------------ functions
    def _build(self, J: Any, cor: _Corridor) -> None:
        """Bounds, shift indices, the solver and the one-call step function."""
        s, N, P = self.settings, self.N, self._P
        g_dyn = self._g_dyn
        n_dyn = len(g_dyn)
        g = ca.vertcat(*g_dyn, *cor.g)
        w = ca.vertcat(*self._parts)
        self.n_w = int(w.numel())
        self.n_g = int(g.numel())
        self.lbw = np.concatenate(self._lbw)
        self.ubw = np.concatenate(self._ubw)
        self.lbg = np.concatenate([np.zeros(n_dyn), np.asarray(cor.lbg, dtype=float)])
        self.ubg = np.concatenate([np.zeros(n_dyn), np.asarray(cor.ubg, dtype=float)])
        self.shift_w = _shift_index(self._blocks, self.n_w)
        g_blocks = [(0, N, STATE_DIM)] if n_dyn else []
        if cor.block is not None:
            rows, steps = cor.block
            g_blocks.append((n_dyn, steps, rows))
        self.shift_g = _shift_index(g_blocks, self.n_g)
        self.solver = ca.nlpsol(f"nmpc_{s.variant}", s.solver.plugin,
                                {"x": w, "p": P, "f": J, "g": g}, s.solver.casadi_options(s.shooting))
        self.lateral = ca.Function("e_lat", [w, P], [ca.vertcat(*self._e_lat)])
        self.cost = ca.Function("J", [w, P], [J])
        self.constraints = ca.Function("g", [w, P], [g])
        # One call per step: solve, then max |e_lat,i| of the solution, all outputs in one vector
        # (bounds are constants of the wrapper) -- keeps DM conversions out of the Python loop.
        x0 = ca.MX.sym("x0", self.n_w)
        Pm = ca.MX.sym("P", self.n_p)
        lam_x0 = ca.MX.sym("lam_x0", self.n_w)
        lam_g0 = ca.MX.sym("lam_g0", self.n_g)
        sol = self.solver(x0=x0, p=Pm, lbx=self.lbw, ubx=self.ubw, lbg=self.lbg, ubg=self.ubg,
                          lam_x0=lam_x0, lam_g0=lam_g0)
        e_max = ca.mmax(ca.fabs(self.lateral(sol["x"], Pm)))
        self.step = ca.Function("nmpc_step", [x0, Pm, lam_x0, lam_g0],
                                [ca.vertcat(sol["x"], sol["lam_x"], sol["lam_g"], e_max)])

    # ------------------------------------------------------------------ numeric helpers
    def initial_guess(self, P: np.ndarray) -> np.ndarray:
        """Cold start: the clipped feed-forward torques, their state rollout, feasible slacks."""
        N, p = self.N, self.settings.params
        rows = P[STATE_DIM:].reshape(N + 1, ROW)
        tau = np.clip(rows[:N, STATE_DIM:], -p.torque_limit, p.torque_limit)
        w = np.zeros(self.n_w)
        w[:ACTION_DIM * N] = tau.ravel()
        if self.state_offset is not None:
            X = P[:STATE_DIM].copy()
            for i in range(N):
                X = step(X, tau[i], p)
                o = self.state_offset + STATE_DIM * i
                w[o:o + STATE_DIM] = X
        if self.settings.soft:
            # slacks that make the guess feasible: S_i = max(0, |e_lat,i| - d_safe)
            e = self.lateral(w, P).full().ravel()
            w[ACTION_DIM * N:ACTION_DIM * N + N] = np.maximum(np.abs(e) - p.d_safe, 0.0)
        return w

    def fixed_lateral_errors(self, P: np.ndarray) -> tuple[float, float]:
        """e_lat,0 and e_lat,1 of the NLP's own model and rows (:attr:`fixed_lateral`). Both are
        fixed by the measured state: X_0 is measured and the Euler step moves x, y by the
        measured v, theta only, so no input changes them (asserted symbolically at build)."""
        e = self.fixed_lateral(P).full().ravel()
        return float(e[0]), float(e[1])
