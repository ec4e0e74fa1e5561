"""Episode metrics (docs/formulation.md §6), formats, the N/A rule and sweep statistics, in one place.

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

Across episodes: :func:`aggregate_metrics` (the paper tables' mean ± population std over the ten
initial conditions), :func:`summarise` (the sweeps' mean, sample std and 95 % interval: Student t
for the signed ``clearance_min``, a seeded bootstrap of the mean for the metrics bounded below
(:data:`BOUNDED_KEYS`), so an interval never leaves the metric's range, e.g. [0, 100] %).
:func:`infeasible_start` is the paper's N/A rule; :data:`METRIC_FORMATS`,
:data:`METRIC_UNITS` and :func:`format_metric` are the one definition of how a metric is printed.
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
#: Metrics that are percentages of samples or steps: bounded to [0, 100].
PERCENT_KEYS: tuple[str, ...] = ("viol_pct", "collision_pct", "body_collision_pct", "fallback_pct")
#: Metrics bounded below by 0 (magnitudes, times, percentages): their sweep intervals are
#: bootstrap intervals, which stay in range; ``clearance_min`` (signed) gets a Student-t interval.
BOUNDED_KEYS: tuple[str, ...] = ("latP95", "latMax", "lonP95", "lonMax", "psiP95", "psiMax", "t_ms",
                                 "recovery_s", "action_ms", *PERCENT_KEYS)
#: Unit of each metric (lengths in m, angles in rad).
METRIC_UNITS: dict[str, str] = {
    "latP95": "m", "latMax": "m", "lonP95": "m", "lonMax": "m", "psiP95": "rad", "psiMax": "rad",
    "viol_pct": "%", "t_ms": "ms", "recovery_s": "s", "clearance_min": "m", "body_collision_pct": "%",
    "collision_pct": "%", "fallback_pct": "%", "action_ms": "ms",
}
#: Table format of each metric.
METRIC_FORMATS: dict[str, str] = {
    "latP95": "{:.4f}", "latMax": "{:.4f}", "lonP95": "{:.4f}", "lonMax": "{:.4f}", "psiP95": "{:.4f}",
    "psiMax": "{:.4f}", "viol_pct": "{:.1f}", "t_ms": "{:.2f}", "recovery_s": "{:.2f}",
    "clearance_min": "{:.4f}", "body_collision_pct": "{:.1f}", "collision_pct": "{:.1f}",
    "fallback_pct": "{:.1f}", "action_ms": "{:.2f}",
}
#: Table header of each metric, with its unit.
METRIC_HEADERS: dict[str, str] = {
    k: (f"{k} ({u})" if u not in ("%",) else k.replace("_pct", "%")) for k, u in METRIC_UNITS.items()
}
METRIC_HEADERS["recovery_s"] = "recovery (s)"
METRIC_HEADERS["t_ms"] = "t_ms"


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


def format_metric(key: str, value: Any) -> str:
    """One table cell: ``never`` for a missing recovery time, ``—`` for other missing values,
    ``mean ± std`` for an aggregated ``{"mean", "std"}`` entry."""
    if value is None:
        return "never" if key == "recovery_s" else "—"
    fmt = METRIC_FORMATS.get(key, "{:.4g}")
    if isinstance(value, Mapping):
        if value.get("mean") is None:
            return "never" if key == "recovery_s" else "—"
        std = value.get("std")
        return fmt.format(value["mean"]) + ("" if std is None else " ± " + fmt.format(std))
    if isinstance(value, float) and not math.isfinite(value):
        return "—"
    return fmt.format(value)


def infeasible_start(policy_info: Sequence[Mapping[str, Any]]) -> bool:
    """The paper's N/A rule: the controller reported its first step infeasible (``success`` False
    and a status starting with ``infeasible``, as the hard corridor started outside the band).
    A mere solver failure on the first step is not N/A."""
    if not policy_info:
        return False
    first = policy_info[0]
    return not bool(first.get("success", True)) and str(first.get("status", "")).startswith("infeasible")


def recovery_time(e_lat: Sequence[float] | np.ndarray, d_safe: float, dt: float) -> float | None:
    """Time of the first sample with |e_lat| <= d_safe; None if there is none.

    The paper only says "how long until |e_lat| is back within d_safe"; this reads it as the first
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
    """The metrics (docs/formulation.md §6) of one episode from its error series (one entry per sample); with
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


# ---------------------------------------------------------------------------- sweep statistics
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262)
BOOTSTRAP_RESAMPLES = 2000


def t_quantile_975(df: int) -> float:
    """Two-sided 95 % Student-t quantile: a table for df <= 9, a Cornish-Fisher expansion above
    (within 1e-3 of the exact value there); NaN for df < 1."""
    if df < 1:
        return math.nan
    if df <= len(_T975):
        return _T975[df - 1]
    z = 1.959964
    return (z + (z**3 + z) / (4 * df) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * df**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * df**3))


def bootstrap_mean_interval(values: Sequence[float] | np.ndarray, *, seed: int = 0,
                            resamples: int = BOOTSTRAP_RESAMPLES) -> tuple[float, float]:
    """95 % percentile-bootstrap interval of the mean (seeded, so reproducible). It stays within
    [min(values), max(values)], so the interval of a bounded metric stays in its range."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.size == 0:
        raise ValueError("values must not be empty")
    rng = np.random.default_rng(seed)
    means = arr[rng.integers(0, arr.size, size=(resamples, arr.size))].mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def summarise(values: Sequence[float | None] | Any, bounded: bool = False) -> dict[str, Any]:
    """Mean, sample std (ddof=1 — not the population std of :func:`aggregate_metrics`), a 95 %
    interval ``[ci_low, ci_high]`` and its half-width ``ci95``, ``n`` and ``n_none`` (episodes where
    the metric is None). Unbounded metrics: Student t, ``mean ± t·s/sqrt(n)``. ``bounded=True``
    (percentages): the bootstrap interval of the mean, which never leaves the data's range;
    ``ci95`` is then half its width."""
    vals = list(values)
    arr = np.array([v for v in vals if v is not None and np.isfinite(v)], dtype=np.float64)
    n = int(arr.size)
    out: dict[str, Any] = {"mean": None, "std": None, "ci95": None, "ci_low": None, "ci_high": None,
                           "n": n, "n_none": len(vals) - n}
    if not n:
        return out
    mean = float(arr.mean())
    out["mean"] = mean
    out["std"] = float(arr.std(ddof=1)) if n > 1 else 0.0
    if n > 1:
        if bounded:
            lo, hi = bootstrap_mean_interval(arr)
            out.update(ci_low=lo, ci_high=hi, ci95=0.5 * (hi - lo))
        else:
            half = float(t_quantile_975(n - 1) * out["std"] / math.sqrt(n))
            out.update(ci95=half, ci_low=mean - half, ci_high=mean + half)
    return out
