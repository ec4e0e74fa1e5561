"""The project's copy of DAQP (controllers/daqp): its QP setup skips the zero blocks of the
Hessian, and every result must be bitwise what CasADi's libdaqp (the same DAQP 0.5.1, unchanged)
returns: on random QPs with a dense Hessian, with a trailing diagonal block (the NMPC's slacks),
with couplings that end that block early, and with sparse constraint rows."""

from __future__ import annotations

import ctypes
import shutil

import numpy as np
import pytest

from controllers import codegen

needs_cc = pytest.mark.skipif(shutil.which("gcc") is None or not codegen.supported(),
                              reason="needs a C compiler (Linux)")

_F = ctypes.POINTER(ctypes.c_double)


class _Problem(ctypes.Structure):
    _fields_ = [("n", ctypes.c_int), ("m", ctypes.c_int), ("ms", ctypes.c_int),
                ("H", _F), ("f", _F), ("A", _F), ("bupper", _F), ("blower", _F),
                ("sense", ctypes.POINTER(ctypes.c_int))]


class _Result(ctypes.Structure):
    _fields_ = [("x", _F), ("lam", _F), ("fval", ctypes.c_double), ("soft_slack", ctypes.c_double),
                ("exitflag", ctypes.c_int), ("iter", ctypes.c_int), ("nodes", ctypes.c_int),
                ("solve_time", ctypes.c_double), ("setup_time", ctypes.c_double)]


@pytest.fixture(scope="module")
def libraries(tmp_path_factory):
    """CasADi's libdaqp and the project's DAQP compiled as a shared library (its flags)."""
    lib = tmp_path_factory.mktemp("daqp") / "libproject_daqp.so"
    codegen.build_daqp_library(lib)
    libs = {"project": ctypes.CDLL(str(lib)),
            "casadi": ctypes.CDLL(str(codegen.casadi_directory() / "libdaqp.so"))}
    for handle in libs.values():
        handle.daqp_quadprog.restype = None
        handle.daqp_quadprog.argtypes = [ctypes.POINTER(_Result), ctypes.POINTER(_Problem),
                                         ctypes.c_void_p]
    return libs


def _solve(lib, H, f, A, lower, upper, n_bounds):
    n, m = H.shape[0], lower.size
    arrays = [np.ascontiguousarray(a, dtype=np.float64) for a in (H, f, A, upper, lower)]
    sense = np.zeros(m, dtype=np.intc)
    x, lam = np.zeros(n), np.zeros(m)
    qp = _Problem(n, m, n_bounds, *(a.ctypes.data_as(_F) for a in arrays),
                  sense.ctypes.data_as(ctypes.POINTER(ctypes.c_int)))
    res = _Result(x.ctypes.data_as(_F), lam.ctypes.data_as(_F))
    lib.daqp_quadprog(ctypes.byref(res), ctypes.byref(qp), None)
    return res.exitflag, res.iter, res.fval, x, lam


def _qp(rng, n, nd, rows, coupling=False, a_zeros=0.5):
    """H = blockdiag(dense SPD nd x nd, positive diagonal), optionally one coupling into the
    diagonal block; constraint rows with exact zeros; box bounds on every variable."""
    B = rng.normal(size=(nd, nd))
    H = np.zeros((n, n))
    H[:nd, :nd] = B @ B.T + 0.1 * np.eye(nd)
    H[range(nd, n), range(nd, n)] = rng.uniform(0.5, 5.0, n - nd)
    if coupling and nd < n:
        i, j = int(rng.integers(0, nd)), int(rng.integers(nd, n))
        H[i, j] = H[j, i] = 0.01
    A = rng.normal(size=(rows, n)) * (rng.random((rows, n)) > a_zeros)
    f = rng.normal(size=n) * 3.0
    lower = np.concatenate([-rng.uniform(0.2, 2.0, n), -rng.uniform(0.0, 1.0, rows)])
    upper = np.concatenate([rng.uniform(0.2, 2.0, n), rng.uniform(0.0, 1.0, rows)])
    return H, f, A, lower, upper


@needs_cc
@pytest.mark.parametrize("seed", range(6))
def test_the_projects_daqp_returns_casadis_results_bitwise(libraries, seed):
    rng = np.random.default_rng(seed)
    active = 0
    # (n, dense block, rows, coupling): blocks of slacks, none (12, 12: only A's zeros to
    # skip), a coupling that ends the block early, a 2 x 2 dense block
    for n, nd, rows, coupling in [(12, 8, 8, False), (12, 12, 6, False), (30, 20, 20, False),
                                  (30, 20, 20, True), (9, 2, 5, False), (25, 10, 30, True)]:
        H, f, A, lower, upper = _qp(rng, n, nd, rows, coupling)
        ours = _solve(libraries["project"], H, f, A, lower, upper, n)
        ref = _solve(libraries["casadi"], H, f, A, lower, upper, n)
        assert ours[:2] == ref[:2]  # exit flag, iterations
        assert np.float64(ours[2]).tobytes() == np.float64(ref[2]).tobytes()
        assert ours[3].tobytes() == ref[3].tobytes() and ours[4].tobytes() == ref[4].tobytes()
        assert ref[0] == 1 and np.all(np.isfinite(ref[3]))  # solved: not a trivial agreement
        active += int(np.count_nonzero(ref[4]))
    assert active > 0  # some bounds and rows were active


@needs_cc
def test_a_nonconvex_hessian_is_refused_by_both(libraries):
    rng = np.random.default_rng(0)
    H, f, A, lower, upper = _qp(rng, 10, 6, 4)
    H[8, 8] = -1.0  # in the diagonal block
    flags = {k: _solve(lib, H, f, A, lower, upper, 10)[0] for k, lib in libraries.items()}
    assert flags["project"] == flags["casadi"] < 0


def test_the_daqp_files_are_upstreams_and_the_patch_applies(tmp_path):
    """The copy holds upstream DAQP 0.5.1's files unmodified (their digests) and the project's
    change as a patch that applies exactly; a file that differs from upstream's refuses it."""
    import hashlib

    digests = codegen.upstream_daqp_digests()
    assert "src/utils.c" in digests and "include/daqp/api.h" in digests
    shipped = sorted(p.relative_to(codegen.DAQP_DIRECTORY).as_posix()
                     for p in codegen.DAQP_DIRECTORY.rglob("*") if p.suffix in (".c", ".h"))
    assert shipped == sorted(digests)
    for name, digest in digests.items():
        assert hashlib.sha256((codegen.DAQP_DIRECTORY / name).read_bytes()).hexdigest() == digest, name
    sources = codegen.daqp_sources(tmp_path)
    patched = (tmp_path / "src" / "utils.c").read_text()
    upstream = (codegen.DAQP_DIRECTORY / "src" / "utils.c").read_text()
    assert patched != upstream and "corridor-nmpc" in patched and "corridor-nmpc" not in upstream
    upstream_sources = (codegen.DAQP_DIRECTORY / "src").glob("*.c")
    assert sorted(p.name for p in sources) == sorted(p.name for p in upstream_sources)
    patch = (codegen.DAQP_DIRECTORY / "patches" / codegen.DAQP_PATCHES[0]).read_text()
    removed = next(line[1:] for line in patch.splitlines(keepends=True)
                   if line.startswith("-") and not line.startswith("---") and ";" in line)
    with pytest.raises(ValueError, match="does not apply"):  # a line the patch removes differs
        codegen.apply_patch(upstream.replace(removed, removed.replace(";", " ;"), 1), patch)
    with pytest.raises(ValueError, match="does not apply"):
        codegen.apply_patch(patched, patch)  # already applied


def test_apply_patch_handles_additions_removals_and_the_end_of_file():
    text = "a\nb\nc\nd\n"
    patch = ("--- a/x\n+++ b/x\n@@ -1,2 +1,3 @@\n a\n+a2\n b\n"
             "@@ -4 +5,2 @@\n-d\n+e\n+f\n\\ No newline at end of file\n")
    assert codegen.apply_patch(text, patch) == "a\na2\nb\nc\ne\nf"
    with pytest.raises(ValueError, match="no hunk"):
        codegen.apply_patch(text, "--- a/x\n+++ b/x\n")
