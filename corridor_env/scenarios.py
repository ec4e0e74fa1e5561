"""The paper's scenarios (docs/formulation.md §5) as data.

A :class:`Scenario` names a path (kind and parameters), the initial errors, the episode length in
samples (the initial state included), the paper parameter set and the controllers the paper runs on it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from types import MappingProxyType
from typing import Any

from corridor_env.costs import PAPER_VARIANTS
from corridor_env.params import MAX_N_SAMPLES, ParameterTypeError, check_choice, check_integer
from corridor_env.paths import ReferencePath, make_path


@dataclass(frozen=True)
class Scenario:
    """One named simulation scenario."""

    name: str
    path_kind: str
    path_params: Mapping[str, Any]
    initial_lateral_error: float
    initial_heading_error: float
    n_samples: int
    parameter_set: str
    controllers: tuple[str, ...]
    description: str = ""
    robot_overrides: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "path_params", MappingProxyType(dict(self.path_params)))
        object.__setattr__(self, "robot_overrides", MappingProxyType(dict(self.robot_overrides)))
        check_integer("n_samples", self.n_samples, 2, MAX_N_SAMPLES)

    def __reduce__(self) -> tuple[Any, ...]:
        """Pickle and deep-copy through the constructor (a ``mappingproxy`` does not pickle)."""
        return (type(self), tuple(dict(v) if isinstance(v, Mapping) else v
                                  for v in (getattr(self, f.name) for f in fields(self))))

    def make_path(self, **overrides: Any) -> ReferencePath:
        """The scenario's reference path, with optional parameter overrides."""
        return make_path(self.path_kind, **{**self.path_params, **overrides})


ALL = PAPER_VARIANTS
_SIM = 631  # k = 0..630, 31.5 s, initial state included (docs/formulation.md §5: consistent with the paper)
_HW = 1280  # about 64 s

SCENARIOS: Mapping[str, Scenario] = MappingProxyType({
    s.name: s for s in (
        Scenario("nominal_line", "line", {"speed": 1.5, "angle": math.pi / 4}, 0.04, 0.0, _SIM,
                 "simulation", ("standard", "hard"), "inside the corridor, 45° line, 1.5 m/s"),
        Scenario("nominal_circle", "circle", {"radius": 2.0, "angular_rate": 0.2}, 0.04, 0.0, _SIM,
                 "simulation", ("standard", "hard"), "inside the corridor, R = 2 m, 0.4 m/s"),
        Scenario("recovery_line", "line", {"speed": 0.5, "angle": math.pi / 4}, 0.10, 0.0, _SIM,
                 "simulation", ALL, "start outside the corridor, 45° line, 0.5 m/s"),
        Scenario("recovery_circle", "circle", {"radius": 2.0, "angular_rate": 0.2}, 0.10, 0.0, _SIM,
                 "simulation", ALL, "start outside the corridor, R = 2 m, 0.4 m/s"),
        Scenario("hardware_line", "line", {"speed": 0.08, "angle": 0.0}, -0.08, 0.0, _HW,
                 "hardware", ("standard", "soft_fixed", "improved"),
                 "hardware conditions in simulation, 0° line, 0.08 m/s, ±5 N·m",
                 {"torque_limit": 5.0}),
        Scenario("hardware_circle", "circle", {"radius": 2.0, "angular_rate": 0.04}, -0.08, 0.0, _HW,
                 "hardware", ("standard", "soft_fixed", "improved"),
                 "hardware conditions in simulation, R = 2 m, 0.08 m/s (≈147° arc), ±5 N·m",
                 {"torque_limit": 5.0}),
    )
})

# ---------------------------------------------------------------------------- curving aisles
# Beyond the paper (docs/formulation.md §8): aisles whose corridor follows a curving path (CurvaturePath,
# clothoid transitions so omega_ref is continuous). Start inside the corridor (0.04 m, as the
# nominal scenarios), simulation parameter set, ±50 N·m. Episode: the whole path, plus 1 s.


def _aisle(name: str, segments: tuple[tuple[float, float, float], ...], speed: float,
           description: str) -> Scenario:
    length = sum(seg[0] for seg in segments)
    n_samples = int(round(length / (speed * 0.05))) + 21
    return Scenario(name, "curvature", {"segments": segments, "speed": speed}, 0.04, 0.0, n_samples,
                    "simulation", ALL, description)


_K_TURN = 1.0 / 2.0            # 90° turn, arc radius 2 m, 1 m clothoids (0.25 rad each)
_ARC_TURN = (math.pi / 2 - 2 * 0.25) / _K_TURN
_K_S = 1.0 / 3.0               # S-curve, radius 3 m, about ±48° heading swing
_K_LANE = 0.25                 # lane change, 1.11 m sideways, minimum radius 4 m
AISLE_SCENARIOS: tuple[Scenario, ...] = (
    _aisle("s_curve", ((2.0, 0.0, 0.0), (1.0, 0.0, _K_S), (1.5, _K_S, _K_S), (2.0, _K_S, -_K_S),
                       (1.5, -_K_S, -_K_S), (1.0, -_K_S, 0.0), (2.0, 0.0, 0.0)), 0.5,
           "S-curve: straight, left arc R = 3 m, right arc R = 3 m, straight; clothoid transitions"),
    _aisle("aisle_turn", ((3.0, 0.0, 0.0), (1.0, 0.0, _K_TURN), (_ARC_TURN, _K_TURN, _K_TURN),
                          (1.0, _K_TURN, 0.0), (3.0, 0.0, 0.0)), 0.5,
           "90° aisle turn: straight, clothoid, arc R = 2 m, clothoid, straight"),
    _aisle("lane_change", ((2.0, 0.0, 0.0), (1.5, 0.0, _K_LANE), (1.5, _K_LANE, 0.0),
                           (1.5, 0.0, -_K_LANE), (1.5, -_K_LANE, 0.0), (2.0, 0.0, 0.0)), 1.0,
           "lane change of 1.11 m at 1 m/s: four clothoids between straights"),
)
SCENARIOS = MappingProxyType({**SCENARIOS, **{s.name: s for s in AISLE_SCENARIOS}})

#: Multi-IC pairs (e_lat,0 in m, e_psi,0 in rad), docs/formulation.md §5.
MULTI_IC_PAIRS: tuple[tuple[float, float], ...] = (
    (-0.10, -0.05), (-0.10, 0.05), (-0.08, 0.0), (-0.06, -0.05), (-0.06, 0.05),
    (0.06, -0.05), (0.06, 0.05), (0.08, 0.0), (0.10, -0.05), (0.10, 0.05),
)

#: Multi-IC studies: name -> (base scenario, path overrides). The paper's text says alpha = pi/4
#: for the line; alpha = 0 is run beside it because the paper does not settle the angle
#: (docs/formulation.md §5).
MULTI_IC_STUDIES: Mapping[str, tuple[str, Mapping[str, Any]]] = MappingProxyType({
    "multi_ic_line": ("recovery_line", MappingProxyType({})),
    "multi_ic_circle": ("recovery_circle", MappingProxyType({})),
    "multi_ic_line_alpha0": ("recovery_line", MappingProxyType({"angle": 0.0})),
})


def get_scenario(name: str) -> Scenario:
    """Look up a scenario by name."""
    return SCENARIOS[check_choice("scenario", name, tuple(sorted(SCENARIOS)))]


def episodes_of(name: str) -> tuple[str, dict[str, Any], list[dict[str, float] | None]]:
    """(base scenario, path overrides, reset options per episode) of a scenario or multi-IC study.

    A plain scenario is one episode with no options; a multi-IC study is its base scenario run once
    per :data:`MULTI_IC_PAIRS` entry.
    """
    if not isinstance(name, str):
        raise ParameterTypeError(f"scenario must be a scenario or multi-IC study name, got {name!r}")
    if name in SCENARIOS:
        return name, {}, [None]
    if name in MULTI_IC_STUDIES:
        base, overrides = MULTI_IC_STUDIES[name]
        return base, dict(overrides), [{"initial_lateral_error": lat, "initial_heading_error": psi}
                                       for lat, psi in MULTI_IC_PAIRS]
    raise ValueError(f"scenario must be one of {sorted(SCENARIOS) + sorted(MULTI_IC_STUDIES)}, "
                     f"got {name!r}")
