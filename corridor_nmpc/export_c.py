"""``corridor-nmpc export-c``: a self-contained C solver of one NMPC variant, for a robot's loop.

Writes into OUT_DIR: the generated SQP solver (``nmpc_step_gen.c``/``.h``: the SQP iterations
with the DAQP QP solver, then the KKT check of the solution), with ``--solver rti`` also the
real-time iteration split into preparation and feedback (``rti_functions.c``/``.h``, generated,
and ``rti.c``/``.h`` from ``controllers/templates``), DAQP's C sources and headers (the
project's copy, ``controllers/daqp``, the one the Python controller's generated solvers are
built with; DAQP is MIT-licensed), ``nmpc_layout.h`` (the layout of the parameter and decision
vectors, with a layout version), ``nmpc_api.c``/``.h`` (solver objects, solve with a status;
``nmpc_prepare``/``nmpc_feedback``), ``example.c`` (a control loop), ``replay.c`` and
``episode.txt`` (the calls of an episode of the Python controller), a Makefile and a README,
all from the templates in ``corridor_nmpc/templates/export``. It builds with a plain C compiler
(``make -C OUT_DIR``) and needs neither Python nor CasADi at run time. ``make -C OUT_DIR test``
replays the episode and fails unless every torque agrees to 1e-6 N m; ``make -C OUT_DIR bench``
also times the calls. The interface is re-entrant (its threading contract: the README).

Example: ``corridor-nmpc export-c --variant improved --out build/nmpc_improved``
"""

from __future__ import annotations

import argparse
import logging
import shutil
import sys
from pathlib import Path
from typing import Any

import numpy as np

from corridor_env.params import MAX_HORIZON as ENV_MAX_HORIZON
from corridor_env.params import check_integer

logger = logging.getLogger(__name__)

#: Version of the layout in ``nmpc_layout.h`` and of the recorded episode (bump when the vectors'
#: order or the episode's format changes; 2: the episode's calls are tagged S, P, F).
LAYOUT_VERSION = 2
#: Largest torque difference (N m) ``make test`` accepts.
REPLAY_TOL = 1e-6


def _carray(name: str, values: Any, ctype: str = "double") -> str:
    vals = np.asarray(values).ravel()
    fmt = (lambda v: repr(float(v))) if ctype == "double" else (lambda v: str(int(v)))
    body = ", ".join(fmt(v) for v in vals)
    return f"static const {ctype} {name}[{max(vals.size, 1)}] = {{{body or '0'}}};\n"


def _layout_header(prob: Any, variant: str, solver: str, scenario: str) -> str:
    from controllers import codegen, nlp

    s = prob.settings
    return codegen.render_template(TEMPLATES / "nmpc_layout.h", {
        "layout_version": LAYOUT_VERSION, "variant": variant, "solver": solver, "scenario": scenario,
        "horizon": prob.N, "row": nlp.ROW, "n_p": prob.n_p, "n_theta": nlp.N_THETA,
        "n_param": prob.n_p + nlp.N_THETA, "n_w": prob.n_w, "n_g": prob.n_g,
        "n_out": 2 * prob.n_w + prob.n_g + 4, "tol": repr(s.solver.tol),
        "stall_factor": repr(nlp.STALL_FACTOR),
        "theta_indices": "\n".join(f"#define NMPC_THETA_{name.upper()} {i}"
                                    for i, name in enumerate(nlp.THETA_NAMES)),
        "theta_default": _carray("nmpc_theta_default", prob.theta).rstrip(),
        "shift_w": _carray("nmpc_shift_w", prob.shift_w, "int").rstrip(),
        "shift_g": _carray("nmpc_shift_g", prob.shift_g, "int").rstrip(),
    })


#: The export's templates (C interface, replay, example, Makefile, README; ``@{name}`` placeholders).
TEMPLATES = Path(__file__).resolve().parent / "templates" / "export"

_RTI_LOOP = """
With the real-time iteration (`NMPC_HAS_RTI`), split as the Python controller's
`solver="rti", preparation="manual"`:

1. right after applying the torques, `nmpc_prepare(s, w, p_next, lam_w, lam_g)` at the shifted
   warm start and the parameters predicted for the next sample (X_0 the model's state after the
   applied torque, the reference moved one sample on, positions relative to the predicted one;
   `NMPCPolicy._next_parameters` in Python);
2. once the measurement is there, `nmpc_feedback(s, p, out)`: one QP solve from the prepared
   factorisation and working set, then the KKT test; `NMPC_NOT_CONVERGED`: continue with
   `nmpc_solve(s, out, p, out + NMPC_N_W, out + 2 * NMPC_N_W, out)` (more SQP iterations) or fall
   back. `make bench` times the feedback against that SQP solve on the recorded calls.
"""


def _record_episode(policy: Any, env: Any, steps: int, seed: int) -> list[tuple[str, np.ndarray]]:
    """Run one episode; keep every call of the controller's compiled parts: SQP solves (``S``:
    inputs and the torque), and, with the real-time iteration, its preparations (``P``: inputs)
    and feedbacks (``F``: parameters and the torque)."""
    from controllers.nmpc import _Companion, _Role

    events: list[tuple[str, np.ndarray]] = []
    prob = policy.problem
    sqp = prob if prob.rti is None else policy._extra_problem(_Companion(_Role.MAIN, "sqp"))
    step = sqp.step
    original = step.numpy

    def recording(x0: np.ndarray, P: np.ndarray, lam_x0: np.ndarray, lam_g0: np.ndarray) -> np.ndarray:
        out = original(x0, P, lam_x0, lam_g0)
        events.append(("S", np.concatenate([x0, P, step.theta, lam_x0, lam_g0, out[:2]])))
        return out

    step.numpy = recording  # type: ignore[method-assign]
    backend = prob.rti
    if backend is not None:
        new_state = backend.new_state

        def recorded_state() -> Any:
            state = new_state()
            prepare, feedback = state.prepare, state.feedback

            def rec_prepare(w: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray, pf: np.ndarray) -> bool:
                events.append(("P", np.concatenate([w, pf, lam_w, lam_g])))
                return prepare(w, lam_w, lam_g, pf)

            def rec_feedback(P: np.ndarray, theta: np.ndarray | None = None) -> np.ndarray:
                out = feedback(P, theta)
                pf = P if theta is None else np.concatenate([P, theta])
                events.append(("F", np.concatenate([pf, out[:2]])))
                return out

            state.prepare, state.feedback = rec_prepare, rec_feedback
            return state

        backend.new_state = recorded_state
    try:
        obs, _ = env.reset(seed=seed)
        for _ in range(steps):
            action, _ = policy.predict(obs, deterministic=True)
            obs, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                break
    finally:
        del step.numpy
        if backend is not None:
            del backend.new_state
    return events


#: The NMPC horizon of an export unless given (the paper's N_p) and its range: at least two steps
#: (the first two are fixed by the measured state, docs/formulation.md §4); at most the env's
#: largest preview (generation time and code size grow with it).
DEFAULT_HORIZON = 20
MIN_HORIZON = 2
MAX_HORIZON = ENV_MAX_HORIZON


def max_steps(scenario: str) -> int:
    """Most steps an episode of ``scenario`` has (its samples minus the initial one): the longest
    recording ``export`` can make."""
    from corridor_env.scenarios import get_scenario

    return get_scenario(scenario).n_samples - 1


def not_exported(variant: str) -> str | None:
    """Why ``variant`` is not exported (its record's multiple shooting: the C, the layout header
    and the example loop are the single-shooting DAQP form), or None."""
    from controllers.variants import get_variant

    if get_variant(variant).shooting == "single":
        return None
    return (f"{variant} uses multiple shooting (qrqp, predicted states in the decision vector); "
            "export-c writes single-shooting solvers with DAQP")


def export(variant: str, out: str | Path, solver: str = "sqp", scenario: str = "recovery_line",
           prediction_horizon: int | None = None, steps: int = 200, seed: int = 0, *,
           horizon: int | None = None) -> Path:
    """Write the C solver of ``variant`` into ``out`` (module doc); returns ``out``. ``horizon``:
    the deprecated name of ``prediction_horizon``."""
    import casadi as ca
    import gymnasium as gym

    import corridor_env  # noqa: F401 (registers the env)
    from controllers import codegen, rti
    from controllers.nmpc import NMPCPolicy, _Companion, _Role
    from corridor_env._version import __version__

    if horizon is not None:
        from corridor_env.deprecation import warn_renamed

        warn_renamed("corridor_nmpc.export_c.export", "horizon", "prediction_horizon")
        if prediction_horizon is not None:
            raise ValueError("give prediction_horizon or its deprecated alias horizon, not both")
        prediction_horizon = horizon
    horizon = prediction_horizon
    out = Path(out)
    message = not_exported(variant)
    if message is not None:
        raise ValueError(f"variant: {message}")
    check_integer("prediction_horizon", DEFAULT_HORIZON if horizon is None else horizon, MIN_HORIZON,
                  MAX_HORIZON, unit="steps")
    check_integer("steps", steps, 1, max_steps(scenario), unit=f"steps (the episode of {scenario})")
    # the env previews at least the NMPC's horizon (the controller's window of the reference)
    env = gym.make("CorridorTracking-v0", scenario=scenario,
                   horizon=max(DEFAULT_HORIZON, horizon or DEFAULT_HORIZON))
    kw: dict[str, Any] = {"compiled": False}
    if horizon is not None:
        kw["prediction_horizon"] = horizon
    policy = NMPCPolicy.from_env(env, variant=variant, solver=solver, **kw)
    prob = policy.problem
    events = _record_episode(policy, env, steps, seed)
    if not events:
        raise RuntimeError(f"the {variant} controller made no {solver} solve on {scenario}")
    out.mkdir(parents=True, exist_ok=True)
    sqp = prob if prob.rti is None else policy._extra_problem(_Companion(_Role.MAIN, "sqp"))
    checked = sqp.checked_step(sqp.step.function)
    codegen.generate_source(checked, out, name="nmpc_step_gen", hot_start=sqp.settings.solver.hot_start)
    has_rti = prob.rti is not None
    if has_rti:
        rti.generate_sources(prob, out)
    daqp = codegen.DAQP_DIRECTORY
    shutil.copytree(daqp / "include" / "daqp", out / "include" / "daqp", dirs_exist_ok=True)
    codegen.daqp_sources(out / "daqp")  # upstream's, patched
    shutil.copytree(daqp / "patches", out / "daqp" / "patches", dirs_exist_ok=True)
    for name in ("LICENSE", "README.md", "UPSTREAM.sha256"):
        shutil.copy2(daqp / name, out / "daqp" / name)
    (out / "nmpc_layout.h").write_text(_layout_header(prob, variant, solver, scenario))
    values = {
        "has_rti": int(has_rti), "tol": repr(REPLAY_TOL), "daqp_flags": " ".join(codegen.DAQP_FLAGS),
        "rti_objects": "rti_functions.o rti.o" if has_rti else "",
        "variant": variant, "solver": solver, "scenario": scenario, "version": __version__,
        "casadi": ca.__version__, "events": len(events),
        "bench_note": (" (the feedback against an SQP solve from the same warm start)" if has_rti else ""),
        "rti_files": (", `rti_functions.c`/`.h` (generated: the real-time iteration's linearisation, "
                      "bounds and check) with `rti.c`/`.h` (its preparation and feedback, DAQP called "
                      "directly)" if has_rti else ""),
        "rti_loop": _RTI_LOOP if has_rti else "",
    }
    for name in ("nmpc_api.h", "nmpc_api.c", "replay.c", "example.c", "Makefile", "README.md"):
        (out / name).write_text(codegen.render_template(TEMPLATES / name, values))
    with open(out / "episode.txt", "w") as f:
        f.write(f"{LAYOUT_VERSION} {len(events)}\n")
        for kind, row in events:
            f.write(kind + " " + " ".join(repr(float(v)) for v in row) + "\n")
    logger.info("exported %s (%s) to %s: %d recorded calls", variant, solver, out, len(events))
    return out


def add_export_command(sub: Any) -> None:
    """Register ``export-c`` on the CLI's subparsers."""
    from controllers.modes import MODES
    from controllers.variants import VARIANTS
    from corridor_env.scenarios import SCENARIOS
    from corridor_nmpc.argtypes import add_deprecated_alias, int_range, positive_int

    p = sub.add_parser("export-c", help="write a self-contained C solver of one NMPC variant",
                       description=__doc__.replace("``", ""),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    exported = tuple(name for name in VARIANTS if not_exported(name) is None)

    def variant(value: str) -> str:
        if value in exported:
            return value
        why = not_exported(value) if value in VARIANTS else None
        choices = ", ".join(exported)
        raise argparse.ArgumentTypeError(why or f"invalid choice: {value!r} (choose from {choices})")

    p.add_argument("--variant", required=True, type=variant, metavar="{" + ",".join(exported) + "}",
                   help="NMPC variant (the single-shooting ones; the body-row variants run on multiple "
                        "shooting and are not exported)")
    p.add_argument("--out", required=True, type=Path, help="output directory (created)")
    compiled_modes = tuple(name for name, mode in MODES.items() if mode.compilable)
    p.add_argument("--solver", default="sqp", choices=compiled_modes,
                   help="solver mode (the compiled ones; rti: with the preparation/feedback split)")
    p.add_argument("--scenario", default="recovery_line", choices=tuple(SCENARIOS),
                   help="scenario of the default parameters and of the recorded episode")
    add_deprecated_alias(p, "--horizon", p.add_argument(
        "--prediction-horizon", type=int_range(MIN_HORIZON, MAX_HORIZON), default=None,
        help=f"prediction horizon N, {MIN_HORIZON} to {MAX_HORIZON} (default: {DEFAULT_HORIZON}, "
        "the paper's; generation time and code size grow with N)"))
    p.add_argument("--steps", type=positive_int, default=200,
                   help="steps of the recorded episode (default: 200; at most the steps of the "
                   "scenario's episode: " + ", ".join(f"{k} {max_steps(k)}" for k in SCENARIOS) + ")")
    p.set_defaults(func=run)


def run(args: argparse.Namespace, parser: argparse.ArgumentParser | None = None) -> int:
    """``export-c``: usage errors, before any work, for a variant that is not exported (multiple
    shooting), an output directory that cannot be written, more steps than the scenario's episode
    has and a horizon out of range; writes the directory."""
    message = not_exported(args.variant)
    if message is not None:
        if parser is not None:
            parser.error(f"--variant: {message}")
        raise ValueError(f"variant: {message}")
    from corridor_env.params import writable_dir_problem

    out = Path(args.out)
    problems = {"--out": writable_dir_problem(out)}
    most = max_steps(args.scenario)
    if args.steps > most:
        problems["--steps"] = (f"at most {most} on --scenario {args.scenario} (its episode has {most + 1} "
                               f"samples), got {args.steps}")
    horizon = DEFAULT_HORIZON if args.prediction_horizon is None else args.prediction_horizon
    if not MIN_HORIZON <= horizon <= MAX_HORIZON:
        problems["--prediction-horizon"] = f"must be between {MIN_HORIZON} and {MAX_HORIZON}, got {horizon}"
    for flag, problem in problems.items():
        if problem is None:
            continue
        text = f"{out}: {problem}" if flag == "--out" else problem
        if parser is not None:
            parser.error(f"{flag} {text}")
        raise ValueError(f"{flag.lstrip('-')} {text}")
    export(args.variant, out, args.solver, args.scenario, args.prediction_horizon, args.steps)
    sys.stdout.write(f"wrote {out} (make -C {out} test)\n")
    return 0
