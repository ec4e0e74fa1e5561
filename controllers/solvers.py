"""NLP solver choices for the NMPC controllers: names, paper settings, the real-time budget and
quiet CasADi options.

``sqp`` (default): CasADi ``sqpmethod`` with the exact Hessian of the Lagrangian, convexified
on the torques at their bounds (``NLPProblem._convexified_hessian``), and a bundled active-set
QP solver.
``rti``: the real-time iteration, one warm-started SQP iteration per step (full step, no line
search). ``ipopt``: the paper's solver (MUMPS, 500 iterations, tolerance 1e-6).

Termination of ``sqp`` (:data:`TERMINATIONS`, ``SolverOptions.termination``; None: the variant
record's): ``"sqpmethod"`` lets ``sqpmethod`` iterate to its own test (``tol_pr``/``tol_du`` on the
unscaled residuals); ``"kkt"`` has the policy call one sqpmethod iteration at a time (its line
search included; the merit function's state starts afresh in each call, so the iterates are not
exactly sqpmethod's) and stop at the first iterate that passes the KKT test with IPOPT's scaling
(the test every stalled solve is judged by), at ``max_iter``, on a zero step, or, with a
deployment deadline, once the deadline has passed (then the previous plan is applied and the next
step iterates on from the interrupted iterate; every further call starts before the deadline, so
a step ends at most one call after it). IPOPT ignores ``termination``. The body-row variants use
``"kkt"``: their exact-penalty body slack puts multipliers of about 10^6 on active body rows, and
sqpmethod's unscaled test then runs to a too-small step (4-7 iterations) on steps where one to
three iterations pass the scaled test.

Deployment deadline (``deadline_s``, opt-in; ``deadline_s="variant"`` in ``NMPCPolicy.from_env`` takes
the variant's, :data:`DEADLINE_FRACTION` x T_s = 20 ms at T_s = 50 ms for most variants): wall
time from the call of ``predict``. Without it (the default, and always in evaluation) every budget
is an iteration limit, so the same seed gives the same numbers on a quiet or a loaded machine.
With it, IPOPT, when it retries a failed SQP step, runs under ``max_wall_time`` =
:data:`RETRY_SHARE` x ``deadline_s`` and only starts while at least that much of the deadline is
left (``controllers.nmpc``); ``sqpmethod`` has no time limit in CasADi 3.8 (iteration limits only).
"""

from __future__ import annotations

import dataclasses
import math
import os
import threading
from dataclasses import dataclass
from typing import Any

from controllers.modes import MODE_NAMES, QRQP_DUAL_INF_TOL, QRQP_MAX_ITER, SolverMode, get_mode  # noqa: F401
from corridor_env.deprecation import module_aliases, renamed_attribute
from corridor_env.params import is_integer, is_real

#: The solver names (``controllers.modes.MODES``: what each means).
SOLVERS: tuple[str, ...] = MODE_NAMES
#: Transcriptions of the prediction: ``single`` (states eliminated) or ``multiple`` (states as
#: decision variables, the model as equality rows).
SHOOTING: tuple[str, ...] = ("single", "multiple")
#: How ``sqp`` decides it has converged (module doc).
TERMINATIONS: tuple[str, ...] = ("sqpmethod", "kkt")
#: QP solvers for ``sqp``/``rti``, both bundled with CasADi: ``daqp`` (dual active set for dense
#: QPs) and ``qrqp`` (sparse QR active set). ``auto``: daqp with single shooting, qrqp with
#: multiple shooting.
QP_SOLVERS: tuple[str, ...] = ("auto", "daqp", "qrqp")
#: The DAQP a generated solver is compiled with (:attr:`SolverOptions.daqp`).
DAQP_BUILDS: tuple[str, ...] = ("project", "casadi")
#: What ``compiled`` compiles (:attr:`SolverOptions.generate`).
GENERATE = ("solver", "functions")
#: When the real-time iteration prepares its next step (:attr:`SolverOptions.preparation`).
PREPARATIONS = ("auto", "manual")
#: Default deployment deadline per step as a fraction of the sample period T_s (the variant
#: records' default): 0.4 x 50 ms = 20 ms leaves 30 ms of every period for state estimation,
#: communication and actuation, and is 20x the default solver's p99 (about 1 ms).
DEADLINE_FRACTION = 0.4
#: Share of ``deadline_s`` an IPOPT retry may use (its ``max_wall_time``); it starts only while
#: this much of the deadline is left.
RETRY_SHARE = 0.75
# qrqp's tolerance and iteration limit: controllers.modes.QRQP_DUAL_INF_TOL, QRQP_MAX_ITER
#: Held around every IPOPT call of the process: IPOPT's linear solver MUMPS keeps global state and
#: is not thread-safe, and CasADi releases the GIL during a call. IPOPT only cold-starts and
#: retries, so policies in several threads rarely wait on it.
IPOPT_LOCK = threading.Lock()
#: Held while an NLP is built (``controllers.nlp.NLPProblem``): building CasADi expressions is
#: not thread-safe (the symbolic nodes share reference-counted constants).
BUILD_LOCK = threading.RLock()
#: Environment variable that switches compiled NLP functions off (``0``) by default.
COMPILE_ENV = "CORRIDOR_NMPC_COMPILE"


def compile_default() -> bool:
    """Default of :attr:`SolverOptions.compiled`: on, unless ``$CORRIDOR_NMPC_COMPILE`` is
    ``0``/``false``/``no``/``off``."""
    return os.environ.get(COMPILE_ENV, "1").strip().lower() not in ("0", "false", "no", "off")


@dataclass(frozen=True)
class SolverOptions:
    """Solver name, limits, tolerance, QP solver, Hessian convexification, compilation, budget.

    Attributes:
        name: ``sqp``, ``rti`` or ``ipopt``.
        max_iter: iteration limit; default 500 for IPOPT (the paper's), 50 for ``sqp``
            (warm-started steps take 1-7), 1 for ``rti`` (fixed).
        tol: IPOPT's ``tol``; sqpmethod's ``tol_pr``/``tol_du``. A ``sqp`` solve that stops on
            its step size is accepted when its KKT residual meets ``tol`` with IPOPT's scaling
            (``NLPProblem.converged``).
        qp_solver: QP solver of ``sqp``/``rti`` (:data:`QP_SOLVERS`; ``auto``: daqp with single
            shooting, qrqp with multiple shooting, :meth:`resolve_qp_solver`).
        convexify: convexify the exact Hessian for the QP (``sqp``/``rti``; see
            ``controllers.nlp``). False gives sqpmethod's plain exact Hessian.
        compiled: compile the NLP functions to C (CasADi JIT, cached on disk,
            ``controllers.nlp``); falls back to the uncompiled functions without a C compiler.
            None: on unless ``$CORRIDOR_NMPC_COMPILE=0``.
        compiler: C compiler for ``compiled`` (default ``$CC`` or ``gcc``).
        generate: what ``compiled`` compiles: ``"solver"`` (default) the whole solver call as
            generated C (SQP or RTI iterations with DAQP, called through ctypes,
            ``controllers.codegen``); ``"functions"`` the NLP's functions only, inside CasADi's
            ``sqpmethod`` (the previous default, kept for comparison).
        hot_start: the generated solvers start each DAQP solve from the working set of the
            QP's dual guess (at a step's first iteration the shifted multipliers of the previous
            step), and again from an empty one when that fails (``controllers.codegen``); False
            gives CasADi's cold start. No effect on the uncompiled and ``"functions"`` paths.
        daqp: the DAQP a generated solver is compiled with (:data:`DAQP_BUILDS`):
            ``"project"`` (default) the project's copy of CasADi's DAQP 0.5.1, whose setup skips
            the zero blocks of the QP's Hessian (bitwise the same numbers; faster where there are
            such blocks, the soft variants' slacks; ``controllers/daqp/README.md``);
            ``"casadi"`` CasADi's ``libdaqp`` (the comparison).
            No effect on the uncompiled and ``"functions"`` paths.
        deadline_s: deployment deadline per step (wall s from the call of ``predict``); None or
            ``math.inf``: none (evaluation: iteration limits only).
        preparation: when ``rti`` prepares the next step (``controllers.rti``): ``"auto"``
            (default) at the end of ``predict``; ``"manual"`` when the control loop calls
            ``NMPCPolicy.prepare()`` after applying the action, so that ``predict`` does only the
            feedback (a ``predict`` without it prepares first). No effect on other solvers.
        termination: ``"sqpmethod"`` or ``"kkt"`` (:data:`TERMINATIONS`, module doc; applies to
            ``sqp``, and to the SQP iterations after a real-time iteration that is not a
            solution; IPOPT ignores it); None: the variant record's (``NMPCSettings``; a
            variant's fallback problem keeps the main problem's).
    """

    name: str = "sqp"
    max_iter: int | None = None
    tol: float = 1e-6
    qp_solver: str = "auto"
    convexify: bool = True
    compiled: bool | None = None
    compiler: str | None = None
    generate: str = "solver"
    hot_start: bool = True
    daqp: str = "project"
    deadline_s: float | None = None
    termination: str | None = None
    preparation: str = "auto"

    def __post_init__(self) -> None:
        mode = get_mode(self.name)
        if self.max_iter is None:
            object.__setattr__(self, "max_iter", mode.default_max_iter)
        if not is_integer(self.max_iter) or self.max_iter < 1:
            raise ValueError(f"max_iter must be a positive integer, got {self.max_iter!r}")
        if mode.fixed_max_iter is not None and self.max_iter != mode.fixed_max_iter:
            raise ValueError(f"max_iter must be {mode.fixed_max_iter} for solver {self.name!r}, "
                             f"got {self.max_iter!r}")
        if not is_real(self.tol) or not math.isfinite(self.tol) or self.tol <= 0:
            raise ValueError(f"tol must be positive and finite, got {self.tol!r}")
        for flag in ("convexify", "hot_start"):
            if not isinstance(getattr(self, flag), bool):
                raise ValueError(f"{flag} must be True or False, got {getattr(self, flag)!r}")
        if self.compiled is None:
            object.__setattr__(self, "compiled", compile_default())
        if not isinstance(self.compiled, bool):
            raise ValueError(f"compiled must be True, False or None, got {self.compiled!r}")
        if self.compiler is not None and (not isinstance(self.compiler, str) or not self.compiler):
            raise ValueError(f"compiler must be a non-empty string or None, got {self.compiler!r}")
        if self.generate not in GENERATE:
            raise ValueError(f"generate must be one of {GENERATE}, got {self.generate!r}")
        if not isinstance(self.daqp, str) or self.daqp not in DAQP_BUILDS:
            raise ValueError(f"daqp must be one of {DAQP_BUILDS}, got {self.daqp!r}")
        if self.qp_solver not in QP_SOLVERS:
            raise ValueError(f"qp_solver must be one of {QP_SOLVERS}, got {self.qp_solver!r}")
        if self.preparation not in PREPARATIONS:
            raise ValueError(f"preparation must be one of {PREPARATIONS}, got {self.preparation!r}")
        if self.termination is not None and self.termination not in TERMINATIONS:
            raise ValueError(f"termination must be one of {TERMINATIONS} or None, got {self.termination!r}")
        if self.deadline_s is not None and (not is_real(self.deadline_s) or math.isnan(self.deadline_s)
                                            or self.deadline_s <= 0):
            raise ValueError(f"deadline_s must be positive (math.inf: no budget) or None, "
                             f"got {self.deadline_s!r}")

    @property
    def mode(self) -> SolverMode:
        """The solver mode (``controllers.modes``): options, judge and chain of ``name``."""
        return get_mode(self.name)

    @property
    def plugin(self) -> str:
        """The CasADi ``nlpsol`` plugin name."""
        return self.mode.plugin

    @property
    def stepped(self) -> bool:
        """True when the policy runs the SQP iterations one per call (``termination="kkt"``)."""
        return "sqp_iterations" in self.mode.chain and self.termination == "kkt"

    def one_iteration(self) -> SolverOptions:
        """These options for the one-iteration ``sqp`` call that a stepped SQP repeats."""
        return dataclasses.replace(self, name="sqp", max_iter=1)

    @property
    def deadline(self) -> float:
        """``deadline_s`` as a number of seconds (``math.inf`` without a deadline)."""
        return math.inf if self.deadline_s is None else float(self.deadline_s)

    @property
    def resolved_compiler(self) -> str:
        """The C compiler ``compiled`` uses: ``compiler``, else ``$CC``, else ``gcc``."""
        return self.compiler or os.environ.get("CC") or "gcc"

    def resolve_qp_solver(self, shooting: str) -> str:
        """The QP solver ``sqp``/``rti`` uses with this shooting (resolves ``auto``)."""
        if self.qp_solver != "auto":
            return self.qp_solver
        return "daqp" if shooting == "single" else "qrqp"

    # deprecated names (CHANGELOG.md, 1.0.0)
    budget_s = renamed_attribute("SolverOptions", "budget_s", "deadline")
    c_compiler = renamed_attribute("SolverOptions", "c_compiler", "resolved_compiler")
    qpsol = renamed_attribute("SolverOptions", "qpsol", "qp_solver")

    def casadi_options(self, shooting: str = "single") -> dict[str, Any]:
        """``nlpsol`` options (the mode's, ``controllers.modes``): expanded SX, no output on
        stdout, no exception on failure (the JIT options are added by ``controllers.compiled``)."""
        return self.mode.casadi_options(self, shooting)

__getattr__ = module_aliases(__name__, {"QPSOLS": ("QP_SOLVERS", lambda: QP_SOLVERS)})
