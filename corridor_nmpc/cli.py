"""corridor-nmpc: the paper's study, controller comparisons, robustness sweeps, RL training, benchmarks.

Examples:

    corridor-nmpc reproduce --out results/paper
    corridor-nmpc compare --scenarios aisles --controllers nmpc_improved rl_ppo --out results/cmp
    corridor-nmpc robustness --quick --out results/robustness
    corridor-nmpc delay --n-ic 3 --n-samples 40 --out results/delay
    corridor-nmpc train --algo ppo
    corridor-nmpc rl-report runs/campaign --out results/rl
    corridor-nmpc bench env
    corridor-nmpc list
    corridor-nmpc cache info
    corridor-nmpc export-c --variant improved --out build/nmpc_improved

Every subcommand turns its arguments into controllers by registry name and runs them through the
experiment harness (corridor_nmpc.experiments); corridor_env.report writes the results. A bad
argument exits with status 2 and a message naming the flag, before any work starts and before
anything is written. Works from any directory (shipped models come from the package data).
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from corridor_env.env_ids import RANDOM_ENV_ID
from corridor_nmpc.argtypes import (
    add_deprecated_alias,
    int_range,
    out_dir,
    positive_int,
    require_extra,
    worker_count,
    writable_file,
)

logger = logging.getLogger("corridor_nmpc")

COMPARE_DEFAULT_SCENARIOS = ("recovery_line", "recovery_circle", "multi_ic_line", "multi_ic_circle",
                             "multi_ic_line_alpha0")


#: The env the train subcommand uses unless --env is given.
TRAIN_DEFAULT_ENV = RANDOM_ENV_ID


def plain(text: str) -> str:
    """Help text without reStructuredText markup: ``:mod:`x``` and ````x```` become ``x``."""
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"\1", text)
    return text.replace("``", "")


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Help with the docstrings' layout and every flag's default (unless its help gives it)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        if ("default" not in text and action.default not in (None, False, argparse.SUPPRESS)
                and action.option_strings):
            text += " (default: %(default)s)"
        return text


# ---------------------------------------------------------------------------- argument types
def _samples(text: str) -> int:
    from corridor_env.params import MAX_N_SAMPLES

    value = positive_int(text)
    if value < 2:
        raise argparse.ArgumentTypeError(f"must be at least 2 (the initial state and one step), got {value}")
    if value > MAX_N_SAMPLES:
        raise argparse.ArgumentTypeError(f"must be at most {MAX_N_SAMPLES} (the env's longest episode), "
                                         f"got {value}")
    return value


def _out_dir(parser: argparse.ArgumentParser, path: Path, flag: str = "--out") -> Path:
    """``corridor_nmpc.argtypes.out_dir``: a writable output directory, checked before any work."""
    return out_dir(parser, path, flag)


def _check_scenarios(parser: argparse.ArgumentParser, names: Sequence[str], flag: str) -> list[str]:
    """The names (suites, scenarios, multi-IC studies) with duplicates dropped and said; a usage
    error naming ``flag`` for an unknown one (every suite, scenario and study listed, and the
    closest)."""
    from corridor_env.evaluation import is_case_name, unknown_name_message

    for name in names:
        if not is_case_name(name):
            parser.error(f"{flag}: " + unknown_name_message(name, "each name"))
    unique = list(dict.fromkeys(names))
    twice = [n for n in unique if names.count(n) > 1]
    if twice:
        logger.warning("%s: %s given more than once; run once", flag, ", ".join(twice))
    return unique


def _controller_list(parser: argparse.ArgumentParser, given: Sequence[str] | None, available: Sequence[str],
                     extra: Sequence[str] = (), flag: str = "--controllers") -> list[str]:
    """The controllers to run: ``given`` (default: every ``available`` one) plus ``extra`` (models
    given by their own flag, which are always run), duplicates said once; a usage error naming
    ``flag`` for an unknown name (with the closest)."""
    from corridor_env.params import did_you_mean

    names = list(given) if given else list(available)
    bad = [c for c in names if c not in available]
    if bad:
        parser.error(f"{flag}: unknown controller(s) {bad}; available: {list(available)}"
                     f"{did_you_mean(bad[0], available)}")
    twice = [n for n in dict.fromkeys(names) if names.count(n) > 1]
    if twice:
        logger.warning("%s: %s given more than once; run once", flag, ", ".join(twice))
    names = list(dict.fromkeys(names))
    added = [n for n in extra if n not in names]
    if given and added:
        logger.info("%s: running the --rl model(s) %s beside them", flag, ", ".join(added))
    return names + added


def _model_dirs(root: Path) -> dict[str, str]:
    """``{"rl_<dir name>": path}`` of the model directories directly under ``root``."""
    from controllers.rl import is_model_dir

    return {f"rl_{d.name}": str(d) for d in sorted(root.iterdir()) if d.is_dir() and is_model_dir(d)}


def _resolve(parser: argparse.ArgumentParser, policies: dict[str, Any], flag: str = "--controllers"
             ) -> dict[str, Any]:
    """Registry names resolved before any work (a name that does not build is a usage error)."""
    from corridor_nmpc.experiments import resolve_policies

    try:
        return resolve_policies(policies)
    except ValueError as exc:
        parser.error(f"{flag}: {exc}")


def _rl_names(parser: argparse.ArgumentParser, dirs: Sequence[Path] | None) -> dict[str, str]:
    """``{"rl_<dir name>": path}`` of ``--rl`` directories, each checked."""
    from controllers.rl import is_model_dir

    out: dict[str, str] = {}
    for d in dirs or ():
        if not d.is_dir() or not is_model_dir(d):
            parser.error(f"--rl {d}: not a model directory")
        name = f"rl_{d.resolve().name}"
        while name in out:
            name += "_"
        out[name] = str(d.resolve())
    return out


def _solver_choices() -> tuple[str, ...]:
    from controllers.solvers import SOLVERS

    return tuple(SOLVERS)


# ---------------------------------------------------------------------------- reproduce
def _add_reproduce(sub: Any) -> None:
    p = sub.add_parser("reproduce", formatter_class=_Formatter,
                       help="the paper's simulation study: every scenario with the paper's controllers",
                       description="Run every table of the paper's simulation study (nominal, recovery, "
                       "hardware conditions, multi-IC) with the NMPC variants the paper ran on it; write "
                       "tables.json ({scenario: {controller: metrics | null}}, multi-IC as mean/std, "
                       "null = N/A), tables.md, runs.json and one figure per table.")
    p.add_argument("--out", type=Path, default=Path("results/paper"), help="output directory")
    add_deprecated_alias(p, "--jobs", p.add_argument("--n-jobs", type=worker_count, default=2,
                                                     help="parallel worker processes (-1: all cores)"))
    p.add_argument("--solver", default="sqp", choices=_solver_choices(),
                   help="solver of the NMPC controllers (sqp: the fast default; ipopt: the paper's settings)")
    p.add_argument("--only", nargs="+", default=None, metavar="TABLE",
                   help="restrict to these tables (e.g. recovery_line multi_ic_circle)")
    p.add_argument("--n-samples", type=_samples, default=None,
                   help="shorten every episode to this many samples (smoke runs; not the paper's study)")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.set_defaults(func=_reproduce)


def _reproduce(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from corridor_env.costs import PAPER_VARIANTS
    from corridor_env.evaluation import PAPER_TABLES, PolicySpec, evaluate, paper_pairs
    from corridor_env.report import write_evaluation

    tables = list(PAPER_TABLES)
    if args.only:
        bad = sorted(set(args.only) - set(PAPER_TABLES))
        if bad:
            from corridor_env.params import did_you_mean

            parser.error(f"--only: unknown table(s) {bad}; choose from {list(PAPER_TABLES)}"
                         f"{did_you_mean(bad[0], PAPER_TABLES)}")
        tables = [t for t in PAPER_TABLES if t in args.only]
    out = _out_dir(parser, args.out)
    policies = _resolve(parser, {v: PolicySpec(f"nmpc_{v}", overrides={"solver": args.solver})
                                 for v in PAPER_VARIANTS}, "--solver")
    result = evaluate(policies, tables, n_jobs=args.n_jobs, n_samples=args.n_samples,
                      only={t: l for t, l in paper_pairs().items() if t in tables})
    result.meta["command"] = "corridor-nmpc reproduce " + " ".join(args.argv)
    result.meta["solver"] = args.solver
    write_evaluation(result, out, figures=not args.no_figures, title="Reproduced simulation study",
                     header=f"Solver: `{args.solver}`.", n_jobs=args.n_jobs)
    md = (out / "tables.md").read_text()
    logger.info("%d episodes in %.1f s on %d workers; results in %s", len(result.episodes),
                result.wall_time_s, args.n_jobs, out)
    sys.stdout.write(md)
    return 0


# ---------------------------------------------------------------------------- compare
def _add_compare(sub: Any) -> None:
    p = sub.add_parser("compare", formatter_class=_Formatter,
                       help="every controller (NMPC, Kanayama, RL) on the same scenarios",
                       description="Evaluate controllers by registry name on scenarios or multi-IC studies; "
                       "write tables.json (per scenario and controller: metrics, <metric>_std for "
                       "multi-IC, infeasible_start, fallback_pct, action_ms, never_recovered, "
                       "n_episodes), tables.md with notes, runs.json and e_lat_<scenario>.png.")
    add_deprecated_alias(p, "--scenario", p.add_argument(
        "--scenarios", nargs="+", action="extend", default=None, metavar="NAME",
        help="scenarios, multi-IC studies or suites (paper, aisles, heldout: their cases); see "
        "corridor-nmpc list (default: " + " ".join(COMPARE_DEFAULT_SCENARIOS) + ")"))
    p.add_argument("--controllers", nargs="+", default=None, metavar="NAME",
                   help="controller names (default: every registered one and every --rl model; see "
                   "corridor-nmpc list)")
    p.add_argument("--rl", action="append", type=Path, default=None, metavar="DIR",
                   help="an extra RL model directory, named rl_<dir name> (repeatable; always run, "
                   "beside --controllers)")
    add_deprecated_alias(p, "--nmpc-solver", p.add_argument(
        "--solver", default=None, choices=_solver_choices(),
        help="solver of the NMPC controllers (default: the NMPC default, sqp)"))
    p.add_argument("--n-samples", type=_samples, default=None,
                   help="override the episode length (quick runs)")
    p.add_argument("--n-jobs", type=worker_count, default=2, help="parallel worker processes (-1: all cores)")
    p.add_argument("--seed", type=int_range(0, 2**63 - 1), default=0, help="episode seed")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.set_defaults(func=_compare)


def _compare(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from controllers.registry import CONTROLLERS, NMPC_NAMES
    from corridor_env.evaluation import SUITE_NAMES, PolicySpec, cases_of, evaluate
    from corridor_env.report import write_comparison

    names_given = args.scenarios or list(COMPARE_DEFAULT_SCENARIOS)
    scenarios: list[Any] = []
    for name in _check_scenarios(parser, names_given, "--scenarios"):
        scenarios += cases_of(name, args.n_samples) if name in SUITE_NAMES else [name]
    seen: set[str] = set()
    unique, again = [], []
    for item in scenarios:  # a scenario also in a suite given beside it runs once
        key = getattr(item, "name", item)
        if key in seen:
            again.append(key)
        else:
            seen.add(key)
            unique.append(item)
    if again:
        logger.info("--scenarios: %s in a suite given beside it; run once", ", ".join(again))
    rl = _rl_names(parser, args.rl)
    available = list(CONTROLLERS) + list(rl)
    names = _controller_list(parser, args.controllers, available, extra=list(rl))
    out = _out_dir(parser, args.out)
    policies: dict[str, Any] = {}
    for name in names:
        if name in rl:
            policies[name] = PolicySpec(rl[name])
        elif name in NMPC_NAMES and args.solver:
            policies[name] = PolicySpec(name, overrides={"solver": args.solver})
        else:
            policies[name] = name
    result = evaluate(_resolve(parser, policies), unique, n_jobs=args.n_jobs, seed=args.seed,
                      n_samples=args.n_samples)
    command = "corridor-nmpc compare " + " ".join(args.argv)
    result.meta["command"] = command
    write_comparison(result, out, command=command, n_jobs=args.n_jobs)
    sys.stdout.write((out / "tables.md").read_text())
    return 0


# ---------------------------------------------------------------------------- robustness
def _add_robustness(sub: Any) -> None:
    from corridor_env.sweep import AXES

    p = sub.add_parser("robustness", formatter_class=_Formatter,
                       help="robustness sweep: plant mismatch, speeds, aisles; every controller",
                       description="One axis at a time around the base condition (recovery line path at "
                       "0.5 m/s, nominal plant); n-ic seeded initial conditions per cell, paired across "
                       "controllers. Writes robustness.json (meta, conditions, results, episodes), "
                       "robustness.md and the plots. See corridor_env.sweep.")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--quick", action="store_true", help="tiny grid (under a minute)")
    p.add_argument("--n-ic", type=positive_int, default=None,
                   help="seeded initial conditions per cell (default 50; 3 with --quick)")
    p.add_argument("--n-samples", type=_samples, default=None,
                   help="episode length in samples (default: the scenario's; 40 with --quick)")
    p.add_argument("--controllers", nargs="+", default=None, metavar="NAME",
                   help="subset of controller names "
                   "(default: all NMPC variants, nmpc_improved_dc and nmpc_improved_footprint_dc "
                   "(dead-time compensated, delay axis only), kanayama, shipped RL models)")
    p.add_argument("--axes", nargs="+", default=None, choices=AXES, help="subset of the axes")
    p.add_argument("--models", type=Path, default=None,
                   help="directory of RL model directories to include (default: the shipped models)")
    p.add_argument("--n-jobs", type=worker_count, default=-1,
                   help="parallel workers (-1: all cores or cluster workers)")
    p.add_argument("--replot", action="store_true",
                   help="only rewrite robustness.md and the plots from OUT/robustness.json")
    p.add_argument("--checkpoint", type=Path, default=None, metavar="DIR",
                   help="write every finished cell to DIR and load the cells found there, so an "
                        "interrupted sweep resumes (empty it after changing a controller; "
                        "default: none)")
    p.add_argument("--backend", default="loky", choices=("loky", "dask", "ray"),
                   help="joblib backend (dask/ray: a cluster engine, see docs/guides/sweeps.md)")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="--backend dask: the distributed scheduler, e.g. tcp://10.0.0.5:8786 "
                   "(default: a LocalCluster of --n-jobs worker processes on 127.0.0.1)")
    p.add_argument("--address", default=None, metavar="ADDRESS",
                   help="--backend ray: the Ray cluster, e.g. ray://10.0.0.5:10001 or auto "
                   "(default: a local Ray instance with --n-jobs CPUs)")
    p.set_defaults(func=_robustness)


def _backend_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> tuple[str, str | None]:
    """``(backend, address)`` of --backend/--scheduler/--address, each checked."""
    scheduler = getattr(args, "scheduler", None)
    address = getattr(args, "address", None)
    if scheduler is not None and args.backend != "dask":
        parser.error("--scheduler: applies to --backend dask only")
    if address is not None and args.backend != "ray":
        parser.error("--address: applies to --backend ray only")
    return args.backend, scheduler if args.backend == "dask" else address


def _run_on_backend(parser: argparse.ArgumentParser, backend_name: str, address: str | None,
                    n_jobs: int, work: Callable[[], Any]) -> Any:
    """``work()`` on the joblib backend; an unreachable cluster is a usage error (a missing extra is
    one before, :func:`_check_backend`)."""
    from corridor_env.sweep import ClusterUnreachableError, backend

    _check_backend(parser, backend_name)
    flag = {"dask": "--scheduler", "ray": "--address"}.get(backend_name, "--backend")
    try:
        with backend(backend_name, address, None if n_jobs == -1 else n_jobs):
            return work()
    except ClusterUnreachableError as exc:
        parser.error(f"{flag} {address}: {exc}")


def _check_backend(parser: argparse.ArgumentParser, backend_name: str) -> None:
    """A usage error naming --backend and the extra to install when its engine is missing."""
    from corridor_env.extras import MissingExtraError
    from corridor_env.sweep import check_backend

    try:
        check_backend(backend_name)
    except MissingExtraError as exc:
        parser.error(f"--backend {backend_name}: {exc}")


def _replot(parser: argparse.ArgumentParser, path: Path, write: Callable[..., Any]) -> int:
    """``--replot``: rewrite the tables and plots of a saved document (``path``) beside it."""
    if not path.is_file():
        parser.error(f"--replot: {path} does not exist")
    _out_dir(parser, path.parent)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        parser.error(f"--replot: {path} cannot be read ({exc})")
    write(doc, path.parent, tables_only=True)
    return 0


def _robustness(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from controllers.registry import names as registered
    from corridor_env.report import write_sweep
    from corridor_env.sweep import DC_SUFFIX, IC_RANGE, aggregate, conditions
    from corridor_nmpc.experiments import run_sweep

    if args.replot:
        return _replot(parser, args.out / "robustness.json", write_sweep)
    if args.models is not None:
        if not args.models.is_dir():
            parser.error(f"--models {args.models}: no such directory")
        rl = _model_dirs(args.models)
        if not rl:
            parser.error(f"--models {args.models}: holds no model directory (a directory with model.zip "
                         "or an rl-zoo3 run directly under it)")
    else:
        rl = {n: n for n in registered("rl")}
    nmpc = list(registered("nmpc"))
    known = nmpc + list(registered("kanayama")) + list(rl)
    known += [n + DC_SUFFIX for n in nmpc]  # dead-time compensated, on the delay axis
    backend_name, address = _backend_args(parser, args)
    _check_backend(parser, backend_name)
    if args.quick:
        default = ["nmpc_improved", "nmpc_footprint", "kanayama"]
    else:
        default = (nmpc + [f"nmpc_{v}{DC_SUFFIX}" for v in ("improved", "improved_footprint")]
                   + ["kanayama"] + list(rl))
    if args.models is not None and args.controllers is None:
        logger.info("--models: %s", ", ".join(rl))
    n_ic = args.n_ic or (3 if args.quick else 50)
    n_samples = args.n_samples or (40 if args.quick else None)
    conds = conditions(args.quick, args.axes)
    if not conds:
        parser.error(f"--axes: no condition on axes {args.axes}")
    has_delay = any(c.axis == "delay" for c in conds)
    if args.controllers is None and not has_delay:
        dropped = [n for n in default if n.endswith(DC_SUFFIX)]
        default = [n for n in default if not n.endswith(DC_SUFFIX)]
        if dropped:
            logger.info("not run: %s (the delay axis only, not in --axes)", ", ".join(dropped))
    where = f" (known in --models {args.models})" if args.models is not None else ""
    names = _controller_list(parser, args.controllers, known, flag="--controllers" + where)
    idle = [n for n in names if n.endswith(DC_SUFFIX)] if not has_delay else []
    if idle:
        parser.error(f"--controllers: {', '.join(idle)} run on the delay axis only, which --axes "
                     f"{' '.join(args.axes)} leaves out")
    if args.checkpoint is not None:
        _out_dir(parser, args.checkpoint, "--checkpoint")
    out = _out_dir(parser, args.out)
    policies = {n: rl[n] if n in rl else n for n in names}
    seeds = list(range(n_ic))
    t0 = time.perf_counter()
    result = _run_on_backend(parser, backend_name, address, args.n_jobs,
                             lambda: run_sweep(conds, policies, seeds, n_samples, args.n_jobs,
                                               checkpoint=args.checkpoint))
    results, episodes = aggregate(result, conds)
    meta = {"command": "corridor-nmpc robustness " + " ".join(args.argv), "quick": args.quick, "n_ic": n_ic,
            "n_samples": n_samples, "ic_range": list(IC_RANGE), "controllers": names,
            "rl_models": {n: rl[n] for n in rl}, "seeds": seeds, "wall_time_s": time.perf_counter() - t0,
            "n_jobs": args.n_jobs, "backend": args.backend, "scheduler": args.scheduler,
            "address": args.address}
    doc = {"meta": meta,
           "conditions": [{"axis": c.axis, "level": c.level, "label": c.label, "key": c.key,
                           "scenario": c.scenario, "env_kwargs": dict(c.env_kwargs)} for c in conds],
           "results": results, "episodes": episodes}
    write_sweep(doc, out)
    logger.info("wrote %s, robustness.md and plots in %.1f s", out / "robustness.json", meta["wall_time_s"])
    return 0


# ---------------------------------------------------------------------------- delay
def _add_delay(sub: Any) -> None:
    from corridor_env.sweep import BACKENDS, DELAY_SCENARIOS

    p = sub.add_parser("delay", formatter_class=_Formatter,
                       help="dead-time compensation study: NMPC on a 3-sample input delay",
                       description="The improved, standard and improved_footprint NMPC on a 3-sample "
                       "input delay: uncompensated, compensated, and compensated with the delay off by "
                       "one sample either way, on the recovery line and circle and the three aisles, "
                       "n-ic seeded initial conditions per cell. Writes delay.json (every episode's "
                       "metrics) and delay.md (the tables).")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--n-ic", type=positive_int, default=50, help="seeded initial conditions per cell")
    p.add_argument("--n-samples", type=_samples, default=None,
                   help="episode length in samples (default: the scenario's)")
    p.add_argument("--scenarios", nargs="+", default=list(DELAY_SCENARIOS), choices=DELAY_SCENARIOS,
                   metavar="NAME", help="scenarios (default: " + " ".join(DELAY_SCENARIOS) + ")")
    p.add_argument("--n-jobs", type=worker_count, default=-1, help="parallel workers (-1: all cores)")
    p.add_argument("--backend", default="loky", choices=BACKENDS, help="joblib backend")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="--backend dask: the distributed scheduler (default: a LocalCluster)")
    p.add_argument("--address", default=None, metavar="ADDRESS",
                   help="--backend ray: the Ray cluster (default: a local Ray instance)")
    p.add_argument("--replot", action="store_true", help="only rewrite delay.md from OUT/delay.json")
    p.set_defaults(func=_delay)


def _delay(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from corridor_env.report import write_delay_study
    from corridor_nmpc.experiments import delay_study

    if args.replot:
        return _replot(parser, args.out / "delay.json", write_delay_study)
    backend_name, address = _backend_args(parser, args)
    out = _out_dir(parser, args.out)
    t0 = time.perf_counter()
    doc = _run_on_backend(parser, backend_name, address, args.n_jobs, lambda: delay_study(
        list(range(args.n_ic)), args.n_samples, args.n_jobs, args.scenarios))
    doc["meta"].update(command="corridor-nmpc delay " + " ".join(args.argv),
                       wall_time_s=time.perf_counter() - t0, backend=args.backend)
    write_delay_study(doc, out)
    logger.info("wrote %s and delay.md in %.1f s", out / "delay.json", doc["meta"]["wall_time_s"])
    return 0


def _add_rl_report(sub: Any) -> None:
    p = sub.add_parser("rl-report", formatter_class=_Formatter,
                       help="RL benchmark: export a training campaign, evaluate every seed, aggregate",
                       description="Exports each finished run of a training campaign (python -m "
                       "corridor_nmpc.training campaign OUT 2) into the models directory, evaluates every "
                       "seed beside nmpc_improved, nmpc_standard and kanayama_tl on the held-out family, "
                       "the paper suite and the curving aisles, and writes results.json, results.md and "
                       "performance profiles: IQM over seeds with stratified-bootstrap intervals, the worst "
                       "seed, probability of improvement (docs/rl.md).")
    p.add_argument("campaign", type=Path, help="training campaign directory (ALGO_sK/done.json runs)")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--models", type=Path, default=None,
                   help="models directory to export into (default: the shipped models directory)")
    p.add_argument("--readme", type=Path, default=None, help="README whose generated RL block is rewritten")
    p.add_argument("--budget", default="", help="the declared training budget, quoted in the report")
    p.add_argument("--n-jobs", type=worker_count, default=2, help="parallel workers (-1: all cores)")
    p.set_defaults(func=_rl_report)


def _rl_report(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from controllers.rl import models_dir
    from corridor_nmpc.rl_report import build

    if not args.campaign.is_dir():
        parser.error(f"campaign: {str(args.campaign)!r} is not a directory")
    if args.readme is not None:
        writable_file(parser, args.readme, "--readme")
    _out_dir(parser, args.models or models_dir(), "--models")
    out = _out_dir(parser, args.out)
    build(args.campaign, out, args.models or models_dir(), args.n_jobs, args.readme, budget=args.budget)
    return 0


# ---------------------------------------------------------------------------- train / bench / list
_TRAIN_HELP = f"""usage: corridor-nmpc train [ZOO OPTIONS]

Train an RL baseline with rl-zoo3 (python -m rl_zoo3.train) and the project's additions
(corridor_nmpc.training). The project's defaults, applied unless the option is given:

  --env {TRAIN_DEFAULT_ENV}   the RL training distribution (random paths and initial errors)
  --algo ppo                              ppo, sac or ppo_lagrangian
  --conf-file models/hyperparams/ALGO.yml the shipped hyperparameters of the algorithm (package data)
  --gym-packages corridor_env             registers the env ids in the zoo

Example: corridor-nmpc train --algo ppo -n 200000 --seed 0 --log-folder logs
The batched env (n_envs robots stepped at once, docs/rl.md section 8):
  corridor-nmpc train --algo ppo --vec-env batched --hyperparams n_envs:64 n_steps:32
Export a run into a model directory: python -m corridor_nmpc.training export RUN_DIR models/ppo

rl-zoo3's own options follow.

"""


def _add_train(sub: Any) -> None:
    p = sub.add_parser("train", add_help=False,
                       help="train an RL baseline (rl-zoo3 with the project's defaults)")
    p.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(func=_train)


class _QuietParser(argparse.ArgumentParser):
    """A parser whose errors raise :class:`ValueError` instead of printing and exiting."""

    def error(self, message: str) -> Any:
        raise ValueError(message)


def _zoo_options() -> argparse.ArgumentParser:
    """The options of ``train`` the project checks before handing everything to rl-zoo3 (their
    spellings as the zoo's parser has them)."""
    p = _QuietParser(add_help=False, allow_abbrev=False)
    p.add_argument("--algo", default="ppo")
    p.add_argument("--env", default=TRAIN_DEFAULT_ENV)
    p.add_argument("--gym-packages", nargs="+", default=["corridor_env"])
    p.add_argument("-conf", "--conf-file", "--conf", dest="conf_file", default=None)
    p.add_argument("--vec-env", default="dummy")
    p.add_argument("-f", "--log-folder", dest="log_folder", default="logs")
    p.add_argument("-tb", "--tensorboard-log", dest="tensorboard_log", default="")
    p.add_argument("--track", action="store_true")
    p.add_argument("-i", "--trained-agent", dest="trained_agent", default="")
    for flag in ("--hyperparams", "--env-kwargs", "--eval-env-kwargs"):
        p.add_argument(flag, nargs="+", default=None)
    p.add_argument("-params", dest="hyperparams", nargs="+", default=None)
    return p


def _check_train(parser: argparse.ArgumentParser, rest: list[str]) -> None:
    """The usage errors of ``train`` (rl-zoo3's own parser checks the rest): the ``rl`` extra, the
    env id, the algorithm and its hyperparameter file, the vec env, the log folder, the optional
    packages some flags need and the zoo's ``KEY:VALUE`` lists."""
    import ast
    import importlib

    import gymnasium as gym

    require_extra(parser, "", "rl_zoo3", "rl", "RL training")
    from corridor_env.env_ids import ENV_ID
    from corridor_env.params import did_you_mean
    from corridor_nmpc.training import BATCHED_VEC_ENV, hyperparams_dir

    try:
        opts, _ = _zoo_options().parse_known_args(rest)
    except ValueError:  # a flag without its value: the zoo's parser says so
        return
    for module in opts.gym_packages:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            parser.error(f"--gym-packages {module}: cannot be imported ({exc})")
    registered = sorted(gym.envs.registry)
    if opts.env not in registered:
        parser.error(f"--env {opts.env}: not a registered env id{did_you_mean(opts.env, registered)} (the "
                     f"project's: {TRAIN_DEFAULT_ENV}, {ENV_ID}; --gym-packages MODULE registers others)")
    from rl_zoo3.utils import ALGOS

    algos = sorted({*ALGOS, "ppo_lagrangian"})
    if opts.algo not in algos:
        parser.error(f"--algo {opts.algo}: not one of {algos}{did_you_mean(opts.algo, algos)}")
    if opts.conf_file is None:
        shipped = sorted(f.stem for f in hyperparams_dir().glob("*.yml"))
        if opts.algo not in shipped:
            parser.error(f"--algo {opts.algo}: no shipped hyperparameters (shipped: {', '.join(shipped)}); "
                         "give --conf-file")
        conf = hyperparams_dir() / f"{opts.algo}.yml"
    else:
        conf = Path(opts.conf_file)
    if conf.suffix in (".yml", ".yaml"):
        import yaml

        try:
            entries = yaml.safe_load(conf.read_text())
        except (OSError, yaml.YAMLError) as exc:
            parser.error(f"--conf-file {conf}: cannot be read ({exc})")
        if not isinstance(entries, dict) or opts.env not in entries:
            keys = sorted(entries) if isinstance(entries, dict) else []
            parser.error(f"--conf-file {conf}: no hyperparameters for --env {opts.env} (its entries: "
                         f"{', '.join(map(str, keys)) or 'none'})")
    vec_envs = ("dummy", "subproc", BATCHED_VEC_ENV)
    if opts.vec_env not in vec_envs:
        parser.error(f"--vec-env {opts.vec_env}: not one of {vec_envs}")
    if opts.vec_env == BATCHED_VEC_ENV and opts.env not in (TRAIN_DEFAULT_ENV, ENV_ID):
        parser.error(f"--vec-env {BATCHED_VEC_ENV}: only for the project's envs ({TRAIN_DEFAULT_ENV}, "
                     f"{ENV_ID}), not --env {opts.env}")
    _out_dir(parser, Path(opts.log_folder), "--log-folder")
    if opts.tensorboard_log:
        require_extra(parser, "--tensorboard-log", "tensorboard", None, "logging to TensorBoard")
        _out_dir(parser, Path(opts.tensorboard_log), "--tensorboard-log")
    if opts.track:
        require_extra(parser, "--track", "wandb", None, "tracking with Weights & Biases")
    agent = opts.trained_agent
    if agent and not (agent.endswith(".zip") and Path(agent).is_file()):
        parser.error(f"--trained-agent {opts.trained_agent}: not a model .zip file")
    for flag, items in (("--hyperparams", opts.hyperparams), ("--env-kwargs", opts.env_kwargs),
                        ("--eval-env-kwargs", opts.eval_env_kwargs)):
        for item in items or ():
            key, sep, value = item.partition(":")
            try:
                ast.parse(value, mode="eval")
                ok = bool(key and sep and value)
            except SyntaxError:
                ok = False
            if not ok:
                parser.error(f"{flag} {item}: must be KEY:VALUE with a Python literal or expression as the "
                             "value (e.g. n_envs:8)")


def _train(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    rest = list(args.rest)
    if {"-h", "--help"} & set(rest):
        sys.stdout.write(_TRAIN_HELP)
        sys.stdout.flush()
        require_extra(parser, "", "rl_zoo3", "rl", "RL training (and the list of rl-zoo3's options)")
    else:
        _check_train(parser, rest)
    from corridor_nmpc.training import main as train_main

    if not any(a == "--env" or a.startswith("--env=") for a in rest):
        rest += ["--env", TRAIN_DEFAULT_ENV]
    return int(train_main(rest))


_BENCHES: dict[str, tuple[str, str]] = {
    "env": ("corridor_nmpc.bench_env", "env.step through gym.make against Pendulum-v1"),
    "solvers": ("corridor_nmpc.bench_solvers", "every NMPC variant x solver, side by side"),
    "rl": ("corridor_nmpc.bench_rl", "PPO training throughput against Pendulum-v1"),
}


def _add_bench(sub: Any) -> None:
    p = sub.add_parser("bench", add_help=False, formatter_class=_Formatter,
                       usage="corridor-nmpc bench {" + ",".join(_BENCHES) + "} [OPTIONS]",
                       help="benchmarks: " + ", ".join(f"{k} ({v[1]})" for k, v in _BENCHES.items()),
                       description="Side-by-side benchmarks; corridor-nmpc bench NAME --help shows the "
                       "options of one:\n\n" + "\n".join(f"  {k:8s} {v[1]}" for k, v in _BENCHES.items()))
    p.add_argument("rest", nargs=argparse.REMAINDER)
    p.set_defaults(func=_bench)


def _bench(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    import importlib

    rest = list(args.rest)
    if not rest:
        parser.error("bench: choose one of " + ", ".join(_BENCHES))
    if rest[0] in ("-h", "--help"):
        parser.print_help()
        return 0
    which, rest = rest[0], rest[1:]
    if which not in _BENCHES:
        parser.error(f"bench: invalid choice {which!r} (which benchmark: choose from {', '.join(_BENCHES)})")
    if which == "rl":
        require_extra(parser, "", "rl_zoo3", "rl", "bench rl (the shipped hyperparameters)")
    module = importlib.import_module(_BENCHES[which][0])
    return int(module.main(rest))


def _add_list(sub: Any) -> None:
    p = sub.add_parser("list", formatter_class=_Formatter,
                       help="list controllers, scenarios, suites and the optional extras",
                       description="The registered controllers (name, family, what it is), the scenarios "
                       "and multi-IC studies, the suites (evaluate's and compare --scenarios'), and the "
                       "optional extras with whether each is installed.")
    p.set_defaults(func=_list)


def _installed(module: str) -> bool:
    import importlib.util

    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):  # a module set to None in sys.modules, a broken parent
        return False


def _list(args: argparse.Namespace, parser: argparse.ArgumentParser) -> int:
    from controllers.registry import REGISTRY
    from corridor_env.evaluation import SUITE_DESCRIPTIONS
    from corridor_env.extras import EXTRAS, install_hint
    from corridor_env.scenarios import MULTI_IC_STUDIES, SCENARIOS

    width = max(len(n) for n in REGISTRY)
    fam = max(len(e.family) for e in REGISTRY.values())
    lines = ["controllers:"] + [f"  {n:{width}s}  {e.family:{fam}s}  {e.description}"
                                for n, e in REGISTRY.items()]
    lines += ["scenarios:", "  " + " ".join(SCENARIOS),
              "multi-IC studies:", "  " + " ".join(MULTI_IC_STUDIES),
              "suites:"] + [f"  {k:8s}  {v}" for k, v in SUITE_DESCRIPTIONS.items()]
    lines += ["extras:"]
    for name, (modules, what) in EXTRAS.items():
        state = ("installed" if all(_installed(m) for m in modules)
                 else f"not installed: {install_hint(name)}")
        lines.append(f"  {name:8s}  {what}; {state}")
    sys.stdout.write("\n".join(lines) + "\n")
    return 0


SUBCOMMANDS = ("reproduce", "compare", "robustness", "delay", "train", "rl-report", "bench", "list", "cache",
               "export-c")


def build_parser() -> argparse.ArgumentParser:
    """The ``corridor-nmpc`` argument parser."""
    from corridor_nmpc import __version__

    parser = argparse.ArgumentParser(prog="corridor-nmpc", description=plain(__doc__ or ""),
                                     formatter_class=_Formatter)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    from corridor_nmpc.cache_cli import add_cache_command
    from corridor_nmpc.export_c import add_export_command

    for add in (_add_reproduce, _add_compare, _add_robustness, _add_delay, _add_train, _add_rl_report,
                _add_bench, _add_list, add_cache_command, add_export_command):
        add(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``corridor-nmpc``; returns the exit status (2 for bad arguments)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    from corridor_nmpc import check_controllers

    try:
        check_controllers()
    except ImportError as exc:
        sys.stderr.write(f"corridor-nmpc: {exc}\n")
        return 1
    parser = build_parser()
    command = next((a for a in argv if not a.startswith("-")), None)
    if command in ("train", "bench"):
        # everything after the command goes to the zoo or the benchmark unchanged (argparse's
        # REMAINDER does not take a leading option such as "--algo" or "--help")
        head = argv[:argv.index(command)]
        args = parser.parse_args([*head, command])
        args.rest = argv[argv.index(command) + 1:]
    else:
        args, unknown = parser.parse_known_args(argv)
        if unknown:
            parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    if args.command is None:
        parser.print_help()
        return 2
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.INFO, format="%(message)s")
    args.argv = argv[argv.index(args.command) + 1:]
    sub_parser = _subparser(parser, args.command)
    func: Callable[[argparse.Namespace, argparse.ArgumentParser], int] = args.func
    return func(args, sub_parser)


def _subparser(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    for action in parser._actions:  # noqa: SLF001 - argparse keeps subparsers here
        if isinstance(action, argparse._SubParsersAction):  # noqa: SLF001
            return action.choices[name]
    raise RuntimeError("no subparsers")  # pragma: no cover


def script(command: str) -> Callable[[Sequence[str] | None], int]:
    """``main`` of one subcommand, for the thin wrappers in ``scripts/``."""
    def run(argv: Sequence[str] | None = None) -> int:
        return main([command, *(sys.argv[1:] if argv is None else argv)])
    return run


if __name__ == "__main__":
    raise SystemExit(main())
