"""The real-time iteration split into a preparation and a feedback phase (as acados' RTI).

One real-time iteration is one SQP iteration with a full step from the shifted previous
solution. Most of its work does not need the new measurement: the linearisation of the NLP at
the guess (the convexified Hessian of the Lagrangian, the constraint Jacobian), the QP solver's
factorisation of the Hessian and of the constraints in its basis, and the factorisation of the
guess's working set. The **preparation** does that work between two samples, at the guess and
the parameters predicted for the next sample; the **feedback**, once the measurement is known,
only corrects the QP's vectors, runs the active-set solve from the prepared working set, takes
the step and checks the new iterate.

Single shooting eliminates the states, so the QP depends on the measured state X_0 (and on the
reference window) nonlinearly. The parameters are therefore lifted, as in the initial-value
embedding of multiple shooting (X_0 a decision variable fixed by its bounds): with ``p = [P;
theta]`` linearised too, the QP of the step from ``(w, p_prep)`` to the parameters ``p`` is

    min_d 1/2 d' H d + (f + Hwp dp)' d   s.t.   bounds - w,   lbg - c - Ap dp <= A d <= ...

with ``dp = p - p_prep``, ``Hwp`` the cross derivative of the Lagrangian (its rows of torques at a
bound zeroed, as the convexification zeroes theirs) and ``Ap`` the rows' Jacobian in ``p``. H and A
stay those of ``p_prep``: the step differs from the exact SQP iteration at ``p`` by O(``dp`` times the
step), so near the solution (a tracking controller, where the step is itself of the order of
``dp``) by O(``dp``^2), the tangential predictor; with ``dp = 0`` it is that SQP iteration's QP
exactly. The alternative, a sensitivity update of a QP in ``w`` alone, is the
same first-order correction without the lifted variables' cross terms; the embedding was chosen
because it is what multiple shooting (acados) does with X_0, it needs no second linearisation, and
its ``dp = 0`` case is the full real-time iteration (tested to 1e-9).

The prediction of the next sample's parameters (``NMPCPolicy``): the nominal model's state after
the applied input, the reference window moved one sample on (its last row extrapolated), in the
frame of that predicted position. On the nominal plant only the extrapolated row and rounding
differ from the measurement; under mismatch the first-order correction covers the rest. The
status stays honest: the feedback's iterate is judged by the KKT test at the measured parameters
(``NLPProblem.kkt_verdict``), and one that fails it continues with SQP iterations (the policy's
chain).

Two implementations of the same split: compiled (the default; the CasADi-generated
linearisation and check functions with ``controllers/templates/rti.c``, DAQP called directly,
its workspace kept between the phases, ctypes) and uncompiled (CasADi functions, CasADi's DAQP
interface in the feedback, which then also sets the QP up). Both are per solver state
(:meth:`RTIBackend.new_state`): one per env index and problem, owned by the caller, so the C is
re-entrant. Single-shooting NLPs with DAQP only (:func:`supported`); the multiple-shooting body
variants keep the full real-time iteration of ``sqpmethod``.
"""

from __future__ import annotations

import ctypes
import hashlib
import logging
import math
import os
import time
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from controllers import codegen
from controllers.cache import build_directory, load_or_build

# the problem (controllers.nlp.NLPProblem) and its settings are duck-typed here: controllers.nlp
# builds this module's backends, so it cannot be imported back
NLPProblem = Any
NMPCSettings = Any

__all__ = ["RTIBackend", "RTIState", "RTIStep", "TEMPLATE_DIRECTORY", "rti_functions", "supported",
           "template_signature", "render_templates", "FUNCTION_NAMES"]

logger = logging.getLogger(__name__)

#: The C templates of the project (``rti.c``, ``rti.h``, ...).
TEMPLATE_DIRECTORY = Path(__file__).resolve().parent / "templates"
#: The generated functions the template calls: linearisation, bounds, check.
FUNCTION_NAMES = ("corridor_rti_lin", "corridor_rti_bounds", "corridor_rti_check")
_TEMPLATES = ("rti.h", "rti.c")


def supported(settings: NMPCSettings) -> bool:
    """True when the problem of ``settings`` has the split: single shooting with DAQP."""
    return settings.shooting == "single" and settings.solver.resolve_qp_solver(settings.shooting) == "daqp"


def template_signature() -> str:
    """A digest of the C templates (part of the cache key of the compiled split)."""
    h = hashlib.sha256()
    for name in _TEMPLATES:
        h.update(name.encode() + b"\0" + (TEMPLATE_DIRECTORY / name).read_bytes())
    return h.hexdigest()[:16]


def rti_functions(prob: NLPProblem) -> tuple[ca.Function, ca.Function, ca.Function]:
    """The linearisation ``(w, p, lam_w, lam_g) -> (H, f, A', c, Hwp, Ap)`` (dense; ``A'`` is the
    transposed Jacobian, so that its column-major layout is A's rows), the bounds ``theta ->
    (lbw, ubw, lbg, ubg)`` and the check ``(w, p, lam_w, lam_g) -> (max |e_lat|, |grad L|_inf,
    |grad J|_inf, largest bound or row violation, sum of |multipliers|)`` of ``prob``, with
    ``p = [P; theta]``."""
    s = prob.settings
    w, J, g, pf = prob._w, prob._J, prob._g, prob._Pfull
    n_w, n_g, n_p = prob.n_w, prob.n_g, prob.n_p
    lam_w = ca.SX.sym("lam_w", n_w)
    lam_g = ca.SX.sym("lam_g", n_g)
    grad = ca.gradient(J, w)
    A = ca.jacobian(g, w)
    Hwp = prob.cross_hessian(lam_g)
    if s.solver.convexify:
        H = prob._convexified_hessian(J, g, w, {})(w, pf, 1.0, lam_g)
    else:
        H = ca.hessian(J + ca.dot(lam_g, g), w)[0] if n_g else ca.hessian(J, w)[0]
    Ap = ca.jacobian(g, pf)
    lin = ca.Function(FUNCTION_NAMES[0], [w, pf, lam_w, lam_g],
                      [ca.densify(H), ca.densify(grad), ca.densify(A.T), ca.densify(g),
                       ca.densify(Hwp), ca.densify(Ap)])
    theta = prob._theta
    bounds = ca.Function(FUNCTION_NAMES[1], [theta], [ca.densify(b) for b in prob._bounds_sym])
    lbw, ubw, lbg, ubg = bounds(pf[n_p:])
    k = prob._kkt(w, pf, lam_w, lam_g)
    parts = [ca.DM(0.0), ca.mmax(w - ubw), ca.mmax(lbw - w)]
    if n_g:
        parts += [ca.mmax(k[2:] - ubg), ca.mmax(lbg - k[2:])]
    e_max = ca.mmax(ca.fabs(prob.lateral(w, pf[:n_p])))
    lam_abs = ca.sum1(ca.fabs(lam_w)) + (ca.sum1(ca.fabs(lam_g)) if n_g else 0.0)
    check = ca.Function(FUNCTION_NAMES[2], [w, pf, lam_w, lam_g],
                        [ca.vertcat(e_max, k[0], k[1], ca.mmax(ca.vertcat(*parts)), lam_abs)])
    return lin, bounds, check


#: Entries of the check after the iterate's ``[w, lam_w, lam_g]`` in a feedback's output:
#: max |e_lat|, |grad L|_inf, |grad J|_inf, the largest violation, the sum of |multipliers|.
N_CHECK = 5


def _verdict(prob: NLPProblem, rc: int, out: np.ndarray) -> dict[str, Any]:
    """The stats of a feedback: from its return code and the check of its iterate (the test
    of ``NLPProblem.kkt_verdict``, its multiplier scale from the check's sum)."""
    if rc == 2:
        return {"return_status": "Solver_Error (real-time iteration not prepared)", "success": False,
                "iter_count": 0}
    _, du, grad_f, viol, lam_abs = out[-N_CHECK:].tolist()
    if not (math.isfinite(du) and math.isfinite(grad_f) and math.isfinite(viol) and math.isfinite(lam_abs)):
        return {"return_status": "Not_Converged (real-time iteration: not finite)", "success": False,
                "iter_count": 1}
    ok, detail = prob.kkt_test(du, grad_f, viol, lam_abs, detail=rc != 0)
    if rc != 0:  # the check is the guess's
        return {"return_status": "Not_Converged (real-time iteration: QP not solved; at the guess: "
                                 f"{detail})", "success": False, "iter_count": 1}
    if ok:
        return {"return_status": "Solve_Succeeded", "success": True, "iter_count": 1}
    return {"return_status": f"Not_Converged (real-time iteration; {detail})", "success": False,
            "iter_count": 1}


class RTIState:
    """One prepared real-time iteration (per env index and problem): :meth:`prepare`, then
    :meth:`feedback`. ``prepared_at`` is the guess of the last preparation (primal, dual) and
    ``p_prepared`` its parameters."""

    def __init__(self, backend: RTIBackend) -> None:
        self.backend = backend
        prob = backend.problem
        self.n_w, self.n_g, self.n_pf = prob.n_w, prob.n_g, backend.n_pf
        self.guess: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self.p_prepared: np.ndarray | None = None
        self.prepare_time_s = 0.0
        self._stats: dict[str, Any] = {}
        self._pf = np.zeros(self.n_pf)
        self._out = np.zeros(2 * self.n_w + self.n_g + N_CHECK)

    def prepared_for(self, w: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray) -> bool:
        """True when the last preparation was at exactly this guess (the same arrays, or equal
        ones)."""
        g = self.guess
        if g is None:
            return False
        if g[0] is w and g[1] is lam_w and g[2] is lam_g:
            return True
        return bool(np.array_equal(g[0], w) and np.array_equal(g[1], lam_w) and np.array_equal(g[2], lam_g))

    def prepare(self, w: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray, pf: np.ndarray) -> bool:
        """The preparation at the guess ``(w, lam_w, lam_g)`` and parameters ``pf = [P; theta]``
        (held, not copied: never written afterwards); False when it failed (the next feedback
        then reports it)."""
        t0 = time.perf_counter()
        self.guess = (w, lam_w, lam_g)
        self.p_prepared = pf
        ok = self._prepare(w, lam_w, lam_g, pf)
        if not ok:
            self.guess = None
        self.prepare_time_s = time.perf_counter() - t0
        return ok

    def feedback(self, P: np.ndarray, theta: np.ndarray | None = None) -> np.ndarray:
        """The feedback at the parameters ``[P; theta]`` (``theta`` None: ``P`` is that whole
        vector): ``[w, lam_w, lam_g, max |e_lat|]`` of the new iterate (the layout of
        ``NLPProblem.step``); :meth:`stats` says whether it passed the KKT test."""
        pf = self._pf
        if theta is None:
            pf[:] = P
        else:
            n = P.size
            pf[:n] = P
            pf[n:] = theta
        if self.guess is None:
            out = np.full(2 * self.n_w + self.n_g + 1 + N_CHECK, np.nan)
            rc = 2
        else:
            rc = self._feedback(pf)
            out = self._out
        self._stats = _verdict(self.backend.problem, rc, out)
        return out[:1 - N_CHECK].copy()

    def stats(self) -> dict[str, Any]:
        """The verdict of the last feedback (``return_status``, ``success``, ``iter_count``)."""
        return self._stats

    # implementations
    def _prepare(self, w: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray, pf: np.ndarray) -> bool:
        raise NotImplementedError

    def _feedback(self, pf: np.ndarray) -> int:
        """Write the new iterate and its check into ``self._out``; returns the code of
        ``corridor_rti_feedback`` (0 solved, 1 not solved)."""
        raise NotImplementedError


class _PythonState(RTIState):
    """The split with CasADi functions; the feedback sets up and solves the QP with CasADi's DAQP
    interface (uncompiled path)."""

    def _prepare(self, w: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray, pf: np.ndarray) -> bool:
        b = self.backend
        try:
            outs = [np.asarray(o.full()) for o in b.lin(w, pf, lam_w, lam_g)]
        except Exception as exc:  # noqa: BLE001 - never raise mid-episode
            logger.warning("NMPC: real-time iteration preparation failed (%s)", exc)
            return False
        self._H, f0, self._At, c0, self._Hwp, self._Ap = outs
        self._f0, self._c0 = f0.ravel(), c0.ravel()
        if not all(np.all(np.isfinite(o)) for o in outs):
            return False
        try:  # as the compiled preparation, which factorises H: positive definite, or not prepared
            np.linalg.cholesky(self._H)
        except np.linalg.LinAlgError:
            return False
        return True

    def _feedback(self, pf: np.ndarray) -> int:
        b = self.backend
        w, lam_w, lam_g = self.guess  # type: ignore[misc]
        dp = pf - self.p_prepared
        f = self._f0 + self._Hwp @ dp
        c = self._c0 + self._Ap @ dp
        lbw, ubw, lbg, ubg = (np.asarray(v.full()).ravel() for v in b.bounds(pf[b.problem.n_p:]))
        sol = b.qp(h=self._H, g=f, a=self._At.T, lbx=lbw - w, ubx=ubw - w, lba=lbg - c, uba=ubg - c,
                   lam_x0=lam_w, lam_a0=lam_g)
        ok = bool(b.qp.stats().get("success", False))
        if ok:
            x = np.asarray(sol["x"].full()).ravel()
            lw = np.asarray(sol["lam_x"].full()).ravel()
            lg = np.asarray(sol["lam_a"].full()).ravel()
        else:
            x, lw, lg = np.zeros(self.n_w), lam_w, lam_g
        wn = w + x
        check = np.asarray(b.check(wn, pf, lw, lg).full()).ravel()
        self._out[:] = np.concatenate([wn, lw, lg, check])
        return 0 if ok else 1


class _CompiledState(RTIState):
    """The split in C (``controllers/templates/rti.c``): one solver state of the library."""

    def __init__(self, backend: RTIBackend) -> None:
        super().__init__(backend)
        lib = backend.library
        self._ptr = lib.corridor_rti_new()
        if not self._ptr:
            raise MemoryError("corridor_rti_new: out of memory")
        self._lib = lib
        self._bufs = [np.zeros(self.n_w), np.zeros(self.n_pf), np.zeros(self.n_w), np.zeros(max(self.n_g, 1))]
        self._prep_args = (self._ptr, *(a.ctypes.data for a in self._bufs))
        self._fb_args = (self._ptr, self._pf.ctypes.data, self._out.ctypes.data)

    def _prepare(self, w: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray, pf: np.ndarray) -> bool:
        bw, bp, blw, blg = self._bufs
        bw[:] = w
        bp[:] = pf
        blw[:] = lam_w
        blg[:self.n_g] = lam_g
        return int(self._lib.corridor_rti_prepare(*self._prep_args)) == 0

    def _feedback(self, pf: np.ndarray) -> int:
        return int(self._lib.corridor_rti_feedback(*self._fb_args))  # reads self._pf

    def qp_iterations(self) -> int:
        """DAQP's iterations in the last feedback."""
        return int(self._lib.corridor_rti_qp_iterations(self._ptr))

    def __del__(self) -> None:
        lib, ptr = getattr(self, "_lib", None), getattr(self, "_ptr", None)
        if lib is not None and ptr:
            try:
                lib.corridor_rti_free(ptr)
            except Exception:  # noqa: BLE001 - interpreter shutdown
                pass


class RTIBackend:
    """The split of one NLP: its functions (uncompiled) or its compiled library; solver states
    from :meth:`new_state`. ``compiled`` says which."""

    def __init__(self, problem: NLPProblem, library: Path | None = None) -> None:
        self.problem = problem
        self.n_pf = problem.n_p + len(problem.theta)
        self.library_path = library
        self.compiled = library is not None
        if library is not None:
            lib = ctypes.CDLL(str(library))
            lib.corridor_rti_new.restype = ctypes.c_void_p
            lib.corridor_rti_free.argtypes = [ctypes.c_void_p]
            lib.corridor_rti_prepare.restype = ctypes.c_int
            lib.corridor_rti_prepare.argtypes = [ctypes.c_void_p] * 5
            lib.corridor_rti_feedback.restype = ctypes.c_int
            lib.corridor_rti_feedback.argtypes = [ctypes.c_void_p] * 3
            lib.corridor_rti_qp_iterations.restype = ctypes.c_int
            lib.corridor_rti_qp_iterations.argtypes = [ctypes.c_void_p]
            self.library = lib
        else:
            self.lin, self.bounds, self.check = rti_functions(problem)
            H_sp = ca.Sparsity.dense(problem.n_w, problem.n_w)
            A_sp = ca.Sparsity.dense(problem.n_g, problem.n_w)
            self.qp = ca.conic("rti_qp", "daqp", {"h": H_sp, "a": A_sp},
                               {"error_on_fail": False, "print_time": False})

    def new_state(self) -> RTIState:
        """A new solver state (not prepared)."""
        return _CompiledState(self) if self.compiled else _PythonState(self)

    def __getstate__(self) -> dict[str, Any]:
        raise TypeError("an RTI backend is rebuilt with its NLPProblem, not pickled")


class RTIStep:
    """The full real-time iteration as ``NLPProblem.step``: the preparation at the call's own
    parameters, then the feedback (one SQP iteration's QP exactly); same calls as
    ``controllers.nlp.GeneratedStep``."""

    checked = True

    def __init__(self, backend: RTIBackend) -> None:
        self.backend = backend
        self._state = backend.new_state()

    @property
    def theta(self) -> np.ndarray:
        return self.backend.problem.theta

    @theta.setter
    def theta(self, value: np.ndarray) -> None:  # read from the problem at each call
        pass

    def parameters(self, P: np.ndarray) -> np.ndarray:
        """``[P; theta]`` with the problem's current ``theta``."""
        return np.concatenate([np.asarray(P, dtype=np.float64).ravel(), self.backend.problem.theta])

    def numpy(self, x0: np.ndarray, P: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray) -> np.ndarray:
        pf = self.parameters(P)
        self._state.prepare(x0.copy(), lam_x0.copy(), lam_g0.copy(), pf)
        return self._state.feedback(pf)

    def __call__(self, x0: Any, P: Any, lam_x0: Any, lam_g0: Any) -> Any:
        flat = [np.asarray(v, dtype=np.float64).ravel() for v in (x0, P, lam_x0, lam_g0)]
        return ca.DM(self.numpy(*flat))

    def stats(self) -> dict[str, Any]:
        return self._state.stats()


def render_templates(prob: NLPProblem, directory: Path, functions: tuple[ca.Function, ...]) -> list[Path]:
    """Write ``rti.h`` and ``rti.c`` for ``prob`` into ``directory`` (the templates with the
    NLP's dimensions and the work sizes of ``functions``); returns their paths."""
    values = {
        "n_w": prob.n_w, "n_g": prob.n_g, "n_pf": prob.n_p + len(prob.theta), "theta_offset": prob.n_p,
        "lin": FUNCTION_NAMES[0], "bounds": FUNCTION_NAMES[1], "check": FUNCTION_NAMES[2],
        "sz_arg": max(max(int(f.sz_arg()) for f in functions), 4),
        "sz_res": max(max(int(f.sz_res()) for f in functions), 6),
        "sz_iw": max(max(int(f.sz_iw()) for f in functions), 1),
        "sz_w": max(max(int(f.sz_w()) for f in functions), 1),
    }
    out = []
    for name in _TEMPLATES:
        path = Path(directory) / name
        path.write_text(codegen.render_template(TEMPLATE_DIRECTORY / name, values))
        out.append(path)
    return out


def generate_sources(prob: NLPProblem, directory: Path) -> list[Path]:
    """The C sources of the split of ``prob`` in ``directory``: the generated functions
    (``rti_functions.c``/``.h``) and the rendered templates; returns the ``.c`` files."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    functions = rti_functions(prob)
    cg = ca.CodeGenerator("rti_functions.c", {"with_header": True, "casadi_real": "double",
                                              "casadi_int": "long long int"})
    for f in functions:
        cg.add(f)
    cg.generate(str(directory) + os.sep)
    rendered = render_templates(prob, directory, functions)
    return [directory / "rti_functions.c", *[p for p in rendered if p.suffix == ".c"]]


def compiled_backend(prob: NLPProblem, path: Path, daqp_library: Path) -> tuple[RTIBackend, bool]:
    """The compiled split of ``prob``, loaded from ``path`` after its manifest check, or
    generated and compiled there (linked against the project's DAQP library ``daqp_library``);
    and whether it was built by this call."""
    s = prob.settings

    def build(target: Path) -> list[Path]:
        logger.warning("NMPC: generating and compiling the %s real-time iteration (preparation "
                       "and feedback; once per machine and CasADi version), cache %s", s.name,
                       target.parent)
        t0 = time.perf_counter()
        with build_directory(target.parent) as tmp:
            sources = generate_sources(prob, tmp)
            tmp_lib = tmp / target.name
            cmd = codegen.compile_command(sources[0], tmp_lib, s.solver.resolved_compiler,
                                          codegen.CODEGEN_FLAGS,
                                          (), (*sources[1:], Path(daqp_library)))
            codegen._run(cmd, target.name)
            os.replace(tmp_lib, target)
        logger.warning("NMPC: compiled the %s real-time iteration in %.1f s", s.name,
                       time.perf_counter() - t0)
        return []

    return load_or_build(path, build, lambda p: RTIBackend(prob, p))
