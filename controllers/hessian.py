"""The Hessian the SQP's QPs use: the exact Hessian of the Lagrangian, convexified on the torques
at their bounds and augmented on the active corridor rows, and its cross derivative with the
parameters (the real-time iteration's lifted parameters, ``controllers.rti``).

Measured cause of the SQP failures in the transients: the exact Hessian is indefinite there
(smallest eigenvalue -0.087 at the IPOPT optimum of step 1 of recovery_line, against +0.02 = 2R
from the input weight), daqp rejects the QP (its Cholesky factor does not exist) and sqpmethod
stops with ``Search_Direction_Becomes_Too_Small`` at the warm start. The negative curvature lies
along torques that sit at their bounds (+-50 N m in the recovery transients): the Hessian
restricted to the free variables is positive definite (smallest eigenvalue 0.02). So the rows and
columns of the torques at a bound (within :data:`BOUND_TOL` of the limit) are replaced by a
diagonal entry (the row's absolute sum): the QP step keeps such a torque on its bound, where those
entries multiply a zero step, so the QP solution on its active face, the solution of the NLP and
the local convergence are unchanged.

The remaining negative curvature lies along free inputs that move an active corridor row (the
slack's curvature only appears in the reduced Hessian; seen when the robot stays outside the
corridor over the whole horizon). On the corridor rows an augmented-Lagrangian term ``kappa *
|lambda_i| * a_i a_i^T`` (a_i the row's gradient, kappa = :data:`HESSIAN_AUGMENTATION`) is added:
constant along the QP's face where the row is active, zero for inactive rows (lambda_i = 0).
Measured on 10.8k random-start steps (improved): IPOPT retries 4.2 % with kappa = 0, 1.1 % with
10, 0.46 % with 30, 0.57 % with 100, 1.0 % with 1000 (a large kappa ill-conditions the QP and
leaves a residual floor above the tolerance).
"""

from __future__ import annotations

from typing import Any

import casadi as ca

from controllers.layout import THETA
from corridor_env.dynamics import ACTION_DIM

__all__ = ["BOUND_TOL", "HESSIAN_AUGMENTATION", "convexified_hessian", "cross_hessian", "free_inputs"]

#: A torque within this fraction of its limit counts as at the bound for the Hessian
#: convexification (IPOPT's interior solutions end about 1e-7 of the range inside).
BOUND_TOL = 1e-6
#: kappa (1/m) of the augmented-Lagrangian term ``kappa |lambda_i| a_i a_i^T`` on the corridor
#: rows of the convexified Hessian (module doc).
HESSIAN_AUGMENTATION = 30.0


def free_inputs(ocp: Any, w: Any) -> Any:
    """1 for every entry of ``w`` but the torques within :data:`BOUND_TOL` (relative) of their
    wheel's bound (a runtime parameter), 0 for those: the rows and columns the convexification
    replaces."""
    n_tau = ACTION_DIM * ocp.N
    th = ocp.theta_sym
    lo, hi = THETA.slice("tau_min").start, THETA.slice("tau_max").start
    up = [th[hi + j] - BOUND_TOL * ca.fabs(th[hi + j]) for j in range(ACTION_DIM)]
    down = [th[lo + j] + BOUND_TOL * ca.fabs(th[lo + j]) for j in range(ACTION_DIM)]
    return ca.vertcat(*[ca.if_else(ca.logic_or(w[k] >= up[k % ACTION_DIM], w[k] <= down[k % ACTION_DIM]),
                                   0.0, 1.0) for k in range(n_tau)],
                      ca.DM.ones(ocp.n_w - n_tau))


def convexified_hessian(ocp: Any, J: Any, g: Any, w: Any, jit: dict[str, Any]) -> ca.Function:
    """``hess_lag`` for sqpmethod (module doc): ``(x, p, lam_f, lam_g) -> H``."""
    lam_f = ca.SX.sym("lam_f")
    lam_g = ca.SX.sym("lam_g", ocp.n_g)
    H = ca.hessian(lam_f * J + ca.dot(lam_g, g), w)[0]
    n_dyn = len(ocp.g_dyn)
    if HESSIAN_AUGMENTATION > 0 and ocp.n_g > n_dyn:
        A = ca.jacobian(g[n_dyn:], w)
        H = H + HESSIAN_AUGMENTATION * ca.mtimes([A.T, ca.diag(ca.fabs(lam_g[n_dyn:])), A])
    free = free_inputs(ocp, w)
    H = H * ca.mtimes(free, free.T) + ca.diag((1.0 - free) * ca.sum2(ca.fabs(H)))
    return ca.Function("nlp_hess_l", [w, ocp.Pfull, lam_f, lam_g], [H],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"], jit)


def cross_hessian(ocp: Any, lam_g: Any, convexify: bool = True) -> Any:
    """The derivative of the Lagrangian's gradient in ``w`` with respect to ``[P; theta]``,
    ``Hwp``, as the convexified Hessian treats ``w``: with the augmented term's cross part on the
    corridor rows and the rows of torques at a bound zeroed (``convexify``)."""
    w, J, g, pf = ocp.w, ocp.J, ocp.g, ocp.Pfull
    grad = ca.gradient(J, w)
    lag_w = grad + ca.mtimes(ca.jacobian(g, w).T, lam_g) if ocp.n_g else grad
    Hwp = ca.jacobian(lag_w, pf)
    if not convexify:
        return Hwp
    n_dyn = len(ocp.g_dyn)
    if HESSIAN_AUGMENTATION > 0 and ocp.n_g > n_dyn:
        Ac = ca.jacobian(g[n_dyn:], w)
        Acp = ca.jacobian(g[n_dyn:], pf)
        Hwp = Hwp + HESSIAN_AUGMENTATION * ca.mtimes([Ac.T, ca.diag(ca.fabs(lam_g[n_dyn:])), Acp])
    return Hwp * ca.repmat(free_inputs(ocp, w), 1, pf.numel())
