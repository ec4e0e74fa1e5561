"""The NMPC optimal-control problem [2.2-2.15] as CasADi expressions: variables, the predicted
states, the cost, the lateral errors and the corridor's constraint blocks, with named layouts.

Parameter vector ``P = [X_0 (5), rows i = 0..N_p of [x, y, theta, v, omega, tau_r, tau_l]_ref]``
(the observation's preview rows, :data:`corridor_env.observation.PREVIEW_COLUMNS`); runtime
parameters ``theta`` (:data:`controllers.layout.THETA`); decision vector ``w`` and rows ``g`` as
the layouts ``w_layout`` and ``g_layout`` name them: ``w = [tau (2 per step), the blocks' slacks
(1 per step each), X_1..X_N (5 per step, multiple shooting)]``, ``g = [model defects (multiple
shooting), corridor rows (per step the rows of every block)]``. The blocks are the variant
record's (:func:`controllers.constraints.corridor_blocks`). The solver functions, the compiled
artifacts and the KKT check build on this (:class:`controllers.nlp.NLPProblem`).
"""

from __future__ import annotations

import math
from typing import Any

import casadi as ca
import numpy as np

from controllers.constraints import ConstraintBlock, corridor_blocks, wall_bound
from controllers.layout import THETA, Layout
from controllers.nmpc_settings import NMPCSettings
from corridor_env.dynamics import ACTION_DIM, STATE_DIM, euler_step, inverse_dynamics, step
from corridor_env.geometry import chord_heading, lateral_error, tracking_errors_scalar
from corridor_env.observation import ROW_SIZE

__all__ = ["Formulation", "scenario_parameters", "ROW", "GUESS_BANDWIDTH", "GUESS_LAG"]

ROW = ROW_SIZE  # one reference sample in P and in the observation: state, then torque
if ROW != STATE_DIM + ACTION_DIM:  # P's reference rows are the observation's preview rows
    raise RuntimeError(f"PREVIEW_COLUMNS ({ROW}) must be the state and the input "
                       f"({STATE_DIM} + {ACTION_DIM})")
#: Natural frequency (rad/s) and velocity lag (s) of the tracking law of the cold-start guess
#: (:meth:`Formulation.initial_guess`); only the starting point of the first solve depends on them.
GUESS_BANDWIDTH = 2.0
GUESS_LAG = 0.5


def scenario_parameters(settings: NMPCSettings) -> np.ndarray:
    """``theta`` (:data:`controllers.layout.THETA`) of a controller's settings."""
    p, W, pen = settings.params, settings.weights, settings.penalty
    rho, gamma, lam = (0.0, 0.0, 0.0) if pen is None else (pen.rho_base, pen.gamma, pen.lambda_lin)
    lim = p.torque_limit
    theta = np.array([*W.Q, *W.R, *W.Q_T, rho, gamma, lam, p.d_safe,
                      wall_bound(p, settings.variant), -lim, -lim, lim, lim], dtype=np.float64)
    assert theta.size == len(THETA)
    return theta


def _read_only(values: Any) -> np.ndarray:
    """A read-only float64 copy of ``values``: runtime parameters ``theta`` are replaced, never
    written in place (an in-place write would not reach a generated solver's input buffer)."""
    out = np.array(values, dtype=np.float64)
    out.flags.writeable = False
    return out


class Formulation:
    """The expressions of one NMPC problem (module doc), built from :class:`NMPCSettings`.

    Symbols: ``P``, ``theta_sym``, ``Pfull = [P; theta]``, ``w``, ``J`` (cost), ``g`` (rows),
    ``X`` (predicted states, lists per step), ``ref`` (reference rows), ``e_lat`` (lateral
    errors i = 0..N-1), ``headings``, ``slacks`` (name -> symbol), ``g_dyn`` (the model defects of
    multiple shooting), ``blocks`` (the corridor's :class:`~controllers.constraints.ConstraintBlock`
    s). Layouts ``w_layout``, ``g_layout``; numeric bounds ``lbw``, ``ubw``, ``lbg``, ``ubg`` and
    ``bounds_sym`` (the same in ``theta``); ``theta`` the settings' runtime parameters. Functions
    ``lateral``, ``fixed_lateral``, ``body_excess_sym`` (or None)."""

    THETA = THETA

    def __init__(self, settings: NMPCSettings, fixed_rows: bool = False) -> None:
        self.settings = s = settings
        self.N = s.prediction_horizon
        self.n_p = STATE_DIM + (self.N + 1) * ROW
        self.theta_sym = ca.SX.sym("theta", len(THETA))
        self.theta = _read_only(scenario_parameters(s))
        self.blocks: list[ConstraintBlock] = corridor_blocks(s.variant, fixed_rows)
        self.body_excess_expr: Any = None
        self._variables()
        self._predict_states()
        self.J = self._cost()
        self._lateral_errors()
        self._assemble(self._corridor_rows())

    # ------------------------------------------------------------------ variables
    def _variables(self) -> None:
        """Parameters P, inputs tau_i in [-tau_max, tau_max] (the bounds runtime parameters),
        the blocks' own slacks S >= 0, one per step each."""
        s, p, N = self.settings, self.settings.params, self.N
        self.P = P = ca.SX.sym("P", self.n_p)
        self.X0 = [P[j] for j in range(STATE_DIM)]
        self.ref = [[P[STATE_DIM + ROW * i + j] for j in range(ROW)] for i in range(N + 1)]
        self.U = U = ca.SX.sym("tau", ACTION_DIM * N)
        self.u = [[U[ACTION_DIM * i + j] for j in range(ACTION_DIM)] for i in range(N)]
        self.w_layout = Layout()
        self.w_layout.add("tau", N, ACTION_DIM)
        self._parts: list[Any] = [U]
        th = self.theta_sym
        lo, hi = THETA.slice("tau_min"), THETA.slice("tau_max")
        self._lbw = [np.full(ACTION_DIM * N, -p.torque_limit)]
        self._ubw = [np.full(ACTION_DIM * N, p.torque_limit)]
        self._lbw_sym: list[Any] = [
            ca.vertcat(*[th[lo.start + j] for _ in range(N) for j in range(ACTION_DIM)])]
        self._ubw_sym: list[Any] = [
            ca.vertcat(*[th[hi.start + j] for _ in range(N) for j in range(ACTION_DIM)])]
        self.slacks: dict[str, Any] = {}
        for block in self.blocks:
            if block.owns_slack and block.slack not in self.slacks:
                self._slack_block(block.slack)  # type: ignore[arg-type]
        self.state_offset = self.w_layout.size if s.shooting == "multiple" else None

    def _slack_block(self, name: str) -> None:
        """Append N non-negative slacks ``name`` to the decision vector."""
        N = self.N
        self.slacks[name] = S = ca.SX.sym(name, N)
        self._parts.append(S)
        self.w_layout.add(name, N, 1)
        self._lbw.append(np.zeros(N))
        self._ubw.append(np.full(N, np.inf))
        self._lbw_sym.append(ca.DM.zeros(N))
        self._ubw_sym.append(ca.DM(np.full(N, np.inf)))

    def _predict_states(self) -> None:
        """Predicted states X_0 (measured) .. X_N from the discrete model [1.19]: eliminated
        (single shooting) or decision variables with the model as equality rows (multiple)."""
        s, p, N, u = self.settings, self.settings.params, self.N, self.u
        self.g_dyn: list[Any] = []
        X = [self.X0]
        if s.shooting == "multiple":
            Xs = ca.SX.sym("X", STATE_DIM * N)
            self._parts.append(Xs)
            self.w_layout.add("X", N, STATE_DIM)
            self._lbw.append(np.full(STATE_DIM * N, -np.inf))
            self._ubw.append(np.full(STATE_DIM * N, np.inf))
            self._lbw_sym.append(ca.DM(np.full(STATE_DIM * N, -np.inf)))
            self._ubw_sym.append(ca.DM(np.full(STATE_DIM * N, np.inf)))
            for i in range(N):
                Xi = [Xs[STATE_DIM * i + j] for j in range(STATE_DIM)]
                nxt = euler_step(X[i], u[i], p, ca.cos, ca.sin)
                self.g_dyn += [Xi[j] - nxt[j] for j in range(STATE_DIM)]
                X.append(Xi)
        else:
            for i in range(N):
                X.append(euler_step(X[i], u[i], p, ca.cos, ca.sin))
        self.X = X

    # ------------------------------------------------------------------ cost
    def _cost(self) -> Any:
        """Cost [2.3] in the global frame, component by component, plus every owned slack's
        penalty; the weights and penalty constants are the runtime parameters ``theta``, the
        formulas those of ``corridor_env.costs`` (``quadratic``, ``SlackPenalty``)."""
        N, X, u, ref, th = self.N, self.X, self.u, self.ref, self.theta_sym
        Q = [th[i] for i in range(*THETA.slice("Q").indices(len(THETA)))]
        R = [th[i] for i in range(*THETA.slice("R").indices(len(THETA)))]
        Q_T = [th[i] for i in range(*THETA.slice("Q_T").indices(len(THETA)))]

        def quad(err: list[Any], weights: list[Any]) -> Any:  # corridor_env.costs.quadratic
            total: Any = 0.0
            for e, w in zip(err, weights, strict=True):
                total = total + w * e * e
            return total

        J: Any = 0
        for i in range(N):
            J += quad([X[i][j] - ref[i][j] for j in range(STATE_DIM)], Q)
            J += quad([u[i][j] - ref[i][STATE_DIM + j] for j in range(ACTION_DIM)], R)
        J += quad([X[N][j] - ref[N][j] for j in range(STATE_DIM)], Q_T)
        done = set()
        for block in self.blocks:  # SlackPenalty [2.11-2.13], one per slack
            if block.owns_slack and block.slack not in done:
                done.add(block.slack)
                S = self.slacks[block.slack]
                for i in range(N):
                    J += block.penalty(self, S[i])
        return J

    def _lateral_errors(self) -> None:
        """e_lat,i, i = 0..N-1 [2.7], against the chord i -> i+1 [2.6] (or the tangent), and the
        rows i = 0, 1 fixed by the measured state (``fixed_lateral``)."""
        s, p, N, ref, X0 = self.settings, self.settings.params, self.N, self.ref, self.X0
        self.headings = headings = [
            chord_heading(ref[i + 1][0] - ref[i][0], ref[i + 1][1] - ref[i][1], ca.atan2)
            if s.heading_reference == "chord" else ref[i][2] for i in range(N)]

        def lat(i: int, Xi: list[Any]) -> Any:
            return lateral_error(Xi[0] - ref[i][0], Xi[1] - ref[i][1], headings[i], ca.cos, ca.sin)

        self.e_lat = [lat(i, self.X[i]) for i in range(N)]
        # e_lat,0 and e_lat,1 of the model's own prediction X_1 = f(X_0, tau_0) (single-shooting
        # form, also for multiple shooting): fixed by the measured state, checked symbolically.
        fixed = ca.vertcat(lat(0, X0), lat(1, euler_step(X0, self.u[0], p, ca.cos, ca.sin)))
        if ca.depends_on(fixed, self.U):
            raise RuntimeError("e_lat,0 and e_lat,1 must not depend on the inputs")
        self.fixed_lateral = ca.Function("e_lat_fixed", [self.P], [fixed])

    # ------------------------------------------------------------------ rows
    def _corridor_rows(self) -> list[tuple[ConstraintBlock, list[list[Any]]]]:
        """Every block's rows, block by block (then interleaved per step)."""
        return [(b, [b.rows(self, i) for i in range(b.first_step, self.N)]) for b in self.blocks]

    def _assemble(self, rows: list[tuple[ConstraintBlock, list[list[Any]]]]) -> None:
        """``w``, ``g`` (the model defects, then per step the rows of every block), their layouts
        and bounds (numbers, and in ``theta``)."""
        N, n_dyn = self.N, len(self.g_dyn)
        firsts = {b.first_step for b, _ in rows}
        if len(firsts) > 1:
            raise ValueError(f"the corridor's blocks start at different steps {sorted(firsts)}")
        first = firsts.pop() if firsts else 0
        cor, lbg, ubg, lbg_sym, ubg_sym = [], [], [], [], []
        per_step = [(b.bounds(self), r) for b, r in rows]
        for k in range(N - first):
            for (lo, hi, lo_s, hi_s), r in per_step:
                cor += r[k]
                lbg += lo
                ubg += hi
                lbg_sym += lo_s
                ubg_sym += hi_s
        self.g = ca.vertcat(*self.g_dyn, *cor)
        self.w = ca.vertcat(*self._parts)
        self.n_w = int(self.w.numel())
        self.n_g = int(self.g.numel())
        self.g_layout = Layout()
        if n_dyn:
            self.g_layout.add("model", N, STATE_DIM)
        if rows:
            self.g_layout.add("corridor", N - first, sum(b.rows_per_step for b, _ in rows))
        self.lbw = np.concatenate(self._lbw)
        self.ubw = np.concatenate(self._ubw)
        self.lbg = np.concatenate([np.zeros(n_dyn), np.asarray(lbg, dtype=float)])
        self.ubg = np.concatenate([np.zeros(n_dyn), np.asarray(ubg, dtype=float)])
        zeros = [ca.DM.zeros(n_dyn)] if n_dyn else []
        self.bounds_sym = [ca.vertcat(*self._lbw_sym), ca.vertcat(*self._ubw_sym),
                           ca.vertcat(*zeros, *lbg_sym), ca.vertcat(*zeros, *ubg_sym)]
        self.Pfull = ca.vertcat(self.P, self.theta_sym)
        self.lateral = ca.Function("e_lat", [self.w, self.P], [ca.vertcat(*self.e_lat)])
        self.body_excess_sym = None if self.body_excess_expr is None else ca.Function(
            "body_excess", [self.w, self.P, self.theta_sym], [self.body_excess_expr])

    # ------------------------------------------------------------------ guess
    def initial_guess(self, P: np.ndarray, theta: np.ndarray, numeric: dict[str, Any]) -> np.ndarray:
        """Cold start: the rollout of a tracking feedback on the model, feasible slacks.

        The torques follow a kinematic tracking law (critically damped lateral error at
        :data:`GUESS_BANDWIDTH`, the reference heading of each sample) through the inverse
        dynamics [1.16], clipped to the torque bounds of ``theta``. Against the feed-forward
        torques alone, whose rollout keeps the initial heading error and drifts out of the
        corridor (slacks of decimetres, costs near 1e7 under the cubic penalty from the paper's
        random starts), this keeps the first SQP solve in the basin of the optimum. Each block
        then sets its slacks (:meth:`ConstraintBlock.guess`; ``numeric``: the problem's numeric
        functions)."""
        N, p = self.N, self.settings.params
        rows = P[STATE_DIM:].reshape(N + 1, ROW)
        wn, lag = GUESS_BANDWIDTH, GUESS_LAG
        lo, hi = theta[THETA.slice("tau_min")], theta[THETA.slice("tau_max")]
        tau = np.empty((N, ACTION_DIM))
        X = P[:STATE_DIM].copy()
        states = []
        for i in range(N):
            x_r, y_r, th_r, v_r, w_r = rows[i, :STATE_DIM]
            e_lat, e_lon, e_psi = tracking_errors_scalar(X[0], X[1], X[2], x_r, y_r, th_r)
            v_cmd = v_r * math.cos(e_psi) - wn * e_lon
            w_cmd = w_r - wn * wn * e_lat / max(abs(v_r), 0.1) - 2.0 * wn * math.sin(e_psi)
            tau[i] = inverse_dynamics((v_cmd - X[3]) / lag, (w_cmd - X[4]) / lag, p)
            tau[i] = np.clip(tau[i], lo, hi)
            X = step(X, tau[i], p)
            states.append(X)
        w = np.zeros(self.n_w)
        w[self.w_layout.slice("tau")] = tau.ravel()
        if self.state_offset is not None:
            w[self.w_layout.slice("X")] = np.concatenate(states)
        done = set()
        for block in self.blocks:
            if block.owns_slack and block.slack not in done:
                done.add(block.slack)
                block.guess(self, w, P, theta, numeric)
        return w
