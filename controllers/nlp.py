"""The NMPC optimal-control problem [2.2-2.15] as one CasADi NLP with its solver, built once per
controller: :class:`NLPProblem` puts together the formulation (:mod:`controllers.formulation`:
variables, cost, the corridor's constraint blocks, named layouts), the KKT check
(:mod:`controllers.kkt`), the Hessian the QPs use (:mod:`controllers.hessian`) and the step
function, uncompiled or from a compiled artifact (:mod:`controllers.compiled`,
:mod:`controllers.rti`). The policy around it (warm start, solver modes, fallback chain,
dead-time compensation, SB3 API) is :class:`controllers.nmpc.NMPCPolicy`.

Parameter vector ``P = [X_0 (5), rows i = 0..N_p of [x, y, theta, v, omega, tau_r, tau_l]_ref]``,
runtime parameters ``theta`` (:data:`controllers.layout.THETA`); decision vector and rows as
``w_layout`` and ``g_layout`` name them: ``w = [tau_0..tau_{N-1} (2 each), S_0..S_{N-1} (soft
only), S_body,0..S_body,N-1 (``improved_footprint`` only), X_1..X_N (5 each, multiple shooting
only)]``, time-major; ``g = [model defects (multiple shooting), corridor rows]``, per step the
rows of every constraint block of the variant's record (the centre rows, then the body rows;
``standard`` has none).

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

import dataclasses
import logging
import shutil
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from controllers import codegen, rti
from controllers.cache import CACHE_ENV, cache_dir, check_cache_dir  # noqa: F401 (the cache's names, re-exported)
from controllers.compiled import (  # noqa: F401 (re-exported)
    JIT_FLAGS,
    JIT_MAX_INSTRUCTIONS,
    GeneratedStep,
    StepCall,
    cache_key,
    daqp_library,
    generated_step,
    read_only,
    saved_functions,
)
from controllers.constraints import FOOTPRINT_SMOOTHING, wall_bound  # noqa: F401 (re-exported)
from controllers.formulation import (  # noqa: F401 (re-exported)
    GUESS_BANDWIDTH,
    GUESS_LAG,
    ROW,
    Formulation,
    scenario_parameters,
)
from controllers.hessian import (  # noqa: F401 (re-exported)
    BOUND_TOL,
    HESSIAN_AUGMENTATION,
    convexified_hessian,
    cross_hessian,
    free_inputs,
)
from controllers.kkt import STALL_FACTOR, KKTCheck  # noqa: F401 (re-exported)
from controllers.layout import N_THETA, THETA, THETA_NAMES, Layout  # noqa: F401 (re-exported)
from controllers.nmpc_settings import NMPCSettings
from controllers.solvers import BUILD_LOCK, IPOPT_LOCK
from controllers.variants import BODY_EDGE_POINTS, BODY_LAMBDA_LIN, BODY_MARGIN  # noqa: F401 (the body constants, documented in the module doc)
from corridor_env.dynamics import ACTION_DIM

logger = logging.getLogger(__name__)
_TAU_MIN, _TAU_MAX = THETA.slice("tau_min").start, THETA.slice("tau_max").start


def _shift_index(blocks: list[tuple[int, int, int]], n: int) -> np.ndarray:
    """Index array that shifts time-major blocks ``(offset, steps, dim)`` one step, last repeated
    (``Layout.shift_index`` of those blocks)."""
    layout = Layout()
    for i, (off, steps, dim) in enumerate(blocks):
        if off != layout.size:
            layout.add(f"gap{i}", 1, off - layout.size)
        layout.add(f"b{i}", steps, dim)
    if layout.size < n:
        layout.add("tail", 1, n - layout.size)
    return layout.shift_index()[:n]


class NLPProblem:
    """One NMPC optimal-control problem [2.2-2.15], built once from :class:`NMPCSettings`.

    Layout of ``P``, ``w`` and ``g`` in the module doc (``formulation.w_layout``, ``g_layout``).
    Attributes used by the policy: ``n_p``, ``n_w``, ``n_g``, ``soft`` (slack variables in ``w``),
    the bounds ``lbw``/``ubw``/``lbg``/``ubg``, ``shift_w``/``shift_g`` (index arrays that shift a
    solution one step along the time axis, last step repeated), ``state_offset`` (index of X_1 in
    ``w``, multiple shooting only), the CasADi functions ``step`` (one solve and max |e_lat,i| of
    its solution in one call), ``solver`` (its ``nlpsol``; None when ``step`` came from the
    compiled cache), ``lateral``, ``cost``, ``constraints``, ``kkt`` and ``fixed_lateral``,
    ``rti`` (the real-time iteration's split, or None), and ``compiled`` / ``built`` (compiled by
    this problem, not loaded) / ``cache_file``.

    ``fixed_rows=True`` (tests only) keeps the hard variant's rows i = 0 and 1, which the
    measured state fixes, in the NLP (by default they are the policy's pre-check,
    :meth:`fixed_lateral_errors`).
    """

    def __init__(self, settings: NMPCSettings, fixed_rows: bool = False) -> None:
        self.settings = s = settings
        self.fixed_rows = bool(fixed_rows)
        self.soft = s.soft  # slack variables S_i in w (read per solve)
        self.N = s.prediction_horizon
        with BUILD_LOCK:  # CasADi's symbolic construction is not thread-safe
            self.formulation = f = Formulation(s, fixed_rows)
            self.n_p, self.n_w, self.n_g = f.n_p, f.n_w, f.n_g
            self.theta = read_only(f.theta)  # replaced by set_torque_bounds
            self.lbw, self.ubw, self.lbg, self.ubg = f.lbw, f.ubw, f.lbg, f.ubg
            self.shift_w = f.w_layout.shift_index()
            self.shift_g = f.g_layout.shift_index()
            self.state_offset = f.state_offset
            self.lateral = f.lateral
            self.fixed_lateral = f.fixed_lateral
            bounds = ca.Function("bounds", [f.theta_sym], f.bounds_sym)
            for name, ref, value in zip(("lbw", "ubw", "lbg", "ubg"),
                                        (self.lbw, self.ubw, self.lbg, self.ubg), bounds(self.theta),
                                        strict=True):
                if not np.array_equal(ref, value.full().ravel()):
                    raise RuntimeError(f"NLP bound {name}: the parameterised bounds differ")
            self._cost_full = ca.Function("J", [f.w, f.Pfull], [f.J])
            self.constraints = ca.Function("g", [f.w, f.P], [f.g])
            self.kkt_check = KKTCheck(f.w, f.Pfull, f.theta_sym, f.J, f.g, f.bounds_sym, f.lateral,
                                      self.n_p, s.solver.tol)
            self._kkt = self.kkt_check.function
            self._solver_functions(f.J, f.g, f.w)
            self._numeric_functions()

    @property
    def body_penalty(self) -> Any:
        """The body slack's penalty (``improved_footprint``: the variant's penalty with the body
        rows' linear weight, an exact penalty), None without an own body slack."""
        s = self.settings
        body = s.variant.body
        if body is None or not body.own_slack or s.penalty is None:
            return None
        return dataclasses.replace(s.penalty, lambda_lin=body.lambda_lin)

    # the formulation's expressions, as the solver builders and controllers.rti read them
    @property
    def _w(self) -> Any:
        return self.formulation.w

    @property
    def _J(self) -> Any:
        return self.formulation.J

    @property
    def _g(self) -> Any:
        return self.formulation.g

    @property
    def _P(self) -> Any:
        return self.formulation.P

    @property
    def _Pfull(self) -> Any:
        return self.formulation.Pfull

    @property
    def _theta(self) -> Any:
        return self.formulation.theta_sym

    @property
    def _bounds_sym(self) -> list[Any]:
        return self.formulation.bounds_sym

    @property
    def _g_dyn(self) -> list[Any]:
        return self.formulation.g_dyn

    def _numeric_functions(self) -> None:
        """``cost`` (and the body excess) of ``(w, P)`` with the current ``theta``."""
        w, P = ca.SX.sym("w", self.n_w), ca.SX.sym("P", self.n_p)
        th = ca.DM(self.theta)
        self.cost = ca.Function("J", [w, P], [self._cost_full(w, ca.vertcat(P, th))])
        excess = self.formulation.body_excess_sym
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
        self.theta = read_only(theta)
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

    # ------------------------------------------------------------------ Hessian
    def _convexified_hessian(self, J: Any, g: Any, w: Any, jit: dict[str, Any]) -> ca.Function:
        """``hess_lag`` for sqpmethod (:func:`controllers.hessian.convexified_hessian`)."""
        return convexified_hessian(self.formulation, J, g, w, jit)

    def cross_hessian(self, lam_g: Any) -> Any:
        """``Hwp`` (:func:`controllers.hessian.cross_hessian`), as the solver's Hessian treats ``w``."""
        return cross_hessian(self.formulation, lam_g, self.settings.solver.convexify)

    def free_inputs(self, w: Any) -> Any:
        """The convexification's mask (:func:`controllers.hessian.free_inputs`)."""
        return free_inputs(self.formulation, w)

    def code_size(self, J: Any, g: Any, w: Any) -> int:
        """Operations of the NLP's first derivatives (constraint Jacobian, objective gradient):
        the measure of its compile cost (:data:`JIT_MAX_INSTRUCTIONS`)."""
        return int(ca.Function("nlp_size", [w, self._Pfull],
                               [ca.jacobian(g, w), ca.gradient(J, w)]).n_instructions())

    # ------------------------------------------------------------------ KKT check
    def kkt(self, w: np.ndarray, P: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray) -> np.ndarray:
        """``[|grad L|_inf, |grad J|_inf, max bound violation]`` at a point (current bounds)."""
        return self.kkt_check.residuals(w, P, lam_w, lam_g, self.theta, self.lbw, self.ubw, self.lbg,
                                        self.ubg)

    def converged(self, w: np.ndarray, P: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray) -> bool:
        """True when :meth:`kkt_status` accepts the point."""
        return self.kkt_status(w, P, lam_w, lam_g)[0]

    def kkt_status(self, w: np.ndarray, P: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray
                   ) -> tuple[bool, str]:
        """The KKT test with IPOPT's scaling (:mod:`controllers.kkt`) at a point, for sqpmethod
        solves that stopped on a too small step or the iteration limit (and every real-time
        iteration); returns the verdict and a line for the status."""
        du, grad_f, viol = self.kkt(w, P, lam_w, lam_g)
        return self.kkt_verdict(du, grad_f, viol, lam_w, lam_g)

    def kkt_verdict(self, du: float, grad_f: float, viol: float, lam_w: np.ndarray,
                    lam_g: np.ndarray, detail: bool = True) -> tuple[bool, str]:
        """:meth:`controllers.kkt.KKTCheck.verdict` on given residuals."""
        return self.kkt_check.verdict(du, grad_f, viol, lam_w, lam_g, detail)

    def kkt_test(self, du: float, grad_f: float, viol: float, lam_abs: float,
                 detail: bool = False) -> tuple[bool, str]:
        """:meth:`controllers.kkt.KKTCheck.test` (the multipliers' absolute sum given)."""
        return self.kkt_check.test(du, grad_f, viol, lam_abs, detail)

    def checked_step(self, step: ca.Function) -> ca.Function:
        """``step`` with the KKT check of its solution appended (:meth:`controllers.kkt.KKTCheck.checked`)."""
        return self.kkt_check.checked(step)

    # ------------------------------------------------------------------ solver functions
    def _cache_key(self, nlp: dict[str, Any], extra: str = "") -> str:
        return cache_key(self, nlp, extra)

    def _daqp_library(self, root: Path) -> Path:
        return daqp_library(self, root)

    def _solver_functions(self, J: Any, g: Any, w: Any) -> None:
        """``solver`` and ``step``: compiled and cached on disk (``compiled``), else plain.

        The cache key hashes everything the compiled function depends on
        (:func:`controllers.compiled.cache_key`): the NLP's expression graph (with the runtime
        parameters ``theta`` symbolic, so it does not depend on the scenario or the parameter
        set) and its bounds as functions of ``theta``, the solver options, the CasADi version,
        the machine and the compiler. Without a working C compiler, or with a cache directory
        that other users can write to, the uncompiled functions are used (logged as a warning).
        IPOPT runs uncompiled (it only cold-starts and retries).
        """
        s = self.settings
        self.compiled = False
        self.built = False  # True when this problem compiled its artifact (not from the cache)
        self.cache_file: Path | None = None
        #: the real-time iteration's preparation/feedback split (``controllers.rti``), else None
        self.rti: Any = None
        self.solver: Any = None
        nlp = {"x": w, "p": self._Pfull, "f": J, "g": g}
        mode = s.solver.mode
        if mode.split and rti.supported(s):
            self._rti_split(nlp, J, g, w)
            return
        if s.solver.compiled and mode.compilable:
            cc = s.solver.resolved_compiler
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
                        self.step, self.cache_file, self.built = generated_step(self, nlp)
                    else:
                        self.step, self.cache_file, self.built = saved_functions(self, nlp)
                    self.compiled = True
                    return
                except Exception as exc:  # noqa: BLE001 - any compiler/loader/cache failure
                    logger.warning("NMPC: compiled NLP functions unavailable (%s); using "
                                   "uncompiled ones", str(exc).splitlines()[0] if str(exc) else exc)
                    self.cache_file = None
        self.solver, fn = self._make_step(nlp, {})
        self.step = StepCall(fn, self.theta, None if mode.thread_safe else IPOPT_LOCK)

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
            elif shutil.which(s.solver.resolved_compiler) is None or not codegen.supported():
                logger.warning("NMPC: C compiler %r not found, using uncompiled NLP functions",
                               s.solver.resolved_compiler)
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

    # ------------------------------------------------------------------ numeric helpers
    def initial_guess(self, P: np.ndarray) -> np.ndarray:
        """Cold start (:meth:`controllers.formulation.Formulation.initial_guess`): the rollout of
        a tracking feedback on the model within the current torque bounds, feasible slacks."""
        return self.formulation.initial_guess(P, self.theta, {"body_excess": self.body_excess})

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
