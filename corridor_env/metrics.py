"""Episode metrics of SPEC §6, computed in one place.

Over the episode's N_s samples (the initial state included). Boundaries are inclusive up to
``corridor_env.params.LENGTH_TOL`` (1e-9 m), as in the env's ``info``, so round-off on a start that
sits exactly on a boundary does not count as a violation or collision.

* ``latP95`` / ``latMax``: 95th percentile (numpy's default linear interpolation) / max of |e_lat|, m;
* ``lonP95`` / ``lonMax``: the same for |e_lon|, m;
* ``psiP95`` / ``psiMax``: the same for |e_psi|, rad;
* ``viol_pct``: ``100 / N_s * #{k : |e_lat,k| > d_safe}``;
* ``t_ms``: mean per-step solve time, ms (None when no time was recorded);
* ``recovery_s``: the time of the first sample with ``|e_lat| <= d_safe`` (0 when the episode
  starts inside the corridor, None when it never gets back in).

Body metrics (beyond the paper, when the env's ``wall_clearance`` series is given; keys
``BODY_METRIC_KEYS``):

* ``clearance_min``: the smallest distance between the rectangular body and either aisle wall
  over the episode, m (negative: the body went through a wall by that much);
* ``body_collision_pct``: ``100 / N_s * #{k : wall_clearance_k < 0}``.

Centre collisions (when ``centre_clearance`` = W_aisle/2 - W_robot/2 is given; the env's
``info["collision"]``): ``collision_pct = 100 / N_s * #{k : |e_lat,k| > centre_clearance}``.
Solver fallbacks: :func:`fallback_pct` over the per-step policy infos.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from corridor_env.params import LENGTH_TOL, is_real

METRIC_KEYS: tuple[str, ...] = (
    "latP95", "latMax", "lonP95", "lonMax", "psiP95", "psiMax", "viol_pct", "t_ms", "recovery_s",
)
BODY_METRIC_KEYS: tuple[str, ...] = ("clearance_min", "body_collision_pct")


def _abs_array(name: str, values: Sequence[float] | np.ndarray) -> np.ndarray:
    arr = np.abs(np.asarray(values, dtype=np.float64).reshape(-1))
    if arr.size == 0:
        raise ValueError(f"{name} must not be empty")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def _positive(name: str, value: Any) -> float:
    if not is_real(value):
        raise ValueError(f"{name} must be a positive number, got {value!r}")
    if not math.isfinite(value) or value <= 0:
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return float(value)


def recovery_time(e_lat: Sequence[float] | np.ndarray, d_safe: float, dt: float) -> float | None:
    """Time of the first sample with |e_lat| <= d_safe; None if there is none.

    SPEC §6 only says "how long until |e_lat| is back within d_safe"; this reads it as the first
    re-entry (a later exit does not change it). Rounded to 1e-12 s (no ``0.7000000000000001``).
    """
    inside = np.flatnonzero(_abs_array("e_lat", e_lat) <= d_safe + LENGTH_TOL)
    return round(float(inside[0]) * dt, 12) if inside.size else None


def fallback_pct(policy_info: Sequence[Mapping[str, Any]]) -> float | None:
    """Percentage of steps whose policy info reports ``fallback`` True (None without infos)."""
    if not policy_info:
        return None
    return float(100.0 * sum(bool(i.get("fallback", False)) for i in policy_info) / len(policy_info))


def compute_metrics(
    e_lat: Sequence[float] | np.ndarray,
    e_lon: Sequence[float] | np.ndarray,
    e_psi: Sequence[float] | np.ndarray,
    d_safe: float,
    dt: float,
    solve_times_s: Sequence[float] | np.ndarray | None = None,
    wall_clearance: Sequence[float] | np.ndarray | None = None,
    centre_clearance: float | None = None,
) -> dict[str, float | None]:
    """The SPEC §6 metrics of one episode from its error series (one entry per sample); with
    ``wall_clearance`` (one entry per sample) also the body metrics ``BODY_METRIC_KEYS``; with
    ``centre_clearance`` also ``collision_pct``."""
    d_safe = _positive("d_safe", d_safe)
    dt = _positive("dt", dt)
    lat = _abs_array("e_lat", e_lat)
    lon = _abs_array("e_lon", e_lon)
    psi = _abs_array("e_psi", e_psi)
    if not lat.size == lon.size == psi.size:
        raise ValueError(f"e_lat, e_lon, e_psi must have equal lengths, got "
                         f"{lat.size}, {lon.size}, {psi.size}")
    t_ms: float | None = None
    if solve_times_s is not None and len(solve_times_s) > 0:
        times = np.asarray(solve_times_s, dtype=np.float64)
        if not np.all(np.isfinite(times)) or np.any(times < 0):
            raise ValueError("solve_times_s must be finite and non-negative")
        t_ms = float(1e3 * times.mean())
    out: dict[str, float | None] = {
        "latP95": float(np.percentile(lat, 95)),
        "latMax": float(lat.max()),
        "lonP95": float(np.percentile(lon, 95)),
        "lonMax": float(lon.max()),
        "psiP95": float(np.percentile(psi, 95)),
        "psiMax": float(psi.max()),
        "viol_pct": float(100.0 * np.count_nonzero(lat > d_safe + LENGTH_TOL) / lat.size),
        "t_ms": t_ms,
        "recovery_s": recovery_time(lat, d_safe, dt),
    }
    if wall_clearance is not None:
        clearance = np.asarray(wall_clearance, dtype=np.float64).reshape(-1)
        if clearance.size != lat.size or not np.all(np.isfinite(clearance)):
            raise ValueError(f"wall_clearance must be finite with one entry per sample ({lat.size}), "
                             f"got {clearance.size}")
        out["clearance_min"] = float(clearance.min())
        out["body_collision_pct"] = float(100.0 * np.count_nonzero(clearance < -LENGTH_TOL)
                                          / clearance.size)
    if centre_clearance is not None:
        limit = _positive("centre_clearance", centre_clearance)
        out["collision_pct"] = float(100.0 * np.count_nonzero(lat > limit + LENGTH_TOL) / lat.size)
    return out


def aggregate_metrics(runs: Sequence[dict[str, float | None]]) -> dict[str, dict[str, float | None]]:
    """Mean and (population) std of each metric over runs; None where any run has None."""
    if not runs:
        raise ValueError("runs must not be empty")
    out: dict[str, dict[str, float | None]] = {}
    for key in runs[0]:
        values = [r[key] for r in runs]
        if any(v is None for v in values):
            out[key] = {"mean": None, "std": None}
        else:
            arr = np.asarray(values, dtype=np.float64)
            out[key] = {"mean": float(arr.mean()), "std": float(arr.std())}
    return out
