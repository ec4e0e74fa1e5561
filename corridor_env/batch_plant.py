"""The plant of many robots at once, for the batched env: per-robot effect values and plant state.

Each robot has its own episode values (drawn as the single env's :class:`~corridor_env.plant.Plant`
draws them, :meth:`~corridor_env.plant.PlantEffects.sample`), its input-delay and sensing-delay
buffers, its actuator lag state and its stream of normal draws; one call advances every robot with
the formulas of :mod:`corridor_env.plant` on arrays (:data:`corridor_env.backends.ARRAY`), robots
grouped only by integrator and sub-step count. A robot whose effects are all off goes through the
same formulas with zeros, which give the nominal step's values.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, NamedTuple

import numpy as np

from corridor_env.backends import ARRAY
from corridor_env.params import RobotParams
from corridor_env.plant import (
    alters_observation,
    drive,
    has_noise,
    lag_constants,
    measurement_std,
    nominal_dynamics,
    quantise,
)

#: Steps of normal draws each robot's stream holds ahead.
NORMAL_BLOCK = 64


class LoadedParams(NamedTuple):
    """The robot fields the plant's formulas read, with per-robot mass and inertia (payload)."""

    mass: np.ndarray
    inertia: np.ndarray
    wheel_radius: float
    half_track: float
    dt: float


class NormalStreams:
    """Per robot the standard normals its plant draws each step: torque noise (2) first, then
    measurement noise (5), in the order the single env draws them one call at a time, drawn
    ahead in blocks of :data:`NORMAL_BLOCK` steps from the robot's own generator.

    A generator that outlives the episode (the fixed scenario's, which also draws the next
    episode's start) is put back by :meth:`rewind` to where the single env's would be: the state
    before the last block, advanced by the draws used from it."""

    def __init__(self, n: int, block: int = NORMAL_BLOCK) -> None:
        self.block = block
        self.buffer = np.zeros((n, block, 7))
        self.pos = np.zeros(n, dtype=np.int64)
        self.torque = np.zeros(n, dtype=bool)
        self.measure = np.zeros(n, dtype=bool)
        self.rngs: list[np.random.Generator | None] = [None] * n
        self._saved: list[dict[str, Any] | None] = [None] * n

    def reset(self, i: int, rng: np.random.Generator, torque: bool, measure: bool) -> None:
        """Robot ``i`` draws from ``rng`` from now on (its next draw is the first of a block)."""
        self.rngs[i], self.torque[i], self.measure[i] = rng, torque, measure
        self.buffer[i] = 0.0
        self.pos[i] = self.block
        self._saved[i] = None

    def _columns(self, i: int) -> list[int]:
        return ([0, 1] if self.torque[i] else []) + ([2, 3, 4, 5, 6] if self.measure[i] else [])

    def current(self) -> np.ndarray:
        """This step's draws ``(n, 7)`` (zeros for robots that draw nothing)."""
        drawing = self.torque | self.measure
        for i in np.flatnonzero(drawing & (self.pos >= self.block)).tolist():
            self._refill(i)
        return self.buffer[np.arange(len(self.pos)), np.minimum(self.pos, self.block - 1)]

    def advance(self, steps: Any = 1) -> None:
        """Move every drawing robot ``steps`` (one, or one entry per robot; negative: back) on."""
        self.pos += (self.torque | self.measure) * steps

    def rewind(self, i: int) -> None:
        """Put robot ``i``'s generator where drawing one step at a time would have left it."""
        rng, saved = self.rngs[i], self._saved[i]
        if rng is None or saved is None:
            return
        rng.bit_generator.state = saved
        used = int(min(self.pos[i], self.block)) * len(self._columns(i))
        if used:
            rng.standard_normal(used)
        self._saved[i] = None
        self.pos[i] = self.block

    def _refill(self, i: int) -> None:
        rng = self.rngs[i]
        assert rng is not None
        cols = self._columns(i)
        self._saved[i] = rng.bit_generator.state
        self.buffer[i] = 0.0
        self.buffer[i][:, cols] = rng.standard_normal(self.block * len(cols)).reshape(self.block, len(cols))
        self.pos[i] = 0


class BatchPlant:
    """The true plant of ``n`` robots (module docstring). Episodes of up to ``n_samples`` samples;
    ``max_input_delay`` / ``max_sensing_delay``: the largest delays any episode may draw."""

    def __init__(self, n: int, params: RobotParams, max_input_delay: int, max_sensing_delay: int) -> None:
        self.n = n
        self.params = params
        self.values: list[dict[str, Any]] = [{} for _ in range(n)]
        z = np.zeros
        self.payload_mass, self.payload_inertia = z(n), z(n)
        self.rolling, self.viscous = z(n), z(n)
        self.bias, self.noise_std, self.quant = z((n, 2)), z(n), z(n)
        self.lag_time, self.decay, self.ratio = z(n), z((n, 1)), z((n, 1))
        self.input_delay, self.sensing_delay = z(n, dtype=np.int64), z(n, dtype=np.int64)
        self.std = z((n, 5))
        self.rk4, self.substeps = z(n, dtype=bool), np.ones(n, dtype=np.int64)
        self.active, self.noisy, self.observes = z(n, dtype=bool), z(n, dtype=bool), z(n, dtype=bool)
        self.lag_state = z((n, 2))
        self.applied = z((n, 2))
        self._commands = z((n, max_input_delay + 1, 2))
        self._poses = z((n, max_sensing_delay + 1, 3))
        self.streams = NormalStreams(n)
        self._group_cache: list[tuple[bool, int, Any]] | None = None

    # ------------------------------------------------------------------ episodes
    def set_robot(self, i: int, values: Mapping[str, Any], rng: np.random.Generator | None,
                  pose0: np.ndarray) -> np.ndarray | None:
        """Robot ``i`` starts an episode with the plant ``values`` (one episode's draws) at the
        initial pose ``pose0`` (x, y, theta); returns the normals of its first measurement (5) or
        None without measurement noise. ``rng`` is the robot's generator for the noise."""
        v = dict(values)
        self.values[i] = v
        p = self.params
        self.payload_mass[i], self.payload_inertia[i] = v["payload_mass"], v["payload_inertia"]
        self.rolling[i], self.viscous[i] = v["rolling_resistance"], v["viscous_friction"]
        self.bias[i] = (v["torque_bias_r"], v["torque_bias_l"])
        self.noise_std[i], self.quant[i] = v["torque_noise_std"], v["torque_quantisation"]
        self.lag_time[i] = v["actuator_lag"]
        self.decay[i, 0], self.ratio[i, 0] = lag_constants(v["actuator_lag"], p.dt / v["substeps"])
        self.input_delay[i], self.sensing_delay[i] = v["input_delay"], v["sensing_delay"]
        self.std[i] = measurement_std(v)
        rk4 = v["integrator"] == "rk4"
        if (rk4, v["substeps"]) != (bool(self.rk4[i]), int(self.substeps[i])):
            self._group_cache = None
        self.rk4[i], self.substeps[i] = rk4, v["substeps"]
        self.active[i], self.noisy[i], self.observes[i] = (not nominal_dynamics(v), has_noise(v),
                                                           alters_observation(v))
        self.lag_state[i] = 0.0
        self.applied[i] = 0.0
        self._commands[i] = 0.0
        self._poses[i] = pose0
        first = None
        if self.noisy[i]:
            if rng is None:
                raise ValueError("a random generator is needed for noise; reset the plant with one")
            first = rng.standard_normal(5)
        if rng is not None:
            self.streams.reset(i, rng, bool(v["torque_noise_std"] > 0), bool(self.noisy[i]))
        return first

    # ------------------------------------------------------------------ dynamics
    def step(self, X: list[np.ndarray], tau: np.ndarray, j: np.ndarray, noise: np.ndarray
             ) -> list[np.ndarray]:
        """The true states after one sample of every robot at step ``j`` (its sample index before
        the step) under the commanded torques ``tau`` (n, 2); ``noise`` this step's draws
        (:meth:`NormalStreams.current`). Updates :attr:`applied` (the torque on the wheels)."""
        n = self.n
        rows = np.arange(n)
        cmd = tau
        if self._commands.shape[1] > 1:
            size = self._commands.shape[1]
            self._commands[rows, j % size] = tau
            cmd = self._commands[rows, (j - self.input_delay) % size]
        cmd = quantise(cmd, self.quant[:, None], ARRAY)
        dist = self.bias + self.noise_std[:, None] * noise[:, :2]
        lagged = (self.lag_time > 0)[:, None]
        out = [np.empty(n) for _ in range(5)]
        for rk4, substeps, g in self._groups():
            h = self.params.dt / substeps
            loaded = LoadedParams(self.params.mass + self.payload_mass[g],
                                  self.params.inertia + self.payload_inertia[g],
                                  self.params.wheel_radius, self.params.half_track, h)
            Xg, self.lag_state[g], self.applied[g] = drive(
                [x[g] for x in X], cmd[g], dist[g], self.lag_state[g], substeps, h, rk4, lagged[g],
                self.decay[g], self.ratio[g], self.rolling[g], self.viscous[g], loaded, ARRAY)
            for o, x in zip(out, Xg, strict=True):
                o[g] = x
        return out

    def _groups(self) -> list[tuple[bool, int, Any]]:
        """The robots by integrator and sub-steps: ``(rk4, substeps, rows)``, rows a slice when
        it is every robot (cached until a robot's episode changes them)."""
        if self._group_cache is None:
            pairs = sorted(set(zip(self.rk4.tolist(), self.substeps.tolist(), strict=True)))
            groups = []
            for rk4, substeps in pairs:
                sel = (self.rk4 == rk4) & (self.substeps == substeps)
                groups.append((rk4, substeps, slice(None) if sel.all() else np.flatnonzero(sel)))
            self._group_cache = groups
        return self._group_cache

    # ------------------------------------------------------------------ sensing
    def measure(self, X: list[np.ndarray], k: np.ndarray, noise: np.ndarray,
                rows: np.ndarray | slice = slice(None)) -> list[np.ndarray]:
        """The observed states of robots ``rows`` (default: all) at their samples ``k``: the pose of
        ``sensing_delay`` samples ago, then measurement noise (``noise``: their draws, (m, 7)); the
        true state for robots with neither. Call once per sample (at reset and after every step):
        it records the pose."""
        size = self._poses.shape[1]
        pose = np.stack(X[:3], axis=1)
        if size > 1:
            r = np.arange(self.n)[rows]
            self._poses[r, k % size] = pose
            pose = self._poses[r, np.maximum(k - self.sensing_delay[rows], 0) % size]
        meas = np.concatenate([pose, np.stack(X[3:], axis=1)], axis=1) + self.std[rows] * noise[:, 2:]
        return [meas[:, c] for c in range(5)]
