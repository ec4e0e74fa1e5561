"""Frozen settings of the NMPC controllers (docs/formulation.md §4), built from an env and overrides."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from controllers.solvers import DEADLINE_FRACTION, SolverOptions
from corridor_env.costs import EXTRA_VARIANTS, NMPC_VARIANTS, SOFT_VARIANTS, CostWeights, SlackPenalty
from corridor_env.geometry import HEADING_REFERENCES
from corridor_env.params import RobotParams, is_integer

SHOOTING = ("single", "multiple")
#: Keyword overrides accepted by :func:`settings_from_env` / ``NMPCPolicy.from_env``.
OVERRIDES = ("horizon", "Q", "R", "Q_T", "rho_base", "gamma", "lambda_lin", "shooting",
             "max_iter", "tol", "qpsol", "convexify", "compiled", "jit", "compiler", "deadline_s")
#: Overrides that go to :class:`~controllers.solvers.SolverOptions` (``jit`` is an alias of
#: ``compiled``).
_SOLVER_FIELDS = ("max_iter", "tol", "qpsol", "convexify", "compiled", "compiler", "deadline_s")
_PENALTY_FIELDS = ("rho_base", "gamma", "lambda_lin")
#: Variants without a default real-time budget: the body-row variants' IPOPT solves (cold starts,
#: retries) take 10-16 ms CPU median, 30-75 ms at worst (``corridor-nmpc bench solvers``), so a
#: 20 ms budget cuts them and the closed loop degrades; pass ``deadline_s`` to impose one.
NO_DEFAULT_DEADLINE: tuple[str, ...] = ("footprint", "improved_footprint")
ALL_VARIANTS: tuple[str, ...] = NMPC_VARIANTS  # kept as an alias of corridor_env.costs.NMPC_VARIANTS
_SOFT = SOFT_VARIANTS + EXTRA_VARIANTS


@dataclass(frozen=True)
class NMPCSettings:
    """Everything that defines one NMPC controller; the NLP is built from this alone.

    Attributes:
        variant: one of ``standard``, ``hard``, ``soft_fixed``, ``soft_no_adaptive``, ``improved``,
            or one of ``corridor_env.costs.EXTRA_VARIANTS`` (beyond the paper, ``improved``
            penalty: ``footprint``, body corners against the walls in place of the centre
            corridor; ``improved_footprint``, the centre corridor and body rows against the walls,
            see :mod:`controllers.nlp`).
        params: the prediction model's robot parameters (the env's own).
        weights: Q, R, Q_T of the cost [2.3].
        penalty: slack penalty [2.11-2.13] for the soft variants, ``None`` for standard/hard.
        horizon: N_p.
        solver: solver name and options; a ``sqp``/``rti`` solver without ``deadline_s`` gets
            the default budget ``DEADLINE_FRACTION * params.dt`` (20 ms at T_s = 50 ms), except
            for the variants in :data:`NO_DEFAULT_DEADLINE`.
        shooting: ``"single"`` (default: inputs and slacks are the decision variables, states
            eliminated; small dense QPs for sqpmethod/daqp) or ``"multiple"`` (predicted states
            too, the model as equality constraints; sparse QPs, suits qrqp). Both solve the same
            problem; ``scripts/bench_solvers.py`` measures them side by side.
        corridor_heading: ``"chord"`` [2.6] (heading of reference samples i -> i+1) or
            ``"tangent"`` (the reference heading theta_ref,i) for the corridor's e_lat,i.
        fallback_penalty: penalty of the soft problem the ``hard`` variant solves when it is
            infeasible (the parameter set's ``improved`` penalty); unused by other variants.
        parameter_set: name of the paper parameter set the weights came from (for records).
    """

    variant: str
    params: RobotParams
    weights: CostWeights
    penalty: SlackPenalty | None
    horizon: int = 20
    solver: SolverOptions = field(default_factory=SolverOptions)
    shooting: str = "single"
    corridor_heading: str = "chord"
    fallback_penalty: SlackPenalty | None = None
    parameter_set: str = "simulation"

    def __post_init__(self) -> None:
        if self.variant not in ALL_VARIANTS:
            raise ValueError(f"variant must be one of {ALL_VARIANTS}, got {self.variant!r}")
        if (self.penalty is None) == (self.variant in _SOFT):
            raise ValueError(f"penalty must be given exactly for the soft variants {_SOFT}; "
                             f"variant {self.variant!r} got penalty={self.penalty!r}")
        if not is_integer(self.horizon) or self.horizon < 2:
            raise ValueError(f"horizon must be an integer >= 2, got {self.horizon!r}")
        if self.shooting not in SHOOTING:
            raise ValueError(f"shooting must be one of {SHOOTING}, got {self.shooting!r}")
        if (self.solver.deadline_s is None and self.solver.name != "ipopt"
                and self.variant not in NO_DEFAULT_DEADLINE):
            object.__setattr__(self, "solver", dataclasses.replace(
                self.solver, deadline_s=DEADLINE_FRACTION * self.params.dt))
        if self.corridor_heading not in HEADING_REFERENCES:
            raise ValueError(f"corridor_heading must be one of {HEADING_REFERENCES}, "
                             f"got {self.corridor_heading!r}")

    @property
    def soft(self) -> bool:
        """True for the slack-softened corridor variants (the footprint variants included)."""
        return self.variant in _SOFT

    @property
    def has_corridor(self) -> bool:
        """True for every variant but ``standard``."""
        return self.variant != "standard"

    def replace(self, **changes: Any) -> NMPCSettings:
        """A validated copy with some fields changed."""
        return dataclasses.replace(self, **changes)


def settings_from_env(env: Any, variant: str = "improved", solver: str = "sqp",
                      **overrides: Any) -> NMPCSettings:
    """Settings for ``variant`` from an env: its robot parameters, horizon, paper parameter set and
    heading reference, with explicit overrides (names in :data:`OVERRIDES`)."""
    base = env.unwrapped
    if variant not in ALL_VARIANTS:
        raise ValueError(f"variant must be one of {ALL_VARIANTS}, got {variant!r}")
    unknown = sorted(set(overrides) - set(OVERRIDES))
    if unknown:
        raise ValueError(f"unknown override(s) {unknown}; valid overrides: {list(OVERRIDES)}")
    pset = base.parameter_set
    penalty = pset.penalty("improved" if variant in EXTRA_VARIANTS else variant)
    pen_kw = {k: overrides[k] for k in _PENALTY_FIELDS if k in overrides}
    if pen_kw:
        if penalty is None:
            raise ValueError(f"override(s) {sorted(pen_kw)} apply to the soft variants only, "
                             f"not to {variant!r}")
        penalty = dataclasses.replace(penalty, **pen_kw)
    w = pset.weights
    weights = CostWeights(Q=overrides.get("Q", w.Q), R=overrides.get("R", w.R),
                          Q_T=overrides.get("Q_T", w.Q_T))
    horizon = overrides.get("horizon", base.horizon)
    if is_integer(horizon) and not 2 <= horizon <= base.horizon:
        raise ValueError(f"horizon must be between 2 and the env's preview horizon {base.horizon}, "
                         f"got {horizon!r}")
    solver_kw = {k: overrides[k] for k in _SOLVER_FIELDS if k in overrides}
    if "jit" in overrides:
        if "compiled" in overrides:
            raise ValueError("give compiled or its alias jit, not both")
        if not isinstance(overrides["jit"], bool):
            raise ValueError(f"jit must be True or False, got {overrides['jit']!r}")
        solver_kw["compiled"] = overrides["jit"]
    return NMPCSettings(
        variant=variant,
        params=base.params,
        weights=weights,
        penalty=penalty,
        horizon=horizon,
        solver=SolverOptions(name=solver, **solver_kw),
        shooting=overrides.get("shooting", "single"),
        corridor_heading=getattr(base, "heading_reference", "chord"),
        fallback_penalty=pset.penalty("improved"),
        parameter_set=pset.name,
    )
