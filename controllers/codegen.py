"""Generated C for a whole solver call, and its ctypes binding.

CasADi generates C for a function that calls ``sqpmethod`` with the ``daqp`` QP solver: the SQP
iterations, the line search, the QP solver's setup and the NLP's derivatives in one C function.
This module writes that source (:func:`generate_source`), compiles it into a shared library
together with the project's copy of DAQP 0.5.1 (CasADi's version; ``controllers/daqp``, whose
setup skips the zero blocks of the QP's Hessian and gives bitwise DAQP's numbers), or linked
against the DAQP library that ships with CasADi (:func:`compile_library`), and calls it
through ctypes with persistent numpy buffers (:class:`GeneratedFunction`): one C call per solve,
no CasADi function-call machinery and no numpy <-> DM conversion.

The generated code returns no solver status (neither the iteration limit nor a failed QP is
reported), so the functions generated here carry their own KKT check as extra outputs
(``controllers.nlp.NLPProblem.checked_step``); the policy decides success from it.

DAQP is hot-started (:func:`hot_start_daqp`, on by default): CasADi's generated call starts every
QP from an empty working set, though the SQP hands it a dual guess (at a step's first iteration the
shifted multipliers of the previous step); the patched call marks the bounds and rows that guess has
active as DAQP's initial working set, and solves from the empty one again when that set is
overdetermined or the solve does not end optimal.

Threads (:func:`thread_local_memory`, applied to every generated source): CasADi's generated code
keeps the working memory of the solver and of its QP solver in static arrays with
``CASADI_MAX_NUM_THREADS`` (1) slots, handed out by ``*_checkout`` functions without a lock, and
ctypes releases the GIL during the call: two threads in one library took the same slot (wrong
results) or found none (the call returned 1). The patched source declares those arrays and their
counters thread-local, so each thread has its own slots and calls from several threads run in
parallel; the rest of each call's memory is the caller's (:class:`GeneratedFunction`'s buffers).
Where the patch does not apply (another CasADi's code), :class:`GeneratedFunction` holds a lock of
its library around each call instead.

The library is loaded with ``ctypes`` only (never also through ``casadi.external`` in the same
process).
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import hashlib
import logging
import os
import platform
import re
import string
import subprocess
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

from controllers.cache import DAQP_LIBRARY_PREFIX
from controllers.solvers import DAQP_BUILDS

__all__ = ["CODEGEN_FLAGS", "DAQP_DIRECTORY", "DAQP_FLAGS", "DAQP_PATCHES", "LIB_SUFFIX", "apply_patch",
           "daqp_sources", "upstream_daqp_digests", "render_template",
           "build_daqp_library", "calls_daqp", "casadi_directory", "compile_command",
           "compile_daqp_objects", "compile_library", "daqp_commands", "daqp_library_name",
           "daqp_signature",
           "generate_source", "GeneratedFunction", "hot_start_daqp", "hot_start_signature",
           "supported", "thread_local_memory", "thread_signature", "THREAD_SAFE_MARK"]

logger = logging.getLogger(__name__)

#: The CasADi versions whose generated C the patches here (:func:`thread_local_memory`,
#: :func:`hot_start_daqp`) are tested on; pyproject.toml pins CasADi to them.
CASADI_VERSIONS = ("3.8.2",)
#: Optimisation flags of the generated solvers: -O1 compiles ``improved`` in about 21 s (quiet
#: 2-core machine) with 0.7 GB of compiler memory; -O3 needs about twice the memory.
CODEGEN_FLAGS = ("-O1",)
#: Suffix of a compiled solver library.
LIB_SUFFIX = ".so"
#: The project's copy of DAQP (``src/``, headers in ``include/daqp``; its README says what differs).
DAQP_DIRECTORY = Path(__file__).resolve().parent / "daqp"
#: The C the project writes (hot start, the real-time iteration), as template files.
TEMPLATE_DIRECTORY = Path(__file__).resolve().parent / "templates"
#: Flags of the DAQP sources: -O3 vectorises the contiguous loops of its setup;
#: ``-ffp-contract=off`` keeps every product and sum separately rounded (no fused multiply-add,
#: which some targets contract by default): the rounding of a build of DAQP without fused
#: multiply-add, which is what CasADi's ``libdaqp`` is on x86-64.
DAQP_FLAGS = ("-O3", "-ffp-contract=off")
#: Bump when the DAQP library's build or its cache entry changes (2: with a manifest).
_DAQP_LIBRARY_FORMAT = 2
#: What a source that calls DAQP includes (CasADi's generated DAQP interface).
_DAQP_INCLUDE = "#include <daqp/api.h>"


class _Template(string.Template):
    """The project's C, Makefile and README templates: only ``@{name}`` is a placeholder (``$``
    and ``@`` alone are the Makefiles', ``%`` the format strings')."""

    delimiter = "@"
    pattern = r"@(?:(?P<escaped>(?!))|(?P<named>(?!))|\{(?P<braced>[_a-z][_a-z0-9]*)\}|(?P<invalid>(?!)))"


def render_template(path: Path, values: dict[str, Any]) -> str:
    """The text of the template file ``path`` with its ``@{name}`` placeholders replaced by
    ``values`` (KeyError naming a missing one)."""
    return _Template(Path(path).read_text()).substitute(values)


def supported() -> bool:
    """True where the generated solvers are built (ELF shared libraries: Linux)."""
    return sys.platform.startswith("linux")


def casadi_directory() -> Path:
    """The installed CasADi package: its ``include/`` (with ``daqp/``) and ``libdaqp``."""
    return Path(ca.__file__).resolve().parent


def generate_source(function: ca.Function, directory: Path, name: str | None = None,
                    hot_start: bool = True) -> Path:
    """Write the C source (and header) of ``function`` into ``directory``; returns the ``.c``.

    The file is named ``name`` + ``.c`` (default ``<function name>_gen.c``); the function keeps
    its own name as C symbol. ``hot_start``: patch DAQP's calls (:func:`hot_start_daqp`) when the
    source has them."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    stem = name or f"{function.name()}_gen"
    cg = ca.CodeGenerator(f"{stem}.c", {"with_header": True, "casadi_real": "double",
                                         "casadi_int": "long long int"})
    cg.add(function)
    cg.generate(str(directory) + os.sep)
    source = directory / f"{stem}.c"
    text = source.read_text()
    try:
        text = thread_local_memory(text)
    except ValueError as exc:
        logger.warning("NMPC: the generated solver's memory stays static (%s): its calls are "
                       "serialised by a lock", exc)
    if hot_start and _DAQP_SOLVE in text:
        try:
            text = hot_start_daqp(text)
        except ValueError as exc:
            logger.warning("NMPC: DAQP keeps its cold start (%s)", exc)
    source.write_text(text)
    return source


#: A line of the patched source: a library built from it may be called from several threads
#: (``GeneratedFunction`` looks for its symbol).
THREAD_SAFE_MARK = "corridor_thread_local_memory"
# CasADi 3.8's static working memory of a function with memory (casadi/core/code_generator.cpp),
# four declarations per such function; nothing else in the generated code is static and mutable
_MEMORY_DECLARATIONS = (
    re.compile(r"^static int (casadi_f\d+)_mem_counter = 0;$", re.M),
    re.compile(r"^static int (casadi_f\d+)_unused_stack_counter = -1;$", re.M),
    re.compile(r"^static int (casadi_f\d+)_unused_stack\[CASADI_MAX_NUM_THREADS\];$", re.M),
    re.compile(r"^static struct \w+ (casadi_f\d+)_mem\[CASADI_MAX_NUM_THREADS\];$", re.M),
)
_REF_COUNTER = re.compile(r"^static int casadi_f\d+_ref_counter = 0;$", re.M)
# any other file-scope static that is not const data or a function
_OTHER_STATIC = re.compile(r"^static (?!const\b)(?!CORRIDOR_THREAD_LOCAL\b)[^(=]*(=|;)", re.M)
_MAX_THREADS = "#ifndef CASADI_MAX_NUM_THREADS\n#define CASADI_MAX_NUM_THREADS 1\n#endif\n"
_THREAD_LOCAL_HEADER = """
/* corridor-nmpc: the working memory of the functions with memory (the solver's, the QP
   solver's) is per thread: each thread checks out its own slots, so calls from several threads
   do not share them. -DCORRIDOR_THREAD_LOCAL= gives CasADi's process-wide static memory. */
#ifndef CORRIDOR_THREAD_LOCAL
#define CORRIDOR_THREAD_LOCAL _Thread_local
#endif
int corridor_thread_local_memory(void) { return 1; }
"""


def thread_signature() -> str:
    """A digest of the thread-local memory patch (part of the cache key of the generated solvers)."""
    parts = [r.pattern for r in _MEMORY_DECLARATIONS] + [_THREAD_LOCAL_HEADER]
    return hashlib.sha256("\0".join(parts).encode()).hexdigest()[:16]


def thread_local_memory(source: str) -> str:
    """``source`` (CasADi-generated C) with the static working memory of its functions with
    memory made thread-local (module doc); ValueError when the code is not the form this patch
    knows (another CasADi version, or another static it does not handle)."""
    names = [sorted(m.group(1) for m in r.finditer(source)) for r in _MEMORY_DECLARATIONS]
    if any(n != names[0] for n in names[1:]):
        raise ValueError("the generated memory declarations differ from CasADi 3.8's")
    if source.count(_MAX_THREADS) != 1:
        raise ValueError("no CASADI_MAX_NUM_THREADS default in the generated code")
    for r in _MEMORY_DECLARATIONS:
        source = r.sub(lambda m: m.group(0).replace("static ", "static CORRIDOR_THREAD_LOCAL ", 1), source)
    rest = _REF_COUNTER.sub("", source)
    other = _OTHER_STATIC.search(rest)
    if other is not None:
        raise ValueError(f"a static the patch does not handle: {other.group(0)[:60]!r}")
    at = source.index(_MAX_THREADS) + len(_MAX_THREADS)
    return source[:at] + _THREAD_LOCAL_HEADER + source[at:]


# CasADi 3.8's generated DAQP call (casadi/core/runtime/casadi_daqp.hpp), the lines the hot start
# replaces; each must occur exactly once.
_DAQP_SOLVE = "int casadi_daqp_solve("
_COLD_BOUNDS = "    d->daqp.sense[i] = d_qp->lbx[i]==d_qp->ubx[i] ? 5 : 0;\n"
_COLD_ROWS = "    d->daqp.sense[p_qp->nx+i] = d_qp->lba[i]==d_qp->uba[i] ? 5 : 0;\n"
_SETUP = "  flag = setup_daqp(&d->daqp,&d->work,&(d->res.setup_time));\n  if (flag<0) return 1;\n"
_SOLVE = "  daqp_solve(&d->res,&d->work);\n"


#: The C the hot start puts into CasADi's generated DAQP call (controllers/templates): helpers
#: before the call, the setup and the solve in place of CasADi's.
_HOT_TEMPLATES = ("hot_start_helpers.c", "hot_start_setup.c", "hot_start_solve.c")


def _hot_start_code() -> tuple[str, str, str]:
    return tuple((TEMPLATE_DIRECTORY / name).read_text() for name in _HOT_TEMPLATES)  # type: ignore[return-value]


def hot_start_signature() -> str:
    """A digest of the hot-start patch (part of the cache key of the generated solvers)."""
    return hashlib.sha256("\0".join(_hot_start_code()).encode()).hexdigest()[:16]


def hot_start_daqp(source: str) -> str:
    """``source`` (CasADi-generated C with its DAQP call) with DAQP hot-started from the QP's
    dual guess (module doc); ValueError when the generated call is not the one this patch knows
    (another CasADi version): the caller keeps the cold start."""
    for part in (_DAQP_SOLVE, _COLD_BOUNDS, _COLD_ROWS, _SETUP, _SOLVE):
        if source.count(part) != 1:
            raise ValueError(f"the generated DAQP call differs from CasADi 3.8's at {part.strip()[:40]!r}")
    source = source.replace(_COLD_BOUNDS, "    d->daqp.sense[i] = d_qp->lbx[i]==d_qp->ubx[i] ? 5 : "
                                          "corridor_hot_sense(d_qp->lam_x0, d_qp->lbx, d_qp->ubx, i);\n")
    source = source.replace(_COLD_ROWS, "    d->daqp.sense[p_qp->nx+i] = d_qp->lba[i]==d_qp->uba[i] ? 5 : "
                                        "corridor_hot_sense(d_qp->lam_a0, d_qp->lba, d_qp->uba, i);\n")
    helpers, setup, solve = _hot_start_code()
    source = source.replace(_SETUP, setup).replace(_SOLVE, solve)
    i = source.index(_DAQP_SOLVE)
    return source[:i] + helpers + source[i:]


#: The patches of the project's DAQP against upstream DAQP 0.5.1 (``controllers/daqp``: upstream's
#: files unmodified, their digests in ``UPSTREAM.sha256``), applied in this order by
#: :func:`daqp_sources`.
DAQP_PATCHES = ("skip_zero_blocks.patch",)


def apply_patch(text: str, patch: str) -> str:
    """``text`` with the unified diff ``patch`` (of one file) applied, every hunk's context and
    removed lines matched exactly (no fuzz, no offset); ValueError naming the hunk otherwise. The
    project's own applier: no ``patch`` tool is needed on a user's machine."""
    lines = text.splitlines(keepends=True)
    body = patch.splitlines(keepends=True)
    out: list[str] = []
    pos = 0
    header = re.compile(r"^@@ -(\d+)(?:,(\d+))? \+\d+(?:,\d+)? @@")
    k = 0
    while k < len(body) and not body[k].startswith("@@"):
        k += 1
    if k == len(body):
        raise ValueError("the patch has no hunk")
    while k < len(body):
        m = header.match(body[k])
        if m is None:
            raise ValueError(f"patch line {k + 1}: not a hunk header: {body[k].rstrip()!r}")
        old_start, old_len = int(m.group(1)), int(m.group(2) or 1)
        k += 1
        expected, new = [], []
        tag = ""
        while k < len(body) and not body[k].startswith("@@"):
            line = body[k]
            k += 1
            if line.startswith("\\"):  # "\ No newline at end of file": the previous line's side
                for seq in ((expected,) if tag == "-" else (new,) if tag == "+" else (expected, new)):
                    if seq and seq[-1].endswith("\n"):
                        seq[-1] = seq[-1][:-1]
                continue
            tag, rest = line[:1], line[1:]
            if tag in (" ", "-"):
                expected.append(rest)
            if tag in (" ", "+"):
                new.append(rest)
            if tag not in (" ", "-", "+"):
                raise ValueError(f"patch line {k}: not a hunk line: {line.rstrip()!r}")
        start = old_start - 1 if old_len else old_start
        if len(expected) != old_len or start < pos or lines[start:start + old_len] != expected:
            raise ValueError(f"hunk at line {old_start} does not apply: the file differs from the "
                             "one the patch was made against")
        out += lines[pos:start]
        out += new
        pos = start + old_len
    return "".join(out + lines[pos:])


def upstream_daqp_digests() -> dict[str, str]:
    """Upstream DAQP 0.5.1's files (path relative to ``controllers/daqp``) and their SHA-256,
    as ``UPSTREAM.sha256`` lists them."""
    out = {}
    for line in (DAQP_DIRECTORY / "UPSTREAM.sha256").read_text().splitlines():
        if line.strip():
            digest, name = line.split(maxsplit=1)
            out[name.strip()] = digest
    return out


def daqp_sources(directory: Path) -> list[Path]:
    """Write the project's DAQP sources into ``directory/src``: upstream's, with
    :data:`DAQP_PATCHES` applied (:func:`apply_patch`; ValueError when one does not apply);
    returns the ``.c`` files. The headers stay upstream's (``DAQP_DIRECTORY/include``)."""
    src = Path(directory) / "src"
    src.mkdir(parents=True, exist_ok=True)
    texts = {p.name: p.read_text() for p in sorted((DAQP_DIRECTORY / "src").glob("*.c"))}
    for name in DAQP_PATCHES:
        patch = (DAQP_DIRECTORY / "patches" / name).read_text()
        target = re.search(r"^\+\+\+ b/src/(\S+)", patch, re.M)
        if target is None or target.group(1) not in texts:
            raise ValueError(f"patch {name}: no source file of DAQP it applies to")
        try:
            texts[target.group(1)] = apply_patch(texts[target.group(1)], patch)
        except ValueError as exc:
            raise ValueError(f"patch {name}: {exc}") from None
    out = []
    for name, text in texts.items():
        path = src / name
        path.write_text(text)
        out.append(path)
    return out


@functools.cache
def daqp_signature() -> str:
    """A digest of the project's DAQP: upstream's sources, the patches and :data:`DAQP_FLAGS`
    (part of the cache key of the generated solvers compiled with them; read once per process)."""
    h = hashlib.sha256(" ".join(DAQP_FLAGS).encode())
    paths = sorted(p for p in DAQP_DIRECTORY.rglob("*") if p.suffix in (".c", ".h"))
    paths += [DAQP_DIRECTORY / "patches" / name for name in DAQP_PATCHES]
    for path in paths:
        h.update(path.relative_to(DAQP_DIRECTORY).as_posix().encode() + b"\0")
        h.update(path.read_bytes())
    return h.hexdigest()[:16]


def calls_daqp(source: Path) -> bool:
    """True when the generated C ``source`` calls DAQP (CasADi's DAQP interface)."""
    return _DAQP_INCLUDE in Path(source).read_text()


def daqp_commands(directory: Path, compiler: str = "gcc") -> tuple[list[list[str]], tuple[Path, ...]]:
    """The commands that compile the project's DAQP sources (written, patched, into
    ``directory``: :func:`daqp_sources`) into object files in ``directory``, and those files."""
    commands, objects = [], []
    for src in daqp_sources(directory):
        obj = Path(directory) / f"daqp_{src.stem}.o"
        commands.append([compiler, *DAQP_FLAGS, "-fPIC", "-c", str(src),
                         f"-I{DAQP_DIRECTORY / 'include' / 'daqp'}", "-o", str(obj)])
        objects.append(obj)
    return commands, tuple(objects)


def compile_daqp_objects(directory: Path, compiler: str = "gcc") -> tuple[Path, ...]:
    """Compile the project's DAQP sources into object files in ``directory``
    (:func:`daqp_commands`); returns those files."""
    commands, objects = daqp_commands(directory, compiler)
    for cmd, obj in zip(commands, objects, strict=True):
        _run(cmd, obj.name)
    return objects


@contextlib.contextmanager
def _daqp_objects(parent: Path, compiler: str) -> Iterator[tuple[Path, ...]]:
    """The project's DAQP compiled into object files in a temporary directory under ``parent``
    (:func:`compile_daqp_objects`), removed on exit."""
    with tempfile.TemporaryDirectory(prefix="build-daqp-", dir=parent) as tmp:
        yield compile_daqp_objects(Path(tmp), compiler)


def daqp_library_name(compiler: str = "gcc") -> str:
    """File name of the shared library of the project's DAQP built by ``compiler``
    (:func:`build_daqp_library`; a digest of the sources, the flags, the compiler and the
    machine in the name, as in the solvers' cache key)."""
    key = f"{daqp_signature()} {compiler} {platform.machine()} {platform.system()} {_DAQP_LIBRARY_FORMAT}"
    digest = hashlib.sha256(key.encode()).hexdigest()[:16]
    return f"{DAQP_LIBRARY_PREFIX}{digest}{LIB_SUFFIX}"


def build_daqp_library(library: Path, compiler: str = "gcc") -> None:
    """Compile the project's DAQP into the shared library ``library`` (its soname is its file
    name; the object files in a temporary directory next to it, removed). The generated solvers
    of one cache link this one library (:func:`compile_library`), so a process that runs several
    of them holds one copy of DAQP's code, as with CasADi's ``libdaqp``."""
    library = Path(library)
    with _daqp_objects(library.parent, compiler) as objects:
        tmp_lib = objects[0].parent / library.name
        _run([compiler, "-shared", f"-Wl,-soname,{library.name}", *map(str, objects), "-lm",
              "-o", str(tmp_lib)], library.name)
        os.replace(tmp_lib, library)


def compile_command(source: Path, library: Path, compiler: str = "gcc",
                    flags: tuple[str, ...] = CODEGEN_FLAGS,
                    libraries: tuple[str, ...] = ("daqp",), objects: tuple[Path, ...] = ()
                    ) -> list[str]:
    """The compiler command that builds ``library`` from ``source`` and ``objects``, linked
    against ``libraries`` of CasADi's package (DAQP; e.g. also ``hpipm`` and ``blasfeo`` for a
    solver generated with HPIPM). With ``objects`` (the project's DAQP: its object files,
    :func:`daqp_commands`, or its shared library, :func:`build_daqp_library`, found next to
    ``library`` when loaded) the headers are the project's copy's."""
    cdir = casadi_directory()
    # the project's DAQP headers first (<daqp/api.h>), CasADi's for the other QP solvers
    include = [f"-I{DAQP_DIRECTORY / 'include'}"] if objects else []
    include.append(f"-I{cdir / 'include'}")
    link = [f"-L{cdir}", *(f"-l{name}" for name in libraries), f"-Wl,-rpath,{cdir}"] if libraries else []
    if any(Path(o).suffix == LIB_SUFFIX for o in objects):
        link.append("-Wl,-rpath,$ORIGIN")
    return [compiler, *flags, "-fPIC", "-shared", str(source), *include,
            *(str(o) for o in objects), *link, "-lm", "-o", str(library)]


def _run(cmd: list[str], what: str) -> None:
    proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling {what} failed ({proc.returncode}): "
                           f"{(proc.stderr or proc.stdout).strip()[:2000]}")


def compile_library(source: Path, library: Path, compiler: str = "gcc",
                    flags: tuple[str, ...] = CODEGEN_FLAGS,
                    libraries: tuple[str, ...] = ("daqp",), daqp: str = "project",
                    daqp_library: Path | None = None) -> None:
    """Compile ``source`` into the shared library ``library`` (:func:`compile_command`).

    ``daqp="project"`` (default): a source that calls DAQP gets the project's DAQP instead of
    CasADi's ``libdaqp`` in ``libraries``: linked against ``daqp_library`` (built by
    :func:`build_daqp_library`; ``library`` must then be loaded from that library's directory),
    or, without it, compiled in (object files in a temporary directory next to ``library``).
    ``"casadi"``: linked against ``libraries`` as given. ValueError for another ``daqp``;
    RuntimeError with the compiler's message on failure."""
    if daqp not in DAQP_BUILDS:
        raise ValueError(f"daqp must be one of {DAQP_BUILDS}, got {daqp!r}")
    what = Path(source).name
    if daqp == "casadi" or not calls_daqp(source):
        _run(compile_command(source, library, compiler, flags, libraries), what)
        return
    libraries = tuple(name for name in libraries if name != "daqp")
    if daqp_library is not None:
        _run(compile_command(source, library, compiler, flags, libraries, (Path(daqp_library),)), what)
        return
    # DAQP compiled in: its object files in a directory of this build, removed afterwards
    with _daqp_objects(Path(library).parent, compiler) as objects:
        _run(compile_command(source, library, compiler, flags, libraries, objects), what)


#: Serialises what the generated code's reference counts and checkouts do at load and unload
#: (they are not atomic, and ctypes releases the GIL during each call).
_LOAD_LOCK = threading.Lock()
#: One lock per library whose memory is static (no thread-local patch): held around each call.
_CALL_LOCKS: dict[str, threading.Lock] = {}


class GeneratedFunction:
    """A generated CasADi function in a shared library, called through ctypes.

    Dense inputs and outputs live in persistent numpy arrays (``inputs``, ``outputs``); a call
    reads the inputs and writes the outputs in place and returns the C function's return code
    (0: no error). The working arrays are this object's own; the library's internal working
    memory is per thread where the library was built with :func:`thread_local_memory`
    (``thread_safe``), otherwise a lock of the library is held around each call. One object is
    called by one thread at a time (its buffers are its own)."""

    def __init__(self, library: str | Path, name: str) -> None:
        self.library = Path(library)
        self.name = name
        lib = ctypes.CDLL(str(self.library))
        cint = ctypes.c_longlong
        self._lib = lib
        n_in = lib[f"{name}_n_in"]
        n_out = lib[f"{name}_n_out"]
        for f in (n_in, n_out):
            f.restype = cint
        sp_in = lib[f"{name}_sparsity_in"]
        sp_out = lib[f"{name}_sparsity_out"]
        for f in (sp_in, sp_out):
            f.restype = ctypes.POINTER(cint)
            f.argtypes = [cint]

        def nnz(sp: Any) -> int:
            nrow, ncol = int(sp[0]), int(sp[1])
            if int(sp[2]) == 1:  # CasADi's compressed form of a dense pattern: [nrow, ncol, 1]
                return nrow * ncol
            return int(sp[2 + ncol])  # colind[ncol]

        sizes = [cint() for _ in range(4)]
        lib[f"{name}_work"](*[ctypes.byref(s) for s in sizes])
        sz_arg, sz_res, sz_iw, sz_w = (int(s.value) for s in sizes)
        self.inputs = [np.zeros(nnz(sp_in(i))) for i in range(int(n_in()))]
        self.outputs = [np.zeros(nnz(sp_out(i))) for i in range(int(n_out()))]
        self._iw = np.zeros(max(sz_iw, 1), dtype=np.int64)
        self._w = np.zeros(max(sz_w, 1))
        self._arg = (ctypes.c_void_p * max(sz_arg, 1))()
        self._res = (ctypes.c_void_p * max(sz_res, 1))()
        for i, a in enumerate(self.inputs):
            self._arg[i] = a.ctypes.data
        for i, r in enumerate(self.outputs):
            self._res[i] = r.ctypes.data
        #: True when the library keeps its internal working memory per thread.
        self.thread_safe = hasattr(lib, THREAD_SAFE_MARK)
        checkout = lib[f"{name}_checkout"]
        checkout.restype = ctypes.c_int
        with _LOAD_LOCK:
            lib[f"{name}_incref"]()
            self._mem = int(checkout())
            self._lock = None if self.thread_safe else _CALL_LOCKS.setdefault(
                str(self.library.resolve()), threading.Lock())
        if self._mem < 0:
            with _LOAD_LOCK:
                lib[f"{name}_decref"]()
            self._lib = None
            raise OSError(f"{self.library.name}: no free working memory for {name}")
        call = lib[name]
        call.restype = ctypes.c_int
        call.argtypes = [ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p, ctypes.c_void_p,
                         ctypes.c_int]
        self._call = call
        self._call_args = (ctypes.addressof(self._arg), ctypes.addressof(self._res),
                           self._iw.ctypes.data, self._w.ctypes.data, self._mem)

    def __call__(self) -> int:
        """Evaluate with the current ``inputs``; returns the C return code."""
        if self._lock is None:
            return int(self._call(*self._call_args))
        with self._lock:
            return int(self._call(*self._call_args))

    def __del__(self) -> None:
        lib = getattr(self, "_lib", None)
        if lib is None:
            return
        try:
            with _LOAD_LOCK:
                lib[f"{self.name}_release"](self._mem)
                lib[f"{self.name}_decref"]()
        except Exception:  # noqa: BLE001 - interpreter shutdown
            pass
