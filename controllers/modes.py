"""The solver modes of the NMPC controllers: what ``sqp``, ``rti`` and ``ipopt`` mean.

A mode (:class:`SolverMode`, one object per name in :data:`MODES`) owns

* its options: the ``nlpsol`` plugin, the default and fixed iteration limits, the CasADi options
  it gives (:meth:`SolverMode.casadi_options`, which ``SolverOptions`` and the cache key use);
* how its result is judged (:meth:`SolverMode.judge`: the solver's status, the KKT test where the
  solver's own test is not the verdict, IPOPT's interior point snapped onto its bounds);
* what runs next when a warm-started step is not solved (:attr:`SolverMode.chain`, the steps the
  policy runs in order until one solves the step: ``controllers.nmpc.NMPCPolicy``), before the
  variant's own fallbacks (``controllers.variants.Fallback``).

Adding a mode is a class here and its entry in :data:`MODES` (its options and its judge), plus the
policy's step functions for any new step of its chain (CONTRIBUTING.md, "Add a solver mode").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["MODES", "MODE_NAMES", "Result", "SolverMode", "SQPMode", "RTIMode", "IPOPTMode",
           "QRQP_DUAL_INF_TOL", "QRQP_MAX_ITER", "get_mode"]

#: qrqp's dual-infeasibility tolerance (CasADi's default: 1e-8). qrqp tests |du|, the QP's
#: stationarity residual, in absolute terms; on the body-row variants' QPs the gradient reaches
#: the exact penalty's 1e6 (:data:`controllers.variants.BODY_LAMBDA_LIN`), where 1e-8 asks for
#: 1e-14 relative accuracy on degenerate active sets (body and centre rows of one step, rows fixed
#: by the measured state): qrqp then alternates "enforced to reduce |du|" and "dropped for
#: regularity" up to its iteration limit (4.5 % of its QPs on a random start of nominal_circle).
#: 1e-4 is 1e-10 of that scale and six orders below the stationarity the SQP's own scaled KKT
#: test accepts there (about 4e2-8e2), which still decides every step (docs/design-notes.md).
#: qrqp also weighs primal against dual error by dual_inf_tol / constr_viol_tol (1e-8 stays),
#: so it now favours fixing the primal; its convergence test is |pr| <= 1e-8 and |du| <= 1e-4.
QRQP_DUAL_INF_TOL = 1e-4
#: qrqp's iteration limit per QP (CasADi's default: 1000). On the body variant's QPs the converged
#: solves took at most 16 iterations (about 600 QPs traced, transients and IPOPT restarts
#: included); the ones that reach the limit cycle between two working sets without progress (a
#: row whose enforcement makes the KKT matrix singular), so a limit of about twice the longest
#: converged solve ends them early: at 100, such a QP made a one-iteration SQP step of
#: hardware_circle take 22-31 ms (docs/design-notes.md).
QRQP_MAX_ITER = 30

#: sqpmethod statuses after which the KKT test with IPOPT's scaling decides
_SQP_STALLED = ("Search_Direction_Becomes_Too_Small", "Maximum_Iterations_Exceeded")
#: statuses of a completed real-time iteration (one QP solved, its full step taken)
_RTI_OK = ("Maximum_Iterations_Exceeded", "Solve_Succeeded")
#: IPOPT's statuses when it ran out of its time budget
_OUT_OF_TIME = ("Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded")


@dataclass
class Result:
    """The outcome of one step of the chain (or of the chain so far): ``detail`` the solvers'
    words in the order they ran, ``steps`` their names, the iterate (None without one), times
    and flags."""

    detail: str
    success: bool
    w: np.ndarray | None
    lam_w: np.ndarray | None
    lam_g: np.ndarray | None
    solve_time_s: float
    iterations: int
    slack_max: float | None = None
    out_of_time: bool = False  # the solver stopped on its time limit, or a solve was skipped
    interrupted: bool = False  # a stepped SQP stopped by the deadline (its iterate continues)
    finite: bool = False  # every output of the solver call is finite
    steps: list[str] = field(default_factory=list)


class SolverMode:
    """One solver mode (module doc). Subclasses set ``name``, ``plugin``, ``default_max_iter``,
    ``fixed_max_iter`` (None: any), ``chain`` and implement :meth:`casadi_options` and
    :meth:`judge`."""

    name = ""
    plugin = ""
    default_max_iter = 1
    fixed_max_iter: int | None = None
    #: a local method: a cold start (no solved previous plan) is solved by IPOPT instead
    local = True
    #: its steps can be compiled (generated C or compiled NLP functions); IPOPT runs uncompiled
    compilable = True
    #: its calls may run in several threads at once (IPOPT's MUMPS may not: a process-wide lock)
    thread_safe = True
    #: the mode whose SQP iterations continue an iterate that is not a solution (the
    #: ``"sqp_iterations"`` step): None for the mode's own problem, or a companion's mode name
    continues_with: str | None = None
    #: the single-shooting NLPs get the preparation/feedback split (``controllers.rti``)
    split = False
    #: the steps of a warm-started step, in order, each run while the step is not solved:
    #: ``"solve"`` (the mode's own call), ``"sqp_iterations"`` (SQP iterations from its iterate,
    #: one per call with ``termination="kkt"``), ``"ipopt_retry"`` (IPOPT from the warm start,
    #: where the variant's chain has it and, with a deadline, time is left)
    chain: tuple[str, ...] = ("solve",)

    def casadi_options(self, options: Any, shooting: str) -> dict[str, Any]:
        """``nlpsol`` options of :class:`~controllers.solvers.SolverOptions` ``options``."""
        raise NotImplementedError

    def judge(self, prob: Any, P: np.ndarray, w: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray,
              status: str, success: bool, finite: bool, clear_inactive: bool
              ) -> tuple[bool, str, np.ndarray, np.ndarray, np.ndarray]:
        """The verdict on one call of ``prob``'s step (the solver's ``status`` and ``success``):
        ``(success, status text, w, lam_w, lam_g)``, the iterate possibly corrected."""
        return success, status, w, lam_w, lam_g

    @staticmethod
    def common_options() -> dict[str, Any]:
        # expanded SX, no output on stdout, no exception on failure; calc_lam_p: the multipliers
        # of the parameters are never used (an adjoint sweep per solve)
        return {"expand": True, "print_time": False, "error_on_fail": False, "calc_lam_p": False}

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class SQPMode(SolverMode):
    """CasADi ``sqpmethod`` with the convexified exact Hessian and an active-set QP solver
    (``daqp`` or ``qrqp``). A solve that stops on a too small step or at the iteration limit counts
    as solved when the KKT test with IPOPT's scaling passes (``controllers.kkt``)."""

    name = "sqp"
    plugin = "sqpmethod"
    default_max_iter = 50  # warm-started steps take 1-7
    chain = ("solve", "sqp_iterations", "ipopt_retry")

    def casadi_options(self, options: Any, shooting: str) -> dict[str, Any]:
        qpsol = options.resolve_qp_solver(shooting)
        if qpsol == "qrqp":
            qp_opts: dict[str, Any] = {"print_iter": False, "print_header": False,
                                       "print_info": False, "error_on_fail": False,
                                       "max_iter": QRQP_MAX_ITER,
                                       "dual_inf_tol": QRQP_DUAL_INF_TOL}
        else:
            qp_opts = {"error_on_fail": False}
        return {
            **self.common_options(),
            "qpsol": qpsol,
            "qpsol_options": qp_opts,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "max_iter": options.max_iter,
            "tol_pr": options.tol,
            "tol_du": options.tol,
        }

    def judge(self, prob: Any, P: np.ndarray, w: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray,
              status: str, success: bool, finite: bool, clear_inactive: bool
              ) -> tuple[bool, str, np.ndarray, np.ndarray, np.ndarray]:
        if getattr(prob.step, "checked", False):  # generated: the verdict is its KKT check
            return success, status, w, lam_w, lam_g
        if not success and finite and status in _SQP_STALLED and prob.kkt_status(w, P, lam_w, lam_g)[0]:
            return True, f"Solve_Succeeded (scaled KKT; {status})", w, lam_w, lam_g
        return success, status, w, lam_w, lam_g


class RTIMode(SQPMode):
    """The real-time iteration: one SQP iteration with a full step from the shifted previous
    solution (``controllers.rti``: prepared before the measurement, the feedback after it, for
    the single-shooting NLPs; sqpmethod's one iteration otherwise). Its iterate counts as a
    solution only when it passes the KKT test (stationarity with IPOPT's scaling, no row beyond
    the slack the iterate plans); otherwise the chain goes on with SQP iterations from it."""

    name = "rti"
    default_max_iter = 1
    fixed_max_iter = 1
    continues_with = "sqp"
    split = True

    def casadi_options(self, options: Any, shooting: str) -> dict[str, Any]:
        opts = super().casadi_options(options, shooting)
        opts["max_iter_ls"] = 0  # one full Newton-type step from the shifted previous solution
        return opts

    def judge(self, prob: Any, P: np.ndarray, w: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray,
              status: str, success: bool, finite: bool, clear_inactive: bool
              ) -> tuple[bool, str, np.ndarray, np.ndarray, np.ndarray]:
        if prob.rti is not None or getattr(prob.step, "checked", False):
            # the split or a generated solver: the verdict is its KKT check
            if not success and finite:
                status = f"RTI_Not_Converged ({status})"
            return success, status, w, lam_w, lam_g
        success = False
        if finite and status in _RTI_OK:
            success, detail = prob.kkt_status(w, P, lam_w, lam_g)
            if not success:
                status = f"RTI_Not_Converged ({status}; {detail})"
            elif status != "Solve_Succeeded":  # the iteration limit is not the verdict
                status = f"Solve_Succeeded (scaled KKT; {status})"
        return success, status, w, lam_w, lam_g


class IPOPTMode(SolverMode):
    """The paper's solver: IPOPT with MUMPS, 500 iterations, tolerance 1e-6, warm-started primal
    and dual; with a deployment deadline ``max_wall_time``. Its interior point is snapped onto the
    bounds it ends within ``BOUND_TOL`` of (so that an SQP warm start from it sees them active),
    and before a qrqp warm start the multipliers of inactive constraints are cleared
    (``NLPProblem.complementary_multipliers``)."""

    name = "ipopt"
    plugin = "ipopt"
    default_max_iter = 500
    local = False
    compilable = False
    thread_safe = False

    def casadi_options(self, options: Any, shooting: str) -> dict[str, Any]:
        ipopt: dict[str, Any] = {
            "linear_solver": "mumps",
            "max_iter": options.max_iter,
            "tol": options.tol,
            "print_level": 0,
            "sb": "yes",
            # The paper warm-starts every controller: primal and dual initial point.
            "warm_start_init_point": "yes",
        }
        if math.isfinite(options.deadline):
            ipopt["max_wall_time"] = options.deadline  # deployment only: wall time, as the deadline
        return {**self.common_options(), "ipopt": ipopt}

    def judge(self, prob: Any, P: np.ndarray, w: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray,
              status: str, success: bool, finite: bool, clear_inactive: bool
              ) -> tuple[bool, str, np.ndarray, np.ndarray, np.ndarray]:
        # IPOPT ends up to bound_relax_factor (1e-8 relative) outside the variable bounds and its
        # interior point about 1e-7 inside active ones: snapped onto them
        w = prob.snap_to_bounds(w)
        if clear_inactive and finite:
            lam_w, lam_g = prob.complementary_multipliers(w, P, lam_w, lam_g)
        return success, status, w, lam_w, lam_g

    @staticmethod
    def out_of_time(status: str) -> bool:
        """True for IPOPT's statuses of a stop on its time limit."""
        return status in _OUT_OF_TIME


#: Every solver mode by name (``SolverOptions.name``).
MODES: dict[str, SolverMode] = {m.name: m for m in (SQPMode(), RTIMode(), IPOPTMode())}
MODE_NAMES: tuple[str, ...] = tuple(MODES)


def get_mode(name: str) -> SolverMode:
    """The mode of a solver name; ValueError naming ``solver`` otherwise."""
    try:
        return MODES[name]
    except (KeyError, TypeError):
        raise ValueError(f"solver must be one of {MODE_NAMES}, got {name!r}") from None
