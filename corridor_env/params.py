"""Robot and aisle parameters (docs/formulation.md §1, §2) as a frozen, validated dataclass, and the
one set of input checks (type, finiteness, physical range) every module of the env uses."""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import numbers
import os
import tempfile
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType

import numpy as np


class ParameterTypeError(TypeError, ValueError):
    """An input of the wrong type (a string for a number, a float for a count, ...).

    A ``TypeError``, and a ``ValueError`` as well, so that one ``except ValueError`` still catches
    every rejected input, as it did when wrong types raised ValueError."""


def is_real(value: object) -> bool:
    """A real number (Python or numpy), not a bool: the one type check of every numeric input."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def is_integer(value: object) -> bool:
    """An integer (Python or numpy), not a bool: the one type check of every count input."""
    return isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_))


def _interval(low: float, high: float, low_open: bool, unit: str) -> str:
    text = f"{'(' if low_open else '['}{low:g}, {high:g}]"
    return f"{text} {unit}" if unit else text


def check_real(name: str, value: object, low: float = -math.inf, high: float = math.inf, *,
               unit: str = "", low_open: bool = False) -> float:
    """``value`` as a float, or an error naming ``name``: :class:`ParameterTypeError` for a non-number
    (bools and strings included), ``ValueError`` for NaN, inf or a value outside ``[low, high]``
    (``(low, high]`` with ``low_open``)."""
    if not is_real(value):
        raise ParameterTypeError(f"{name} must be a real number, got {value!r}")
    try:
        v = float(value)  # type: ignore[arg-type]
    except OverflowError:
        v = math.inf
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if v < low or v > high or (low_open and v == low):
        raise ValueError(f"{name} must be in {_interval(low, high, low_open, unit)}, got {value!r}")
    return v


def check_integer(name: str, value: object, low: int, high: int, *, unit: str = "") -> int:
    """``value`` as an int in ``[low, high]``, or an error naming ``name`` (floats such as 2.0, bools
    and strings are :class:`ParameterTypeError`)."""
    if not is_integer(value):
        raise ParameterTypeError(f"{name} must be an integer, got {value!r}")
    v = int(value)  # type: ignore[call-overload]
    if v < low or v > high:
        raise ValueError(f"{name} must be an integer in {_interval(low, high, False, unit)}, got {value!r}")
    return v


def check_n_jobs(n_jobs: object) -> int:
    """``n_jobs`` as an int: a positive worker count or -1 (all cores); ValueError naming it."""
    value = check_integer("n_jobs", n_jobs, -1, 10**6)
    if value == 0:
        raise ValueError("n_jobs must be a positive integer or -1 (all cores), got 0")
    return value


def check_bool(name: str, value: object) -> bool:
    """``value`` as a bool; anything but ``True``/``False`` (or numpy bools) is a
    :class:`ParameterTypeError` naming ``name`` (``"no"`` is not False)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ParameterTypeError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def did_you_mean(value: object, choices: Iterable[str]) -> str:
    """``"; did you mean 'x'?"`` for the choice closest to ``value`` (difflib), or ``""``."""
    if not isinstance(value, str):
        return ""
    close = difflib.get_close_matches(value, list(choices), n=1, cutoff=0.6)
    return f"; did you mean {close[0]!r}?" if close else ""


def check_choice(name: str, value: object, choices: tuple[str, ...]) -> str:
    """``value`` if it is one of the strings ``choices``, else an error naming ``name`` (with the
    closest choice, :func:`did_you_mean`)."""
    if not isinstance(value, str):
        raise ParameterTypeError(f"{name} must be one of {choices}, got {value!r}")
    if value not in choices:
        raise ValueError(f"{name} must be one of {choices}, got {value!r}{did_you_mean(value, choices)}")
    return value


def writable_dir_problem(path: str | os.PathLike[str]) -> str | None:
    """Why a directory cannot be written at ``path`` (None when it can): ``path`` is an existing
    directory, or its nearest existing parent is, and a file can be created there. Tried with a
    temporary file that is removed at once (permission bits do not tell for root, nor for a
    read-only mount); nothing else is created."""
    target = Path(path)
    if target.exists() and not target.is_dir():
        return "exists and is not a directory"
    parent = target
    while not parent.exists():
        if parent.parent == parent:
            break
        parent = parent.parent
    if not parent.is_dir():
        return f"cannot be created ({parent} is not a directory)"
    try:
        fd, probe = tempfile.mkstemp(dir=parent, prefix=".corridor-nmpc-write-test-")
    except OSError as exc:
        why = exc.strerror or str(exc)
        if parent == target:
            return f"is not writable ({why})"
        return f"cannot be created ({parent} is not writable: {why})"
    os.close(fd)
    os.unlink(probe)
    return None


def check_writable_dir(name: str, path: object) -> Path:
    """``path`` as a :class:`~pathlib.Path` of a directory that can be written (it may not exist
    yet: :func:`writable_dir_problem`), or a ValueError naming ``name``."""
    if not isinstance(path, (str, os.PathLike)):
        raise ParameterTypeError(f"{name} must be a path, got {path!r}")
    problem = writable_dir_problem(path)
    if problem is not None:
        raise ValueError(f"{name} {str(path)!r}: {problem}")
    return Path(path)


#: Longest episode accepted, in samples (83 min at the paper's T_s = 0.05 s; its longest run is 1280).
MAX_N_SAMPLES: int = 100_000
#: Longest preview accepted, in steps (the paper's N_p is 20).
MAX_HORIZON: int = 1_000

#: Accepted range of each robot parameter (inclusive; unit in the field docs). Wide enough for any
#: wheeled robot from a 100 g toy to a 100 t carrier, narrow enough that an episode of up to
#: ``MAX_N_SAMPLES`` samples at full torque keeps every state, observation (float32) and reward
#: finite: the largest acceleration is 2 torque_limit / (mass wheel_radius) <= 4e8 m/s².
ROBOT_PARAM_RANGES: Mapping[str, tuple[float, float]] = MappingProxyType({
    "mass": (0.1, 1e5),
    "inertia": (1e-4, 1e6),
    "wheel_radius": (0.005, 2.0),
    "half_track": (0.01, 10.0),
    "robot_width": (0.01, 10.0),
    "aisle_width": (0.01, 20.0),
    "safety_margin": (0.0, 10.0),
    "dt": (1e-4, 1.0),
    "torque_limit": (1e-3, 1e5),
    "robot_length": (0.01, 20.0),
})
_UNITS = {"mass": "kg", "inertia": "kg·m²", "dt": "s", "torque_limit": "N·m"}


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of the container-transfer robot and its aisle.

    Defaults are the paper's values (docs/formulation.md §1). Every field is validated on
    construction: a non-number raises :class:`ParameterTypeError`, a value outside its
    :data:`ROBOT_PARAM_RANGES` entry ``ValueError``, both naming the field. Ranges (inclusive):
    mass 0.1-1e5 kg, inertia 1e-4-1e6 kg·m², wheel_radius 0.005-2 m, half_track 0.01-10 m,
    robot_width 0.01-10 m, aisle_width 0.01-20 m (and wider than the robot), safety_margin 0-10 m
    (and d_safe > 0), dt 1e-4-1 s, torque_limit 1e-3-1e5 N·m, robot_length 0.01-20 m.

    Fields: ``mass`` m (kg); ``inertia`` I, the yaw moment of inertia (kg·m²); ``wheel_radius`` r
    (m); ``half_track`` L, half the distance between the wheels (m); ``robot_width`` W_robot (m);
    ``aisle_width`` W_aisle, the width of the virtual corridor (m); ``safety_margin`` d_margin, one
    side (m); ``dt`` T_s, the sampling period (s); ``torque_limit``, the symmetric wheel-torque bound
    (N·m; the paper does not state it for its simulations, 50 N·m is the value consistent with its
    results, docs/formulation.md §4); ``robot_length`` (m; the paper gives only the width, 1.2 m is
    this project's assumption, used only for the body footprint: rendering, wall clearance).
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
            low, high = ROBOT_PARAM_RANGES[f.name]
            if is_real(value) and value <= 0.0 and low > 0.0:
                raise ValueError(f"{f.name} must be positive, got {value!r}")
            object.__setattr__(self, f.name, check_real(f.name, value, low, high,
                                                        unit=_UNITS.get(f.name, "m")))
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

    def with_substep(self, n: int) -> RobotParams:
        """A copy with ``dt / n``: the sub-step of a plant that integrates one sample in ``n`` steps.

        Not range-checked (a sub-step may be shorter than the smallest sampling period accepted
        from users); ``n`` itself is a validated ``substeps`` count."""
        out = copy.copy(self)
        object.__setattr__(out, "dt", self.dt / check_integer("substeps", n, 1, 10**6))
        return out


ROBOT_PARAM_NAMES: tuple[str, ...] = tuple(f.name for f in dataclasses.fields(RobotParams))

#: Tolerance (m) of the corridor and wall checks (violation, collision, body collision, recovery):
#: a centre exactly on a boundary is inside it. Without it, round-off flags the paper's recovery
#: start, which sits exactly on the 0.10 m wall clearance, as a collision one step later
#: (e_lat = 0.10000000000000002 after the first Euler step on the 45° line).
LENGTH_TOL: float = 1e-9
