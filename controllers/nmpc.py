"""The paper's five NMPC variants (SPEC §4) as one stable-baselines3-style policy.

The NLP is built once per controller (CasADi SX, expanded) with the measured state and the
reference window as its only parameters; every step solves it from the previous solution shifted
one step along the time axis (primal and dual), the last step repeated.

Parameter vector ``P = [X_0 (5), rows i = 0..N_p of [x, y, theta, v, omega, tau_r, tau_l]_ref]``.
From a global-frame observation (``obs_frame="global"``) the policy sets ``X_0 = [0, 0, theta, v,
omega]`` and ``X_ref,i = [dx_i, dy_i, theta + dtheta_i, v_ref,i, omega_ref,i]``: the dynamics are
translation invariant and 2*pi periodic in theta, so this is the problem of the global state
(``NMPCPolicy.solve_global`` solves that one, for checks).

Failure handling (never an exception, NaN or out-of-bounds action mid-episode):

* ``hard`` started outside the corridor (``|e_lat,0| > d_safe``; the i = 0 constraint involves only
  the measured state, so no input can satisfy it) is detected before solving: status
  ``"infeasible_initial_state"``, ``success`` False. Whenever the hard problem is infeasible or its
  solver fails, the policy solves the soft problem with the parameter set's ``improved`` penalty
  instead (``fallback_source="soft"``).
* Any other failure (solver status not successful, exception, non-finite result): the previous
  successful plan shifted one step (``"previous_plan"``), else the reference feed-forward torque
  tau_ref,0 (``"feedforward"``), clipped to the torque bounds. A non-finite observation gives zero
  torque (``"zero"``).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from controllers.nmpc_settings import NMPCSettings, settings_from_env
from corridor_env.costs import quadratic
from corridor_env.dynamics import ACTION_DIM, STATE_DIM, euler_step, step
from corridor_env.geometry import lateral_error

logger = logging.getLogger(__name__)

ROW = STATE_DIM + ACTION_DIM  # one reference sample in P: state then feed-forward torque
HEADER = 6  # global observation header: theta, v, omega, e_lat, e_lon, e_psi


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
    """

    def __init__(self, settings: NMPCSettings) -> None:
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
        e_lat = []
        for i in range(N):
            if s.corridor_heading == "chord":
                heading = ca.atan2(ref[i + 1][1] - ref[i][1], ref[i + 1][0] - ref[i][0])
            else:
                heading = ref[i][2]
            e_lat.append(lateral_error(X[i][0] - ref[i][0], X[i][1] - ref[i][1], heading,
                                       ca.cos, ca.sin))
        d = p.d_safe
        g_cor: list[Any] = []
        lbg_cor: list[float] = []
        ubg_cor: list[float] = []
        cor_block = None
        n_dyn = len(g_dyn)
        if s.variant == "hard":
            # i = 0 involves only the measured state: checked before solving (see module doc).
            g_cor = e_lat[1:]
            lbg_cor, ubg_cor = [-d] * (N - 1), [d] * (N - 1)
            cor_block = (n_dyn, N - 1, 1)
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
                                {"x": w, "p": P, "f": J, "g": g}, s.solver.casadi_options())
        self.lateral = ca.Function("e_lat", [w, P], [ca.vertcat(*e_lat)])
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
        """Cold start: the clipped feed-forward torques, zero slack, their state rollout."""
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
        return w

    def e_lat0(self, P: np.ndarray) -> float:
        """e_lat of the measured state (the i = 0 corridor row), as in the NLP."""
        r0 = P[STATE_DIM:STATE_DIM + ROW]
        if self.settings.corridor_heading == "chord":
            r1 = P[STATE_DIM + ROW:STATE_DIM + 2 * ROW]
            heading = math.atan2(r1[1] - r0[1], r1[0] - r0[0])
        else:
            heading = r0[2]
        return float(lateral_error(P[0] - r0[0], P[1] - r0[1], heading, math.cos, math.sin))


@dataclass
class _Warm:
    """Warm start of one problem for one env: shifted primal/dual guess and frame reference."""

    w: np.ndarray
    lam_w: np.ndarray
    lam_g: np.ndarray
    ref1: np.ndarray  # x, y, theta of reference sample 1 in the frame of the solve
    ok: bool


@dataclass
class _Result:
    status: str
    success: bool
    w: np.ndarray | None
    solve_time_s: float
    iterations: int
    slack_max: float = math.nan


class NMPCPolicy:
    """NMPC controller with stable-baselines3's ``predict`` API (SPEC §4).

    Build it with :meth:`from_env`. It acts from the observation alone (``obs_frame="global"``)
    and keeps one warm-start memory per env index of a batch. ``last_info`` after each
    ``predict`` (a list for a batch) holds ``status``, ``success``, ``solve_time_s``,
    ``iterations``, ``slack_max`` (largest predicted ``max(0, |e_lat,i| - d_safe)``, m),
    ``fallback`` and ``fallback_source``.
    """

    def __init__(self, settings: NMPCSettings, obs_horizon: int | None = None) -> None:
        self.settings = settings
        self.obs_horizon = settings.horizon if obs_horizon is None else int(obs_horizon)
        if self.obs_horizon < settings.horizon:
            raise ValueError(f"obs_horizon ({self.obs_horizon}) must be >= the NMPC horizon "
                             f"({settings.horizon})")
        self.obs_dim = HEADER + (self.obs_horizon + 1) * ROW
        self.problem = NLPProblem(settings)
        self._fallback_problem: NLPProblem | None = None
        self._memory: dict[int, dict[str, _Warm]] = {}
        self._P = np.zeros(self.problem.n_p)
        self._n_ref = (settings.horizon + 1) * ROW
        self._limit = settings.params.torque_limit
        self.last_info: dict[str, Any] | list[dict[str, Any]] = {}

    @classmethod
    def from_env(cls, env: Any, variant: str = "improved", solver: str = "sqp",
                 **overrides: Any) -> NMPCPolicy:
        """Controller for ``env`` (its model parameters, horizon, paper parameter set).

        Overrides: ``horizon`` (<= the env's), ``Q``, ``R``, ``Q_T``, ``rho_base``, ``gamma``,
        ``lambda_lin`` (soft variants), ``shooting``, ``max_iter``, ``tol``.
        """
        base = env.unwrapped
        if getattr(base, "obs_frame", None) != "global":
            raise ValueError(f"obs_frame must be 'global' for NMPCPolicy, got "
                             f"{getattr(base, 'obs_frame', None)!r}")
        return cls(settings_from_env(env, variant, solver, **overrides), obs_horizon=base.horizon)

    # ------------------------------------------------------------------ SB3 API
    def reset(self, index: int | None = None) -> None:
        """Forget the warm start of one env index (or of all)."""
        if index is None:
            self._memory.clear()
        else:
            self._memory.pop(int(index), None)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Normalised torques ``tau / torque_limit`` (float32 in [-1, 1]) for one observation
        ``(dim,)`` or a batch ``(n, dim)``; ``state`` is passed through unchanged."""
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        if single:
            obs = obs[None, :]
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(f"observation must have shape ({self.obs_dim},) or (n, {self.obs_dim}), "
                             f"got {np.shape(observation)}")
        n = obs.shape[0]
        starts = None if episode_start is None else np.asarray(episode_start, dtype=bool).reshape(-1)
        if starts is not None and starts.size not in (1, n):
            raise ValueError(f"episode_start must have {n} entries, got {starts.size}")
        actions = np.empty((n, ACTION_DIM), dtype=np.float32)
        infos = []
        for i in range(n):
            if starts is not None and starts[i if starts.size == n else 0]:
                self._memory.pop(i, None)
            tau, info = self._act(obs[i], i)
            actions[i] = np.clip(tau / self._limit, -1.0, 1.0)
            infos.append(info)
        if single:
            self.last_info = infos[0]
            return actions[0], state
        self.last_info = infos
        return actions, state

    def solve_global(self, state: np.ndarray, ref_states: np.ndarray, ref_torques: np.ndarray,
                     index: int = 0) -> tuple[np.ndarray, dict[str, Any]]:
        """Solve from a global state and global reference window (rows 0..N_p); returns the
        applied torque (N·m, unclipped by normalisation) and the info dict. Uses the warm start
        memory of ``index`` like ``predict`` (for checks against the observation path)."""
        N = self.settings.horizon
        P = np.empty(self.problem.n_p)
        P[:STATE_DIM] = state
        rows = P[STATE_DIM:].reshape(N + 1, ROW)
        rows[:, :STATE_DIM] = np.asarray(ref_states, dtype=np.float64)[:N + 1]
        rows[:, STATE_DIM:] = np.asarray(ref_torques, dtype=np.float64)[:N + 1]
        return self._solve_params(P, index)

    # ------------------------------------------------------------------ internals
    def _act(self, obs: np.ndarray, index: int) -> tuple[np.ndarray, dict[str, Any]]:
        P = self._P
        P[0] = 0.0
        P[1] = 0.0
        P[2:STATE_DIM] = obs[0:3]
        P[STATE_DIM:] = obs[HEADER:HEADER + self._n_ref]
        P[STATE_DIM + 2::ROW] += obs[0]
        return self._solve_params(P, index)

    def _fallback(self) -> NLPProblem:
        if self._fallback_problem is None:
            s = self.settings
            self._fallback_problem = NLPProblem(s.replace(variant="improved",
                                                          penalty=s.fallback_penalty))
        return self._fallback_problem

    def _solve_params(self, P: np.ndarray, index: int) -> tuple[np.ndarray, dict[str, Any]]:
        mem = self._memory.setdefault(index, {})
        prob = self.problem
        if not np.all(np.isfinite(P)):
            return np.zeros(ACTION_DIM), self._info("invalid_observation", False, None, 0.0, 0,
                                                     math.nan, "zero")
        infeasible = (self.settings.variant == "hard"
                      and abs(prob.e_lat0(P)) > self.settings.params.d_safe)
        if infeasible:
            res = _Result("infeasible_initial_state", False, None, 0.0, 0)
            mem.pop("main", None)  # the hard plan is void once the state left the corridor
        else:
            res = self._solve(prob, P, mem, "main")
        if res.success:
            return res.w[:ACTION_DIM].copy(), self._info(res.status, True, res, res.solve_time_s,
                                                         res.iterations, res.slack_max,
                                                         None)
        # ---- fallback chain (documented in the module docstring)
        if self.settings.variant == "hard":
            fb = self._fallback()
            fres = self._solve(fb, P, mem, "fallback")
            if fres.success:
                return fres.w[:ACTION_DIM].copy(), self._info(
                    res.status, False, res, res.solve_time_s + fres.solve_time_s,
                    res.iterations + fres.iterations, fres.slack_max, "soft")
        warm = mem.get("main")
        if warm is not None and warm.ok and np.all(np.isfinite(warm.w[:ACTION_DIM])):
            tau, source = warm.w[:ACTION_DIM].copy(), "previous_plan"
        else:
            tau, source = P[STATE_DIM + STATE_DIM:STATE_DIM + ROW].copy(), "feedforward"
        tau = np.clip(tau, -self._limit, self._limit)
        return tau, self._info(res.status, False, res, res.solve_time_s, res.iterations,
                               math.nan, source)

    def _solve(self, prob: NLPProblem, P: np.ndarray, mem: dict[str, _Warm], key: str) -> _Result:
        warm = mem.get(key)
        if warm is None:
            x0, lam_x0, lam_g0 = prob.initial_guess(P), np.zeros(prob.n_w), np.zeros(prob.n_g)
        else:
            x0, lam_x0, lam_g0 = warm.w, warm.lam_w, warm.lam_g
            if prob.state_offset is not None:
                # Multiple shooting: move the predicted states into this solve's frame (the
                # observation frame follows the robot) using reference sample k+1 in both frames.
                delta = warm.ref1 - P[STATE_DIM:STATE_DIM + 3]
                x0 = x0.copy()
                o = prob.state_offset
                for j in range(3):
                    x0[o + j::STATE_DIM] -= delta[j]
        t0 = time.perf_counter()
        try:
            out = prob.step(x0, P, lam_x0, lam_g0).full().ravel()
            elapsed = time.perf_counter() - t0
            stats = prob.step.stats()
        except Exception as exc:  # noqa: BLE001 - never raise mid-episode
            logger.warning("NMPC solver raised %s", exc)
            mem.pop(key, None)
            return _Result(f"exception: {exc}", False, None, time.perf_counter() - t0, 0, math.nan)
        n_w, n_g = prob.n_w, prob.n_g
        w = out[:n_w]
        status = str(stats.get("return_status", "unknown"))
        success = bool(stats.get("success", False)) and bool(np.all(np.isfinite(out)))
        iters = int(stats.get("iter_count", 0))
        slack_max = max(0.0, float(out[-1]) - self.settings.params.d_safe)
        if success:
            lam_w = out[n_w:2 * n_w]
            lam_g = out[2 * n_w:2 * n_w + n_g]
            mem[key] = _Warm(w[prob.shift_w], lam_w[prob.shift_w], lam_g[prob.shift_g],
                             P[STATE_DIM + ROW:STATE_DIM + ROW + 3].copy(), True)
        elif warm is not None:
            # Keep the (older) plan aligned in time for the next step.
            mem[key] = _Warm(warm.w[prob.shift_w], warm.lam_w[prob.shift_w],
                             warm.lam_g[prob.shift_g], P[STATE_DIM + ROW:STATE_DIM + ROW + 3].copy(),
                             warm.ok)
            if prob.state_offset is not None:
                mem[key].w[prob.state_offset:] = x0[prob.state_offset:][prob.shift_w[
                    prob.state_offset:] - prob.state_offset]
        return _Result(status, success, w, elapsed, iters, slack_max)

    @staticmethod
    def _info(status: str, success: bool, res: _Result | None, solve_time_s: float,
              iterations: int, slack_max: float, fallback_source: str | None) -> dict[str, Any]:
        return {
            "status": status,
            "success": success,
            "solve_time_s": float(solve_time_s),
            "iterations": int(iterations),
            "slack_max": float(slack_max),
            "fallback": fallback_source is not None,
            "fallback_source": fallback_source,
        }
