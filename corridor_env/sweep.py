"""Robustness sweep: plant mismatch, speeds and curving aisles, one axis at a time, paired seeds.

:func:`conditions` lists the sweep's points around the base condition (the recovery line's path at
0.5 m/s, nominal plant); each (condition, controller) cell runs ``n_ic`` seeded episodes whose
initial errors and plant draws are the same for every controller, so comparisons are paired (the
controllers keep the nominal model). :func:`run_sweep` runs the cells through
``corridor_env.evaluation.evaluate`` on the joblib backend :func:`backend` selects (loky, dask or
ray; every backend gives the same numbers but for the timings); :func:`aggregate` gives the
statistics (``corridor_env.metrics.summarise``). The dead-time study's cases and document
(:func:`delay_cases`, :func:`delay_document`) live here too. Controllers by name, including the
dead-time compensated ``nmpc_<variant>_dc``: ``corridor_nmpc.experiments``; the offset-free
``nmpc_improved_of`` and ``nmpc_standard_of`` run on every axis like the others. Documents:
``corridor_env.report``. The levels of each axis: docs/robustness/README.md.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from corridor_env import extras
from corridor_env.evaluation import Case, EvaluationResult, evaluate
from corridor_env.metrics import BOUNDED_KEYS, summarise, swept_metrics
from corridor_env.params import check_integer

logger = logging.getLogger(__name__)

IC_RANGE = (0.10, 0.05)
BASE_SCENARIO = "recovery_line"
AXES = ("payload", "disturbance", "delay", "noise", "speed", "aisle")
#: Metrics each cell summarises (``corridor_env.metrics.swept_metrics`` at import).
METRICS = swept_metrics()
#: Metrics that are wall-clock timings (differ between runs and backends; everything else is exact).
TIMING_METRICS = ("t_ms",)
BACKENDS = ("loky", "dask", "ray")
#: Seconds :func:`backend` waits for a cluster at an address before :class:`ClusterUnreachableError`.
CONNECT_TIMEOUT_S = 10.0


class ClusterUnreachableError(ConnectionError):
    """No cluster answers at the given address (the message names it)."""
#: Controller-name suffix of the dead-time compensated NMPC variants (module doc).
DC_SUFFIX = "_dc"
#: The paper's N_p, kept by the compensated variants (their env previews N_p + delay samples).
DC_HORIZON = 20


@dataclass(frozen=True)
class Condition:
    """One point of the sweep: an axis, its level, and the env keywords that realise it."""

    axis: str
    level: Any
    label: str
    scenario: str = BASE_SCENARIO
    env_kwargs: Mapping[str, Any] = field(default_factory=dict)

    @property
    def key(self) -> str:
        return f"{self.axis}={self.label}"

    @property
    def signature(self) -> str:
        """Identical runs share a signature (the base condition appears on every axis)."""
        return json.dumps([self.scenario, dict(self.env_kwargs)], sort_keys=True)

    def case(self, seeds: Sequence[int], n_samples: int | None) -> Case:
        """The evaluation case of this condition: one episode per seed."""
        kw: dict[str, Any] = {**self.env_kwargs, "initial_error_range": IC_RANGE}
        if n_samples is not None:
            kw["n_samples"] = n_samples
        return Case(self.signature, self.scenario, kw, tuple((int(s), None) for s in seeds), multi=True,
                    description=self.key)


def _noise(pos: float, head: float, vel: float, yaw: float) -> dict[str, float]:
    return {"noise_position": pos, "noise_heading": head, "noise_velocity": vel, "noise_yaw_rate": yaw}


def conditions(quick: bool = False, axes: Sequence[str] | None = None) -> list[Condition]:
    """The sweep's conditions, one axis at a time around the base (which appears on every axis)."""
    if axes is not None:
        bad = sorted(set(axes) - set(AXES))
        if bad:
            raise ValueError(f"axes must be among {AXES}, got {bad}")
    c: list[Condition] = []
    payloads = (0.0, 300.0) if quick else (0.0, 100.0, 200.0, 300.0)
    c += [Condition("payload", m, f"{m:g} kg", env_kwargs={"payload_mass": m} if m else {}) for m in payloads]
    dist: dict[str, dict[str, float]] = {
        "none": {}, "bias 5 N·m": {"torque_bias_r": 5.0, "torque_bias_l": 5.0},
        "noise σ 5 N·m": {"torque_noise_std": 5.0},
        "bias+noise": {"torque_bias_r": 5.0, "torque_bias_l": 5.0, "torque_noise_std": 5.0},
        "bias ±3 N·m": {"torque_bias_r": 3.0, "torque_bias_l": -3.0},
        "rolling 0.02": {"rolling_resistance": 0.02}}
    if quick:
        dist = {k: dist[k] for k in ("none", "bias+noise")}
    c += [Condition("disturbance", i, k, env_kwargs=v) for i, (k, v) in enumerate(dist.items())]
    delays = (0, 2) if quick else (0, 1, 2, 3)
    c += [Condition("delay", d, f"{d} samples", env_kwargs={"input_delay": d} if d else {}) for d in delays]
    noise = {"none": {}, "low": _noise(0.002, 0.005, 0.01, 0.01), "high": _noise(0.005, 0.01, 0.02, 0.02)}
    if quick:
        noise = {k: noise[k] for k in ("none", "high")}
    c += [Condition("noise", i, k, env_kwargs=v) for i, (k, v) in enumerate(noise.items())]
    speeds = (0.08, 1.5) if quick else (0.08, 0.5, 1.0, 1.5)
    c += [Condition("speed", v, f"{v:g} m/s", env_kwargs={"speed": v} if v != 0.5 else {}) for v in speeds]
    aisles = ("aisle_turn",) if quick else ("s_curve", "aisle_turn", "lane_change")
    c += [Condition("aisle", a, a, scenario=a) for a in aisles]
    if axes is not None:
        c = [x for x in c if x.axis in axes]
    return c


def max_delay(conds: Sequence[Condition]) -> int:
    """The largest fixed input delay of the conditions (samples)."""
    return max([int(c.env_kwargs.get("input_delay", 0)) for c in conds] + [0])


def run_sweep(conds: Sequence[Condition], policies: Mapping[str, Any], seeds: Sequence[int],
              n_samples: int | None = None, n_jobs: int = -1, progress: bool = True,
              delay_only: Sequence[str] = (), checkpoint: str | os.PathLike[str] | None = None
              ) -> EvaluationResult:
    """Every (unique condition, policy) cell through :func:`evaluate`, series dropped.

    ``policies``: label -> factory or ``PolicySpec`` (as for :func:`evaluate`); the labels in
    ``delay_only`` run on the conditions of the ``delay`` axis only (the dead-time compensated
    controllers). ``checkpoint``: :func:`evaluate`'s (every finished cell written as it ends, found
    cells loaded: an interrupted sweep resumes)."""
    unique = list({c.signature: c for c in reversed(list(conds))}.values())[::-1]
    cases = [c.case(seeds, n_samples) for c in unique]
    only = None
    if delay_only:
        unknown = sorted(set(delay_only) - set(policies))
        if unknown:
            raise ValueError(f"delay_only: labels {unknown} are not in policies")
        delay_sigs = {c.signature for c in conds if c.axis == "delay"}
        plain = [label for label in policies if label not in delay_only]
        only = {case.name: plain + (list(delay_only) if case.name in delay_sigs else []) for case in cases}
    return evaluate(policies, cases, n_jobs=n_jobs, seed=0, progress=progress, keep_series=False,
                    only=only, checkpoint=checkpoint)


def check_backend(name: str) -> None:
    """ValueError for an unknown backend name, :class:`corridor_env.extras.MissingExtraError` when
    its extra is not installed; starts nothing."""
    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")
    if name == "dask":
        extras.require("distributed", "cluster", "backend 'dask'")
    elif name == "ray":
        extras.require("ray", "cluster", "backend 'ray'")


@contextmanager
def backend(name: str = "loky", address: str | None = None, n_workers: int | None = None
            ) -> Iterator[Any]:
    """The joblib backend the sweep's tasks run on (module doc); yields the cluster client
    (``dask``), the Ray context (``ray``) or None (``loky``).

    ``address``: a ``distributed`` scheduler (``tcp://host:8786``) for ``dask``, a Ray cluster
    (``ray://host:10001`` or ``host:6379``, or ``auto``) for ``ray``; None starts a local one with
    ``n_workers`` single-threaded worker processes (default: the CPU count) on the loopback
    interface, stopped on exit. Needs the ``cluster`` extra (``pip install "corridor-nmpc[cluster]"``)
    for dask and ray: :class:`corridor_env.extras.MissingExtraError` (an ImportError) naming it
    otherwise, before anything starts (:func:`check_backend` tells without starting)."""
    import joblib

    if name not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {name!r}")
    if address is not None and (not isinstance(address, str) or not address):
        raise ValueError(f"address must be a non-empty string or None, got {address!r}")
    if address is not None and name == "loky":
        raise ValueError("address applies to the dask and ray backends, not to loky")
    if n_workers is not None:
        n_workers = check_integer("n_workers", n_workers, 1, 10**6)
    workers = n_workers or os.cpu_count() or 1
    if name == "loky":
        with joblib.parallel_config(backend="loky"):
            yield None
        return
    if name == "dask":
        extras.require("distributed", "cluster", "backend 'dask'")
        from distributed import Client, LocalCluster
        cluster = None
        if address is None:
            cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                                   host="127.0.0.1", dashboard_address=None)
            address = cluster.scheduler_address
        try:
            client = Client(address, timeout=CONNECT_TIMEOUT_S)
        except (OSError, TimeoutError, ValueError) as exc:
            if cluster is not None:
                cluster.close()
            raise ClusterUnreachableError(f"no dask scheduler answers at {address!r} within "
                                          f"{CONNECT_TIMEOUT_S:g} s ({type(exc).__name__}: {exc})") from None
        logger.info("dask scheduler %s, %d workers", address, len(client.scheduler_info()["workers"]))
        try:
            with joblib.parallel_config(backend="dask"):
                yield client
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
        return
    extras.require("ray", "cluster", "backend 'ray'")
    import ray
    from ray.util.joblib import register_ray
    started = not ray.is_initialized()
    if started:
        kw: dict[str, Any] = {"address": address, "log_to_driver": False}
        if address is None:
            kw.update(num_cpus=workers, include_dashboard=False)
        try:
            ctx = ray.init(**kw)
        except (ConnectionError, OSError, TimeoutError) as exc:
            raise ClusterUnreachableError(f"no Ray cluster answers at {address!r} ({type(exc).__name__}: "
                                          f"{exc})") from None
    else:
        ctx = None
    register_ray()
    logger.info("ray cluster %s", address or "local")
    try:
        with joblib.parallel_config(backend="ray"):
            yield ctx
    finally:
        if started:
            ray.shutdown()


def aggregate(result: EvaluationResult, conds: Sequence[Condition]) -> tuple[list[dict[str, Any]],
                                                                             list[dict[str, Any]]]:
    """``(results, episodes)`` of robustness.json: one results entry per (condition, controller)
    with :func:`summarise` of each metric, and every episode's record, per condition."""
    results, episodes = [], []
    for c in conds:
        for label in result.labels:
            recs = result.records(c.signature, label)
            if not recs:  # a controller run on some axes only (the *_dc ones)
                continue
            metrics = []
            for r in recs:
                m = dict(r.metrics)
                m["fallback_pct"] = 0.0 if r.fallback_pct is None else r.fallback_pct
                metrics.append(m)
            entry = {"axis": c.axis, "level": c.level, "label": c.label, "condition": c.key,
                     "controller": label, "n_episodes": len(recs), "n_errors": 0,
                     "metrics": {k: summarise((m.get(k) for m in metrics), bounded=k in BOUNDED_KEYS)
                                 for k in swept_metrics()}}
            results.append(entry)
            episodes.append({"condition": c.key, "controller": label,
                             "episodes": [{"seed": r.seed, "metrics": m, "initial": list(r.initial),
                                           "plant": r.plant} for r, m in zip(recs, metrics, strict=True)]})
    return results, episodes


# ---------------------------------------------------------------------------- dead-time study
#: Scenarios of the dead-time study: the paper's recovery runs and the three curving aisles.
DELAY_SCENARIOS = ("recovery_line", "recovery_circle", "s_curve", "aisle_turn", "lane_change")
#: (NMPC variant, assumed delay, true delay) of the study: each variant without delay, the
#: uncompensated and the compensated controller on a 3-sample plant, and the compensation off by
#: one sample either way.
DELAY_CELLS: tuple[tuple[str, int, int], ...] = (
    ("improved", 0, 0), ("improved", 0, 3), ("improved", 3, 3), ("improved", 2, 3), ("improved", 4, 3),
    ("standard", 0, 0), ("standard", 0, 3),
    ("improved_footprint", 0, 0), ("improved_footprint", 3, 3))


def delay_label(variant: str, assumed: int) -> str:
    """Label of a study controller: ``improved``, ``improved_dc3`` (compensating 3 samples), ..."""
    return variant if assumed == 0 else f"{variant}_dc{assumed}"


def delay_preview(cells: Sequence[tuple[str, int, int]] = DELAY_CELLS) -> int:
    """Preview horizon of the study's env: N_p = 20 plus the largest assumed delay."""
    return DC_HORIZON + max(a for _, a, _ in cells)


def delay_cases(seeds: Sequence[int], n_samples: int | None = None,
                scenarios: Sequence[str] = DELAY_SCENARIOS,
                cells: Sequence[tuple[str, int, int]] = DELAY_CELLS
                ) -> tuple[list[Case], dict[str, list[str]]]:
    """``(cases, only)`` of the dead-time study for :func:`evaluate`: one case per (scenario, true
    delay), one episode per seed with the sweep's seeded initial conditions, nominal plant but for
    the delay; ``only`` runs each case with the cells of its true delay (labels :func:`delay_label`)."""
    cases, only = [], {}
    for scen in scenarios:
        for true in sorted({t for _, _, t in cells}):
            kw: dict[str, Any] = {"initial_error_range": IC_RANGE}
            if true:
                kw["input_delay"] = true
            if n_samples is not None:
                kw["n_samples"] = n_samples
            name = f"{scen} delay={true}"
            cases.append(Case(name, scen, kw, tuple((int(s), None) for s in seeds), multi=True,
                              description=f"{scen}, {true}-sample input delay"))
            only[name] = [delay_label(v, a) for v, a, t in cells if t == true]
    return cases, only


def delay_document(result: EvaluationResult, seeds: Sequence[int], n_samples: int | None = None,
                   scenarios: Sequence[str] = DELAY_SCENARIOS,
                   cells: Sequence[tuple[str, int, int]] = DELAY_CELLS) -> dict[str, Any]:
    """The study's document (``meta`` and one entry per (scenario, cell) with every episode's
    metrics) from the evaluation of :func:`delay_cases`; ``corridor_env.report`` writes it."""
    out = []
    for scen in scenarios:
        for v, a, t in cells:
            recs = result.records(f"{scen} delay={t}", delay_label(v, a))
            eps = [{**r.metrics, "fallback_pct": 0.0 if r.fallback_pct is None else r.fallback_pct}
                   for r in recs]
            out.append({"scenario": scen, "variant": v, "assumed": a, "true": t,
                        "seeds": [r.seed for r in recs], "episodes": eps})
    return {"meta": {"n_ic": len(seeds), "n_samples": n_samples, "ic_range": list(IC_RANGE)},
            "cells": out}
