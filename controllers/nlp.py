"""The NMPC optimal-control problem [2.2-2.15] as one CasADi NLP, built once per controller.

Parameter vector ``P = [X_0 (5), rows i = 0..N_p of [x, y, theta, v, omega, tau_r, tau_l]_ref]``
(the reference rows are the observation's preview rows, :data:`corridor_env.observation.PREVIEW_COLUMNS`).
Decision vector ``w = [tau_0..tau_{N-1} (2 each), S_0..S_{N-1} (soft only), S_body,0..S_body,N-1
(``improved_footprint`` only), X_1..X_N (5 each, multiple shooting only)]``, time-major;
constraints ``g = [model defects (multiple shooting), corridor rows]``. The corridor rows are built
from the variant's record (:mod:`controllers.variants`) by :meth:`NLPProblem._corridor`: per step
the centre rows, then the body rows (``standard`` has none). The policy around it (warm start,
fallback chain, dead-time compensation, SB3 API) is :class:`controllers.nmpc.NMPCPolicy`.

Body-footprint variants (beyond the paper, which bounds the centre only, docs/formulation.md §7):

* ``footprint``: the body corners against W_aisle/2 - d_margin + S_i replace the centre corridor
  (improved penalty on S_i). It keeps the body in but gives up centre tracking: a body at the
  corridor edge cannot turn back without swinging a rear corner out by about (L/2) |e_psi|, and
  within the 1 s horizon the centre moves back only v N_p T_s |e_psi| = 0.5 |e_psi| m < 0.6
  |e_psi| m (L/2), so every return costs corner slack inside the horizon and the centre stays
  outside d_safe (viol 43 % on the sweep's base case, 200-sample episodes).
* ``improved_footprint``: the centre corridor [2.10] with the improved penalty (exactly the
  ``improved`` rows and cost) AND body rows against the walls themselves, W_aisle/2 -
  :data:`BODY_MARGIN` (0), with their own slack S_body,i and penalty: the improved penalty with
  the linear weight raised to :data:`BODY_LAMBDA_LIN` = 1e6. This is an exact penalty: larger
  than the multiplier the centre rows can put on a body row (the improved penalty's slope
  lambda_lin + 2 rho S + 3 rho gamma S^2 is 1.9e5 at S = 0.05 m, a start 0.10 m off), so
  S_body stays 0 whenever the body can stay inside at all and is only used where it cannot (a
  start with the body already through a wall: rows i = 0, 1 are fixed by the measured state).
  The margin d_margin stays in the centre rows (d_safe); applied to the body rows too it makes
  them coincide with the centre rows for an aligned body and bind on every heading change near
  the edge (measured: viol 10 % on the base case, 631 samples). Body points: the corners, and
  :data:`BODY_EDGE_POINTS` points along each long edge (on an inner curved wall the deepest
  point of an edge is the foot of the normal from the centre of curvature, which moves along the
  edge with the heading error; the corners alone let the body 11 mm through on the recovery
  circle); with 0.3 m spacing the depth error is at most 0.15^2 / (2 (R - W_aisle/2)) = 8 mm on
  the R = 2 m circle, exact on straight walls. Per side the maximum of the points is taken
  smoothly, nested (conservative by at most 1 mm per nesting, :data:`FOOTPRINT_SMOOTHING`).

Both body variants default to multiple shooting (their records' ``shooting``), where each body row
depends on its own predicted state only: their derivatives stay small enough to compile
(:data:`JIT_MAX_INSTRUCTIONS`) and the sparse QP goes to qrqp (warm-started with complementary
multipliers after an IPOPT solve, :meth:`NLPProblem.complementary_multipliers`).
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import hashlib
import json
import logging
import math
import os
import platform
import shutil
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from controllers import codegen, rti
from controllers.cache import CACHE_ENV, build_directory, cache_dir, check_cache_dir, load_or_build  # noqa: F401 (CACHE_ENV, cache_dir: the cache's names, re-exported)
from controllers.cache import SUFFIX as CACHE_SUFFIX
from controllers.nmpc_settings import NMPCSettings
from controllers.solvers import BUILD_LOCK, IPOPT_LOCK
from controllers.variants import BODY_EDGE_POINTS, BODY_LAMBDA_LIN, BODY_MARGIN, CentreRows  # noqa: F401 (the body constants, documented in the module doc)
from corridor_env.dynamics import ACTION_DIM, STATE_DIM, euler_step, inverse_dynamics, step
from corridor_env.footprint import aisle_offset, body_points
from corridor_env.geometry import chord_heading, lateral_error, tracking_errors_scalar
from corridor_env.observation import ROW_SIZE

ROW = ROW_SIZE  # one reference sample in P and in the observation: state, then torque
if ROW != STATE_DIM + ACTION_DIM:  # P's reference rows are the observation's preview rows
    raise RuntimeError(f"PREVIEW_COLUMNS ({ROW}) must be the state and the input "
                       f"({STATE_DIM} + {ACTION_DIM})")
FOOTPRINT_SMOOTHING = 1e-3  # m, smooth corner maximum of the footprint variants
#: A torque within this fraction of its limit counts as at the bound for the Hessian
#: convexification (IPOPT's interior solutions end about 1e-7 of the range inside).
BOUND_TOL = 1e-6
#: Natural frequency (rad/s) and velocity lag (s) of the tracking law of the cold-start guess
#: (:meth:`NLPProblem.initial_guess`); only the starting point of the first solve depends on them.
GUESS_BANDWIDTH = 2.0
GUESS_LAG = 0.5
#: kappa (1/m) of the augmented-Lagrangian term ``kappa |lambda_i| a_i a_i^T`` on the corridor
#: rows of the convexified Hessian (:meth:`NLPProblem._convexified_hessian`).
HESSIAN_AUGMENTATION = 30.0
#: Factor on IPOPT's scaled stationarity tolerance for stalled sqpmethod solves
#: (:meth:`NLPProblem.converged`).
STALL_FACTOR = 10.0
#: Optimisation flags of the compiled NLP functions (-O1: about 25 s of compiler time and 0.65 GB
#: for ``improved``; -O2/-O3 are about 7 % faster per step for twice the memory).
JIT_FLAGS = ("-O1",)
#: Largest NLP that is compiled, in operations of its first derivatives (the constraint Jacobian
#: and the objective gradient, :meth:`NLPProblem.code_size`); the generated solver (with the
#: convexified Hessian) is about ten times larger. Measured at N = 20: ``improved`` 7.8e3 (single
#: shooting; about 20 s of compiler time and 0.7 GB at -O1), ``improved_footprint`` 2.1e4 with
#: multiple shooting (its default; about 20 s) but 1.1e5 with single shooting, ``footprint``
#: 4.7e4 single, 9.0e3 multiple. In single shooting every body row depends on every earlier
#: input through the smooth maxima over the body points: 16 MB of generated C for
#: ``improved_footprint`` (minutes and 2.6 GB even at -O0), so those run uncompiled. The sizes
#: grow with N (about N^2 in single shooting), so the decision depends on the horizon: at N = 20
#: every variant but the single-shooting body variants is compiled; ``hard`` from N = 43 and the
#: soft variants from N = 41 are not.
JIT_MAX_INSTRUCTIONS = 30000
#: Bump when the cached files' layout changes.
_CACHE_FORMAT = 7

logger = logging.getLogger(__name__)


#: Runtime parameters ``theta`` of the NLP after ``P``: everything a scenario changes, so that one
#: compiled artifact per (variant, solver mode) serves every scenario and both parameter sets:
#: the weights Q, R, Q_T [2.3], the slack penalty constants [2.11-2.13] (0 for a variant without
#: slack), d_safe, the body rows' wall bound W_aisle/2 - margin (0 without body rows) and the
#: torque bounds per wheel (lower, upper; per call, see :meth:`NLPProblem.set_torque_bounds`).
THETA_NAMES: tuple[str, ...] = (
    *(f"Q_{c}" for c in ("x", "y", "theta", "v", "omega")), "R_r", "R_l",
    *(f"Q_T_{c}" for c in ("x", "y", "theta", "v", "omega")),
    "rho_base", "gamma", "lambda_lin", "d_safe", "wall_bound",
    "tau_min_r", "tau_min_l", "tau_max_r", "tau_max_l")
N_THETA = len(THETA_NAMES)
_Q, _R, _Q_T = 0, 5, 7
_RHO, _GAMMA, _LAMBDA, _D_SAFE, _WALL = 12, 13, 14, 15, 16
_TAU_MIN, _TAU_MAX = 17, 19


def wall_bound(params: Any, variant: Any) -> float:
    """The body rows' bound W_aisle/2 - margin of a variant record (0.0 without body rows)."""
    if variant.body is None:
        return 0.0
    margin = params.safety_margin if variant.body.margin is None else variant.body.margin
    return 0.5 * params.aisle_width - margin


def scenario_parameters(settings: NMPCSettings) -> np.ndarray:
    """``theta`` (:data:`THETA_NAMES`) of a controller's settings."""
    p, W, pen = settings.params, settings.weights, settings.penalty
    rho, gamma, lam = (0.0, 0.0, 0.0) if pen is None else (pen.rho_base, pen.gamma, pen.lambda_lin)
    lim = p.torque_limit
    theta = np.array([*W.Q, *W.R, *W.Q_T, rho, gamma, lam, p.d_safe,
                      wall_bound(p, settings.variant), -lim, -lim, lim, lim], dtype=np.float64)
    assert theta.size == N_THETA
    return theta


@contextlib.contextmanager
def _working_directory(path: str) -> Iterator[None]:
    """Run a block in another working directory (``contextlib.chdir`` from Python 3.11)."""
    old = os.getcwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(old)


class StepCall:
    """The step function of an :class:`NLPProblem` called with ``(x0, P, lam_x0, lam_g0)``: the
    runtime parameters ``theta`` are appended to ``P``; ``stats()`` is the function's. The
    CasADi function itself is ``function`` (inputs ``x0, [P; theta], lam_x0, lam_g0``).

    Calling it returns a DM (as the CasADi function); :meth:`numpy` is the fast path the policy
    uses: the function's ``buffer()`` with persistent numpy inputs and output, no numpy <-> DM
    conversion per call.
    """

    def __init__(self, function: ca.Function, theta: np.ndarray,
                 lock: threading.Lock | None = None) -> None:
        self.function = function
        self.theta = theta
        self._buffer: Any = None
        #: held around each call when the solver is not thread-safe (IPOPT: ``IPOPT_LOCK``)
        self.lock = lock

    def __call__(self, x0: Any, P: Any, lam_x0: Any, lam_g0: Any) -> Any:
        self._stats_from_buffer = False
        with self.lock or contextlib.nullcontext():
            return self.function(x0, np.concatenate([np.asarray(P, dtype=np.float64).ravel(),
                                                     self.theta]), lam_x0, lam_g0)

    def numpy(self, x0: np.ndarray, P: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray) -> np.ndarray:
        """One call through the function's buffer; returns a new array of the outputs."""
        if self._buffer is None:
            buf, trigger = self.function.buffer()
            f = self.function
            ins = [np.zeros(f.nnz_in(i)) for i in range(f.n_in())]
            out = np.zeros(f.nnz_out(0))
            for i, arr in enumerate(ins):
                buf.set_arg(i, memoryview(arr))
            buf.set_res(0, memoryview(out))
            self._buffer = (buf, trigger, ins, out)
        _, trigger, ins, out = self._buffer
        n_p = P.size
        ins[0][:] = x0
        ins[1][:n_p] = P
        ins[1][n_p:] = self.theta
        ins[2][:] = lam_x0
        ins[3][:] = lam_g0
        if self.lock is None:
            trigger()
        else:
            with self.lock:
                trigger()
        self._stats_from_buffer = True
        return out.copy()

    def stats(self) -> dict[str, Any]:
        """The statistics of the last call (through the buffer or not)."""
        if getattr(self, "_stats_from_buffer", False):
            return self._buffer[0].stats()
        return self.function.stats()

    def __getstate__(self) -> dict[str, Any]:
        return {"function": self.function, "theta": self.theta, "_buffer": None,
                "_stats_from_buffer": False, "ipopt": self.lock is IPOPT_LOCK}

    def __setstate__(self, state: dict[str, Any]) -> None:
        ipopt = state.pop("ipopt", False)
        self.__dict__.update(state)
        self.lock = IPOPT_LOCK if ipopt else None


class GeneratedStep:
    """The step function as one generated C function (:mod:`controllers.codegen`): the whole
    SQP (or real-time) iteration with DAQP, then max |e_lat,i| and the KKT check of the solution
    (:meth:`NLPProblem.checked_step`), called through ctypes. Same calls as :class:`StepCall`.

    Generated code reports no solver status, so :meth:`stats` is the verdict of the generated
    KKT check (:meth:`NLPProblem.kkt_verdict`): ``success`` when the solution meets the tolerance
    with IPOPT's scaling, ``iter_count`` 0 (not reported)."""

    checked = True

    def __init__(self, library: Path, theta: np.ndarray, problem: NLPProblem) -> None:
        self.library = Path(library)
        self._verdict = problem.kkt_verdict
        self._n_w, self._n_g, self._n_p = problem.n_w, problem.n_g, problem.n_p
        self._fn = codegen.GeneratedFunction(self.library, "nmpc_step")
        self.theta = theta
        self._stats: dict[str, Any] = {}

    @property
    def theta(self) -> np.ndarray:
        """The runtime parameters ``theta`` of the next calls (written into the input buffer
        when set, not on every call; assign a new array to change them)."""
        return self._theta

    @theta.setter
    def theta(self, value: np.ndarray) -> None:
        self._theta = _read_only(value)
        self._fn.inputs[1][self._n_p:] = self._theta

    def __call__(self, x0: Any, P: Any, lam_x0: Any, lam_g0: Any) -> Any:
        return ca.DM(self.numpy(np.asarray(x0, dtype=np.float64).ravel(),
                                np.asarray(P, dtype=np.float64).ravel(),
                                np.asarray(lam_x0, dtype=np.float64).ravel(),
                                np.asarray(lam_g0, dtype=np.float64).ravel()))

    def numpy(self, x0: np.ndarray, P: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray) -> np.ndarray:
        """One C call; returns ``[w, lam_w, lam_g, max |e_lat|]`` (as :class:`StepCall`)."""
        fn = self._fn
        ins = fn.inputs
        ins[0][:] = x0
        ins[1][:self._n_p] = P
        ins[2][:] = lam_x0
        ins[3][:] = lam_g0
        rc = fn()
        out = fn.outputs[0]
        n_w, n_g = self._n_w, self._n_g
        du, grad_f, viol = out[-3:].tolist()
        if rc != 0:
            self._stats = {"return_status": f"Solver_Error (generated solver returned {rc})",
                           "success": False, "iter_count": 0}
        elif not math.isfinite(float(np.add.reduce(out))):  # NaN or inf anywhere
            self._stats = {"return_status": "Not_Converged (generated solver: not finite)",
                           "success": False, "iter_count": 0}
        else:
            ok, detail = self._verdict(du, grad_f, viol, out[n_w:2 * n_w], out[2 * n_w:2 * n_w + n_g],
                                       detail=False)
            self._stats = ({"return_status": "Solve_Succeeded", "success": True, "iter_count": 0}
                           if ok else
                           {"return_status": f"Not_Converged (generated solver; {detail})",
                            "success": False, "iter_count": 0})
        return out[:-3].copy()

    def stats(self) -> dict[str, Any]:
        """The verdict of the last call (see the class doc)."""
        return self._stats

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_fn"] = None
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._fn = codegen.GeneratedFunction(self.library, "nmpc_step")
        self.theta = self._theta


def _read_only(values: Any) -> np.ndarray:
    """A read-only float64 copy of ``values``: runtime parameters ``theta`` are replaced, never
    written in place (an in-place write would not reach a generated solver's input buffer)."""
    out = np.array(values, dtype=np.float64)
    out.flags.writeable = False
    return out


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
    lbg_sym: list[Any] = field(default_factory=list)  # the bounds in the runtime parameters
    ubg_sym: list[Any] = field(default_factory=list)


class NLPProblem:
    """One NMPC optimal-control problem [2.2-2.15], built once from :class:`NMPCSettings`.

    Layout of ``P``, ``w`` and ``g`` in the module doc. Attributes used by the policy: ``n_p``,
    ``n_w``, ``n_g``, ``soft`` (slack variables in ``w``), the bounds ``lbw``/``ubw``/``lbg``/
    ``ubg``, ``shift_w``/``shift_g`` (index arrays that shift a solution one step along the time
    axis, last step repeated),
    ``state_offset`` (index of X_1 in ``w``, multiple shooting only), the CasADi functions
    ``step`` (one solve and max |e_lat,i| of its solution in one call), ``solver`` (its
    ``nlpsol``; None when ``step`` came from the compiled cache), ``lateral``, ``cost``,
    ``constraints``, ``kkt`` and ``fixed_lateral``, and ``compiled`` / ``built`` (compiled by this
    problem, not loaded) / ``cache_file``.

    ``fixed_rows=True`` (tests only) keeps the hard variant's rows i = 0 and 1, which the
    measured state fixes, in the NLP (by default they are the policy's pre-check,
    :meth:`fixed_lateral_errors`).
    """

    def __init__(self, settings: NMPCSettings, fixed_rows: bool = False) -> None:
        self.settings = s = settings
        self.fixed_rows = bool(fixed_rows)
        self.soft = s.soft  # slack variables S_i in w (read per solve)
        self._tol = s.solver.tol
        self.N = s.horizon
        self.n_p = STATE_DIM + (self.N + 1) * ROW
        with BUILD_LOCK:  # CasADi's symbolic construction is not thread-safe
            self._theta = ca.SX.sym("theta", N_THETA)
            self.theta = _read_only(scenario_parameters(s))  # replaced by set_torque_bounds
            self._variables()
            self._predict_states()
            J = self._cost()
            self._lateral_errors()
            self._build(J, self._corridor())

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
        th = self._theta
        self._lbw_sym: list[Any] = [
            ca.vertcat(*[th[_TAU_MIN + j] for _ in range(N) for j in range(ACTION_DIM)])]
        self._ubw_sym: list[Any] = [
            ca.vertcat(*[th[_TAU_MAX + j] for _ in range(N) for j in range(ACTION_DIM)])]
        self._off = ACTION_DIM * N
        # one slack per step, S_i >= 0; the body rows of improved_footprint have their own
        self._S = self._slack_block("S") if s.soft else None
        self._S_body = self._slack_block("S_body") if s.variant.has_body_slack else None
        self.state_offset = self._off if s.shooting == "multiple" else None

    def _slack_block(self, name: str) -> Any:
        """Append N non-negative slacks to the decision vector (after ``self._off``)."""
        N = self.N
        S = ca.SX.sym(name, N)
        self._parts.append(S)
        self._blocks.append((self._off, N, 1))
        self._lbw.append(np.zeros(N))
        self._ubw.append(np.full(N, np.inf))
        self._lbw_sym.append(ca.DM.zeros(N))
        self._ubw_sym.append(ca.DM(np.full(N, np.inf)))
        self._off += N
        return S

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
            self._lbw_sym.append(ca.DM(np.full(STATE_DIM * N, -np.inf)))
            self._ubw_sym.append(ca.DM(np.full(STATE_DIM * N, np.inf)))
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
        """Cost [2.3] in the global frame, component by component, plus the slack penalty; the
        weights and the penalty constants are the runtime parameters ``theta``
        (:data:`THETA_NAMES`), the formulas those of ``corridor_env.costs`` (``quadratic``,
        ``SlackPenalty``)."""
        s, N, X, u, ref, th = self.settings, self.N, self._X, self._u, self._ref, self._theta
        Q = [th[_Q + j] for j in range(STATE_DIM)]
        R = [th[_R + j] for j in range(ACTION_DIM)]
        Q_T = [th[_Q_T + j] for j in range(STATE_DIM)]
        rho, gamma, lam = th[_RHO], th[_GAMMA], th[_LAMBDA]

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
        if self._S is not None:  # SlackPenalty [2.11-2.13]
            for i in range(N):
                S = self._S[i]
                J += lam * S + rho * S**2 + rho * gamma * S**3
        self.body_penalty = None
        if self._S_body is not None:
            body = s.variant.body
            assert s.penalty is not None and body is not None and body.lambda_lin is not None
            self.body_penalty = dataclasses.replace(s.penalty, lambda_lin=body.lambda_lin)
            for i in range(N):
                S = self._S_body[i]
                J += body.lambda_lin * S + rho * S**2 + rho * gamma * S**3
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

    def _corridor(self) -> _Corridor:
        """The corridor rows of the variant's record (:mod:`controllers.variants`), time-major:
        per step the centre rows, then the body rows."""
        v, p, N = self.settings.variant, self.settings.params, self.N
        d, S, SB, e_lat = p.d_safe, self._S, self._S_body, self._e_lat
        d_sym, wall_sym = self._theta[_D_SAFE], self._theta[_WALL]
        if v.centre is CentreRows.HARD:
            # [2.5]: |e_lat,i| <= d_safe for i = 2..N-1 (i = 0..N-1 with ``fixed_rows``). Rows
            # i = 0, 1 are fixed by the measured state (no input moves x, y before i = 2):
            # checked before solving (see controllers.nmpc) and left out of the NLP, where they
            # would be constant rows (zero Jacobian) in single shooting.
            first = 0 if self.fixed_rows else 2
            return _Corridor(e_lat[first:], [-d] * (N - first), [d] * (N - first), (1, N - first),
                             [-d_sym] * (N - first), [d_sym] * (N - first))
        per_step: list[list[Any]] = [[] for _ in range(N)]
        ub: list[float] = []
        ub_sym: list[Any] = []
        if v.centre is CentreRows.SOFT:  # [2.10]: |e_lat,i| <= d_safe + S_i, two rows per step
            assert S is not None
            for i in range(N):
                per_step[i] += [e_lat[i] - S[i], -e_lat[i] - S[i]]
            ub += [d, d]
            ub_sym += [d_sym, d_sym]
        if v.body is not None:  # beyond the paper (module doc): body rows <= W/2 - margin + slack
            bound = wall_bound(p, v)
            body = self._body_rows(v.body.edge_points)
            slack = SB if v.body.own_slack else S
            assert slack is not None
            for i in range(N):
                per_step[i] += [body[2 * i] - slack[i], body[2 * i + 1] - slack[i]]
            ub += [bound, bound]
            ub_sym += [wall_sym, wall_sym]
            if v.body.own_slack:
                self._body_excess = ca.Function("body_excess", [ca.vertcat(*self._parts), self._P,
                                                                self._theta],
                                                [ca.vertcat(*body) - wall_sym])
        if not ub:  # no corridor (standard)
            return _Corridor()
        rows = len(ub)
        return _Corridor([r for step_rows in per_step for r in step_rows], [-np.inf] * (rows * N),
                         ub * N, (rows, N), [-np.inf] * (rows * N), ub_sym * N)

    def _body_rows(self, edge_points: int) -> list[Any]:
        """Per step i, two smooth rows: the largest offset of the body's left points towards the
        left wall and of its right points towards the right wall (osculating-circle walls at
        reference i, corridor_env.footprint.aisle_offset); points: the corners, plus
        ``edge_points`` along each long edge. For |e_psi| < 90 deg only the left points can reach
        the left wall (and the right ones the right wall). The maximum is smooth and nested,
        max(a, b) <= (a + b)/2 + sqrt(((a - b)/2)^2 + eps^2) <= max + eps, so there are two rows
        per step as for the centre line (eight corner rows made degenerate QPs for
        sqpmethod/qrqp); eps = 1 mm, conservative by <= eps per nesting."""
        p, N, X, ref = self.settings.params, self.N, self._X, self._ref
        eps2 = FOOTPRINT_SMOOTHING ** 2
        rows: list[Any] = []
        for i in range(N):
            v_r, w_r = ref[i][3], ref[i][4]
            kappa = w_r * v_r / (v_r * v_r + 1e-9)  # omega_ref / v_ref, safe at v_ref = 0
            off = [aisle_offset(cx - ref[i][0], cy - ref[i][1], self._headings[i], kappa,
                                ca.cos, ca.sin, ca.sqrt)
                   for cx, cy in body_points(X[i][0], X[i][1], X[i][2], p.robot_length,
                                             p.robot_width, ca.cos, ca.sin, per_edge=edge_points)]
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

    # ------------------------------------------------------------------ functions
    def _build(self, J: Any, cor: _Corridor) -> None:
        """Bounds, shift indices, the solver and the one-call step function."""
        N, P = self.N, self._P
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
        th = self._theta
        self._Pfull = Pf = ca.vertcat(P, th)
        # the bounds as functions of theta (runtime parameters of the step function)
        zeros = [ca.DM.zeros(n_dyn)] if n_dyn else []
        self._bounds_sym = [ca.vertcat(*self._lbw_sym), ca.vertcat(*self._ubw_sym),
                            ca.vertcat(*zeros, *cor.lbg_sym), ca.vertcat(*zeros, *cor.ubg_sym)]
        bounds = ca.Function("bounds", [th], self._bounds_sym)
        for name, ref, value in zip(("lbw", "ubw", "lbg", "ubg"),
                                    (self.lbw, self.ubw, self.lbg, self.ubg), bounds(self.theta),
                                    strict=True):
            if not np.array_equal(ref, value.full().ravel()):
                raise RuntimeError(f"NLP bound {name}: the parameterised bounds differ")
        self.lateral = ca.Function("e_lat", [w, P], [ca.vertcat(*self._e_lat)])
        self._cost_full = ca.Function("J", [w, Pf], [J])
        self._J, self._w, self._g = J, w, g  # the NLP's expressions (controllers.rti builds on them)
        self.constraints = ca.Function("g", [w, P], [g])
        self._kkt_function(J, g, w)
        self._solver_functions(J, g, w)
        self._numeric_functions()

    def _numeric_functions(self) -> None:
        """``cost`` (and the body excess) of ``(w, P)`` with the current ``theta``."""
        w, P = ca.SX.sym("w", self.n_w), ca.SX.sym("P", self.n_p)
        th = ca.DM(self.theta)
        self.cost = ca.Function("J", [w, P], [self._cost_full(w, ca.vertcat(P, th))])
        excess = getattr(self, "_body_excess", None)
        self.body_excess = None if excess is None else ca.Function(
            "body_excess", [w, P], [excess(w, P, th)])

    def set_torque_bounds(self, lower: Any, upper: Any) -> None:
        """Per-call torque bounds (N m, per wheel, r then l; every step of the horizon): the
        next solves use ``lower <= tau_i <= upper`` (the same compiled artifact; e.g. torque
        limits shifted by an estimated disturbance). ValueError unless ``lower < upper``, finite."""
        lo = np.asarray(lower, dtype=np.float64).reshape(-1)
        hi = np.asarray(upper, dtype=np.float64).reshape(-1)
        if lo.size == 1:
            lo = np.repeat(lo, ACTION_DIM)
        if hi.size == 1:
            hi = np.repeat(hi, ACTION_DIM)
        if lo.shape != (ACTION_DIM,) or hi.shape != (ACTION_DIM,):
            raise ValueError(f"torque bounds must have {ACTION_DIM} entries, got {lo.shape}, {hi.shape}")
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo < hi)):
            raise ValueError(f"torque bounds must be finite with lower < upper, got {lo}, {hi}")
        theta = self.theta.copy()
        theta[_TAU_MIN:_TAU_MIN + ACTION_DIM] = lo
        theta[_TAU_MAX:_TAU_MAX + ACTION_DIM] = hi
        self.theta = _read_only(theta)
        n_tau = ACTION_DIM * self.N
        self.lbw = self.lbw.copy()
        self.ubw = self.ubw.copy()
        self.lbw[:n_tau] = np.tile(lo, self.N)
        self.ubw[:n_tau] = np.tile(hi, self.N)
        self.step.theta = self.theta

    def torque_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The torque bounds of the next solves (lower, upper; N m per wheel)."""
        return (self.theta[_TAU_MIN:_TAU_MIN + ACTION_DIM].copy(),
                self.theta[_TAU_MAX:_TAU_MAX + ACTION_DIM].copy())

    def _convexified_hessian(self, J: Any, g: Any, w: Any, jit: dict[str, Any]) -> ca.Function:
        """``hess_lag`` for sqpmethod: the exact Hessian of the Lagrangian made usable by a
        convex QP solver without moving the SQP fixed point.

        Measured cause of the SQP failures in the transients: the exact Hessian is indefinite
        there (smallest eigenvalue -0.087 at the IPOPT optimum of step 1 of recovery_line,
        against +0.02 = 2R from the input weight), daqp rejects the QP (its Cholesky factor does
        not exist) and sqpmethod stops with ``Search_Direction_Becomes_Too_Small`` at the warm
        start. The negative curvature lies along torques that sit at their bounds (+-50 N m in
        the recovery transients): the Hessian restricted to the free variables is positive
        definite (smallest eigenvalue 0.02). So the rows and columns of the torques at a bound
        (within :data:`BOUND_TOL` of the limit) are replaced by a diagonal entry (the row's
        absolute sum): the QP step keeps such a torque on its bound, where those entries
        multiply a zero step, so the QP solution on its active face, the solution of the NLP and
        the local convergence are unchanged.

        The remaining negative curvature lies along free inputs that move an active corridor
        row (the slack's curvature only appears in the reduced Hessian; seen when the robot stays
        outside the corridor over the whole horizon). On the corridor rows an augmented-
        Lagrangian term ``kappa * |lambda_i| * a_i a_i^T`` (a_i the row's gradient, kappa =
        :data:`HESSIAN_AUGMENTATION`) is added: constant along the QP's face where the row is
        active, zero for inactive rows (lambda_i = 0). Measured on 10.8k random-start steps
        (improved): IPOPT retries 4.2 % with kappa = 0, 1.1 % with 10, 0.46 % with 30, 0.57 %
        with 100, 1.0 % with 1000 (a large kappa ill-conditions the QP and leaves a residual
        floor above the tolerance).
        """
        lam_f = ca.SX.sym("lam_f")
        lam_g = ca.SX.sym("lam_g", self.n_g)
        H = ca.hessian(lam_f * J + ca.dot(lam_g, g), w)[0]
        n_dyn = len(self._g_dyn)
        if HESSIAN_AUGMENTATION > 0 and self.n_g > n_dyn:
            A = ca.jacobian(g[n_dyn:], w)
            H = H + HESSIAN_AUGMENTATION * ca.mtimes([A.T, ca.diag(ca.fabs(lam_g[n_dyn:])), A])
        free = self.free_inputs(w)
        H = H * ca.mtimes(free, free.T) + ca.diag((1.0 - free) * ca.sum2(ca.fabs(H)))
        return ca.Function("nlp_hess_l", [w, self._Pfull, lam_f, lam_g], [H],
                           ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"], jit)

    def cross_hessian(self, lam_g: Any) -> Any:
        """The derivative of the Lagrangian's gradient in ``w`` with respect to ``[P; theta]``,
        ``Hwp``, as the convexified Hessian treats ``w`` (:meth:`_convexified_hessian`): with the
        augmented-Lagrangian term's cross part on the corridor rows and the rows of torques at a
        bound zeroed (the real-time iteration's lifted parameters, ``controllers.rti``)."""
        w, J, g, pf = self._w, self._J, self._g, self._Pfull
        grad = ca.gradient(J, w)
        lag_w = grad + ca.mtimes(ca.jacobian(g, w).T, lam_g) if self.n_g else grad
        Hwp = ca.jacobian(lag_w, pf)
        if not self.settings.solver.convexify:
            return Hwp
        n_dyn = len(self._g_dyn)
        if HESSIAN_AUGMENTATION > 0 and self.n_g > n_dyn:
            Ac = ca.jacobian(g[n_dyn:], w)
            Acp = ca.jacobian(g[n_dyn:], pf)
            Hwp = Hwp + HESSIAN_AUGMENTATION * ca.mtimes([Ac.T, ca.diag(ca.fabs(lam_g[n_dyn:])), Acp])
        return Hwp * ca.repmat(self.free_inputs(w), 1, pf.numel())

    def free_inputs(self, w: Any) -> Any:
        """1 for every entry of ``w`` but the torques within :data:`BOUND_TOL` (relative) of their
        wheel's bound (a runtime parameter), 0 for those: the rows and columns the Hessian
        convexification replaces (:meth:`_convexified_hessian`)."""
        n_tau = ACTION_DIM * self.N
        th = self._theta
        hi = [th[_TAU_MAX + j] - BOUND_TOL * ca.fabs(th[_TAU_MAX + j]) for j in range(ACTION_DIM)]
        lo = [th[_TAU_MIN + j] + BOUND_TOL * ca.fabs(th[_TAU_MIN + j]) for j in range(ACTION_DIM)]
        return ca.vertcat(*[ca.if_else(ca.logic_or(w[k] >= hi[k % ACTION_DIM], w[k] <= lo[k % ACTION_DIM]),
                                       0.0, 1.0) for k in range(n_tau)],
                          ca.DM.ones(self.n_w - n_tau))

    def code_size(self, J: Any, g: Any, w: Any) -> int:
        """Operations of the NLP's first derivatives (constraint Jacobian, objective gradient):
        the measure of its compile cost (:data:`JIT_MAX_INSTRUCTIONS`)."""
        return int(ca.Function("nlp_size", [w, self._Pfull],
                               [ca.jacobian(g, w), ca.gradient(J, w)]).n_instructions())

    def _kkt_function(self, J: Any, g: Any, w: Any) -> None:
        """``_kkt(w, [P; theta], lam_w, lam_g) -> [|grad L|_inf, |grad J|_inf, g]`` (the bound
        violation is taken in :meth:`kkt_status` against the current bounds)."""
        lam_w = ca.SX.sym("lam_w", self.n_w)
        lam_g = ca.SX.sym("lam_g", self.n_g)
        grad_l = ca.gradient(J + ca.dot(lam_g, g), w) + lam_w
        self._kkt = ca.Function("kkt", [w, self._Pfull, lam_w, lam_g],
                                [ca.vertcat(ca.norm_inf(grad_l), ca.norm_inf(ca.gradient(J, w)), g)])

    def kkt(self, w: np.ndarray, P: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray) -> np.ndarray:
        """``[|grad L|_inf, |grad J|_inf, max bound violation]`` at a point (current bounds)."""
        out = self._kkt(w, np.concatenate([P, self.theta]), lam_w, lam_g).full().ravel()
        g = out[2:]
        viol = max(0.0, float(np.max(g - self.ubg, initial=0.0)), float(np.max(self.lbg - g, initial=0.0)),
                   float(np.max(w - self.ubw)), float(np.max(self.lbw - w)))
        return np.array([out[0], out[1], viol])

    def converged(self, w: np.ndarray, P: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray) -> bool:
        """True when :meth:`kkt_status` accepts the point."""
        return self.kkt_status(w, P, lam_w, lam_g)[0]

    def kkt_status(self, w: np.ndarray, P: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray
                   ) -> tuple[bool, str]:
        """KKT test with IPOPT's scaling, for sqpmethod solves that stopped on a too small step or
        the iteration limit (and every real-time iteration); returns the verdict and a line for
        the status.

        sqpmethod's ``tol_du`` is absolute; with the cubic slack penalty the gradients reach
        1e5 in the transients and the QP's round-off alone leaves a stationarity residual of
        1e-6-1e-5 at the optimum. IPOPT (the paper's solver, ``tol`` 1e-6) tests the same
        residual after scaling the objective by ``min(1, 100 / |grad f|_inf)`` and the dual
        residual by ``s_d = max(100, mean |multiplier|) / 100``. This test: bound/row violation
        ``<= tol`` and ``|grad L|_inf <= STALL_FACTOR * tol * s_d * max(1, |grad f|_inf / 100)``;
        :data:`STALL_FACTOR` = 10 admits the round-off floor of the stalled QP (measured up to
        5e-6 where IPOPT's threshold is 2e-6; it moves the torques by about du / 2R = 1e-4 N m),
        while failed solves far from the optimum have residuals of 1e-1 and more.
        """
        du, grad_f, viol = self.kkt(w, P, lam_w, lam_g)
        return self.kkt_verdict(du, grad_f, viol, lam_w, lam_g)

    def kkt_verdict(self, du: float, grad_f: float, viol: float, lam_w: np.ndarray,
                    lam_g: np.ndarray, detail: bool = True) -> tuple[bool, str]:
        """The test of :meth:`kkt_status` on given residuals ``|grad L|_inf``, ``|grad J|_inf``
        and the largest bound or row violation (computed in Python by :meth:`kkt`, or in the
        generated solver, :meth:`checked_step`); the text says why (with ``detail=False`` only
        when the test fails: the per-step fast path)."""
        lam_abs = float(np.add.reduce(np.abs(lam_w)) + np.add.reduce(np.abs(lam_g)))
        return self.kkt_test(du, grad_f, viol, lam_abs, detail)

    def kkt_test(self, du: float, grad_f: float, viol: float, lam_abs: float,
                 detail: bool = False) -> tuple[bool, str]:
        """:meth:`kkt_verdict` with the multipliers' absolute sum ``lam_abs`` given (computed in
        C by the real-time iteration's check)."""
        tol = self._tol
        s_d = max(100.0, lam_abs / (self.n_w + self.n_g)) / 100.0
        limit = STALL_FACTOR * tol * s_d * max(1.0, grad_f / 100.0)
        ok = bool(viol <= tol and du <= limit)
        if ok and not detail:
            return ok, ""
        return ok, f"KKT residual {du:.1e} (limit {limit:.1e}), row violation {viol:.1e}"

    def _jit_options(self, directory: Path) -> dict[str, Any]:
        """CasADi JIT options: shell compiler, the shared libraries kept in the artifact's own
        directory and linked from the saved function (nothing is written when it is loaded)."""
        cc = self.settings.solver.c_compiler
        return {"jit": True, "compiler": "shell", "jit_serialize": "link",
                "jit_options": {"compiler": cc, "linker": cc, "flags": list(JIT_FLAGS),
                                "verbose": False, "cleanup": False,
                                "directory": str(directory) + os.sep}}

    def _solver_functions(self, J: Any, g: Any, w: Any) -> None:
        """``solver`` and ``step``: compiled and cached on disk (``compiled``), else plain.

        The cache key hashes everything the compiled function depends on: the NLP's expression
        graph (with the runtime parameters ``theta`` symbolic, so it does not depend on the
        scenario or the parameter set) and its bounds as functions of ``theta``, the solver
        options, the CasADi version, the machine and the compiler. Without a working C compiler,
        or with a cache directory that other users can write to, the uncompiled functions are
        used (logged as a warning). IPOPT runs uncompiled (it only cold-starts and retries).
        """
        s = self.settings
        self.compiled = False
        self.built = False  # True when this problem compiled its artifact (not from the cache)
        self.cache_file: Path | None = None
        #: the real-time iteration's preparation/feedback split (``controllers.rti``), else None
        self.rti: Any = None
        nlp = {"x": w, "p": self._Pfull, "f": J, "g": g}
        if s.solver.name == "rti" and rti.supported(s):
            self._rti_split(nlp, J, g, w)
            return
        if s.solver.compiled and s.solver.name != "ipopt":
            cc = s.solver.c_compiler
            size = self.code_size(J, g, w)
            if size > JIT_MAX_INSTRUCTIONS:
                logger.info("NMPC: the %s NLP's derivatives have %d operations (> %d: its solver "
                            "is too large to compile within 30 s and 1 GB): uncompiled", s.name,
                            size, JIT_MAX_INSTRUCTIONS)
            elif shutil.which(cc) is None:
                logger.warning("NMPC: C compiler %r not found, using uncompiled NLP functions", cc)
            else:
                try:
                    if s.solver.generate == "solver" and codegen.supported():
                        self._generated_step(nlp)
                    else:
                        self._compiled_step(nlp)
                    return
                except Exception as exc:  # noqa: BLE001 - any compiler/loader/cache failure
                    logger.warning("NMPC: compiled NLP functions unavailable (%s); using "
                                   "uncompiled ones", str(exc).splitlines()[0] if str(exc) else exc)
        self.solver, fn = self._make_step(nlp, {})
        self.step = StepCall(fn, self.theta, IPOPT_LOCK if s.solver.name == "ipopt" else None)

    def _rti_split(self, nlp: dict[str, Any], J: Any, g: Any, w: Any) -> None:
        """The real-time iteration as preparation and feedback (``controllers.rti``): compiled
        and cached like the generated solvers (``compiled``), else the uncompiled functions;
        ``step`` is then the full iteration (both phases in one call)."""
        s = self.settings
        self.solver = None
        backend = None
        if s.solver.compiled:
            size = self.code_size(J, g, w)
            if size > JIT_MAX_INSTRUCTIONS:
                logger.info("NMPC: the %s NLP's derivatives have %d operations (> %d): uncompiled",
                            s.name, size, JIT_MAX_INSTRUCTIONS)
            elif shutil.which(s.solver.c_compiler) is None or not codegen.supported():
                logger.warning("NMPC: C compiler %r not found, using uncompiled NLP functions",
                               s.solver.c_compiler)
            else:
                try:
                    root = check_cache_dir()
                    key = self._cache_key(nlp, f"rti split {rti.template_signature()}")
                    path = root / f"nmpc_rti_split_{key}{codegen.LIB_SUFFIX}"
                    self.cache_file = path
                    backend, self.built = rti.compiled_backend(self, path, self._daqp_library(root))
                    self.compiled = True
                except Exception as exc:  # noqa: BLE001 - any compiler/loader/cache failure
                    logger.warning("NMPC: compiled real-time iteration unavailable (%s); using "
                                   "uncompiled functions", str(exc).splitlines()[0] if str(exc) else exc)
                    self.cache_file = None
        if backend is None:
            backend = rti.RTIBackend(self)
        self.rti = backend
        self.step = rti.RTIStep(backend)

    def _make_step(self, nlp: dict[str, Any], jit: dict[str, Any]
                   ) -> tuple[ca.Function, ca.Function]:
        """The ``nlpsol`` and the one-call step function (solve, then max |e_lat,i|) of
        ``(x0, [P; theta], lam_x0, lam_g0)``; the bounds are functions of ``theta``."""
        s = self.settings
        opts = s.solver.casadi_options(s.shooting)
        opts.update(jit)
        if s.solver.plugin == "sqpmethod" and s.solver.convexify:
            opts["hess_lag"] = self._convexified_hessian(nlp["f"], nlp["g"], nlp["x"], jit)
        solver = ca.nlpsol(f"nmpc_{s.name}", s.solver.plugin, nlp, opts)
        # One call per step: solve, then max |e_lat,i| of the solution, all outputs in one vector
        # -- keeps DM conversions out of the Python loop.
        x0 = ca.MX.sym("x0", self.n_w)
        Pm = ca.MX.sym("P", self.n_p + N_THETA)
        lam_x0 = ca.MX.sym("lam_x0", self.n_w)
        lam_g0 = ca.MX.sym("lam_g0", self.n_g)
        bounds = ca.Function("bounds", [self._theta], self._bounds_sym)
        lbw, ubw, lbg, ubg = bounds(Pm[self.n_p:])
        sol = solver(x0=x0, p=Pm, lbx=lbw, ubx=ubw, lbg=lbg, ubg=ubg, lam_x0=lam_x0, lam_g0=lam_g0)
        e_max = ca.mmax(ca.fabs(self.lateral(sol["x"], Pm[:self.n_p])))
        step = ca.Function("nmpc_step", [x0, Pm, lam_x0, lam_g0],
                           [ca.vertcat(sol["x"], sol["lam_x"], sol["lam_g"], e_max)])
        return solver, step

    def checked_step(self, step: ca.Function) -> ca.Function:
        """``step`` with the KKT check of its solution appended to its output: ``[w, lam_w,
        lam_g, max |e_lat|, |grad L|_inf, |grad J|_inf, max bound or row violation]`` (the
        bounds are functions of ``theta``), for solvers that report no status (generated code);
        :meth:`kkt_verdict` turns the three residuals into a verdict."""
        n_w, n_g, n_p = self.n_w, self.n_g, self.n_p
        x0 = ca.MX.sym("x0", n_w)
        Pm = ca.MX.sym("P", n_p + N_THETA)
        lam_x0 = ca.MX.sym("lam_x0", n_w)
        lam_g0 = ca.MX.sym("lam_g0", n_g)
        out = step(x0, Pm, lam_x0, lam_g0)
        w, lam_w, lam_g = out[:n_w], out[n_w:2 * n_w], out[2 * n_w:2 * n_w + n_g]
        k = self._kkt(w, Pm, lam_w, lam_g)
        bounds = ca.Function("bounds", [self._theta], self._bounds_sym)
        lbw, ubw, lbg, ubg = bounds(Pm[n_p:])
        g = k[2:]
        parts = [ca.DM(0.0), ca.mmax(w - ubw), ca.mmax(lbw - w)]
        if n_g:
            parts += [ca.mmax(g - ubg), ca.mmax(lbg - g)]
        viol = ca.mmax(ca.vertcat(*parts))
        return ca.Function("nmpc_step", [x0, Pm, lam_x0, lam_g0],
                           [ca.vertcat(out, k[0], k[1], viol)])

    def _generated_step(self, nlp: dict[str, Any]) -> None:
        """The whole solver call as generated C (:class:`GeneratedStep`), loaded from the cache
        after its manifest check, or generated, compiled and stored (``controllers.cache.
        load_or_build``: one process at a time per artifact, the others wait on its lock, then
        load it). The uncompiled solver is built only to generate the C."""
        s = self.settings
        root = check_cache_dir()
        stem = f"nmpc_{s.solver.name}_gen_{self._cache_key(nlp)}"
        path = root / f"{stem}{codegen.LIB_SUFFIX}"
        self.cache_file = path
        self.solver = None
        daqp_lib = None  # what the solver links: checked (and built) before the solver is loaded
        if s.solver.daqp == "project" and s.solver.qp_solver(s.shooting) == "daqp":
            daqp_lib = self._daqp_library(root)

        def build(target: Path) -> list[Path]:
            self.solver, plain = self._make_step(nlp, {})
            self._build_library(target, self.checked_step(plain), daqp_lib)
            return []

        self.step, self.built = load_or_build(path, build, lambda p: GeneratedStep(p, self.theta, self))
        self.compiled = True

    def _build_library(self, path: Path, checked: ca.Function, daqp_lib: Path | None) -> None:
        """Generate the C of ``checked`` and compile it into ``path`` (temporaries removed),
        linked against the project's DAQP library ``daqp_lib`` where it calls DAQP (None:
        CasADi's, ``daqp="casadi"``, or no DAQP)."""
        s = self.settings
        # on the console even under a worker pool (a warning reaches stderr without any handler)
        logger.warning("NMPC: generating and compiling the %s %s solver (once per machine and "
                       "CasADi version; about 10-30 s), cache %s", s.name, s.solver.name, path.parent)
        t0 = time.perf_counter()
        with build_directory(path.parent) as tmp:
            src = codegen.generate_source(checked, tmp, hot_start=s.solver.hot_start)
            tmp_lib = tmp / path.name
            codegen.compile_library(src, tmp_lib, s.solver.c_compiler, daqp=s.solver.daqp,
                                    daqp_library=daqp_lib)
            os.replace(tmp_lib, path)
        seconds = time.perf_counter() - t0
        logger.warning("NMPC: compiled the %s %s solver in %.1f s", s.name, s.solver.name, seconds)
        about = {"built_for": s.name, "solver": s.solver.name, "shooting": s.shooting,
                 "horizon": self.N, "casadi": ca.__version__, "compile_s": round(seconds, 1)}
        try:  # what the artifact is, for `corridor-nmpc cache info` (not read back as code)
            path.with_name(path.name + ".json").write_text(json.dumps(about) + "\n")
        except OSError:
            pass

    def _daqp_library(self, root: Path) -> Path:
        """The project's DAQP as one shared library in the cache ``root``, built once (under
        its lock) and built again when it is missing or damaged (its manifest check); every
        generated solver of the cache links it."""
        cc = self.settings.solver.c_compiler
        lib = root / codegen.daqp_library_name(cc)

        def build(target: Path) -> list[Path]:
            codegen.build_daqp_library(target, cc)
            return []

        load_or_build(lib, build, lambda p: ctypes.CDLL(str(p)))
        return lib

    def _cache_key(self, nlp: dict[str, Any], extra: str = "") -> str:
        """sha256 of the NLP graph, its bounds (functions of theta), solver options (the
        settings and the CasADi options they give), CasADi version, machine, compiler, and
        ``extra`` (what else the artifact is built from)."""
        s = self.settings
        h = hashlib.sha256()
        graph = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]])
        bounds = ca.Function("bounds", [self._theta], self._bounds_sym)
        hessian = repr(BOUND_TOL)
        if s.solver.plugin == "sqpmethod" and s.solver.convexify:
            hessian += f" {HESSIAN_AUGMENTATION!r}"
        generated = s.solver.generate == "solver"
        # not in the artifact: the deadline; the hot start outside the generated solver
        # nor the termination (a loop of the policy around the artifact); DAQP's build only in
        # a generated solver
        solver = dataclasses.replace(s.solver, deadline_s=None, termination=None, preparation="auto",
                                     hot_start=s.solver.hot_start and generated,
                                     daqp=s.solver.daqp if generated else "project")
        flags = codegen.CODEGEN_FLAGS if generated else JIT_FLAGS
        hot = f"hot start {codegen.hot_start_signature()}" if solver.hot_start else "cold start"
        if generated and solver.daqp == "project":  # compiled into the library
            hot += f"; daqp {codegen.daqp_signature()}"
        if generated:
            hot += f"; threads {codegen.thread_signature()}"
        for part in (str(_CACHE_FORMAT), ca.__version__, platform.machine(), platform.system(),
                     s.solver.c_compiler, " ".join(flags), repr(solver), hot, s.shooting,
                     repr(sorted(solver.casadi_options(s.shooting).items())), hessian,
                     graph.serialize(), bounds.serialize(), self.lateral.serialize(), extra):
            h.update(part.encode())
            h.update(b"\0")
        return h.hexdigest()[:24]

    def _compiled_step(self, nlp: dict[str, Any]) -> None:
        """Load the compiled step function from the cache after its manifest check (the saved
        function and the libraries it links), or compile and store it (``controllers.cache.
        load_or_build``: one process at a time per artifact, the others wait on its lock)."""
        s = self.settings
        root = check_cache_dir()
        # named by the mode and the key, not the variant: variants that differ only in runtime
        # parameters (the soft variants' penalty constants) share one artifact
        stem = f"nmpc_{s.solver.name}_{self._cache_key(nlp)}"
        path = root / f"{stem}{CACHE_SUFFIX}"
        libdir = root / f"{stem}.d"
        self.cache_file = path

        def build(target: Path) -> list[Path]:  # the libraries the saved function links
            self._build_artifact(target, libdir, nlp)
            return sorted(libdir.glob(f"*{codegen.LIB_SUFFIX}"))

        def load(target: Path) -> ca.Function:
            try:
                return ca.Function.load(str(target))
            except Exception as exc:  # noqa: BLE001 - CasADi raises plain exceptions
                raise RuntimeError(str(exc)) from None

        fn, self.built = load_or_build(path, build, load, companions=(libdir,), pinned=True)
        if not self.built:
            self.solver = None
        self.step = StepCall(fn, self.theta)
        self.compiled = True

    def _build_artifact(self, path: Path, libdir: Path, nlp: dict[str, Any]) -> None:
        """Compile the step function's NLP functions into ``libdir`` (shared libraries and their
        C sources) and save the step function that links them as ``path`` (through a temporary
        name and a rename)."""
        s = self.settings
        # on the console even under a worker pool (a warning reaches stderr without any handler)
        logger.warning("NMPC: compiling the %s %s solver (once per machine and CasADi version; "
                       "about 10-30 s), cache %s", s.name, s.solver.name, path.parent)
        t0 = time.perf_counter()
        shutil.rmtree(libdir, ignore_errors=True)
        libdir.mkdir(mode=0o700)
        jit = self._jit_options(libdir)
        try:
            with build_directory(path.parent) as tmp, _working_directory(str(tmp)):
                # nlpsol writes some of its generated C files into the working directory
                self.solver, fn = self._make_step(nlp, jit)
            for obj in libdir.glob("*.o"):  # the objects are linked into the libraries
                obj.unlink()
            tmp_file = path.with_name(f"{path.name}.{os.getpid()}.tmp")
            try:
                fn.save(str(tmp_file))
                os.replace(tmp_file, path)
            finally:
                tmp_file.unlink(missing_ok=True)
        except BaseException:
            shutil.rmtree(libdir, ignore_errors=True)
            raise
        logger.warning("NMPC: compiled the %s %s solver in %.1f s", s.name, s.solver.name,
                       time.perf_counter() - t0)

    # ------------------------------------------------------------------ numeric helpers
    def initial_guess(self, P: np.ndarray) -> np.ndarray:
        """Cold start: the rollout of a tracking feedback on the model, feasible slacks.

        The torques follow a kinematic tracking law (critically damped lateral error at
        :data:`GUESS_BANDWIDTH`, the reference heading of each sample) through the inverse
        dynamics [1.16], clipped to the torque bounds. Against the feed-forward torques alone,
        whose rollout keeps the initial heading error and drifts out of the corridor (slacks of
        decimetres, costs near 1e7 under the cubic penalty from the paper's random starts), this
        keeps the first SQP solve in the basin of the optimum.
        """
        N, p = self.N, self.settings.params
        rows = P[STATE_DIM:].reshape(N + 1, ROW)
        wn, lag = GUESS_BANDWIDTH, GUESS_LAG
        lo, hi = self.torque_bounds()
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
        w[:ACTION_DIM * N] = tau.ravel()
        if self.state_offset is not None:
            o = self.state_offset
            w[o:o + STATE_DIM * N] = np.concatenate(states)
        if self.settings.soft:
            # slacks that make the guess feasible: S_i = max(0, |e_lat,i| - d_safe)
            e = self.lateral(w, P).full().ravel()
            w[ACTION_DIM * N:ACTION_DIM * N + N] = np.maximum(np.abs(e) - self.theta[_D_SAFE], 0.0)
        if self.body_excess is not None and self._S_body is not None:  # S_body,i = max(0, rows - bound)
            r = self.body_excess(w, P).full().ravel().reshape(N, 2).max(axis=1)
            w[ACTION_DIM * N + N:ACTION_DIM * N + 2 * N] = np.maximum(r, 0.0)
        return w

    @staticmethod
    def _near(value: np.ndarray, bound: np.ndarray) -> np.ndarray:
        """Where ``value`` is within :data:`BOUND_TOL` (relative to ``max(1, |bound|)``) of a
        finite ``bound``."""
        return np.isfinite(bound) & (np.abs(value - bound) <= BOUND_TOL * np.maximum(1.0, np.abs(bound)))

    def snap_to_bounds(self, w: np.ndarray) -> np.ndarray:
        """``w`` clipped to the variable bounds, values within :data:`BOUND_TOL` (relative to
        ``max(1, |bound|)``) of a bound moved onto it."""
        w = np.clip(w, self.lbw, self.ubw)
        for bound in (self.lbw, self.ubw):
            w = np.where(self._near(w, bound), bound, w)
        return w

    def complementary_multipliers(self, w: np.ndarray, P: np.ndarray, lam_w: np.ndarray,
                                  lam_g: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The multipliers with those of inactive bounds and rows set to zero (complementarity).

        An interior-point solution (IPOPT) has small nonzero multipliers on every inequality,
        about mu / slack; an active-set QP solver warm-started with them (qrqp) starts with
        every such constraint in its working set, a degenerate set it then leaves one
        constraint per iteration (measured: ``improved_footprint`` with multiple shooting
        stopped at qrqp's iteration limit on every step after an IPOPT cold start). A bound or
        row counts as active within :data:`BOUND_TOL` (relative to ``max(1, |bound|)``) or when
        it is violated; equality rows always are."""
        def active(value: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
            return self._near(value, lo) | self._near(value, hi) | (value < lo) | (value > hi)
        lam_w = np.where(active(w, self.lbw, self.ubw), lam_w, 0.0)
        if self.n_g:
            g = self.constraints(w, P).full().ravel()
            lam_g = np.where(active(g, self.lbg, self.ubg), lam_g, 0.0)
        return lam_w, lam_g

    def fixed_lateral_errors(self, P: np.ndarray) -> tuple[float, float]:
        """e_lat,0 and e_lat,1 of the NLP's own model and rows (:attr:`fixed_lateral`). Both are
        fixed by the measured state: X_0 is measured and the Euler step moves x, y by the
        measured v, theta only, so no input changes them (asserted symbolically at build)."""
        e = self.fixed_lateral(P).full().ravel()
        return float(e[0]), float(e[1])
