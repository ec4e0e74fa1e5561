#!/usr/bin/env python
"""Does a structured QP (multiple shooting with HPIPM) beat the condensed DAQP QP in CasADi?

    python scripts/structured_qp.py [--horizon 20] [--calls 3000] [--out docs/solvers/structured_qp.md]

One tracking problem on the project's discrete model, of the ``improved`` variant's size (a line
along x, reference speed 0.5 m/s, start 0.04 m off it heading 0.1 rad outwards; per step two
torques within their bounds and a slack s_k >= 0 in two soft corridor rows |y_k| <= 0.05 m + s_k;
a least-squares cost with its Gauss-Newton Hessian plus a linear slack penalty; 60 variables and
40 rows condensed at N = 20, not the paper's cost), written three ways, each solved by CasADi's
``sqpmethod`` as generated C (compiled with the project's flags, called through ctypes):

- ``single/daqp``: inputs and slacks only, states predicted in the expressions (the project's
  layout);
- ``multiple/hpipm``: stage-wise states and inputs with the dynamics as rows, HPIPM (the stage
  structure given to CasADi's interface; ``--hpipm-mode``, default ``balance``: in ``speed``
  mode the SQP does not converge on the second problem);
- ``multiple/daqp``: the same stage-wise NLP with the dense DAQP.

Each is solved to convergence, and so is the next sample's problem (the robot moved by the model
under the first input, the reference by one sample); the script stops unless the three agree. The
timed call is one SQP iteration (``max_iter=1``, a full step: one QP, zero multipliers) on that
next problem, warm-started from the first solution shifted by one step, as a real-time iteration
is; the three one-iteration steps must agree too. The calls are interleaved call by call and
printed with the ratio to ``single/daqp``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import casadi as ca
import numpy as np

from controllers import codegen
from corridor_env.dynamics import ACTION_DIM, STATE_DIM, casadi_dynamics
from corridor_env.params import RobotParams

D_CORRIDOR = 0.05
V_REF = 0.5
R_SQRT = 0.03  # input weight 9e-4 per (N m)^2
SLACK_LINEAR, SLACK_SQRT = 100.0, 30.0  # slack penalty 100 s + 900 s^2 (s in m)
NU = ACTION_DIM + 1  # per step: the two torques and the slack
SLACK_MAX = ROW_FAR = 10.0  # m, never reached: finite one-sided bounds (HPIPM's interface takes
# an infinite one as a huge number)


def problem(N: int, shooting: str) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                             dict | None]:
    """``(problem, lbx, ubx, lbg, ubg, hpipm structure)`` with ``p`` = [X_0, x_ref (N+1)];
    ``problem`` holds the residuals ``r`` and the linear cost ``c`` (cost ``|r|^2 + c``).

    Per step k = 0..N-1 the inputs (tau_r, tau_l) and a slack s_k >= 0, and the two soft corridor
    rows -d - s_k <= y_k and y_k <= d + s_k (the `improved` variant's sizes: 3 N variables and
    2 N rows condensed)."""
    p = RobotParams()
    f = casadi_dynamics(p)
    lim = p.torque_limit
    P = ca.SX.sym("P", STATE_DIM + N + 1)
    x0, xref = P[:STATE_DIM], P[STATE_DIM:]
    sq = ca.sqrt(ca.DM([10.0, 10.0, 1.0, 1.0, 0.1]))
    w, lbx, ubx, g, lbg, ubg, r, c = [], [], [], [], [], [], [], 0
    multiple = shooting == "multiple"
    X = x0
    if multiple:  # X_0 fixed by bounds to the parameter's value at the call
        X = ca.SX.sym("X0", STATE_DIM)
        w.append(X)
        lbx += [-np.inf] * STATE_DIM
        ubx += [np.inf] * STATE_DIM
    for k in range(N):
        U = ca.SX.sym(f"U{k}", NU)  # tau_r, tau_l, s_k
        w.append(U)
        lbx += [-lim, -lim, 0.0]
        ubx += [lim, lim, SLACK_MAX]
        r += [sq * (X - ca.vertcat(xref[k], 0, 0, V_REF, 0)), R_SQRT * U[:ACTION_DIM],
              SLACK_SQRT * U[ACTION_DIM]]
        c += SLACK_LINEAR * U[ACTION_DIM]
        rows = [X[1] - U[ACTION_DIM], X[1] + U[ACTION_DIM]]
        Xn = f(X, U[:ACTION_DIM])
        if multiple:  # stage k: its dynamics rows, then its path rows
            X = ca.SX.sym(f"X{k + 1}", STATE_DIM)
            w.append(X)
            lbx += [-np.inf] * STATE_DIM
            ubx += [np.inf] * STATE_DIM
            g.append(Xn - X)
            lbg += [0.0] * STATE_DIM
            ubg += [0.0] * STATE_DIM
        else:
            X = Xn
        g += rows
        lbg += [-ROW_FAR, -D_CORRIDOR]
        ubg += [D_CORRIDOR, ROW_FAR]
    r.append(sq * (X - ca.vertcat(xref[N], 0, 0, V_REF, 0)))
    structure = ({"N": N, "nx": [STATE_DIM] * (N + 1), "nu": [NU] * N + [0], "ng": [2] * N + [0]}
                 if multiple else None)
    return ({"x": ca.vertcat(*w), "p": P, "r": ca.vertcat(*r), "c": c, "g": ca.vertcat(*g)},
            np.array(lbx), np.array(ubx), np.array(lbg), np.array(ubg), structure)


def solver(problem_: dict, qp: str, structure: dict | None, max_iter: int,
           hpipm_mode: str = "balance") -> ca.Function:
    """sqpmethod with the Gauss-Newton Hessian 2 J_r^T J_r of the cost ``|r|^2 + c``."""
    w, P, r = problem_["x"], problem_["p"], problem_["r"]
    nlp = {"x": w, "p": P, "f": ca.sumsqr(r) + problem_["c"], "g": problem_["g"]}
    Jr = ca.jacobian(r, w)
    lam_f = ca.SX.sym("lam_f")
    lam_g = ca.SX.sym("lam_g", problem_["g"].shape[0])
    hess = ca.Function("nlp_hess_l", [w, P, lam_f, lam_g], [2 * lam_f * ca.mtimes(Jr.T, Jr)],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    qp_opts: dict = {"error_on_fail": False}
    if qp == "hpipm":
        qp_opts.update(structure or {})
        qp_opts["hpipm"] = {"mode": hpipm_mode, "warm_start": 0}
    extra = {"max_iter_ls": 0} if max_iter == 1 else {}  # one full step, as a real-time iteration
    return ca.nlpsol("S", "sqpmethod", nlp, {
        **extra, "qpsol": qp, "qpsol_options": qp_opts, "max_iter": max_iter, "tol_pr": 1e-9,
        "tol_du": 1e-9, "print_header": False, "print_iteration": False, "print_status": False,
        "print_time": False, "error_on_fail": False, "hess_lag": hess})


def compiled(function: ca.Function, directory: Path, name: str) -> codegen.GeneratedFunction:
    """``function`` as generated C (CasADi's DAQP call as generated, not hot-started), compiled
    and loaded as the project's solvers are."""
    source = codegen.generate_source(function, directory, name, hot_start=False)
    library = directory / f"{name}{codegen.LIB_SUFFIX}"
    codegen.compile_library(source, library, libraries=("hpipm", "blasfeo", "daqp"))
    return codegen.GeneratedFunction(library, function.name())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=int, default=20)
    ap.add_argument("--calls", type=int, default=3000)
    ap.add_argument("--hpipm-mode", default="balance", choices=("speed", "balance", "robust"))
    ap.add_argument("--out", help="also write the table (markdown, with this command) to this file")
    args = ap.parse_args(argv)
    N = args.horizon
    dt = RobotParams().dt
    f_model = casadi_dynamics(RobotParams())
    x0 = np.array([0.0, 0.04, 0.1, V_REF, 0.0])  # heading towards the wall at y = 0.05
    pval = np.concatenate([x0, V_REF * dt * np.arange(N + 1)])
    configs = [("single/daqp", "single", "daqp"), ("multiple/hpipm", "multiple", "hpipm"),
               ("multiple/daqp", "multiple", "daqp")]
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for label, shooting, qp in configs:
            nlp, lbx, ubx, lbg, ubg, structure = problem(N, shooting)
            if shooting == "multiple":
                lbx[:STATE_DIM] = ubx[:STATE_DIM] = x0
            full = solver(nlp, qp, structure, 100, args.hpipm_mode)
            sol = full(x0=0, p=pval, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            status = full.stats()["return_status"]
            u = np.asarray(sol["x"]).ravel()
            first = 0 if shooting == "single" else STATE_DIM  # index of tau_0 in w
            u0 = u[first:first + ACTION_DIM]
            # the next sample's problem (the robot moved by the model under u_0, the reference
            # by one sample), warm-started from this solution shifted by one step (the last
            # inputs repeated, in multiple shooting the last state predicted under them);
            # multipliers zero (a cold QP for every formulation)
            x1 = np.asarray(f_model(x0, u0)).ravel()
            p1 = np.concatenate([x1, pval[STATE_DIM + 1:], [pval[-1] + V_REF * dt]])
            if shooting == "single":
                guess = np.concatenate([u[NU:], u[-NU:]])
            else:
                last_u, last_x = u[-STATE_DIM - NU:-STATE_DIM], u[-STATE_DIM:]
                guess = np.concatenate([u[STATE_DIM + NU:], last_u,
                                        np.asarray(f_model(last_x, last_u[:ACTION_DIM])).ravel()])
                lbx = lbx.copy()
                ubx = ubx.copy()
                lbx[:STATE_DIM] = ubx[:STATE_DIM] = x1
            nxt = full(x0=guess, p=p1, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            if status != "Solve_Succeeded" or full.stats()["return_status"] != "Solve_Succeeded":
                print(f"{label}: not solved ({status}; next: {full.stats()['return_status']})",
                      file=sys.stderr)
                return 1
            u1 = np.asarray(nxt["x"]).ravel()[first:first + ACTION_DIM]
            one = compiled(solver(nlp, qp, structure, 1, args.hpipm_mode), Path(tmp),
                           label.replace("/", "_"))
            for i, value in enumerate((guess, p1, lbx, ubx, lbg, ubg, np.zeros(len(lbx)),
                                       np.zeros(len(lbg)))):
                one.inputs[i][:] = value
            one()
            s1 = one.outputs[0][first:first + ACTION_DIM].copy()
            rows.append((label, status, float(sol["f"]), u0, u1, s1, one,
                         int(nlp["x"].shape[0]), int(nlp["g"].shape[0])))
        # the comparison holds only if the three are the same problem: same solutions, same step
        for row in rows[1:]:
            for a, b, what in ((row[3], rows[0][3], "solution"), (row[5], rows[0][5], "one-iteration step")):
                if not np.allclose(a, b, rtol=0.0, atol=1e-6):
                    print(f"{row[0]}: its {what} u_0 {a} differs from single/daqp's {b}", file=sys.stderr)
                    return 1
        times = np.empty((len(rows), args.calls))
        for k in range(args.calls):  # interleaved, call by call
            for i, row in enumerate(rows):
                t0 = time.perf_counter()
                rc = row[6]()
                times[i, k] = time.perf_counter() - t0
                if rc:
                    print(f"{row[0]}: generated solver returned {rc}", file=sys.stderr)
                    return 1
    ref = np.median(times[0])
    lines = [f"N = {N}, {args.calls} warm one-iteration calls each, interleaved; HPIPM mode "
             f"{args.hpipm_mode}; CasADi {ca.__version__}",
             "",
             "| formulation / QP | variables | rows | converged | cost | u_0 (N m) | next u_0 | "
             "its one-iteration u_0 | median us | min us | / single/daqp |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for (label, status, fval, u0, u1, s1, _, nw, ng), t in zip(rows, times, strict=True):
        lines.append(f"| {label} | {nw} | {ng} | {status} | {fval:.6f} | {u0[0]:.4f}, {u0[1]:.4f} | "
                     f"{u1[0]:.4f}, {u1[1]:.4f} | {s1[0]:.4f}, {s1[1]:.4f} | "
                     f"{np.median(t) * 1e6:.1f} | {t.min() * 1e6:.1f} | {np.median(t) / ref:.2f} |")
    print("\n".join(lines))
    if args.out:
        command = "python scripts/structured_qp.py " + " ".join(sys.argv[1:] if argv is None else argv)
        head = ["# Structured QP against the condensed QP (CasADi's generated solvers)", "",
                f"Generated by `{command.strip()}`.", "", __doc__.split("\n\n", 2)[2].strip(), ""]
        Path(args.out).write_text("\n".join(head + lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
