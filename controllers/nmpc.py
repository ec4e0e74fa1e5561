"""The paper's five NMPC variants (SPEC §4) as one stable-baselines3-style policy.

The NLP is built once per controller (CasADi SX, expanded) with the measured state and the
reference window as its only parameters; every step solves it from the previous solution shifted
one step along the time axis (primal and dual), the last step repeated.

Parameter vector ``P = [X_0 (5), rows i = 0..N_p of [x, y, theta, v, omega, tau_r, tau_l]_ref]``.
From a global-frame observation (``obs_frame="global"``) the policy sets ``X_0 = [0, 0, theta, v,
omega]`` and ``X_ref,i = [dx_i, dy_i, theta + dtheta_i, v_ref,i, omega_ref,i]``: the dynamics are
translation invariant and 2*pi periodic in theta, so this is the problem of the global state
(``NMPCPolicy.solve_global`` solves that one, for checks).

Solvers (``controllers.solvers``): the default is CasADi ``sqpmethod`` (exact Hessian) with the
bundled dense active-set QP solver ``daqp`` on the single-shooting NLP; ``solver="ipopt"`` is the
paper's IPOPT (MUMPS, 500 iterations, tol 1e-6) on the same NLP. Measured side by side
(``scripts/bench_solvers.py``): the default reaches IPOPT's closed loop within 2e-7 m of e_lat and
is about 5-15x faster per step; ``sqpmethod`` + ``qrqp`` on the multiple-shooting NLP has similar
medians but active-set runs of 0.1-1.5 s in some transients of the multi-IC starts, so it is not
the default (``shooting="multiple"`` selects it).

Failure handling (never an exception, NaN or out-of-bounds action mid-episode), in this order:

* ``hard``: the corridor rows i = 0 and i = 1 are fixed by the measured state (X_0 is measured,
  and the Euler step moves x, y with the measured v, theta), so no input can satisfy them if they
  are violated. They are checked before solving, on the NLP's own expressions of the two rows
  (``NLPProblem.fixed_lateral``; input independence asserted at build): ``|e_lat,0| > d_safe`` gives status
  ``"infeasible_initial_state"`` (the paper's N/A), ``|e_lat,1| > d_safe`` gives
  ``"infeasible_first_prediction"``; ``success`` is False.
* Cold starts (first step of an episode, or after the hard plan was void) are solved by IPOPT on
  the same NLP: SQP is a local method and fails from poor guesses far outside the corridor
  (status ``"ipopt (cold start): ..."``, not a fallback). Every warm-started step uses the default
  solver; a default-solver failure is retried once on the same NLP with IPOPT from the same warm
  start; if that succeeds the step counts as solved (``success`` True, ``fallback`` True,
  ``fallback_source="ipopt"``).
* ``hard`` infeasible or failed: the soft problem with the parameter set's ``improved`` penalty
  is solved instead (``fallback_source="soft"``, ``success`` False).
* Otherwise: the previous successful plan's input for this step (``"previous_plan"``), else the
  reference feed-forward torque tau_ref,0 (``"feedforward"``), clipped to the torque bounds. A
  non-finite observation gives zero torque (``"zero"``).

Every fallback and every IPOPT retry is logged at DEBUG level (status and source).
``predicted_inputs()`` / ``last_solution()`` return the plan that was applied (main solve, soft
fallback or shifted previous plan), None after a feed-forward or zero-torque step.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from controllers._api import as_batch, finish
from controllers.nmpc_settings import NMPCSettings, settings_from_env
from controllers.solvers import SolverOptions
from corridor_env.costs import quadratic
from corridor_env.dynamics import ACTION_DIM, STATE_DIM, euler_step, step
from corridor_env.env import GLOBAL_HEADER, PREVIEW_COLUMNS
from corridor_env.footprint import aisle_offset, body_points
from corridor_env.geometry import chord_heading, lateral_error

logger = logging.getLogger(__name__)

ROW = len(PREVIEW_COLUMNS)  # one reference sample in P and in the observation: state, then torque
HEADER = len(GLOBAL_HEADER)  # global observation header: theta, v, omega, e_lat, e_lon, e_psi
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


class NLPProblem:
    """One NMPC optimal-control problem [2.2-2.15], built once from :class:`NMPCSettings`.

    Decision vector ``w = [tau_0..tau_{N-1} (2 each), S_0..S_{N-1} (soft only),
    X_1..X_N (5 each, multiple shooting only)]``, time-major; constraints
    ``g = [model defects (multiple shooting), corridor rows]``.

    ``fixed_rows=True`` (tests only) keeps the hard variant's rows i = 0 and 1, which the
    measured state fixes, in the NLP (by default they are the pre-check, see the module doc).
    """

    def __init__(self, settings: NMPCSettings, fixed_rows: bool = False) -> None:
        self.settings = s = settings
        p = s.params
        N = s.horizon
        self.N = N
        self.n_p = STATE_DIM + (N + 1) * ROW
        P = ca.SX.sym("P", self.n_p)
        X0 = [P[j] for j in range(STATE_DIM)]
        ref = [[P[STATE_DIM + ROW * i + j] for j in range(ROW)] for i in range(N + 1)]
        U = ca.SX.sym("tau", ACTION_DIM * N)
        u = [[U[ACTION_DIM * i + j] for j in range(ACTION_DIM)] for i in range(N)]
        parts = [U]
        blocks = [(0, N, ACTION_DIM)]
        lbw = [np.full(ACTION_DIM * N, -p.torque_limit)]
        ubw = [np.full(ACTION_DIM * N, p.torque_limit)]
        off = ACTION_DIM * N
        S = None
        if s.soft:
            S = ca.SX.sym("S", N)
            parts.append(S)
            blocks.append((off, N, 1))
            lbw.append(np.zeros(N))
            ubw.append(np.full(N, np.inf))
            off += N
        self.state_offset = off if s.shooting == "multiple" else None

        # Predicted states X_0 (measured) .. X_N from the discrete model [1.19].
        g_dyn: list[Any] = []
        X = [X0]
        if s.shooting == "multiple":
            Xs = ca.SX.sym("X", STATE_DIM * N)
            parts.append(Xs)
            blocks.append((off, N, STATE_DIM))
            lbw.append(np.full(STATE_DIM * N, -np.inf))
            ubw.append(np.full(STATE_DIM * N, np.inf))
            for i in range(N):
                Xi = [Xs[STATE_DIM * i + j] for j in range(STATE_DIM)]
                nxt = euler_step(X[i], u[i], p, ca.cos, ca.sin)
                g_dyn += [Xi[j] - nxt[j] for j in range(STATE_DIM)]
                X.append(Xi)
        else:
            for i in range(N):
                X.append(euler_step(X[i], u[i], p, ca.cos, ca.sin))

        # Cost [2.3] in the global frame, component by component, plus the slack penalty.
        W = s.weights
        J: Any = 0
        for i in range(N):
            J += quadratic([X[i][j] - ref[i][j] for j in range(STATE_DIM)], W.Q)
            J += quadratic([u[i][j] - ref[i][STATE_DIM + j] for j in range(ACTION_DIM)], W.R)
        J += quadratic([X[N][j] - ref[N][j] for j in range(STATE_DIM)], W.Q_T)
        if S is not None:
            for i in range(N):
                J += s.penalty(S[i])

        # Lateral errors e_lat,i, i = 0..N-1 [2.7], against the chord i -> i+1 [2.6].
        headings = [chord_heading(ref[i + 1][0] - ref[i][0], ref[i + 1][1] - ref[i][1], ca.atan2)
                    if s.corridor_heading == "chord" else ref[i][2] for i in range(N)]

        def lat(i: int, Xi: list[Any]) -> Any:
            return lateral_error(Xi[0] - ref[i][0], Xi[1] - ref[i][1], headings[i], ca.cos, ca.sin)

        e_lat = [lat(i, X[i]) for i in range(N)]
        # e_lat,0 and e_lat,1 of the model's own prediction X_1 = f(X_0, tau_0) (single-shooting
        # form, also for multiple shooting): fixed by the measured state, checked symbolically.
        fixed = ca.vertcat(lat(0, X0), lat(1, euler_step(X0, u[0], p, ca.cos, ca.sin)))
        if ca.depends_on(fixed, U):
            raise RuntimeError("e_lat,0 and e_lat,1 must not depend on the inputs")
        self.fixed_lateral = ca.Function("e_lat_fixed", [P], [fixed])
        d = p.d_safe
        g_cor: list[Any] = []
        lbg_cor: list[float] = []
        ubg_cor: list[float] = []
        cor_block = None
        n_dyn = len(g_dyn)
        if s.variant == "hard":
            # Rows i = 0, 1 are fixed by the measured state (no input moves x, y before i = 2):
            # checked before solving (see module doc) and left out of the NLP, where they would be
            # constant rows (zero Jacobian) in single shooting.
            first = 0 if fixed_rows else 2
            g_cor = e_lat[first:]
            lbg_cor, ubg_cor = [-d] * (N - first), [d] * (N - first)
            cor_block = (n_dyn, N - first, 1)
        elif s.variant == "footprint":
            # Beyond the paper: the body corners' offsets from the centreline (osculating-circle
            # walls at reference i, corridor_env.footprint.aisle_offset) within W_aisle/2 - d_margin
            # + S_i, one slack per step, the improved penalty. For |e_psi| < 90 deg only the two left
            # corners can reach the left wall (and the right ones the right wall); their maximum is
            # taken smoothly, max(a, b) <= (a + b)/2 + sqrt(((a - b)/2)^2 + eps^2) <= max + eps, so
            # there are two smooth rows per step, as for the centre line (eight corner rows made
            # degenerate QPs for sqpmethod/qrqp). eps = 1 mm makes the rows conservative by <= 1 mm.
            bound = 0.5 * p.aisle_width - p.safety_margin
            eps2 = FOOTPRINT_SMOOTHING ** 2
            for i in range(N):
                v_r, w_r = ref[i][3], ref[i][4]
                kappa = w_r * v_r / (v_r * v_r + 1e-9)  # omega_ref / v_ref, safe at v_ref = 0
                off = [aisle_offset(cx - ref[i][0], cy - ref[i][1], headings[i], kappa,
                                    ca.cos, ca.sin, ca.sqrt)
                       for cx, cy in body_points(X[i][0], X[i][1], X[i][2], p.robot_length,
                                                 p.robot_width, ca.cos, ca.sin)]
                left = (off[0], off[3])                # front-left, rear-left (CORNER_SIGNS order)
                right = (-off[1], -off[2])             # front-right, rear-right, towards the right
                for a, b in (left, right):
                    g_cor.append(0.5 * (a + b) + ca.sqrt(0.25 * (a - b) ** 2 + eps2) - S[i])
            lbg_cor, ubg_cor = [-np.inf] * (2 * N), [bound] * (2 * N)
            cor_block = (n_dyn, N, 2)
        elif s.soft:
            for i in range(N):  # |e_lat,i| <= d_safe + S_i [2.10]
                g_cor += [e_lat[i] - S[i], -e_lat[i] - S[i]]
            lbg_cor, ubg_cor = [-np.inf] * (2 * N), [d] * (2 * N)
            cor_block = (n_dyn, N, 2)
        g = ca.vertcat(*g_dyn, *g_cor)
        w = ca.vertcat(*parts)
        self.n_w = int(w.numel())
        self.n_g = int(g.numel())
        self.lbw = np.concatenate(lbw)
        self.ubw = np.concatenate(ubw)
        self.lbg = np.concatenate([np.zeros(n_dyn), np.asarray(lbg_cor, dtype=float)])
        self.ubg = np.concatenate([np.zeros(n_dyn), np.asarray(ubg_cor, dtype=float)])
        self.shift_w = _shift_index(blocks, self.n_w)
        g_blocks = ([(0, N, STATE_DIM)] if n_dyn else []) + ([cor_block] if cor_block else [])
        self.shift_g = _shift_index(g_blocks, self.n_g)
        self.solver = ca.nlpsol(f"nmpc_{s.variant}", s.solver.plugin,
                                {"x": w, "p": P, "f": J, "g": g}, s.solver.casadi_options(s.shooting))
        self.lateral = ca.Function("e_lat", [w, P], [ca.vertcat(*e_lat)])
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


@dataclass
class _Warm:
    """Warm start of one problem for one env: the shifted primal/dual guess, in the frame of the
    solve that produced it (``ref1`` = x, y, theta of its reference sample 1)."""

    w: np.ndarray
    lam_w: np.ndarray
    lam_g: np.ndarray
    ref1: np.ndarray


@dataclass
class _Result:
    status: str
    success: bool
    w: np.ndarray | None
    lam_w: np.ndarray | None
    lam_g: np.ndarray | None
    solve_time_s: float
    iterations: int
    slack_max: float = math.nan


class NMPCPolicy:
    """NMPC controller with stable-baselines3's ``predict`` API (SPEC §4).

    :meth:`predicted_inputs` / :meth:`last_solution` describe the plan whose first input was
    applied at the last step: the main solve, the hard variant's soft fallback (layout of that
    soft NLP), or the previous plan shifted (``previous_plan``); None after a feed-forward or zero
    torque step.

    Build it with :meth:`from_env`. It acts from the observation alone (``obs_frame="global"``)
    and keeps one warm-start memory per env index of a batch. ``last_info`` after each
    ``predict`` (a list for a batch) holds ``status`` (the solver's word, or
    ``infeasible_initial_state`` / ``infeasible_first_prediction`` for the hard variant),
    ``success``, ``solve_time_s`` (wall time of the solver calls), ``iterations``, ``slack_max``
    (largest predicted ``max(0, |e_lat,i| - d_safe)`` of the applied plan, m), ``fallback`` and
    ``fallback_source`` (None, ``ipopt``, ``soft``, ``previous_plan``, ``feedforward``, ``zero``).
    """

    def __init__(self, settings: NMPCSettings, obs_horizon: int | None = None) -> None:
        self.settings = settings
        self.obs_horizon = settings.horizon if obs_horizon is None else int(obs_horizon)
        if self.obs_horizon < settings.horizon:
            raise ValueError(f"obs_horizon ({self.obs_horizon}) must be >= the NMPC horizon "
                             f"({settings.horizon})")
        self.obs_dim = HEADER + (self.obs_horizon + 1) * ROW
        self.problem = NLPProblem(settings)
        self._extra: dict[str, NLPProblem] = {}  # lazily built: "ipopt" retry, "soft" fallback
        self._memory: dict[int, dict[str, _Warm]] = {}
        self._solutions: dict[int, np.ndarray] = {}
        self._P = np.zeros(self.problem.n_p)
        self._n_ref = (settings.horizon + 1) * ROW
        self._limit = settings.params.torque_limit
        self.last_info: dict[str, Any] | list[dict[str, Any]] = {}

    @classmethod
    def from_env(cls, env: Any, variant: str = "improved", solver: str = "sqp",
                 **overrides: Any) -> NMPCPolicy:
        """Controller for ``env`` (its model parameters, horizon, paper parameter set).

        Overrides: ``horizon`` (<= the env's), ``Q``, ``R``, ``Q_T``, ``rho_base``, ``gamma``,
        ``lambda_lin`` (soft variants), ``shooting``, ``max_iter``, ``tol``, ``qpsol``, ``jit``.
        """
        base = env.unwrapped
        if getattr(base, "obs_frame", None) != "global":
            raise ValueError(f"obs_frame must be 'global' for NMPCPolicy, got "
                             f"{getattr(base, 'obs_frame', None)!r}")
        return cls(settings_from_env(env, variant, solver, **overrides), obs_horizon=base.horizon)

    @property
    def variant(self) -> str:
        """The variant's name."""
        return self.settings.variant

    # ------------------------------------------------------------------ SB3 API
    def reset(self, index: int | None = None) -> None:
        """Forget the warm start of one env index (or of all)."""
        if index is None:
            self._memory.clear()
            self._solutions.clear()
        else:
            self._memory.pop(int(index), None)
            self._solutions.pop(int(index), None)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Normalised torques ``tau / torque_limit`` (float32 in [-1, 1]) for one observation
        ``(dim,)`` or a batch ``(n, dim)``; ``state`` is passed through unchanged."""
        obs, single = as_batch(observation, self.obs_dim)
        n = obs.shape[0]
        starts = None if episode_start is None else np.asarray(episode_start, dtype=bool).reshape(-1)
        if starts is not None and starts.size not in (1, n):
            raise ValueError(f"episode_start must have 1 or {n} entries, got {starts.size}")
        actions = np.empty((n, ACTION_DIM), dtype=np.float32)
        infos = []
        for i in range(n):
            if starts is not None and starts[i if starts.size == n else 0]:
                self.reset(i)
            tau, info = self._act(obs[i], i)
            a0, a1 = float(tau[0]) / self._limit, float(tau[1]) / self._limit
            actions[i, 0] = min(max(a0, -1.0), 1.0)
            actions[i, 1] = min(max(a1, -1.0), 1.0)
            infos.append(info)
        action, self.last_info = finish(actions, infos, single)
        return action, state

    def solve_global(self, state: np.ndarray, ref_states: np.ndarray, ref_torques: np.ndarray,
                     index: int = 0) -> tuple[np.ndarray, dict[str, Any]]:
        """Solve from a global state and a global reference window (rows 0..N_p, e.g.
        ``env.unwrapped.reference_window()``); returns the torque to apply (N·m) and the info
        dict. Uses and updates the warm start of ``index`` like ``predict``."""
        N = self.settings.horizon
        P = np.empty(self.problem.n_p)
        P[:STATE_DIM] = state
        rows = P[STATE_DIM:].reshape(N + 1, ROW)
        rows[:, :STATE_DIM] = np.asarray(ref_states, dtype=np.float64)[:N + 1]
        rows[:, STATE_DIM:] = np.asarray(ref_torques, dtype=np.float64)[:N + 1]
        return self._solve_params(P, index)

    def predicted_inputs(self, index: int = 0) -> np.ndarray | None:
        """Torques tau_{k+i|k}, i = 0..N_p-1 (N·m, shape (N_p, 2)) of the plan applied at the last
        step of env ``index``: the solution of the main problem, of the hard variant's soft
        fallback, or the shifted previous plan; None if that step applied the feed-forward or
        zero torque (or before the first step)."""
        w = self._solutions.get(index)
        N = self.settings.horizon
        return None if w is None else w[:ACTION_DIM * N].reshape(N, ACTION_DIM).copy()

    def last_solution(self, index: int = 0) -> np.ndarray | None:
        """The unshifted decision vector of that plan (layout in :class:`NLPProblem`: the main
        problem's, or the soft fallback's when ``last_info["fallback_source"] == "soft"``)."""
        w = self._solutions.get(index)
        return None if w is None else w.copy()

    # ------------------------------------------------------------------ internals
    def _act(self, obs: np.ndarray, index: int) -> tuple[np.ndarray, dict[str, Any]]:
        P = self._P
        P[0] = 0.0
        P[1] = 0.0
        P[2:STATE_DIM] = obs[0:3]
        P[STATE_DIM:] = obs[HEADER:HEADER + self._n_ref]
        P[STATE_DIM + 2::ROW] += obs[0]
        return self._solve_params(P, index)

    def _extra_problem(self, kind: str) -> NLPProblem:
        """Companion NLPs, built on first use: ``ipopt`` (this NLP solved by IPOPT), ``soft`` (the
        hard variant's soft fallback, ``improved`` penalty) and ``soft_ipopt``."""
        if kind not in self._extra:
            s = self.settings
            if kind.startswith("soft"):
                s = s.replace(variant="improved", penalty=s.fallback_penalty)
            if kind.endswith("ipopt"):
                s = s.replace(solver=SolverOptions(name="ipopt"))
            self._extra[kind] = NLPProblem(s)
        return self._extra[kind]

    def _solve_robust(self, prob: NLPProblem, twin: str, P: np.ndarray, mem: dict[str, _Warm],
                      key: str) -> tuple[_Result, tuple[np.ndarray, np.ndarray, np.ndarray],
                                         str | None]:
        """Solve ``prob`` from its warm start. With the default (SQP, a local method) solver the
        same NLP goes to IPOPT for a cold start (no previous solution) and as a second chance
        after a failure; returns the result, the guess used and the fallback source."""
        warm = mem.get(key)
        guess = self._guess(prob, P, warm)
        if self.settings.solver.name == "ipopt":
            return self._solve(prob, P, guess), guess, None
        if warm is None:
            res = self._solve(self._extra_problem(twin), P, guess)
            res.status = f"ipopt (cold start): {res.status}"
            return res, guess, None
        res = self._solve(prob, P, guess)
        if res.success:
            return res, guess, None
        retry = self._solve(self._extra_problem(twin), P, guess)
        logger.debug("NMPC %s: %s failed (%s), IPOPT retry: %s", prob.settings.variant,
                     self.settings.solver.name, res.status, retry.status)
        retry.status = f"{res.status}; ipopt: {retry.status}"
        retry.solve_time_s += res.solve_time_s
        retry.iterations += res.iterations
        return retry, guess, "ipopt"

    def _hard_status(self, P: np.ndarray) -> str | None:
        """Pre-check of the hard corridor rows fixed by the measured state (i = 0 and 1)."""
        e0, e1 = self.problem.fixed_lateral_errors(P)
        d = self.settings.params.d_safe
        if abs(e0) > d:
            return "infeasible_initial_state"
        if abs(e1) > d:
            return "infeasible_first_prediction"
        return None

    def _solve_params(self, P: np.ndarray, index: int) -> tuple[np.ndarray, dict[str, Any]]:
        if not math.isfinite(float(P.sum())):  # NaN or inf anywhere
            self._solutions.pop(index, None)
            logger.debug("NMPC env %d: invalid observation, fallback zero torque", index)
            return np.zeros(ACTION_DIM), self._info("invalid_observation", False, 0.0, 0, math.nan,
                                                     "zero")
        mem = self._memory.setdefault(index, {})
        prob = self.problem
        pre = self._hard_status(P) if self.settings.variant == "hard" else None
        source = None
        guess = None
        warm = mem.get("main")
        if pre is not None:
            res = _Result(pre, False, None, None, None, 0.0, 0)
            mem.pop("main", None)  # the hard plan is void: restart cold once feasible again
        else:
            res, guess, source = self._solve_robust(prob, "ipopt", P, mem, "main")
        if res.success:
            self._store(prob, res, P, mem, "main", index)
            return res.w[:ACTION_DIM].copy(), self._info(res.status, True, res.solve_time_s,
                                                         res.iterations, res.slack_max, source)
        if guess is not None:
            self._keep_shifted(prob, guess, P, mem, "main")
        # ---- fallback chain (documented in the module docstring)
        elapsed, iters = res.solve_time_s, res.iterations
        if self.settings.variant == "hard":
            fb = self._extra_problem("soft")
            fres, fguess, _ = self._solve_robust(fb, "soft_ipopt", P, mem, "fallback")
            elapsed += fres.solve_time_s
            iters += fres.iterations
            if fres.success:
                self._store(fb, fres, P, mem, "fallback", index)
                logger.debug("NMPC env %d: %s, fallback soft (%s)", index, res.status, fres.status)
                return fres.w[:ACTION_DIM].copy(), self._info(res.status, False, elapsed, iters,
                                                              fres.slack_max, "soft")
            self._keep_shifted(fb, fguess, P, mem, "fallback")
        if (guess is not None and warm is not None
                and np.all(np.isfinite(guess[0][:ACTION_DIM]))):
            tau, source = guess[0][:ACTION_DIM].copy(), "previous_plan"
            self._solutions[index] = guess[0].copy()
        else:
            tau, source = P[2 * STATE_DIM:STATE_DIM + ROW].copy(), "feedforward"
            self._solutions.pop(index, None)
        logger.debug("NMPC env %d: %s, fallback %s", index, res.status, source)
        tau = np.clip(np.nan_to_num(tau), -self._limit, self._limit)
        return tau, self._info(res.status, False, elapsed, iters, math.nan, source)

    @staticmethod
    def _guess(prob: NLPProblem, P: np.ndarray, warm: _Warm | None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cold start, or the stored shifted solution moved into this solve's frame."""
        if warm is None:
            return prob.initial_guess(P), np.zeros(prob.n_w), np.zeros(prob.n_g)
        x0 = warm.w
        if prob.state_offset is not None:
            # Multiple shooting: the observation frame follows the robot; move the predicted
            # states by the offset of reference sample k+1 between the two frames.
            delta = warm.ref1 - P[STATE_DIM:STATE_DIM + 3]
            if np.any(delta != 0.0):
                x0 = x0.copy()
                o = prob.state_offset
                for j in range(3):
                    x0[o + j::STATE_DIM] -= delta[j]
        return x0, warm.lam_w, warm.lam_g

    def _store(self, prob: NLPProblem, res: _Result, P: np.ndarray, mem: dict[str, _Warm],
               key: str, index: int | None) -> None:
        """Keep a successful solution, shifted one step along the time axis, as next warm start."""
        assert res.w is not None and res.lam_w is not None and res.lam_g is not None
        mem[key] = _Warm(res.w[prob.shift_w], res.lam_w[prob.shift_w], res.lam_g[prob.shift_g],
                         P[STATE_DIM + ROW:STATE_DIM + ROW + 3].copy())
        if index is not None:
            self._solutions[index] = res.w

    @staticmethod
    def _keep_shifted(prob: NLPProblem, guess: tuple[np.ndarray, np.ndarray, np.ndarray],
                      P: np.ndarray, mem: dict[str, _Warm], key: str) -> None:
        """After a failure keep the previous plan, shifted once more, aligned in time."""
        if key in mem:
            x0, lam_w, lam_g = guess
            mem[key] = _Warm(x0[prob.shift_w], lam_w[prob.shift_w], lam_g[prob.shift_g],
                             P[STATE_DIM + ROW:STATE_DIM + ROW + 3].copy())

    def _solve(self, prob: NLPProblem, P: np.ndarray,
               guess: tuple[np.ndarray, np.ndarray, np.ndarray]) -> _Result:
        """One solver call; never raises."""
        t0 = time.perf_counter()
        try:
            out = prob.step(guess[0], P, guess[1], guess[2]).full().ravel()
            elapsed = time.perf_counter() - t0
            stats = prob.step.stats()
        except Exception as exc:  # noqa: BLE001 - never raise mid-episode
            logger.warning("NMPC solver raised %s", exc)
            return _Result(f"exception: {exc}", False, None, None, None,
                           time.perf_counter() - t0, 0)
        n_w, n_g = prob.n_w, prob.n_g
        status = str(stats.get("return_status", "unknown"))
        success = bool(stats.get("success", False)) and math.isfinite(float(out.sum()))
        w = out[:n_w]
        if prob.settings.solver.name == "ipopt":
            # IPOPT may end up to bound_relax_factor (1e-8 relative) outside the variable bounds.
            w = np.clip(w, prob.lbw, prob.ubw)
        return _Result(status, success, w, out[n_w:2 * n_w], out[2 * n_w:2 * n_w + n_g],
                       elapsed, int(stats.get("iter_count", 0)),
                       max(0.0, float(out[-1]) - self.settings.params.d_safe))

    @staticmethod
    def _info(status: str, success: bool, solve_time_s: float, iterations: int,
              slack_max: float, fallback_source: str | None) -> dict[str, Any]:
        return {
            "status": status,
            "success": success,
            "solve_time_s": float(solve_time_s),
            "iterations": int(iterations),
            "slack_max": float(slack_max),
            "fallback": fallback_source is not None,
            "fallback_source": fallback_source,
        }
