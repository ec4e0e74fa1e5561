"""Frozen settings of the NMPC controllers (docs/formulation.md §4), built from an env and overrides."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from controllers.solvers import SHOOTING, SolverOptions
from controllers.variants import VARIANT_NAMES, Variant, get_variant
from corridor_env.costs import CostWeights, ParameterSet, SlackPenalty
from corridor_env.deprecation import module_aliases, register, renamed_attribute, warn_renamed
from corridor_env.geometry import HEADING_REFERENCES
from corridor_env.params import RobotParams, is_integer

#: Keyword overrides accepted by :func:`settings_from_env` / ``NMPCPolicy.from_env``.
OVERRIDES = ("prediction_horizon", "Q", "R", "Q_T", "rho_base", "gamma", "lambda_lin", "shooting",
             "max_iter", "tol", "qp_solver", "convexify", "compiled", "compiler", "generate", "hot_start",
             "daqp", "deadline_s", "termination", "preparation")
#: Deprecated override names (removed in corridor_env.deprecation.REMOVAL) and their new names;
#: ``realtime=True`` is ``deadline_s="variant"``.
DEPRECATED_OVERRIDES = {"horizon": "prediction_horizon", "qpsol": "qp_solver", "jit": "compiled",
                        "realtime": "deadline_s"}
#: Overrides that go to :class:`~controllers.solvers.SolverOptions`.
_SOLVER_FIELDS = ("max_iter", "tol", "qp_solver", "convexify", "compiled", "compiler", "generate",
                  "hot_start",
                  "daqp", "deadline_s", "termination", "preparation")
_PENALTY_FIELDS = ("rho_base", "gamma", "lambda_lin")
#: How the new name of a deprecated override reads (``realtime=True`` is a value of the new one).
_NEW_SPELLING = {**DEPRECATED_OVERRIDES, "realtime": 'deadline_s="variant"'}
for _old, _new in _NEW_SPELLING.items():
    register("NMPCPolicy.from_env", _old, _new)
__getattr__ = module_aliases(__name__, {"ALL_VARIANTS": ("controllers.variants.VARIANT_NAMES",
                                                         lambda: VARIANT_NAMES)})


@dataclass(frozen=True)
class NMPCSettings:
    """Everything that defines one NMPC controller; the NLP is built from this alone.

    Attributes:
        variant: the variant's record (:class:`controllers.variants.Variant`; a name of
            :data:`controllers.variants.VARIANTS` is accepted and replaced by its record).
        params: the prediction model's robot parameters (the env's own).
        weights: Q, R, Q_T of the cost [2.3].
        penalty: slack penalty [2.11-2.13] of a variant with slacks, ``None`` otherwise.
        prediction_horizon: the NMPC's prediction horizon N_p (the env's ``horizon`` is its
            preview; the policy needs ``prediction_horizon`` <= it).
        solver: solver name and options. ``deadline_s`` is a deployment setting (opt-in, wall
            clock from the call of ``predict``); without it every budget is an iteration limit,
            so that evaluations do not depend on the machine's load. Its ``termination`` None is
            replaced by the variant record's (:attr:`~controllers.variants.Variant.termination`).
        shooting: ``"single"`` (inputs and slacks are the decision variables, states
            eliminated; small dense QPs for sqpmethod/daqp) or ``"multiple"`` (predicted states
            too, the model as equality constraints; sparse QPs, suits qrqp). Both are NLPs of the
            same optimal-control problem; None (the default): the variant record's
            (:attr:`~controllers.variants.Variant.shooting`).
        heading_reference: ``"chord"`` [2.6] (heading of reference samples i -> i+1) or
            ``"tangent"`` (the reference heading theta_ref,i) for the corridor's e_lat,i.
        fallback_penalty: penalty of the variant's fallback problem
            (:attr:`~controllers.variants.Variant.fallback_variant`, the hard variant's improved
            soft problem), None without one.
        parameter_set: name of the paper parameter set the weights came from (for records).
    """

    variant: Variant
    params: RobotParams
    weights: CostWeights
    penalty: SlackPenalty | None
    prediction_horizon: int = 20
    solver: SolverOptions = field(default_factory=SolverOptions)
    shooting: str | None = None
    heading_reference: str = "chord"
    fallback_penalty: SlackPenalty | None = None
    parameter_set: str = "simulation"

    def __post_init__(self) -> None:
        object.__setattr__(self, "variant", get_variant(self.variant))
        if self.shooting is None:
            object.__setattr__(self, "shooting", self.variant.shooting)
        if not isinstance(self.solver, SolverOptions):
            raise ValueError(f"solver must be a SolverOptions, got {self.solver!r}")
        if self.solver.termination is None:
            object.__setattr__(self, "solver", dataclasses.replace(
                self.solver, termination=self.variant.termination))
        if (self.penalty is None) == self.variant.has_slack:
            raise ValueError(f"penalty must be given exactly for a variant with slacks; "
                             f"variant {self.variant.name!r} got penalty={self.penalty!r}")
        if self.penalty is not None and not isinstance(self.penalty, SlackPenalty):
            raise ValueError(f"penalty must be a SlackPenalty or None, got {self.penalty!r}")
        if not is_integer(self.prediction_horizon) or self.prediction_horizon < 2:
            raise ValueError(f"prediction_horizon must be an integer >= 2, got {self.prediction_horizon!r}")
        if self.shooting not in SHOOTING:
            raise ValueError(f"shooting must be one of {SHOOTING}, got {self.shooting!r}")
        if self.heading_reference not in HEADING_REFERENCES:
            raise ValueError(f"heading_reference must be one of {HEADING_REFERENCES}, "
                             f"got {self.heading_reference!r}")

    @property
    def name(self) -> str:
        """The variant's name."""
        return self.variant.name

    # deprecated names (CHANGELOG.md, 1.0.0)
    horizon = renamed_attribute("NMPCSettings", "horizon", "prediction_horizon")
    corridor_heading = renamed_attribute("NMPCSettings", "corridor_heading", "heading_reference")

    @property
    def soft(self) -> bool:
        """True for a variant with the slack block ``S_i`` (the footprint variants included)."""
        return self.variant.has_slack

    @property
    def has_corridor(self) -> bool:
        """True for every variant with corridor rows (all but ``standard``)."""
        return self.variant.has_corridor

    def replace(self, **changes: Any) -> NMPCSettings:
        """A validated copy with some fields changed."""
        return dataclasses.replace(self, **changes)


def resolve_penalty(variant: Variant, pset: ParameterSet) -> SlackPenalty | None:
    """The slack penalty of ``variant`` under a parameter set: its explicit constants, or the
    set's constants under the record's key (None for a variant without slack)."""
    if variant.penalty is None or isinstance(variant.penalty, SlackPenalty):
        return variant.penalty
    return pset.penalty(variant.penalty)


def renamed_overrides(overrides: dict[str, Any], where: str = "NMPCPolicy.from_env") -> dict[str, Any]:
    """``overrides`` with the deprecated names (:data:`DEPRECATED_OVERRIDES`) replaced by the new
    ones, each with a warning; ValueError when both the old and the new name are given."""
    out = dict(overrides)
    for old, new in DEPRECATED_OVERRIDES.items():
        if old not in out:
            continue
        warn_renamed(where, old, _NEW_SPELLING[old], stacklevel=4)
        value = out.pop(old)
        if new in out:
            raise ValueError(f"give {new} or its deprecated alias {old}, not both")
        if old == "realtime":
            if not isinstance(value, bool):
                raise ValueError(f"realtime must be True or False, got {value!r}")
            if not value:
                continue
            value = "variant"
        elif old == "jit" and not isinstance(value, bool):
            raise ValueError(f"jit must be True or False, got {value!r}")
        out[new] = value
    return out


def settings_from_env(env: Any, variant: str | Variant = "improved", solver: str = "sqp",
                      **overrides: Any) -> NMPCSettings:
    """Settings for ``variant`` (a name or a record) from an env: its robot parameters, preview
    horizon (the default prediction horizon), paper parameter set and heading reference, with
    explicit overrides (names in :data:`OVERRIDES`; the deprecated ones of
    :data:`DEPRECATED_OVERRIDES` still work, with a warning). ``deadline_s="variant"`` sets the
    variant's deployment deadline (``deadline_fraction * T_s``); never use a deadline in
    evaluation."""
    base = env.unwrapped
    spec = get_variant(variant)
    overrides = renamed_overrides(overrides)
    unknown = sorted(set(overrides) - set(OVERRIDES))
    if unknown:
        raise ValueError(f"unknown override(s) {unknown}; valid overrides: {list(OVERRIDES)}")
    pset = base.parameter_set
    penalty = resolve_penalty(spec, pset)
    pen_kw = {k: overrides[k] for k in _PENALTY_FIELDS if k in overrides}
    if pen_kw:
        if penalty is None:
            raise ValueError(f"override(s) {sorted(pen_kw)} apply to the variants with slacks only, "
                             f"not to {spec.name!r}")
        penalty = dataclasses.replace(penalty, **pen_kw)
    w = pset.weights
    weights = CostWeights(Q=overrides.get("Q", w.Q), R=overrides.get("R", w.R),
                          Q_T=overrides.get("Q_T", w.Q_T))
    horizon = overrides.get("prediction_horizon", base.horizon)
    if is_integer(horizon) and not 2 <= horizon <= base.horizon:
        raise ValueError(f"prediction_horizon must be between 2 and the env's preview horizon "
                         f"{base.horizon}, got {horizon!r}")
    solver_kw = {k: overrides[k] for k in _SOLVER_FIELDS if k in overrides}
    if isinstance(solver_kw.get("deadline_s"), str):
        if solver_kw["deadline_s"] != "variant":
            raise ValueError(f"deadline_s must be seconds, None or 'variant', got "
                             f"{solver_kw['deadline_s']!r}")
        if spec.deadline_fraction is None:
            raise ValueError(f"deadline_s: variant {spec.name!r} has no default deployment deadline; "
                             f"give it in seconds")
        solver_kw["deadline_s"] = spec.deadline_fraction * base.params.dt
    fallback = spec.fallback_variant
    return NMPCSettings(
        variant=spec,
        params=base.params,
        weights=weights,
        penalty=penalty,
        prediction_horizon=horizon,
        solver=SolverOptions(name=solver, **solver_kw),
        shooting=overrides.get("shooting"),  # None: the record's (NMPCSettings)
        heading_reference=getattr(base, "heading_reference", "chord"),
        fallback_penalty=None if fallback is None else resolve_penalty(get_variant(fallback), pset),
        parameter_set=pset.name,
    )
