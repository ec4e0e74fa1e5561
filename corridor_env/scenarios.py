"""The paper's scenarios (SPEC §5) as data.

A :class:`Scenario` names a path (kind and parameters), the initial errors, the episode length in
samples (the initial state included), the paper parameter set and the controllers the paper runs on it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any

from corridor_env.costs import VARIANTS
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
        if self.n_samples < 2:
            raise ValueError(f"n_samples must be at least 2, got {self.n_samples}")

    def make_path(self, **overrides: Any) -> ReferencePath:
        """The scenario's reference path, with optional parameter overrides."""
        return make_path(self.path_kind, **{**self.path_params, **overrides})


ALL = VARIANTS
_SIM = 631  # k = 0..630, 31.5 s, initial state included (SPEC §5: consistent with the paper)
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

#: Multi-IC pairs (e_lat,0 in m, e_psi,0 in rad), SPEC §5.
MULTI_IC_PAIRS: tuple[tuple[float, float], ...] = (
    (-0.10, -0.05), (-0.10, 0.05), (-0.08, 0.0), (-0.06, -0.05), (-0.06, 0.05),
    (0.06, -0.05), (0.06, 0.05), (0.08, 0.0), (0.10, -0.05), (0.10, 0.05),
)

#: Multi-IC studies: name -> (base scenario, path overrides). The paper's text says alpha = pi/4
#: for the line; alpha = 0 is run beside it because the paper does not settle the angle (SPEC §5).
MULTI_IC_STUDIES: Mapping[str, tuple[str, Mapping[str, Any]]] = MappingProxyType({
    "multi_ic_line": ("recovery_line", MappingProxyType({})),
    "multi_ic_circle": ("recovery_circle", MappingProxyType({})),
    "multi_ic_line_alpha0": ("recovery_line", MappingProxyType({"angle": 0.0})),
})


def get_scenario(name: str) -> Scenario:
    """Look up a scenario by name."""
    if name not in SCENARIOS:
        raise ValueError(f"scenario must be one of {sorted(SCENARIOS)}, got {name!r}")
    return SCENARIOS[name]
