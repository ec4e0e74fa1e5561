"""NLP solver choices for the NMPC controllers: names, paper settings and quiet CasADi options."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from corridor_env.params import is_integer, is_real

#: ``sqp``: CasADi ``sqpmethod`` (exact Hessian) with a bundled active-set QP solver (default:
#: fastest here and reaches the IPOPT optimum, see ``scripts/bench_solvers.py``). ``ipopt``: the
#: paper's solver (MUMPS, 500 iterations, tolerance 1e-6).
SOLVERS: tuple[str, ...] = ("sqp", "ipopt")
#: QP solvers for ``sqp``, both bundled with CasADi: ``daqp`` (dual active set for dense QPs) and
#: ``qrqp`` (sparse QR active set). ``auto``: daqp with single shooting, qrqp with multiple
#: shooting (the fast pairs on this problem, see ``scripts/bench_solvers.py``).
QPSOLS: tuple[str, ...] = ("auto", "daqp", "qrqp")
_PLUGINS = {"sqp": "sqpmethod", "ipopt": "ipopt"}


@dataclass(frozen=True)
class SolverOptions:
    """Solver name, iteration limit, tolerance, (for ``sqp``) the QP solver, and opt-in JIT.

    ``tol`` is IPOPT's ``tol`` and sqpmethod's ``tol_pr``/``tol_du``. ``max_iter`` defaults to the
    paper's 500 for IPOPT and to 50 SQP iterations (warm-started solves take 1-5; a solve
    that needs more is handed to IPOPT by the policy).
    """

    name: str = "sqp"
    max_iter: int | None = None
    tol: float = 1e-6
    qpsol: str = "auto"
    jit: bool = False

    def __post_init__(self) -> None:
        if self.name not in SOLVERS:
            raise ValueError(f"solver must be one of {SOLVERS}, got {self.name!r}")
        if self.max_iter is None:
            object.__setattr__(self, "max_iter", 500 if self.name == "ipopt" else 50)
        if not is_integer(self.max_iter) or self.max_iter < 1:
            raise ValueError(f"max_iter must be a positive integer, got {self.max_iter!r}")
        if not is_real(self.tol) or not math.isfinite(self.tol) or self.tol <= 0:
            raise ValueError(f"tol must be positive and finite, got {self.tol!r}")
        if not isinstance(self.jit, bool):
            raise ValueError(f"jit must be True or False, got {self.jit!r}")
        if self.qpsol not in QPSOLS:
            raise ValueError(f"qpsol must be one of {QPSOLS}, got {self.qpsol!r}")

    @property
    def plugin(self) -> str:
        """The CasADi ``nlpsol`` plugin name."""
        return _PLUGINS[self.name]

    def qp_solver(self, shooting: str) -> str:
        """The QP solver ``sqp`` uses with this shooting (resolves ``auto``)."""
        if self.qpsol != "auto":
            return self.qpsol
        return "daqp" if shooting == "single" else "qrqp"

    def casadi_options(self, shooting: str = "single") -> dict[str, Any]:
        """``nlpsol`` options: expanded SX, no output on stdout, no exception on failure."""
        common: dict[str, Any] = {"expand": True, "print_time": False, "error_on_fail": False}
        if self.jit:
            # Opt-in: compile the NLP functions to C with the system compiler (about 8 s per
            # build here, about 30 % faster solves; see scripts/bench_solvers.py).
            common.update({"jit": True, "compiler": "shell",
                           "jit_options": {"flags": ["-O1"], "verbose": False}})
        if self.name == "ipopt":
            return {
                **common,
                "ipopt": {
                    "linear_solver": "mumps",
                    "max_iter": self.max_iter,
                    "tol": self.tol,
                    "print_level": 0,
                    "sb": "yes",
                    # The paper warm-starts every controller: primal and dual initial point.
                    "warm_start_init_point": "yes",
                },
            }
        qpsol = self.qp_solver(shooting)
        if qpsol == "qrqp":
            qp_opts: dict[str, Any] = {"print_iter": False, "print_header": False,
                                       "print_info": False, "error_on_fail": False,
                                       # bounds the rare long active-set runs in transients
                                       "max_iter": 100}
        else:
            qp_opts = {"error_on_fail": False}
        return {
            **common,
            "qpsol": qpsol,
            "qpsol_options": qp_opts,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "max_iter": self.max_iter,
            "tol_pr": self.tol,
            "tol_du": self.tol,
        }
