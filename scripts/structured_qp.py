#!/usr/bin/env python
"""Does a structured QP (multiple shooting with HPIPM) beat the condensed DAQP QP in CasADi?

    python scripts/structured_qp.py [--horizon 20] [--calls 3000] [--out docs/solvers/structured_qp.md]

One tracking problem on the project's discrete model (a line along x, reference speed 0.5 m/s,
start 0.04 m off it heading 0.1 rad outwards, a least-squares cost with its Gauss-Newton
Hessian, torque bounds, corridor rows |y_i| <= 0.05 m), written three ways, each solved by
CasADi's ``sqpmethod`` as generated C (compiled with the project's flags, called through ctypes):

- ``single/daqp``: inputs only, states predicted in the expressions (the project's layout);
- ``multiple/hpipm``: stage-wise states and inputs with the dynamics as rows, HPIPM in its
  ``speed`` mode (the stage structure given to CasADi's interface);
- ``multiple/daqp``: the same stage-wise NLP with the dense DAQP.

Each is solved to convergence (the three solutions are compared), and so is the next sample's
problem (the robot moved by the model under the first input, the reference by one sample). The
timed call is one SQP iteration (``max_iter=1``: one QP, zero multipliers) on that next problem,
warm-started from the first solution shifted by one step, as a real-time iteration is; the three
are interleaved call by call and printed with the ratio to ``single/daqp``. The problem is a
stand-in of the same size as the NMPC's (N steps, 5 states, 2 inputs, one corridor row per
step), not the paper's cost.
"""

from __future__ import annotations

import argparse
import subprocess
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


def problem(N: int, shooting: str) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                             dict | None]:
    """``(nlp, lbx, ubx, lbg, ubg, hpipm structure)`` with ``p`` = [X_0, x_ref (N+1)]."""
    p = RobotParams()
    f = casadi_dynamics(p)
    lim = p.torque_limit
    P = ca.SX.sym("P", STATE_DIM + N + 1)
    x0, xref = P[:STATE_DIM], P[STATE_DIM:]
    Q = ca.DM([10.0, 10.0, 1.0, 1.0, 0.1])
    sq = ca.sqrt(Q)
    w, lbx, ubx, g, lbg, ubg, r = [], [], [], [], [], [], []
    if shooting == "single":
        X = x0
        for k in range(N):
            U = ca.SX.sym(f"U{k}", ACTION_DIM)
            w.append(U)
            lbx += [-lim] * ACTION_DIM
            ubx += [lim] * ACTION_DIM
            e = X - ca.vertcat(xref[k], 0, 0, V_REF, 0)
            r += [sq * e, R_SQRT * U]
            X = f(X, U)
            g.append(X[1])
            lbg.append(-D_CORRIDOR)
            ubg.append(D_CORRIDOR)
        r.append(sq * (X - ca.vertcat(xref[N], 0, 0, V_REF, 0)))
        return ({"x": ca.vertcat(*w), "p": P, "r": ca.vertcat(*r), "g": ca.vertcat(*g)}, np.array(lbx),
                np.array(ubx), np.array(lbg), np.array(ubg), None)
    # stage-wise: X_0 (fixed by bounds to the parameter's value at the call), U_0, X_1, ...
    X = ca.SX.sym("X0", STATE_DIM)
    w.append(X)
    lbx += [-np.inf] * STATE_DIM
    ubx += [np.inf] * STATE_DIM
    for k in range(N):
        U = ca.SX.sym(f"U{k}", ACTION_DIM)
        Xn = ca.SX.sym(f"X{k + 1}", STATE_DIM)
        w += [U, Xn]
        lbx += [-lim] * ACTION_DIM + [-np.inf] * STATE_DIM
        ubx += [lim] * ACTION_DIM + [np.inf] * STATE_DIM
        e = X - ca.vertcat(xref[k], 0, 0, V_REF, 0)
        r += [sq * e, R_SQRT * U]
        g.append(f(X, U) - Xn)  # stage k: its dynamics rows, then its path row
        lbg += [0.0] * STATE_DIM
        ubg += [0.0] * STATE_DIM
        g.append(X[1] if k else 0 * X[1])  # the row of X_0 is fixed by the measurement
        lbg.append(-D_CORRIDOR)
        ubg.append(D_CORRIDOR)
        X = Xn
    r.append(sq * (X - ca.vertcat(xref[N], 0, 0, V_REF, 0)))
    g.append(X[1])
    lbg.append(-D_CORRIDOR)
    ubg.append(D_CORRIDOR)
    structure = {"N": N, "nx": [STATE_DIM] * (N + 1), "nu": [ACTION_DIM] * N + [0],
                 "ng": [1] * (N + 1)}
    return ({"x": ca.vertcat(*w), "p": P, "r": ca.vertcat(*r), "g": ca.vertcat(*g)}, np.array(lbx),
            np.array(ubx), np.array(lbg), np.array(ubg), structure)


def solver(problem_: dict, qp: str, structure: dict | None, max_iter: int) -> ca.Function:
    """sqpmethod with the Gauss-Newton Hessian 2 J_r^T J_r of the cost ``|r|^2``."""
    w, P, r = problem_["x"], problem_["p"], problem_["r"]
    nlp = {"x": w, "p": P, "f": ca.sumsqr(r), "g": problem_["g"]}
    Jr = ca.jacobian(r, w)
    lam_f = ca.SX.sym("lam_f")
    lam_g = ca.SX.sym("lam_g", problem_["g"].shape[0])
    hess = ca.Function("nlp_hess_l", [w, P, lam_f, lam_g], [2 * lam_f * ca.mtimes(Jr.T, Jr)],
                       ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"])
    qp_opts: dict = {"error_on_fail": False}
    if qp == "hpipm":
        qp_opts.update(structure or {})
        qp_opts["hpipm"] = {"mode": "speed", "warm_start": 0}
    return ca.nlpsol("S", "sqpmethod", nlp, {
        "qpsol": qp, "qpsol_options": qp_opts, "max_iter": max_iter, "tol_pr": 1e-9,
        "tol_du": 1e-9, "print_header": False, "print_iteration": False, "print_status": False,
        "print_time": False, "error_on_fail": False, "hess_lag": hess})


def compiled(function: ca.Function, directory: Path, name: str) -> codegen.GeneratedFunction:
    cg = ca.CodeGenerator(f"{name}.c", {"with_header": False})
    cg.add(function)
    cg.generate(str(directory) + "/")
    cdir = codegen.casadi_directory()
    library = directory / f"{name}{codegen.LIB_SUFFIX}"
    cmd = ["gcc", *codegen.CODEGEN_FLAGS, "-fPIC", "-shared", str(directory / f"{name}.c"),
           f"-I{cdir / 'include'}", f"-L{cdir}", "-lhpipm", "-lblasfeo", "-ldaqp",
           f"-Wl,-rpath,{cdir}", "-lm", "-o", str(library)]
    subprocess.run(cmd, check=True, capture_output=True)
    fn = codegen.GeneratedFunction(library, "S")
    fn._name = name  # noqa: SLF001 - for the table
    return fn


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--horizon", type=int, default=20)
    ap.add_argument("--calls", type=int, default=3000)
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
            full = solver(nlp, qp, structure, 100)
            sol = full(x0=0, p=pval, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            u = np.asarray(sol["x"]).ravel()
            u0 = u[:ACTION_DIM] if shooting == "single" else u[STATE_DIM:STATE_DIM + ACTION_DIM]
            # the next sample's problem (the robot moved by the model under u_0, the reference
            # by one sample), warm-started from this solution shifted by one step; multipliers
            # zero (a cold QP for every formulation)
            x1 = np.asarray(f_model(x0, u0)).ravel()
            p1 = np.concatenate([x1, pval[STATE_DIM + 1:], [pval[-1] + V_REF * dt]])
            if shooting == "single":
                guess = np.concatenate([u[ACTION_DIM:], u[-ACTION_DIM:]])
            else:
                stage = ACTION_DIM + STATE_DIM
                guess = np.concatenate([u[stage:], u[-stage:]])
                lbx = lbx.copy()
                ubx = ubx.copy()
                lbx[:STATE_DIM] = ubx[:STATE_DIM] = x1
            nxt = full(x0=guess, p=p1, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            un = np.asarray(nxt["x"]).ravel()
            u1 = un[:ACTION_DIM] if shooting == "single" else un[STATE_DIM:STATE_DIM + ACTION_DIM]
            one = compiled(solver(nlp, qp, structure, 1), Path(tmp), label.replace("/", "_"))
            for i, value in enumerate((guess, p1, lbx, ubx, lbg, ubg, np.zeros(len(lbx)),
                                       np.zeros(len(lbg)))):
                one.inputs[i][:] = value
            one()
            step = one.outputs[0]
            s1 = step[:ACTION_DIM] if shooting == "single" else step[STATE_DIM:STATE_DIM + ACTION_DIM]
            rows.append((label, full.stats()["return_status"], float(sol["f"]), u0, u1, s1, one,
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
    lines = [f"N = {N}, {args.calls} warm one-iteration calls each, interleaved; CasADi {ca.__version__}",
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
