"""Evaluation as a library: policy factories on a suite of scenarios, in one call.

``policies`` maps a label to a factory ``env -> policy`` (any object with stable-baselines3's
``predict``; picklable by joblib for ``n_jobs > 1``, which lambdas and closures are through
cloudpickle) or a :class:`PolicySpec` (a factory with the env keywords it needs). Controller names
(``"nmpc_improved"``, ``"rl_ppo"``) are resolved above this layer, by
``corridor_nmpc.experiments.evaluate``. Suites (:data:`SUITE_NAMES`) are ``paper``, ``aisles``,
``heldout`` or any list of suite / scenario / multi-IC study names or :class:`Case` objects. Every
episode is
:func:`corridor_env.runner.run_episode`, one task per (case, label) on joblib's current backend.
The result is plain data (:class:`EvaluationResult`); ``corridor_env.report`` writes it.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections import Counter
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from corridor_env.deprecation import register, warn_renamed
from corridor_env.env_ids import ENV_ID
from corridor_env.metrics import aggregate_metrics, fallback_pct, infeasible_start
from corridor_env.params import MAX_N_SAMPLES, check_integer, check_n_jobs, check_writable_dir
from corridor_env.runner import Policy, PolicyContractError, check_policy, run_episode
from corridor_env.scenarios import MULTI_IC_STUDIES, SCENARIOS, episodes_of

logger = logging.getLogger(__name__)
register("corridor_env.evaluation.evaluate", "controller names", "corridor_nmpc.experiments.evaluate")
register("EvaluationResult", "to_markdown", "corridor_env.report.tables_markdown(result)")
register("EvaluationResult", "save", "corridor_env.report.write_evaluation(result, directory)")

PolicyFactory = Callable[[gym.Env], Policy]

#: Paper tables in the order of the study (``multi_ic_line_alpha0`` is the project's addition: the
#: paper does not settle the line angle of its multi-IC test, docs/formulation.md §5).
PAPER_TABLES: tuple[str, ...] = ("nominal_line", "nominal_circle", "recovery_line", "recovery_circle",
                                 "hardware_line", "hardware_circle", *MULTI_IC_STUDIES)
AISLE_TABLES: tuple[str, ...] = ("s_curve", "aisle_turn", "lane_change")
SUITES: Mapping[str, tuple[str, ...]] = {"paper": PAPER_TABLES, "aisles": AISLE_TABLES}
#: The frozen held-out test family (:mod:`corridor_env.heldout`), a suite of its own cases.
HELDOUT_SUITE = "heldout"
#: Every suite name ``evaluate`` takes, and what each runs (``corridor-nmpc list`` shows them).
SUITE_NAMES: tuple[str, ...] = (*SUITES, HELDOUT_SUITE)
SUITE_DESCRIPTIONS: Mapping[str, str] = {
    "paper": "every table of the paper's study: " + ", ".join(PAPER_TABLES),
    "aisles": "the curving aisles: " + ", ".join(AISLE_TABLES),
    HELDOUT_SUITE: "the frozen held-out family of 40 cases (corridor_env.heldout; line, circle, curve, "
                   "plant, ood)",
}
#: Series kept per episode for the figures (``keep_series=True``).
SERIES_KEYS = ("t", "x", "y", "x_ref", "y_ref", "e_lat", "e_lon", "e_psi")


@dataclass(frozen=True)
class PolicySpec:
    """A policy factory and the env keywords it needs (e.g. an RL model's ``obs_frame`` and
    ``horizon``); a controller name with overrides for the registry is resolved by
    ``corridor_nmpc.experiments`` before it gets here."""

    policy: PolicyFactory | str
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (isinstance(self.policy, str) or callable(self.policy)):
            raise TypeError(f"policy must be a factory env -> policy or a controller name, "
                            f"got {type(self.policy).__name__}")
        if self.overrides and not isinstance(self.policy, str):
            raise ValueError("overrides apply to a controller name only, not to a factory")


@dataclass(frozen=True)
class Case:
    """One table of an evaluation: a scenario, env keywords, and its episodes.

    ``episodes`` holds ``(seed offset, reset options or None)`` per episode; ``multi`` marks a case
    whose table entry is the mean ± std over its episodes (the multi-IC studies)."""

    name: str
    scenario: str
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)
    episodes: tuple[tuple[int, Mapping[str, Any] | None], ...] = ((0, None),)
    multi: bool = False
    description: str = ""

    def __post_init__(self) -> None:
        if self.scenario not in SCENARIOS:
            raise ValueError(f"scenario must be one of {sorted(SCENARIOS)}, got {self.scenario!r}")
        if not self.episodes:
            raise ValueError(f"episodes of case {self.name!r} must not be empty")

    @property
    def n_samples(self) -> int:
        """Samples per episode."""
        return int(self.env_kwargs.get("n_samples", SCENARIOS[self.scenario].n_samples))

    def make_env(self, **extra: Any) -> gym.Env:
        """The case's env (``extra``: e.g. a policy's observation layout)."""
        import corridor_env  # noqa: F401  (registers the env id)

        return gym.make(ENV_ID, scenario=self.scenario, **{**self.env_kwargs, **extra})


def case_of(name: str, n_samples: int | None = None) -> Case:
    """The :class:`Case` of a scenario or multi-IC study name (``n_samples`` shortens it)."""
    base, overrides, options = episodes_of(name)
    env_kwargs: dict[str, Any] = dict(overrides)
    if n_samples is not None:
        env_kwargs["n_samples"] = n_samples
    if name in MULTI_IC_STUDIES:
        desc = f"multi-IC study on {base}" + (f" with {dict(overrides)}" if overrides else "")
    else:
        desc = SCENARIOS[name].description
    return Case(name, base, env_kwargs, tuple((0, o) for o in options), multi=len(options) > 1,
                description=desc)


def unknown_name_message(value: object, what: str = "suite") -> str:
    """The error of a name that is no suite, scenario or multi-IC study: every choice of each
    kind, and the closest one."""
    from corridor_env.params import did_you_mean

    names = [*SUITE_NAMES, *SCENARIOS, *MULTI_IC_STUDIES]
    return (f"{what} must be a suite ({', '.join(SUITE_NAMES)}), a scenario ({', '.join(SCENARIOS)}) or a "
            f"multi-IC study ({', '.join(MULTI_IC_STUDIES)}), got {value!r}{did_you_mean(value, names)}")


def is_case_name(name: object) -> bool:
    """A suite, scenario or multi-IC study name."""
    return isinstance(name, str) and (name in SUITE_NAMES or name in SCENARIOS or name in MULTI_IC_STUDIES)


def _suite_cases(name: str, n_samples: int | None) -> list[Case]:
    if name == HELDOUT_SUITE:
        from corridor_env.heldout import case_records

        return [Case(**r) for r in case_records(n_samples=n_samples)]
    return [case_of(n, n_samples) for n in SUITES[name]]


def cases_of(suite: str | Sequence[str | Case], n_samples: int | None = None) -> list[Case]:
    """Cases of a suite name (:data:`SUITE_NAMES`), or of a list of suite / scenario / study names and
    :class:`Case` objects (a suite in the list stands for its cases). An unknown name is a
    ValueError listing the suites, scenarios and studies, with the closest one."""
    items: list[Any] = [suite] if isinstance(suite, str) else list(suite)
    if not items:
        raise ValueError("suite must name at least one scenario")
    out: list[Case] = []
    for i, item in enumerate(items):
        if isinstance(item, Case):
            out.append(item)
        elif not is_case_name(item):
            raise ValueError(unknown_name_message(item, "suite" if isinstance(suite, str) else f"suite[{i}]"))
        elif item in SUITE_NAMES:
            out += _suite_cases(item, n_samples)
        else:
            out.append(case_of(item, n_samples))
    dup = [n for n, k in Counter(c.name for c in out).items() if k > 1]
    if dup:
        raise ValueError(f"suite has duplicate case names {dup}")
    return out


@dataclass
class EpisodeRecord:
    """One evaluated episode: its metrics and what the policy reported."""

    case: str
    label: str
    index: int
    seed: int
    options: dict[str, Any] | None
    metrics: dict[str, float | None]
    first_status: str | None
    first_success: bool | None
    infeasible_start: bool
    fallback_steps: dict[str, int]
    fallback_pct: float | None
    action_ms: float
    initial: tuple[float, float]
    plant: dict[str, Any]
    series: dict[str, np.ndarray] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """The ``runs.json`` entry (no series)."""
        return {"case": self.case, "controller": self.label, "index": self.index, "seed": self.seed,
                "options": self.options, "first_status": self.first_status,
                "first_success": self.first_success, "infeasible_start": self.infeasible_start,
                "fallback_steps": self.fallback_steps, "fallback_pct": self.fallback_pct,
                "action_ms": self.action_ms, "initial": list(self.initial), "plant": self.plant,
                "metrics": self.metrics}


    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> EpisodeRecord:
        """The record of a :meth:`to_json` entry (no series)."""
        return cls(case=d["case"], label=d["controller"], index=int(d["index"]), seed=int(d["seed"]),
                   options=d["options"], metrics=dict(d["metrics"]), first_status=d["first_status"],
                   first_success=d["first_success"], infeasible_start=bool(d["infeasible_start"]),
                   fallback_steps=dict(d["fallback_steps"]), fallback_pct=d["fallback_pct"],
                   action_ms=float(d["action_ms"]), initial=tuple(d["initial"]), plant=dict(d["plant"]))


def task_key(case: Case, label: str, policy: Any, seed: int) -> str:
    """Checkpoint key of one (case, label) task: a hash of the case (scenario, env keywords,
    episodes), the label, what the label resolves to (its name, or the factory's qualified name,
    with the spec's env keywords and overrides) and the evaluation seed. Code changes are not in
    the key: empty the checkpoint directory after changing a controller."""
    import hashlib

    if isinstance(policy, PolicySpec):
        ident: Any = [_identity(policy.policy), dict(policy.env_kwargs), dict(policy.overrides)]
    else:
        ident = _identity(policy)
    blob = json.dumps([case.name, case.scenario, dict(case.env_kwargs), [list(e) for e in case.episodes],
                       label, ident, int(seed)], sort_keys=True, default=repr)
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def _identity(policy: Any) -> str:
    """What a policy value stands for: a name, a dataclass factory's fields (e.g. a registry
    ``ControllerSpec``: its name, overrides and env keywords), or a function's qualified name with
    a ``functools.partial``'s arguments."""
    import dataclasses

    if isinstance(policy, str):
        return policy
    if dataclasses.is_dataclass(policy) and not isinstance(policy, type):
        return f"{type(policy).__module__}.{type(policy).__qualname__}{policy!r}"
    func = getattr(policy, "func", policy)  # functools.partial
    name = f"{getattr(func, '__module__', '')}.{getattr(func, '__qualname__', type(func).__name__)}"
    args = getattr(policy, "args", ())
    kwargs = getattr(policy, "keywords", {})
    return f"{name}{args!r}{sorted(kwargs.items())!r}" if (args or kwargs) else name


class PolicyError(RuntimeError):
    """A policy raised during :func:`evaluate`: the message names the label, the case, the episode
    and the step (``step`` is None when the factory itself raised). The policy's exception is the
    ``__cause__``."""

    def __init__(self, message: str, label: str, case: str, step: int | None) -> None:
        super().__init__(message, label, case, step)
        self.label, self.case, self.step = label, case, step

    def __str__(self) -> str:
        return str(self.args[0])


#: The function that turns a controller name (and overrides) into a factory, registered by the
#: controllers layer when it is imported (``controllers.registry``); None until then.
_name_resolver: Callable[..., PolicyFactory] | None = None


def register_name_resolver(resolver: Callable[..., PolicyFactory]) -> None:
    """Let the (deprecated) controller names in ``policies`` resolve through ``resolver(name,
    **overrides)``; a higher layer calls this, this module never imports one."""
    global _name_resolver
    _name_resolver = resolver


def _resolve(label: str, value: Any) -> tuple[PolicyFactory, dict[str, Any]]:
    """(picklable factory, env keywords) of one ``policies`` entry."""
    spec = value if isinstance(value, PolicySpec) else PolicySpec(value)
    if isinstance(spec.policy, str):
        if _name_resolver is None:
            raise ValueError(f"policies[{label!r}]: {spec.policy!r} is a controller name; names are "
                             "resolved by corridor_nmpc.experiments.evaluate (or pass the factory "
                             "controllers.controller_spec(name))")
        warn_renamed("corridor_env.evaluation.evaluate", "controller names",
                     "corridor_nmpc.experiments.evaluate", stacklevel=5)
        try:
            reg = _name_resolver(spec.policy, **dict(spec.overrides))
        except ValueError as exc:
            raise ValueError(f"policies[{label!r}]: {exc}") from None
        return reg, {**getattr(reg, "env_kwargs", {}), **spec.env_kwargs}
    return spec.policy, dict(spec.env_kwargs)


class _Counted:
    """A policy seen through ``evaluate``: counts the steps so an exception can name its step."""

    def __init__(self, policy: Any) -> None:
        self.policy = policy
        self.step = 0
        self._contract_name = type(policy).__name__

    @property
    def last_info(self) -> Any:
        return getattr(self.policy, "last_info", None)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> Any:
        out = self.policy.predict(observation, state=state, episode_start=episode_start,
                                  deterministic=deterministic)
        self.step += 1
        return out


def _run_task(case: Case, label: str, factory: PolicyFactory, env_kwargs: Mapping[str, Any], seed: int,
              keep_series: bool) -> list[EpisodeRecord]:
    """Every episode of one (case, label), in one worker: one env, one policy."""
    env = case.make_env(**env_kwargs)
    try:
        try:
            policy = factory(env)
        except Exception as exc:
            raise PolicyError(f"policy {label!r} on case {case.name!r}: its factory raised "
                              f"{type(exc).__name__}: {exc}", label, case.name, None) from exc
        try:
            check_policy(policy)
        except PolicyContractError as exc:
            raise PolicyError(f"policy {label!r} on case {case.name!r}: its factory returned a policy that "
                              f"breaks the contract: {exc}", label, case.name, None) from exc
        records = []
        for index, (offset, options) in enumerate(case.episodes):
            reset = getattr(policy, "reset", None)
            if callable(reset):
                reset()
            ep_seed = seed + int(offset)
            counted = _Counted(policy)
            try:
                res = run_episode(env, counted, seed=ep_seed, options=dict(options) if options else None)
            except PolicyContractError as exc:
                step = max(counted.step - 1, 0)  # predict returned: the step it returned at
                raise PolicyError(f"policy {label!r} on case {case.name!r} (episode {index}, seed "
                                  f"{ep_seed}) broke the contract at step {step}: {exc}", label,
                                  case.name, step) from exc
            except Exception as exc:
                raise PolicyError(f"policy {label!r} on case {case.name!r} (episode {index}, seed "
                                  f"{ep_seed}) raised at step {counted.step}: {type(exc).__name__}: "
                                  f"{exc}", label, case.name, counted.step) from exc
            log = res.log
            info = log.policy_info
            series: dict[str, np.ndarray] = {}
            if keep_series:
                series = {"t": log.t, "x": log.state[:, 0], "y": log.state[:, 1],
                          "x_ref": log.reference[:, 0], "y_ref": log.reference[:, 1],
                          "e_lat": log.e_lat, "e_lon": log.e_lon, "e_psi": log.e_psi}
            plant = getattr(env.unwrapped, "plant_values", {}) or {}
            records.append(EpisodeRecord(
                case=case.name, label=label, index=index, seed=ep_seed,
                options=dict(options) if options else None, metrics=dict(res.metrics),
                first_status=str(info[0].get("status")) if info else None,
                first_success=bool(info[0].get("success")) if info else None,
                infeasible_start=infeasible_start(info),
                fallback_steps=dict(Counter(str(i.get("fallback_source"))
                                            for i in info if i.get("fallback"))),
                fallback_pct=fallback_pct(info),
                action_ms=float(1e3 * np.median(log.predict_time_s)) if log.predict_time_s.size else 0.0,
                initial=(float(log.e_lat[0]), float(log.e_psi[0])),
                plant={k: v for k, v in plant.items() if v not in (0, 0.0, None)},
                series=series,
            ))
        return records
    finally:
        env.close()


@dataclass
class EvaluationResult:
    """What :func:`evaluate` returns: the cases, the labels, every episode, and the tables."""

    cases: list[Case]
    labels: list[str]
    episodes: list[EpisodeRecord]
    wall_time_s: float = 0.0
    meta: dict[str, Any] = field(default_factory=dict)

    def records(self, case: str, label: str) -> list[EpisodeRecord]:
        """Episodes of one (case, label), in episode order."""
        return sorted((r for r in self.episodes if r.case == case and r.label == label),
                      key=lambda r: r.index)

    @property
    def tables(self) -> dict[str, dict[str, Any]]:
        """``{case: {label: metrics | None}}``: a single-episode case gives the episode's metrics, a
        multi-IC case ``{metric: {"mean", "std"}}`` (population std over its episodes); ``None`` is
        the paper's N/A (an episode whose first step the controller reported infeasible)."""
        out: dict[str, dict[str, Any]] = {}
        for case in self.cases:
            row: dict[str, Any] = {}
            for label in self.labels:
                recs = self.records(case.name, label)
                if not recs:
                    continue
                if any(r.infeasible_start for r in recs):
                    row[label] = None
                elif case.multi:
                    row[label] = aggregate_metrics([r.metrics for r in recs])
                else:
                    row[label] = dict(recs[0].metrics)
            if row:
                out[case.name] = row
        return out

    def summary(self, case: str, label: str) -> dict[str, Any]:
        """Table entry of one (case, label) with the extras a comparison shows: the metrics (mean
        over the episodes, ``<metric>_std`` for multi-IC cases) even where the paper's rule says
        N/A, ``infeasible_start`` (episode count), ``fallback_pct``, ``action_ms`` (median),
        ``never_recovered`` and ``n_episodes``."""
        recs = self.records(case, label)
        if not recs:
            raise ValueError(f"no episodes of ({case!r}, {label!r})")
        entry: dict[str, Any] = {}
        if len(recs) == 1:
            entry.update(recs[0].metrics)
        else:
            for key, agg in aggregate_metrics([r.metrics for r in recs]).items():
                entry[key] = agg["mean"]
                entry[f"{key}_std"] = agg["std"]
        entry["infeasible_start"] = sum(r.infeasible_start for r in recs)
        entry["fallback_pct"] = float(np.mean([r.fallback_pct or 0.0 for r in recs]))
        entry["action_ms"] = float(np.median([r.action_ms for r in recs]))
        entry["never_recovered"] = sum(r.metrics.get("recovery_s") is None for r in recs)
        entry["n_episodes"] = len(recs)
        return entry

    def summaries(self) -> dict[str, dict[str, dict[str, Any]]]:
        """:meth:`summary` of every (case, label)."""
        return {c.name: {lab: self.summary(c.name, lab) for lab in self.labels
                         if self.records(c.name, lab)} for c in self.cases}

    def to_markdown(self, title: str = "Evaluation", columns: Sequence[str] | None = None) -> str:
        """Deprecated: ``corridor_env.report.tables_markdown(result, ...)``."""
        warn_renamed("EvaluationResult", "to_markdown", "corridor_env.report.tables_markdown(result)")
        return _report().tables_markdown(self, title=title, columns=columns)

    def save(self, directory: str | Path, *, figures: bool = True, title: str = "Evaluation",
             columns: Sequence[str] | None = None, header: str = "") -> Path:
        """Deprecated: ``corridor_env.report.write_evaluation(result, directory, ...)``."""
        warn_renamed("EvaluationResult", "save", "corridor_env.report.write_evaluation(result, directory)")
        return _report().write_evaluation(self, Path(directory), figures=figures, title=title,
                                          columns=columns, header=header)


def _report() -> Any:
    """The writer module, for the deprecated methods above only (it never imports this module)."""
    from corridor_env import report

    return report


def evaluate(
    policies: Mapping[str, PolicyFactory | str | PolicySpec],
    suite: str | Sequence[str | Case],
    *,
    n_jobs: int = 1,
    seed: int = 0,
    progress: bool = True,
    n_samples: int | None = None,
    only: Mapping[str, Iterable[str]] | None = None,
    keep_series: bool = True,
    checkpoint: str | Path | None = None,
) -> EvaluationResult:
    """Evaluate every policy on every case of ``suite`` (see the module docstring).

    ``only`` restricts some cases to some labels (``{case: labels}``; the paper's study runs each
    scenario with the controllers the paper ran on it); a label it names must be in ``policies``,
    and a case or label left without a task is logged as a warning. ``n_samples`` shortens every episode
    (smoke runs). ``keep_series=False`` drops the per-sample series (large sweeps).
    ``checkpoint``: a directory where every finished (case, label) task is written as it ends
    (``<key>.json``, :func:`task_key`); tasks found there are loaded instead of run, so an
    interrupted evaluation resumes where it stopped, with the same numbers (needs
    ``keep_series=False``)."""
    if not isinstance(policies, Mapping) or not policies:
        raise ValueError("policies must be a non-empty mapping label -> factory, name or PolicySpec")
    for label in policies:
        if not isinstance(label, str) or not label:
            raise ValueError(f"policies: labels must be non-empty strings, got {label!r}")
    n_jobs = check_n_jobs(n_jobs)
    seed = check_integer("seed", seed, 0, 2**63 - 1)
    if n_samples is not None:
        n_samples = check_integer("n_samples", n_samples, 2, MAX_N_SAMPLES, unit="samples")
    cases = cases_of(suite, n_samples)
    resolved = {label: _resolve(label, value) for label, value in policies.items()}
    names = {c.name for c in cases}
    if only is not None:
        bad = sorted(set(only) - names)
        if bad:
            raise ValueError(f"only: unknown case(s) {bad}; cases: {sorted(names)}")
        only = {k: {v} if isinstance(v, str) else set(v) for k, v in only.items()}
        unknown = sorted({lab for labs in only.values() for lab in labs} - set(policies))
        if unknown:
            raise ValueError(f"only: label(s) {unknown} are not in policies {list(policies)}")
    tasks = [(c, label) for c in cases for label in policies
             if only is None or c.name not in only or label in only[c.name]]
    idle = [c.name for c in cases if not any(t[0] is c for t in tasks)]
    if idle:
        logger.warning("no policy runs on case(s) %s (only: %s); they are left out", idle,
                       {k: sorted(only[k]) for k in idle} if only is not None else {})
    unused = [label for label in policies if not any(t[1] == label for t in tasks)]
    if unused:
        logger.warning("policies %s run on no case (only); they are left out of the result", unused)
    # Longest tasks first keeps every worker busy to the end.
    tasks.sort(key=lambda t: -len(t[0].episodes) * t[0].n_samples)
    done: list[EpisodeRecord] = []
    ckpt: Path | None = None
    if checkpoint is not None:
        if keep_series:
            raise ValueError("checkpoint needs keep_series=False (series are not checkpointed)")
        ckpt = check_writable_dir("checkpoint", checkpoint)
        ckpt.mkdir(parents=True, exist_ok=True)
        todo = []
        for c, label in tasks:
            path = ckpt / f"{task_key(c, label, policies[label], seed)}.json"
            loaded = None
            if path.is_file():
                try:
                    loaded = [EpisodeRecord.from_json(d) for d in json.loads(path.read_text())]
                    if (len(loaded) != len(c.episodes) or any(r.case != c.name or r.label != label
                                                              for r in loaded)):
                        raise ValueError("its episodes are not the task's")
                except (ValueError, KeyError, TypeError) as exc:
                    logger.warning("checkpoint %s unreadable (%s): running its task again", path, exc)
                    loaded = None
            if loaded is None:
                todo.append((c, label))
            else:
                done += loaded
        logger.info("checkpoint %s: %d of %d tasks done, %d to run", ckpt, len(tasks) - len(todo),
                    len(tasks), len(todo))
        loaded_tasks = len(tasks) - len(todo)
        tasks_run = todo
    else:
        tasks_run = tasks
        loaded_tasks = 0
    t0 = time.perf_counter()
    if n_jobs == 1:
        it: Iterable[list[EpisodeRecord]] = (
            _run_task(c, label, *resolved[label], int(seed), keep_series) for c, label in tasks_run)
    else:
        from joblib import Parallel, delayed

        jobs = [delayed(_run_task)(c, label, *resolved[label], int(seed), keep_series)
                for c, label in tasks_run]
        try:
            it = Parallel(n_jobs=n_jobs, return_as="generator_unordered")(jobs)
        except ValueError:  # a backend without generators (ray): results when all are done
            it = Parallel(n_jobs=n_jobs, return_as="list")(jobs)
    if progress:
        from tqdm import tqdm

        it = tqdm(it, total=len(tasks_run), desc="evaluate", unit="task")
    episodes = list(done)
    for recs in it:
        episodes += recs
        if ckpt is not None and recs:
            c = next(x for x in cases if x.name == recs[0].case)
            path = ckpt / f"{task_key(c, recs[0].label, policies[recs[0].label], seed)}.json"
            tmp = path.with_suffix(".tmp")
            try:
                tmp.write_text(json.dumps([r.to_json() for r in recs]))
                os.replace(tmp, path)
            except OSError as exc:  # the results are kept; only the resumability is lost
                logger.warning("checkpoint %s not written (%s)", path, exc)
    wall = time.perf_counter() - t0
    order = {c.name: i for i, c in enumerate(cases)}
    labels = list(policies)
    episodes.sort(key=lambda r: (order[r.case], labels.index(r.label), r.index))
    logger.info("%d episodes of %d tasks in %.1f s", len(episodes), len(tasks), wall)
    return EvaluationResult(cases, labels, episodes, wall,
                            {"seed": int(seed), "n_jobs": n_jobs, "n_samples": n_samples,
                             "n_tasks": len(tasks), "wall_time_s": wall,
                             "tasks_from_checkpoint": loaded_tasks})


def paper_pairs(labels: Mapping[str, str] | None = None) -> dict[str, list[str]]:
    """``only`` for :func:`evaluate` that runs each paper table with the controllers the paper ran
    on it; ``labels`` maps a variant name to its label (default: the variant name itself)."""
    out: dict[str, list[str]] = {}
    for name in PAPER_TABLES:
        base = episodes_of(name)[0]
        out[name] = [(labels or {}).get(v, v) for v in SCENARIOS[base].controllers]
    return out

