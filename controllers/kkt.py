"""The KKT check of an NMPC iterate: the test that decides whether a solver's result is a solution
(a stalled sqpmethod solve, every generated solver's and every real-time iteration's verdict).

sqpmethod's ``tol_du`` is absolute; with the cubic slack penalty the gradients reach 1e5 in the
transients and the QP's round-off alone leaves a stationarity residual of 1e-6-1e-5 at the optimum.
IPOPT (the paper's solver, ``tol`` 1e-6) tests the same residual after scaling the objective by
``min(1, 100 / |grad f|_inf)`` and the dual residual by ``s_d = max(100, mean |multiplier|) /
100``. This test: bound/row violation ``<= tol`` and ``|grad L|_inf <= STALL_FACTOR * tol * s_d *
max(1, |grad f|_inf / 100)``; :data:`STALL_FACTOR` = 10 admits the round-off floor of the stalled
QP (measured up to 5e-6 where IPOPT's threshold is 2e-6; it moves the torques by about du / 2R =
1e-4 N m), while failed solves far from the optimum have residuals of 1e-1 and more. The
residuals are computed in Python (:meth:`KKTCheck.residuals`) or appended to a generated solver's
output (:meth:`KKTCheck.checked`) and judged by :meth:`KKTCheck.verdict`.
"""

from __future__ import annotations

from typing import Any

import casadi as ca
import numpy as np

__all__ = ["KKTCheck", "STALL_FACTOR"]

#: Factor on IPOPT's scaled stationarity tolerance (module doc).
STALL_FACTOR = 10.0


class KKTCheck:
    """The KKT check of one NLP (``w``, ``Pfull = [P; theta]``, cost ``J``, rows ``g``, their
    bounds ``bounds_sym`` in ``theta``, the lateral errors ``lateral``) at tolerance ``tol``."""

    def __init__(self, w: Any, Pfull: Any, theta: Any, J: Any, g: Any, bounds_sym: list[Any],
                 lateral: ca.Function, n_p: int, tol: float) -> None:
        self.tol = float(tol)
        self.n_w, self.n_g, self.n_p = int(w.numel()), int(g.numel()), int(n_p)
        lam_w = ca.SX.sym("lam_w", self.n_w)
        lam_g = ca.SX.sym("lam_g", self.n_g)
        grad_l = ca.gradient(J + ca.dot(lam_g, g), w) + lam_w
        #: ``(w, [P; theta], lam_w, lam_g) -> [|grad L|_inf, |grad J|_inf, g]``
        self.function = ca.Function("kkt", [w, Pfull, lam_w, lam_g],
                                    [ca.vertcat(ca.norm_inf(grad_l), ca.norm_inf(ca.gradient(J, w)), g)])
        self._bounds = ca.Function("bounds", [theta], bounds_sym)
        self._lateral = lateral

    def residuals(self, w: np.ndarray, P: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray,
                  theta: np.ndarray, lbw: np.ndarray, ubw: np.ndarray, lbg: np.ndarray,
                  ubg: np.ndarray) -> np.ndarray:
        """``[|grad L|_inf, |grad J|_inf, largest bound or row violation]`` at a point, with the
        given bounds."""
        out = self.function(w, np.concatenate([P, theta]), lam_w, lam_g).full().ravel()
        g = out[2:]
        viol = max(0.0, float(np.max(g - ubg, initial=0.0)), float(np.max(lbg - g, initial=0.0)),
                   float(np.max(w - ubw)), float(np.max(lbw - w)))
        return np.array([out[0], out[1], viol])

    def verdict(self, du: float, grad_f: float, viol: float, lam_w: np.ndarray, lam_g: np.ndarray,
                detail: bool = True) -> tuple[bool, str]:
        """The test on given residuals (module doc); the text says why (with ``detail=False``
        only when the test fails: the per-step fast path)."""
        lam_abs = float(np.add.reduce(np.abs(lam_w)) + np.add.reduce(np.abs(lam_g)))
        return self.test(du, grad_f, viol, lam_abs, detail)

    def test(self, du: float, grad_f: float, viol: float, lam_abs: float,
             detail: bool = False) -> tuple[bool, str]:
        """:meth:`verdict` with the multipliers' absolute sum ``lam_abs`` given (computed in C by
        the real-time iteration's check)."""
        tol = self.tol
        s_d = max(100.0, lam_abs / (self.n_w + self.n_g)) / 100.0
        limit = STALL_FACTOR * tol * s_d * max(1.0, grad_f / 100.0)
        ok = bool(viol <= tol and du <= limit)
        if ok and not detail:
            return ok, ""
        return ok, f"KKT residual {du:.1e} (limit {limit:.1e}), row violation {viol:.1e}"

    def checked(self, step: ca.Function) -> ca.Function:
        """``step`` (inputs ``x0, [P; theta], lam_x0, lam_g0``, output ``[w, lam_w, lam_g, max
        |e_lat|]``) with the residuals of its solution appended: ``[..., |grad L|_inf, |grad J|_inf,
        largest bound or row violation]`` (the bounds are functions of ``theta``), for solvers that
        report no status (generated code); :meth:`verdict` turns them into a verdict."""
        n_w, n_g, n_p = self.n_w, self.n_g, self.n_p
        x0 = ca.MX.sym("x0", n_w)
        Pm = ca.MX.sym("P", step.nnz_in(1))
        lam_x0 = ca.MX.sym("lam_x0", n_w)
        lam_g0 = ca.MX.sym("lam_g0", n_g)
        out = step(x0, Pm, lam_x0, lam_g0)
        w, lam_w, lam_g = out[:n_w], out[n_w:2 * n_w], out[2 * n_w:2 * n_w + n_g]
        k = self.function(w, Pm, lam_w, lam_g)
        lbw, ubw, lbg, ubg = self._bounds(Pm[n_p:])
        g = k[2:]
        parts = [ca.DM(0.0), ca.mmax(w - ubw), ca.mmax(lbw - w)]
        if n_g:
            parts += [ca.mmax(g - ubg), ca.mmax(lbg - g)]
        viol = ca.mmax(ca.vertcat(*parts))
        return ca.Function("nmpc_step", [x0, Pm, lam_x0, lam_g0], [ca.vertcat(out, k[0], k[1], viol)])
