"""The step functions of an NMPC problem and its compiled artifacts.

:class:`StepCall` calls the CasADi step function (uncompiled, or linking compiled NLP functions)
through its buffer; :class:`GeneratedStep` calls the whole solver generated as C
(:mod:`controllers.codegen`) through ctypes. Every compiled path loads or builds its artifact
through the one load-or-build of the cache (:func:`controllers.cache.load_or_build`: the manifest
checked before anything is loaded, one builder per artifact across processes):
:func:`generated_step` (the generated solver, linking :func:`daqp_library`), :func:`saved_functions`
(the compiled NLP functions inside CasADi's ``sqpmethod``, ``generate="functions"``) and the
real-time iteration's split (``controllers.rti.compiled_backend``). :func:`cache_key` names them.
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
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from controllers import codegen
from controllers.cache import SUFFIX as CACHE_SUFFIX
from controllers.cache import build_directory, check_cache_dir, load_or_build
from controllers.hessian import BOUND_TOL, HESSIAN_AUGMENTATION

__all__ = ["StepCall", "GeneratedStep", "cache_key", "daqp_library", "generated_step", "saved_functions",
           "JIT_FLAGS", "JIT_MAX_INSTRUCTIONS", "CACHE_FORMAT"]

logger = logging.getLogger(__name__)

#: Optimisation flags of the compiled NLP functions (-O1: about 25 s of compiler time and 0.65 GB
#: for ``improved``; -O2/-O3 are about 7 % faster per step for twice the memory).
JIT_FLAGS = ("-O1",)
#: Largest NLP that is compiled, in operations of its first derivatives (the constraint Jacobian
#: and the objective gradient, ``NLPProblem.code_size``); the generated solver (with the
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
CACHE_FORMAT = 7


def read_only(values: Any) -> np.ndarray:
    """A read-only float64 copy of ``values``: runtime parameters ``theta`` are replaced, never
    written in place (an in-place write would not reach a generated solver's input buffer)."""
    out = np.array(values, dtype=np.float64)
    out.flags.writeable = False
    return out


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
    """The step function of an NLP called with ``(x0, P, lam_x0, lam_g0)``: the runtime
    parameters ``theta`` are appended to ``P``; ``stats()`` is the function's. The CasADi
    function itself is ``function`` (inputs ``x0, [P; theta], lam_x0, lam_g0``).

    Calling it returns a DM (as the CasADi function); :meth:`numpy` is the fast path the policy
    uses: the function's ``buffer()`` with persistent numpy inputs and output, no numpy <-> DM
    conversion per call. ``lock``: held around each call when the solver is not thread-safe
    (IPOPT: ``controllers.solvers.IPOPT_LOCK``).
    """

    def __init__(self, function: ca.Function, theta: np.ndarray,
                 lock: threading.Lock | None = None) -> None:
        self.function = function
        self.theta = theta
        self._buffer: Any = None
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
        from controllers.solvers import IPOPT_LOCK

        return {"function": self.function, "theta": self.theta, "_buffer": None,
                "_stats_from_buffer": False, "ipopt": self.lock is IPOPT_LOCK}

    def __setstate__(self, state: dict[str, Any]) -> None:
        from controllers.solvers import IPOPT_LOCK

        ipopt = state.pop("ipopt", False)
        self.__dict__.update(state)
        self.lock = IPOPT_LOCK if ipopt else None


class GeneratedStep:
    """The step function as one generated C function (:mod:`controllers.codegen`): the whole
    SQP iteration with DAQP, then max |e_lat,i| and the KKT check of the solution
    (:meth:`controllers.kkt.KKTCheck.checked`), called through ctypes. Same calls as
    :class:`StepCall`.

    Generated code reports no solver status, so :meth:`stats` is the verdict of the generated
    KKT check (``verdict``, :meth:`controllers.kkt.KKTCheck.verdict`): ``success`` when the
    solution meets the tolerance with IPOPT's scaling, ``iter_count`` 0 (not reported)."""

    checked = True

    def __init__(self, library: Path, theta: np.ndarray, problem: Any) -> None:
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
        self._theta = read_only(value)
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


# ---------------------------------------------------------------------- artifacts
def cache_key(prob: Any, nlp: dict[str, Any], extra: str = "") -> str:
    """sha256 of the NLP graph, its bounds (functions of theta), solver options (the settings
    and the CasADi options they give), CasADi version, machine, compiler, and ``extra`` (what
    else the artifact is built from)."""
    s = prob.settings
    h = hashlib.sha256()
    graph = ca.Function("nlp", [nlp["x"], nlp["p"]], [nlp["f"], nlp["g"]])
    bounds = ca.Function("bounds", [prob._theta], prob._bounds_sym)
    hessian = repr(BOUND_TOL)
    if s.solver.plugin == "sqpmethod" and s.solver.convexify:
        hessian += f" {HESSIAN_AUGMENTATION!r}"
    generated = s.solver.generate == "solver"
    # not in the artifact: the deadline; the hot start outside the generated solver nor the
    # termination and the preparation (loops of the policy around the artifact); DAQP's build
    # only in a generated solver
    solver = dataclasses.replace(s.solver, deadline_s=None, termination=None, preparation="auto",
                                 hot_start=s.solver.hot_start and generated,
                                 daqp=s.solver.daqp if generated else "project")
    flags = codegen.CODEGEN_FLAGS if generated else JIT_FLAGS
    hot = f"hot start {codegen.hot_start_signature()}" if solver.hot_start else "cold start"
    if generated and solver.daqp == "project":  # compiled into the library
        hot += f"; daqp {codegen.daqp_signature()}"
    if generated:
        hot += f"; threads {codegen.thread_signature()}"
    for part in (str(CACHE_FORMAT), ca.__version__, platform.machine(), platform.system(),
                 s.solver.resolved_compiler, " ".join(flags), repr(solver), hot, s.shooting,
                 repr(sorted(solver.casadi_options(s.shooting).items())), hessian,
                 graph.serialize(), bounds.serialize(), prob.lateral.serialize(), extra):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()[:24]


def daqp_library(prob: Any, root: Path) -> Path:
    """The project's DAQP as one shared library in the cache ``root``, built once (under its
    lock) and built again when it is missing or damaged (its manifest check); every generated
    solver of the cache links it."""
    cc = prob.settings.solver.resolved_compiler
    lib = root / codegen.daqp_library_name(cc)

    def build(target: Path) -> list[Path]:
        codegen.build_daqp_library(target, cc)
        return []

    load_or_build(lib, build, lambda p: ctypes.CDLL(str(p)))
    return lib


def generated_step(prob: Any, nlp: dict[str, Any]) -> tuple[GeneratedStep, Path, bool]:
    """The whole solver call as generated C (:class:`GeneratedStep`), loaded from the cache after
    its manifest check, or generated, compiled and stored; returns it, its file and whether this
    call built it. The uncompiled solver is built only to generate the C (``prob.solver``)."""
    s = prob.settings
    root = check_cache_dir()
    stem = f"nmpc_{s.solver.name}_gen_{cache_key(prob, nlp)}"
    path = root / f"{stem}{codegen.LIB_SUFFIX}"
    daqp_lib = None  # what the solver links: checked (and built) before the solver is loaded
    if s.solver.daqp == "project" and s.solver.resolve_qp_solver(s.shooting) == "daqp":
        daqp_lib = daqp_library(prob, root)

    def build(target: Path) -> list[Path]:
        prob.solver, plain = prob._make_step(nlp, {})
        _build_library(prob, target, prob.checked_step(plain), daqp_lib)
        return []

    step, built = load_or_build(path, build, lambda p: GeneratedStep(p, prob.theta, prob))
    return step, path, built


def _build_library(prob: Any, path: Path, checked: ca.Function, daqp_lib: Path | None) -> None:
    """Generate the C of ``checked`` and compile it into ``path`` (temporaries removed), linked
    against the project's DAQP library ``daqp_lib`` where it calls DAQP (None: CasADi's,
    ``daqp="casadi"``, or no DAQP)."""
    s = prob.settings
    # on the console even under a worker pool (a warning reaches stderr without any handler)
    logger.warning("NMPC: generating and compiling the %s %s solver (once per machine and "
                   "CasADi version; about 10-30 s), cache %s", s.name, s.solver.name, path.parent)
    t0 = time.perf_counter()
    with build_directory(path.parent) as tmp:
        src = codegen.generate_source(checked, tmp, hot_start=s.solver.hot_start)
        tmp_lib = tmp / path.name
        codegen.compile_library(src, tmp_lib, s.solver.resolved_compiler, daqp=s.solver.daqp,
                                daqp_library=daqp_lib)
        os.replace(tmp_lib, path)
    seconds = time.perf_counter() - t0
    logger.warning("NMPC: compiled the %s %s solver in %.1f s", s.name, s.solver.name, seconds)
    about = {"built_for": s.name, "solver": s.solver.name, "shooting": s.shooting,
             "horizon": prob.N, "casadi": ca.__version__, "compile_s": round(seconds, 1)}
    try:  # what the artifact is, for `corridor-nmpc cache info` (not read back as code)
        path.with_name(path.name + ".json").write_text(json.dumps(about) + "\n")
    except OSError:
        pass


def jit_options(prob: Any, directory: Path) -> dict[str, Any]:
    """CasADi JIT options: shell compiler, the shared libraries kept in the artifact's own
    directory and linked from the saved function (nothing is written when it is loaded)."""
    cc = prob.settings.solver.resolved_compiler
    return {"jit": True, "compiler": "shell", "jit_serialize": "link",
            "jit_options": {"compiler": cc, "linker": cc, "flags": list(JIT_FLAGS),
                            "verbose": False, "cleanup": False,
                            "directory": str(directory) + os.sep}}


def saved_functions(prob: Any, nlp: dict[str, Any]) -> tuple[StepCall, Path, bool]:
    """The step function linking compiled NLP functions (``generate="functions"``), loaded from
    the cache after its manifest check (the saved function and the libraries it links), or
    compiled and stored; returns it, its file and whether this call built it."""
    s = prob.settings
    root = check_cache_dir()
    # named by the mode and the key, not the variant: variants that differ only in runtime
    # parameters (the soft variants' penalty constants) share one artifact
    stem = f"nmpc_{s.solver.name}_{cache_key(prob, nlp)}"
    path = root / f"{stem}{CACHE_SUFFIX}"
    libdir = root / f"{stem}.d"

    def build(target: Path) -> list[Path]:  # the libraries the saved function links
        _build_artifact(prob, target, libdir, nlp)
        return sorted(libdir.glob(f"*{codegen.LIB_SUFFIX}"))

    def load(target: Path) -> ca.Function:
        try:
            return ca.Function.load(str(target))
        except Exception as exc:  # noqa: BLE001 - CasADi raises plain exceptions
            raise RuntimeError(str(exc)) from None

    fn, built = load_or_build(path, build, load, companions=(libdir,), pinned=True)
    if not built:
        prob.solver = None
    return StepCall(fn, prob.theta), path, built


def _build_artifact(prob: Any, path: Path, libdir: Path, nlp: dict[str, Any]) -> None:
    """Compile the step function's NLP functions into ``libdir`` (shared libraries and their C
    sources) and save the step function that links them as ``path`` (through a temporary name
    and a rename)."""
    s = prob.settings
    # on the console even under a worker pool (a warning reaches stderr without any handler)
    logger.warning("NMPC: compiling the %s %s solver (once per machine and CasADi version; "
                   "about 10-30 s), cache %s", s.name, s.solver.name, path.parent)
    t0 = time.perf_counter()
    shutil.rmtree(libdir, ignore_errors=True)
    libdir.mkdir(mode=0o700)
    jit = jit_options(prob, libdir)
    try:
        with build_directory(path.parent) as tmp, _working_directory(str(tmp)):
            # nlpsol writes some of its generated C files into the working directory
            prob.solver, fn = prob._make_step(nlp, jit)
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
