"""The experiment harness: controllers by name on the env's suites, sweeps and the dead-time study.

This is where controller names meet the evaluation: :func:`evaluate` accepts, for each label, a
factory ``env -> policy``, a registered name (``controllers.CONTROLLERS``) or a model directory, or
a :class:`~corridor_env.evaluation.PolicySpec` of either; names become picklable factories through
``controllers.registry.controller_spec`` and the rest is ``corridor_env.evaluation.evaluate``.
:func:`run_sweep` and :func:`delay_study` do the same for the robustness sweep and the dead-time
study (``corridor_env.sweep``). Documents are written by ``corridor_env.report``.

::

    from corridor_nmpc.experiments import evaluate
    from corridor_env.report import write_evaluation

    result = evaluate({"mine": MyPolicy, "improved": "nmpc_improved"}, "paper")
    write_evaluation(result, "results/mine")
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from controllers.registry import controller_spec
from corridor_env import evaluation as _evaluation
from corridor_env import sweep as _sweep
from corridor_env.evaluation import Case, EvaluationResult, PolicySpec
from corridor_nmpc import check_controllers

check_controllers()

#: Controller-name suffix of the dead-time compensated NMPC variants of the sweep's delay axis.
DC_SUFFIX = _sweep.DC_SUFFIX


def resolve(label: str, value: Any) -> Any:
    """One ``policies`` entry with names resolved: a factory, or a :class:`PolicySpec` of a factory
    with the env keywords the controller needs; ValueError naming the label for an unknown name."""
    spec = value if isinstance(value, PolicySpec) else None
    name = spec.policy if spec is not None else value
    if not isinstance(name, str):
        return value
    overrides = dict(spec.overrides) if spec is not None else {}
    try:
        factory = controller_spec(name, **overrides)
    except ValueError as exc:
        raise ValueError(f"policies[{label!r}]: {exc}") from None
    extra = dict(spec.env_kwargs) if spec is not None else {}
    return PolicySpec(factory, env_kwargs={**factory.env_kwargs, **extra})


def resolve_policies(policies: Mapping[str, Any]) -> dict[str, Any]:
    """:func:`resolve` of every entry."""
    if not isinstance(policies, Mapping) or not policies:
        raise ValueError("policies must be a non-empty mapping label -> factory, name or PolicySpec")
    return {label: resolve(label, value) for label, value in policies.items()}


def evaluate(policies: Mapping[str, Any], suite: str | Sequence[str | Case], *, n_jobs: int = 1,
             seed: int = 0, progress: bool = True, n_samples: int | None = None,
             only: Mapping[str, Iterable[str]] | None = None, keep_series: bool = True,
             checkpoint: Any = None) -> EvaluationResult:
    """``corridor_env.evaluation.evaluate`` with controller names resolved (module docstring)."""
    return _evaluation.evaluate(resolve_policies(policies), suite, n_jobs=n_jobs, seed=seed,
                                progress=progress, n_samples=n_samples, only=only, keep_series=keep_series,
                                checkpoint=checkpoint)


def dc_spec(name: str, conds: Sequence[_sweep.Condition]) -> PolicySpec:
    """The policy of a dead-time compensated name ``nmpc_<variant>_dc``: the variant compensating the
    env's fixed input delay with N_p = 20, on an env that previews 20 + the sweep's largest delay."""
    base = name.removesuffix(DC_SUFFIX)
    return PolicySpec(controller_spec(base, compensated_delay="env", prediction_horizon=_sweep.DC_HORIZON),
                      env_kwargs={"horizon": _sweep.DC_HORIZON + _sweep.max_delay(conds)})


def is_dc_name(value: Any) -> bool:
    """A dead-time compensated sweep name (``nmpc_<variant>_dc``)."""
    return isinstance(value, str) and value.endswith(DC_SUFFIX)


def run_sweep(conds: Sequence[_sweep.Condition], controllers: Mapping[str, Any], seeds: Sequence[int],
              n_samples: int | None = None, n_jobs: int = -1, progress: bool = True,
              checkpoint: Any = None) -> EvaluationResult:
    """``corridor_env.sweep.run_sweep`` with names resolved; a ``*_dc`` name (:func:`dc_spec`) runs on
    the ``delay`` axis only; ``checkpoint``: a directory that makes the sweep resumable."""
    dc = [label for label, v in controllers.items() if is_dc_name(v)]
    policies = {label: dc_spec(v, conds) if label in dc else resolve(label, v)
                for label, v in controllers.items()}
    return _sweep.run_sweep(conds, policies, seeds, n_samples, n_jobs, progress, delay_only=dc,
                            checkpoint=checkpoint)


def delay_study(seeds: Sequence[int], n_samples: int | None = None, n_jobs: int = -1,
                scenarios: Sequence[str] = _sweep.DELAY_SCENARIOS,
                cells: Sequence[tuple[str, int, int]] = _sweep.DELAY_CELLS,
                progress: bool = True) -> dict[str, Any]:
    """Run the dead-time study (``corridor_env.sweep.DELAY_CELLS`` on each scenario, one episode per
    seed) on joblib's current backend; returns the document ``corridor_env.report`` writes. Every
    NMPC keeps N_p = 20; the env previews 20 + the largest assumed delay samples."""
    preview = _sweep.delay_preview(cells)
    policies = {_sweep.delay_label(v, a): PolicySpec(
        controller_spec(f"nmpc_{v}", prediction_horizon=_sweep.DC_HORIZON, compensated_delay=a),
        env_kwargs={"horizon": preview}) for v, a, _ in cells}
    cases, only = _sweep.delay_cases(seeds, n_samples, scenarios, cells)
    result = _evaluation.evaluate(policies, cases, n_jobs=n_jobs, seed=0, progress=progress,
                                  keep_series=False, only=only)
    return _sweep.delay_document(result, seeds, n_samples, scenarios, cells)


__all__ = ["DC_SUFFIX", "dc_spec", "delay_study", "evaluate", "is_dc_name", "resolve", "resolve_policies",
           "run_sweep"]
