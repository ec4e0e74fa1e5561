"""Robot and aisle parameters (docs/formulation.md §1, §2) as a frozen, validated dataclass."""

from __future__ import annotations

import dataclasses
import math
import numbers
from dataclasses import dataclass

import numpy as np


def is_real(value: object) -> bool:
    """A real number (Python or numpy), not a bool: the one type check of every numeric input."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def is_integer(value: object) -> bool:
    """An integer (Python or numpy), not a bool: the one type check of every count input."""
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of the container-transfer robot and its aisle.

    Defaults are the paper's values (docs/formulation.md §1). Every field is validated on construction;
    an invalid value raises ``ValueError`` naming the field.

    Attributes:
        mass: m, kg.
        inertia: I, yaw moment of inertia, kg·m².
        wheel_radius: r, m.
        half_track: L, half the distance between the wheels, m.
        robot_width: W_robot, body width, m.
        aisle_width: W_aisle, width of the virtual corridor (aisle), m.
        safety_margin: d_margin, one-side safety margin, m.
        dt: T_s, sampling period, s.
        torque_limit: symmetric wheel-torque bound |tau| <= torque_limit, N·m. The paper does not
            state it for its simulations; 50 N·m is the value consistent with its results
            (docs/formulation.md §4).
        robot_length: body length, m. The paper gives only the width; 1.2 m is an assumption of
            this project, used only for body-footprint geometry (rendering, wall clearance).
    """

    mass: float = 200.0
    inertia: float = 59.33
    wheel_radius: float = 0.1
    half_track: float = 0.4
    robot_width: float = 1.0
    aisle_width: float = 1.2
    safety_margin: float = 0.05
    dt: float = 0.05
    torque_limit: float = 50.0
    robot_length: float = 1.2

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if not is_real(value):
                raise ValueError(f"{f.name} must be a real number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"{f.name} must be finite, got {value!r}")
            object.__setattr__(self, f.name, float(value))
        for name in ("mass", "inertia", "wheel_radius", "half_track", "robot_width",
                     "aisle_width", "dt", "torque_limit", "robot_length"):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if self.safety_margin < 0.0:
            raise ValueError(f"safety_margin must be non-negative, got {self.safety_margin!r}")
        if self.robot_width >= self.aisle_width:
            raise ValueError(
                f"robot_width ({self.robot_width}) must be smaller than aisle_width "
                f"({self.aisle_width})"
            )
        if self.d_safe <= 0.0:
            raise ValueError(
                "safety_margin too large: d_safe = aisle_width/2 - robot_width/2 - safety_margin "
                f"= {self.d_safe:.4g} must be positive"
            )

    @property
    def wall_clearance(self) -> float:
        """Centre offset at which a heading-aligned body touches a wall: W_aisle/2 - W_robot/2.

        Rounded to 1e-12 m (as is ``d_safe``) so that decimal inputs give the decimal result:
        in floats 0.6 - 0.5 = 0.09999999999999998, which would flag the paper's recovery start
        e_lat,0 = 0.10 m as beyond the wall clearance, and e_lat = 0.05 m as a violation.
        """
        return round(0.5 * self.aisle_width - 0.5 * self.robot_width, 12)

    @property
    def d_safe(self) -> float:
        """Half-width of the safety corridor for the centre [2.5]: W_aisle/2 - W_robot/2 - d_margin."""
        return round(self.wall_clearance - self.safety_margin, 12)

    def replace(self, **changes: float) -> RobotParams:
        """Return a copy with some fields changed (validated)."""
        return dataclasses.replace(self, **changes)


ROBOT_PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(RobotParams))

#: Tolerance (m) of the corridor and wall checks (violation, collision, body collision, recovery):
#: a centre exactly on a boundary is inside it. Without it, round-off flags the paper's recovery
#: start, which sits exactly on the 0.10 m wall clearance, as a collision one step later
#: (e_lat = 0.10000000000000002 after the first Euler step on the 45° line).
LENGTH_TOL: float = 1e-9
