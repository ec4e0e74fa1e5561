"""The paper's cost weights, slack penalties and stage cost (docs/formulation.md §4), written once.

The NMPC controllers and the env's reward both use these definitions, so RL and NMPC optimise
the same objective.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

import numpy as np

from corridor_env.deprecation import module_aliases
from corridor_env.params import ParameterTypeError, check_choice, is_real

#: The paper's five NMPC variants' names (docs/formulation.md §4).
PAPER_VARIANTS: tuple[str, ...] = ("standard", "hard", "soft_fixed", "soft_no_adaptive", "improved")
SOFT_VARIANTS: tuple[str, ...] = ("soft_fixed", "soft_no_adaptive", "improved")
#: Variants beyond the paper: ``footprint`` softens the body corners against the aisle walls
#: (``W_aisle/2 - d_margin``) with the ``improved`` penalty, instead of the centre line;
#: ``improved_footprint`` keeps the ``improved`` centre corridor and adds body rows against the
#: walls with their own, exact-penalty slack (controllers.nlp).
EXTRA_VARIANTS: tuple[str, ...] = ("footprint", "improved_footprint")
#: Every NMPC variant's name, the paper's five first (the records, with what each variant is, are
#: ``controllers.variants.VARIANTS``; this layer lists the names only and a test keeps both equal).
VARIANT_NAMES: tuple[str, ...] = PAPER_VARIANTS + EXTRA_VARIANTS

__getattr__ = module_aliases(__name__, {"VARIANTS": ("PAPER_VARIANTS", lambda: PAPER_VARIANTS),
                                        "NMPC_VARIANTS": ("VARIANT_NAMES", lambda: VARIANT_NAMES)})


#: Saturation of every numeric cost term (stage cost, slack penalty): far above any cost a robot
#: on a bounded episode reaches (the improved penalty reaches it only at a slack of ~3e7 m), low
#: enough that ``reward_scale * COST_CAP`` (reward_scale <= 1e6) is finite even in float32.
COST_CAP: float = 1e30
#: Numeric slacks are clipped at this value (m) before they are squared and cubed, so that no
#: term raises OverflowError; with the paper's weights the penalty is past COST_CAP well before.
_S_CAP = 1e15


def saturate(value: Any) -> Any:
    """A numeric cost clipped to :data:`COST_CAP` (inf becomes the cap; NaN stays NaN; CasADi
    expressions pass unchanged)."""
    if type(value) is float or is_real(value):
        return COST_CAP if value > COST_CAP else value
    if isinstance(value, np.ndarray):
        return np.minimum(value, COST_CAP)
    return value


def _vector(name: str, values: Sequence[float], n: int) -> tuple[float, ...]:
    if isinstance(values, (str, bytes)) or any(isinstance(v, (str, bytes))
                                               for v in np.ravel(np.asarray(values, dtype=object))):
        raise ParameterTypeError(f"{name} must be {n} numbers (the diagonal), got {values!r}")
    try:
        arr = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise ParameterTypeError(f"{name} must be {n} numbers (the diagonal), got {values!r}") from None
    if arr.shape != (n,):
        raise ValueError(f"{name} must have {n} diagonal entries, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
        raise ValueError(f"{name} entries must be finite and non-negative, got {values!r}")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class SlackPenalty:
    """Per-step slack penalty [2.11-2.13]: ``lambda_lin*S + rho_base*S^2 + rho_base*gamma*S^3``.

    ``rho(S) = rho_base*(1 + gamma*S)`` is the "adaptive" weight on S^2.
    """

    rho_base: float = 5e4
    gamma: float = 0.0
    lambda_lin: float = 0.0

    def __post_init__(self) -> None:
        for name in ("rho_base", "gamma", "lambda_lin"):
            value = getattr(self, name)
            if not is_real(value) or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be finite and non-negative, got {value!r}")

    def __call__(self, S: Any) -> Any:
        """Penalty of slack ``S >= 0`` (float, array or CasADi symbol).

        Numbers and arrays are evaluated overflow-safe: never an ``OverflowError`` (``S**3`` of a
        Python float raises one beyond ~1e102), never inf for a finite ``S``: ``S`` is clipped at
        1e15 m and the value saturates at :data:`COST_CAP` (below both, the plain polynomial to the
        bit). A negative numeric ``S`` raises ValueError; NaN gives NaN. CasADi symbols get the
        plain polynomial.
        """
        if type(S) is float or is_real(S):
            s = float(S)
            if s < 0.0:
                raise ValueError(f"S must be non-negative, got {S!r}")
            if s > _S_CAP:               # s**3 of a float past ~1e102 raises OverflowError
                s = _S_CAP
            value = self.lambda_lin * s + self.rho_base * s**2 + self.rho_base * self.gamma * s**3
            return COST_CAP if value > COST_CAP else value
        if isinstance(S, np.ndarray):
            s = np.asarray(S, dtype=np.float64)
            if np.any(s < 0.0):
                raise ValueError(f"S must be non-negative, got {S!r}")
            s = np.minimum(s, _S_CAP)
            return np.minimum(self.lambda_lin * s + self.rho_base * s**2 + self.rho_base * self.gamma * s**3,
                              COST_CAP)
        return self.lambda_lin * S + self.rho_base * S**2 + self.rho_base * self.gamma * S**3


@dataclass(frozen=True)
class CostWeights:
    """Diagonal weights of the tracking cost [2.3]: Q (5), R (2), terminal Q_T (5)."""

    Q: tuple[float, ...]
    R: tuple[float, ...]
    Q_T: tuple[float, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "Q", _vector("Q", self.Q, 5))
        object.__setattr__(self, "R", _vector("R", self.R, 2))
        object.__setattr__(self, "Q_T", _vector("Q_T", self.Q_T, 5))


@dataclass(frozen=True)
class ParameterSet:
    """A named parameter set of the paper: cost weights and per-variant slack penalties."""

    name: str
    weights: CostWeights
    penalties: Mapping[str, SlackPenalty] = field(default_factory=dict)
    notes: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "penalties", MappingProxyType(dict(self.penalties)))

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle and deep-copy through the constructor (a ``mappingproxy`` does not pickle)."""
        return (type(self), (self.name, self.weights, dict(self.penalties), self.notes))

    def penalty(self, variant: str) -> SlackPenalty | None:
        """The slack penalty stored under a key (the paper's soft variants' names); None for the
        paper's variants without slack (``standard``, ``hard``). The NMPC variant records
        (``controllers.variants``) name the key their penalty comes from."""
        if variant in self.penalties:
            return self.penalties[variant]
        if variant in PAPER_VARIANTS:
            return None
        raise ValueError(f"variant must be one of {PAPER_VARIANTS} or a penalty key "
                         f"{tuple(self.penalties)}, got {variant!r}")


SIMULATION = ParameterSet(
    name="simulation",
    weights=CostWeights(Q=(150, 200, 150, 8, 2), R=(0.01, 0.01), Q_T=(200, 250, 200, 10, 3)),
    penalties={
        "soft_fixed": SlackPenalty(rho_base=5e4, gamma=0.0, lambda_lin=0.0),
        "soft_no_adaptive": SlackPenalty(rho_base=5e4, gamma=0.0, lambda_lin=200.0),
        "improved": SlackPenalty(rho_base=5e4, gamma=500.0, lambda_lin=200.0),
    },
    notes="[3.1], docs/formulation.md §4; torque limit ±50 N·m (not stated by the paper) is in the scenarios.",
)

HARDWARE = ParameterSet(
    name="hardware",
    weights=CostWeights(Q=(100, 300, 120, 300, 80), R=(0.1, 0.1), Q_T=(200, 600, 240, 500, 120)),
    penalties={
        "soft_fixed": SlackPenalty(rho_base=5e4, gamma=0.0, lambda_lin=0.0),
        # Not given by the paper (it runs no soft_no_adaptive on hardware): the improved
        # variant's lambda_lin without the cubic term, by analogy with the simulation set.
        "soft_no_adaptive": SlackPenalty(rho_base=5e4, gamma=0.0, lambda_lin=30.0),
        "improved": SlackPenalty(rho_base=5e4, gamma=20.0, lambda_lin=30.0),
    },
    notes="[4.1], docs/formulation.md §4, torque ±5 N·m (in the scenarios); soft_no_adaptive is an assumption.",
)

PARAMETER_SETS: Mapping[str, ParameterSet] = MappingProxyType(
    {"simulation": SIMULATION, "hardware": HARDWARE}
)


def get_parameter_set(name: str) -> ParameterSet:
    """Look up a parameter set by name (``"simulation"`` or ``"hardware"``)."""
    return PARAMETER_SETS[check_choice("parameter_set", name, tuple(sorted(PARAMETER_SETS)))]


def quadratic(err: Sequence[Any], weights: Sequence[float]) -> Any:
    """``sum_j w_j * err_j^2`` for a diagonal weight (floats, arrays or CasADi symbols).

    Numeric results saturate at :data:`COST_CAP` (finite inputs never give inf: a float product
    that overflows is inf, never an exception, and inf is clipped)."""
    total = 0.0
    for e, w in zip(err, weights, strict=True):
        if w != 0.0:
            total = total + w * e * e
    return saturate(total)


def slack(e_lat: Any, d_safe: float) -> Any:
    """Corridor violation ``S = max(0, |e_lat| - d_safe)`` for floats or arrays."""
    return np.maximum(np.abs(e_lat) - d_safe, 0.0)


def stage_cost(dX: Sequence[Any], dtau: Sequence[Any], S: Any, weights: CostWeights,
               penalty: SlackPenalty) -> Any:
    """The improved NMPC's stage cost [2.3, 2.13] the env rewards: ``||dX||²_Q + ||dtau||²_R``
    plus ``penalty(S)`` where the corridor excess ``S = |e_lat| - d_safe`` is positive, saturated
    at :data:`COST_CAP`. Floats for one robot or arrays of one entry per robot (the same values)."""
    total = quadratic(dX, weights.Q) + quadratic(dtau, weights.R)
    if isinstance(S, np.ndarray):
        return np.minimum(total + np.where(S > 0.0, penalty(np.maximum(S, 0.0)), 0.0), COST_CAP)
    if S > 0.0:
        total = total + penalty(S)
    return COST_CAP if total > COST_CAP else total
