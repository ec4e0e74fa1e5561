"""The generated whole solver (controllers.codegen, GeneratedStep) and ``corridor-nmpc export-c``:
the same closed loop as CasADi's sqpmethod, a status from the generated KKT check, and an
exported C solver that builds without Python and replays a recorded episode to 1e-6 N m."""

from __future__ import annotations

import shutil
import subprocess

import gymnasium as gym
import numpy as np
import pytest
from test_nmpc_compiled import params_vector  # the NLP's parameter vector at the env's state

import corridor_env  # noqa: F401
from controllers import codegen
from controllers.cache import cache_entries, cache_libraries
from controllers.nlp import CACHE_ENV, GeneratedStep
from controllers.nmpc import NMPCPolicy
from controllers.rti import RTIStep
from controllers.solvers import SolverOptions

HORIZON = 4  # a small NLP: generated and compiled in seconds
needs_cc = pytest.mark.skipif(shutil.which("gcc") is None or shutil.which("make") is None,
                              reason="needs a C compiler and make")


@pytest.fixture(scope="module")
def shared_cache(tmp_path_factory):
    """One cache for the tests that only use compiled solvers (each artifact compiled once)."""
    return tmp_path_factory.mktemp("cache")


def closed_loop(policy: NMPCPolicy, scenario: str = "recovery_line", steps: int = 80, **reset):
    env = gym.make("CorridorTracking-v0", scenario=scenario)
    obs, _ = env.reset(seed=0, options=reset or None)
    actions, statuses = [], []
    for _ in range(steps):
        a, _ = policy.predict(obs, deterministic=True)
        actions.append(a)
        info = policy.last_info
        statuses.append((info["success"], info["fallback_source"], info["detail"].split(" ")[0]))
        obs, _, term, trunc, _ = env.step(a)
        if term or trunc:
            break
    return np.array(actions), statuses


@needs_cc
@pytest.mark.parametrize("solver", ["sqp", "rti"])
def test_generated_solver_gives_the_closed_loop_of_sqpmethod(shared_cache, monkeypatch, solver):
    monkeypatch.setenv(CACHE_ENV, str(shared_cache))
    env = gym.make("CorridorTracking-v0", scenario="recovery_line")
    gen = NMPCPolicy.from_env(env, variant="improved", solver=solver, prediction_horizon=HORIZON,
                              compiled=True)
    assert gen.problem.compiled
    if solver == "rti":  # the preparation/feedback split, compiled (controllers.rti)
        assert gen.problem.rti.compiled and isinstance(gen.problem.step, RTIStep)
    else:
        assert isinstance(gen.problem.step, GeneratedStep)
    plain = NMPCPolicy.from_env(env, variant="improved", solver=solver, prediction_horizon=HORIZON,
                                compiled=False)
    a_gen, s_gen = closed_loop(gen)
    a_plain, s_plain = closed_loop(plain)
    np.testing.assert_allclose(a_gen, a_plain, rtol=0, atol=1e-9)
    assert s_gen == s_plain  # the same verdicts, fallbacks and kinds of status on every step
    assert sum(s[0] for s in s_gen) >= 0.9 * len(s_gen)
    # generated code does not report its iterations; a real-time iteration is one
    assert gen.last_info["iterations"] == (1 if solver == "rti" else 0)
    # a second controller in the process loads the same library (not built again) and
    # interleaved with the first gives the same numbers (the library's memory is set up per call)
    again = NMPCPolicy.from_env(env, variant="improved", solver=solver, prediction_horizon=HORIZON,
                                compiled=True)
    assert not again.problem.built and again.problem.cache_file == gen.problem.cache_file
    gen.reset()
    env2 = gym.make("CorridorTracking-v0", scenario="recovery_line")
    o1, _ = env.reset(seed=0)
    o2, _ = env2.reset(seed=0)
    for k in range(20):
        a1, _ = gen.predict(o1, deterministic=True)
        a2, _ = again.predict(o2, deterministic=True)
        assert np.array_equal(a1, a2) and np.array_equal(a1, a_gen[k])  # and the first run's
        o1 = env.step(a1)[0]
        o2 = env2.step(a2)[0]


def test_hot_start_patch_replaces_the_daqp_call_once_and_refuses_unknown_code():
    call = ("int casadi_daqp_solve(struct casadi_daqp_data* d) {\n"
            "    d->daqp.sense[i] = d_qp->lbx[i]==d_qp->ubx[i] ? 5 : 0;\n"
            "    d->daqp.sense[p_qp->nx+i] = d_qp->lba[i]==d_qp->uba[i] ? 5 : 0;\n"
            "  flag = setup_daqp(&d->daqp,&d->work,&(d->res.setup_time));\n  if (flag<0) return 1;\n"
            "  daqp_solve(&d->res,&d->work);\n}\n")
    hot = codegen.hot_start_daqp(call)
    assert "corridor_hot_sense(d_qp->lam_x0, d_qp->lbx, d_qp->ubx, i)" in hot
    assert "corridor_hot_sense(d_qp->lam_a0, d_qp->lba, d_qp->uba, i)" in hot
    assert hot.index("static int corridor_hot_sense") < hot.index("int casadi_daqp_solve(")
    assert hot.count("daqp_solve(&d->res,&d->work);") == 2  # the cold retry
    assert "EXIT_OVERDETERMINED_INITIAL" in hot
    changed = call.replace("? 5 : 0;\n    d->daqp.sense[p", "? 5 : 1;\n    d->daqp.sense[p")
    for bad in (hot, changed, call * 2):
        with pytest.raises(ValueError, match="DAQP call"):
            codegen.hot_start_daqp(bad)


@needs_cc
def test_hot_started_daqp_gives_the_cold_solution_from_any_dual_guess(shared_cache, monkeypatch, tmp_path):
    """The hot start changes where DAQP starts, not what it finds: from the closed loop's own
    (shifted) multipliers and from random ones, whose working sets are wrong or dependent, the
    generated solver gives the cold-started one's solution."""
    monkeypatch.setenv(CACHE_ENV, str(shared_cache))
    env = gym.make("CorridorTracking-v0", scenario="recovery_line")
    hot = NMPCPolicy.from_env(env, variant="improved", prediction_horizon=HORIZON, compiled=True)
    cold = NMPCPolicy.from_env(env, variant="improved", prediction_horizon=HORIZON, compiled=True,
                               hot_start=False)
    assert hot.problem.cache_file != cold.problem.cache_file
    # the patch applies to the C that CasADi generates for the policy (not only to a sample)
    plain = NMPCPolicy.from_env(env, variant="improved", prediction_horizon=HORIZON, compiled=False)
    source = codegen.generate_source(plain.problem.checked_step(plain.problem.step.function),
                                     tmp_path / "src")
    assert "corridor_hot_sense(d_qp->lam_x0" in source.read_text()
    # at this small horizon the two closed loops coincide; at N = 20 they differ at the SQP's
    # tolerance (docs/design-notes.md)
    a_hot, s_hot = closed_loop(hot)
    a_cold, s_cold = closed_loop(cold)
    np.testing.assert_allclose(a_hot, a_cold, rtol=0, atol=1e-9)
    assert s_hot == s_cold
    env.reset(seed=0)
    prob_h, prob_c = hot.problem, cold.problem
    P = params_vector(prob_h, env.unwrapped)
    w0 = prob_h.initial_guess(P)
    rng = np.random.default_rng(1)
    for _ in range(20):
        lam_w = rng.choice([-1.0, 0.0, 1.0], prob_h.n_w) * rng.uniform(0.0, 10.0, prob_h.n_w)
        lam_g = rng.choice([-1.0, 0.0, 1.0], prob_h.n_g) * rng.uniform(0.0, 10.0, prob_h.n_g)
        out_h = prob_h.step.numpy(w0, P, lam_w, lam_g)
        out_c = prob_c.step.numpy(w0, P, lam_w, lam_g)
        np.testing.assert_allclose(out_h[:prob_h.n_w], out_c[:prob_h.n_w], rtol=0, atol=1e-8)
        assert prob_h.step.stats()["success"] == prob_c.step.stats()["success"]


@needs_cc
def test_the_projects_daqp_gives_casadis_numbers_bitwise(shared_cache, monkeypatch):
    """The generated solver compiled with the project's DAQP (controllers/daqp) and the same
    solver linked against CasADi's libdaqp: bitwise the same closed loop, and the same outputs
    byte for byte from random primal and dual guesses (wrong working sets included)."""
    monkeypatch.setenv(CACHE_ENV, str(shared_cache))
    env = gym.make("CorridorTracking-v0", scenario="recovery_line")
    ours = NMPCPolicy.from_env(env, variant="improved", prediction_horizon=HORIZON, compiled=True)
    ref = NMPCPolicy.from_env(env, variant="improved", prediction_horizon=HORIZON, compiled=True,
                              daqp="casadi")
    assert ours.settings.solver.daqp == "project" and ref.settings.solver.daqp == "casadi"
    assert ours.problem.cache_file != ref.problem.cache_file
    a_ours, s_ours = closed_loop(ours)
    a_ref, s_ref = closed_loop(ref)
    assert a_ours.tobytes() == a_ref.tobytes() and s_ours == s_ref
    env.reset(seed=0)
    prob_o, prob_r = ours.problem, ref.problem
    P = params_vector(prob_o, env.unwrapped)
    rng = np.random.default_rng(2)
    w0 = prob_o.initial_guess(P)
    for k in range(12):
        lam_w = rng.normal(0.0, 5.0, prob_o.n_w) * (k > 0)
        lam_g = rng.normal(0.0, 5.0, prob_o.n_g) * (k > 0)
        out_o = prob_o.step.numpy(w0, P, lam_w, lam_g)
        out_r = prob_r.step.numpy(w0, P, lam_w, lam_g)
        assert np.all(np.isfinite(out_o)) and out_o.tobytes() == out_r.tobytes()
        assert prob_o.step.stats() == prob_r.step.stats()
        w0 = out_o[:prob_o.n_w] + rng.normal(0.0, 0.5, prob_o.n_w)


@needs_cc
def test_body_variant_generated_with_multiple_shooting(shared_cache, monkeypatch):
    """``improved_footprint`` (multiple shooting, qrqp): the generated solver gives the closed
    loop of sqpmethod, step for step, with the same verdicts."""
    monkeypatch.setenv(CACHE_ENV, str(shared_cache))
    env = gym.make("CorridorTracking-v0", scenario="recovery_circle")
    kw = {"variant": "improved_footprint", "prediction_horizon": 6}
    gen = NMPCPolicy.from_env(env, compiled=True, **kw)
    assert gen.settings.shooting == "multiple" and isinstance(gen.problem.step, GeneratedStep)
    plain = NMPCPolicy.from_env(env, compiled=False, **kw)
    a_gen, s_gen = closed_loop(gen, "recovery_circle", 60)
    a_plain, s_plain = closed_loop(plain, "recovery_circle", 60)
    np.testing.assert_allclose(a_gen, a_plain, rtol=0, atol=1e-9)
    assert s_gen == s_plain
    assert all(s[0] and s[1] is None for s in s_gen[1:])  # every warm-started step solved, no retry


@needs_cc
def test_generated_status_is_the_kkt_check_and_can_fail(shared_cache, monkeypatch):
    """One SQP iteration from a poor guess, judged at a tight tolerance, is not a solution: the
    generated check says so, with the residuals of the Python KKT test."""
    monkeypatch.setenv(CACHE_ENV, str(shared_cache))
    env = gym.make("CorridorTracking-v0", scenario="recovery_line")
    env.reset(seed=0)
    pol = NMPCPolicy.from_env(env, variant="improved", prediction_horizon=HORIZON, compiled=True, max_iter=1,
                              tol=1e-12)
    prob = pol.problem
    P = params_vector(prob, env.unwrapped)
    w0 = prob.initial_guess(P)
    w0[:2 * prob.N] = np.random.default_rng(0).uniform(-40.0, 40.0, 2 * prob.N)  # far from the plan
    out = prob.step.numpy(w0, P, np.zeros(prob.n_w), np.zeros(prob.n_g))
    stats = prob.step.stats()
    assert out.shape == (2 * prob.n_w + prob.n_g + 1,)
    assert not stats["success"] and stats["return_status"].startswith("Not_Converged")
    # the generated residuals are the Python KKT test's
    w, lam_w, lam_g = out[:prob.n_w], out[prob.n_w:2 * prob.n_w], out[2 * prob.n_w:-1]
    assert prob.kkt_status(w, P, lam_w, lam_g)[0] is False
    full = prob.step._fn.outputs[0][-3:]
    np.testing.assert_allclose(full, prob.kkt(w, P, lam_w, lam_g), rtol=1e-9, atol=1e-12)


@needs_cc
@pytest.mark.parametrize("solver", ["sqp", "rti"])
def test_export_c_builds_without_python_and_replays_the_episode(tmp_path, solver):
    """The exported solver replays the Python controller's calls to 1e-6 N m (SQP solves; with
    the real-time iteration its preparations and feedbacks too), in one thread and in four at
    once (each with its own solver: the interface is re-entrant), and times the feedback
    against an SQP solve from the same warm start."""
    from corridor_nmpc.cli import main

    out = tmp_path / "nmpc"
    assert main(["export-c", "--variant", "improved", "--solver", solver, "--out", str(out),
                 "--prediction-horizon", str(HORIZON), "--steps", "60"]) == 0
    names = ["Makefile", "README.md", "nmpc_layout.h", "nmpc_api.c", "nmpc_api.h", "nmpc_step_gen.c",
             "example.c", "replay.c", "episode.txt", "include/daqp/api.h", "daqp/src/utils.c", "daqp/LICENSE"]
    if solver == "rti":
        names += ["rti.c", "rti.h", "rti_functions.c", "rti_functions.h"]
    for name in names:
        assert (out / name).is_file(), name
    assert "#define NMPC_LAYOUT_VERSION 2" in (out / "nmpc_layout.h").read_text()
    assert f"#define NMPC_HAS_RTI {int(solver == 'rti')}" in (out / "nmpc_api.h").read_text()
    assert "@{" not in "".join((out / n).read_text() for n in names if not n.endswith((".txt", "LICENSE")))
    events = [line.split()[0] for line in (out / "episode.txt").read_text().splitlines()[1:]]
    assert set(events) == ({"S"} if solver == "sqp" else {"P", "F"} | ({"S"} & set(events)))
    test = subprocess.run(["make", "-s", "-C", str(out), "test"], capture_output=True, text=True)
    assert test.returncode == 0, test.stdout + test.stderr
    assert " 0 above 1e-06" in test.stdout
    threads = subprocess.run(["make", "-s", "-C", str(out), "threads"], capture_output=True, text=True)
    assert threads.returncode == 0, threads.stdout + threads.stderr
    assert threads.stdout.count(" 0 above 1e-06") == 4
    if solver == "rti":
        bench = subprocess.run(["make", "-s", "-C", str(out), "bench"], capture_output=True, text=True)
        assert bench.returncode == 0 and "feedback / that solve" in bench.stdout, bench.stdout
    ldd = subprocess.run(["ldd", str(out / "replay")], capture_output=True, text=True).stdout
    assert "casadi" not in ldd and "python" not in ldd
    build = subprocess.run(["make", "-s", "-C", str(out), "example"], capture_output=True, text=True)
    assert build.returncode == 0, build.stderr
    assert subprocess.run([str(out / "example")], capture_output=True).returncode == 0
    # a recorded torque moved by 1e-5 N m: the replay fails
    lines = (out / "episode.txt").read_text().splitlines()
    row = next(i for i, line in enumerate(lines[1:], 1) if line.startswith(("S", "F")) and i > 3)
    vals = lines[row].split()
    vals[-1] = repr(float(vals[-1]) + 1e-5)
    lines[row] = " ".join(vals)
    (out / "episode.txt").write_text("\n".join(lines) + "\n")
    bad = subprocess.run(["make", "-s", "-C", str(out), "test"], capture_output=True, text=True)
    assert bad.returncode != 0 and " 1 above 1e-06" in bad.stdout


def test_export_c_usage_errors(tmp_path, capsys):
    from corridor_nmpc.cli import main

    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(SystemExit) as exc:
        main(["export-c", "--variant", "improved", "--out", str(blocker / "sub")])
    assert exc.value.code == 2 and "--out" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["export-c", "--variant", "no_such_variant", "--out", str(tmp_path / "x")])
    assert exc.value.code == 2
    with pytest.raises(SystemExit) as exc:  # multiple shooting (qrqp) is not exported
        main(["export-c", "--variant", "improved_footprint", "--out", str(tmp_path / "x")])
    assert exc.value.code == 2 and "multiple shooting" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


BUILD = """
import gymnasium as gym, corridor_env
from controllers.nlp import GeneratedStep
from controllers.nmpc import NMPCPolicy
from controllers.rti import RTIStep
env = gym.make("CorridorTracking-v0", scenario="recovery_line")
pol = NMPCPolicy.from_env(env, variant="standard", prediction_horizon=4, compiled=True)
assert isinstance(pol.problem.step, GeneratedStep)
print(pol.problem.cache_file, pol.problem.built)
"""


@needs_cc
def test_the_generated_solvers_of_a_cache_share_one_daqp_library(tmp_path):
    """Built once per cache and linked by every generated solver that calls DAQP (found next
    to it when loaded); a missing or damaged library is built again, alone."""
    import os
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, CACHE_ENV: str(tmp_path), "PYTHONPATH": str(root), "CORRIDOR_NMPC_COMPILE": "1"}

    def build(variant="improved"):
        code = BUILD.replace('variant="standard"', f'variant="{variant}"')
        proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        path, built = proc.stdout.split()
        return Path(path), built == "True", proc.stderr

    path, built, _ = build()
    libs = sorted(tmp_path.glob("libcorridor_daqp_*.so"))
    assert built and len(libs) == 1
    assert libs[0].name == codegen.daqp_library_name(SolverOptions().resolved_compiler)
    needed = subprocess.run(["ldd", str(path)], capture_output=True, text=True).stdout
    assert f"{libs[0].name} => {libs[0]}" in needed and "casadi/libdaqp" not in needed
    path2, built2, _ = build("standard")
    assert built2 and path2 != path and sorted(tmp_path.glob("libcorridor_daqp_*.so")) == libs
    # two artifacts; the library they link is listed apart
    assert [p for p, _ in cache_entries(tmp_path)] == sorted([path, path2])
    assert [p for p, _ in cache_libraries(tmp_path)] == libs
    assert not list(tmp_path.glob("build*")) and not list(tmp_path.glob("*.o"))
    # the library alone is built again (the solver is loaded, not compiled again): missing ...
    libs[0].unlink()
    path3, built3, err = build()
    assert path3 == path and not built3 and libs[0].is_file() and "compiling" not in err
    # ... or damaged
    damaged = libs[0].with_suffix(".tmp")
    damaged.write_bytes(b"not a shared library")
    os.replace(damaged, libs[0])
    path4, built4, err = build()
    assert path4 == path and not built4 and f"{libs[0].name} is damaged" in err
    assert "compiling" not in err


def test_casadi_is_a_version_the_patches_are_tested_on_and_they_apply(tmp_path):
    """pyproject.toml pins CasADi to the versions the generated-C patches are tested on; on the
    installed one both patches apply to the solver CasADi generates (a failure here means the
    pin was widened without them)."""
    import casadi as ca
    tomllib = pytest.importorskip("tomllib")  # Python >= 3.11
    from pathlib import Path

    assert ca.__version__ in codegen.CASADI_VERSIONS
    project = tomllib.loads((Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())
    pins = [d for d in project["project"]["dependencies"] if d.startswith("casadi")]
    assert pins == [f"casadi=={v}" for v in codegen.CASADI_VERSIONS]
    env = gym.make("CorridorTracking-v0", scenario="recovery_line")
    plain = NMPCPolicy.from_env(env, variant="improved", prediction_horizon=HORIZON, compiled=False)
    text = plain.problem.checked_step(plain.problem.step.function)
    source = codegen.generate_source(text, tmp_path).read_text()
    assert codegen.THREAD_SAFE_MARK in source and "static CORRIDOR_THREAD_LOCAL" in source
    assert "corridor_hot_sense(d_qp->lam_x0" in source
