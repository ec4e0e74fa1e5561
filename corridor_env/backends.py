"""The numeric backends of the formulas written once: plain floats and numpy arrays.

The env's formulas (tracking errors, angle wrap, wall clearance, plant effects) are each written
once as a function of a :class:`Backend`, the way :mod:`corridor_env.dynamics` is written once for
floats and CasADi. :data:`SCALAR` evaluates them on Python floats (the single env's fast path),
:data:`ARRAY` on numpy arrays, one entry per robot (the batched env). Both give the same bits
wherever their elementary functions do: the basic operations always; ``cos``, ``sin``, ``sqrt`` and
``fmod`` where numpy calls the C library's (it does on the machines this project is tested on);
``tanh``, which numpy may evaluate with SIMD code of another rounding, is numpy's in both.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np


def _select(condition: Any, if_true: Any, if_false: Any) -> Any:
    """``np.where`` for one value."""
    return if_true if condition else if_false


def _round_int(x: float) -> int:
    """Nearest integer, halves to even (``np.rint``)."""
    return round(x)


def _ceil_int(x: float) -> int:
    return math.ceil(x)


def _tanh(x: float) -> float:
    """numpy's tanh of one float (the batched env's rounding, see the module docstring)."""
    return float(np.tanh(x))


@dataclass(frozen=True)
class Backend:
    """The elementary functions a formula may call: ``where(condition, a, b)`` selects,
    ``minimum``/``maximum`` are elementwise with two arguments, ``round_int`` rounds to the
    nearest integer (halves to even) and ``ceil_int`` up, both to integers."""

    name: str
    cos: Callable[[Any], Any]
    sin: Callable[[Any], Any]
    sqrt: Callable[[Any], Any]
    fmod: Callable[[Any, Any], Any]
    tanh: Callable[[Any], Any]
    hypot: Callable[[Any, Any], Any]
    where: Callable[[Any, Any, Any], Any]
    minimum: Callable[[Any, Any], Any]
    maximum: Callable[[Any, Any], Any]
    round_int: Callable[[Any], Any]
    ceil_int: Callable[[Any], Any]


#: Python floats (``math``), for one robot.
SCALAR = Backend("scalar", math.cos, math.sin, math.sqrt, math.fmod, _tanh, math.hypot, _select, min, max,
                 _round_int, _ceil_int)
#: numpy arrays of one entry per robot.
ARRAY = Backend("array", np.cos, np.sin, np.sqrt, np.fmod, np.tanh, np.hypot, np.where, np.minimum,
                np.maximum, lambda x: np.rint(x).astype(np.int64), lambda x: np.ceil(x).astype(np.int64))
