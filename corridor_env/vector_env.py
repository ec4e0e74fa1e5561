"""The batched envs: ``CorridorTracking-v0`` and ``CorridorTrackingRandom-v0`` for many robots at once.

``gym.make_vec(ID, num_envs=N, vectorization_mode="vector_entry_point", **kwargs)`` steps N robots
in one call of numpy on arrays of one entry per robot. The formulas are the single env's, written
once (:mod:`corridor_env.backends`): dynamics, plant effects (:mod:`corridor_env.batch_plant`),
tracking errors, stage cost, corridor checks, wall clearance (:mod:`corridor_env.tube`) and the
observation encoder. Each robot draws its episodes from its own generators exactly as the single env
does (seeds ``seed + i``), so the batched env equals gymnasium's ``SyncVectorEnv`` of the single env
with the same autoreset mode: the same observations, rewards, terminations and truncations.
Per-episode work (paths, reference tables, draws) is Python per robot at its reset.

:class:`TrackingVectorEnv` (``CorridorTracking-v0``: every robot on the scenario's path) and
:class:`RandomTrackingVectorEnv` (``CorridorTrackingRandom-v0``: every robot on its own draws of the
training distribution, with its reward and early termination built in) are documented in their
class docstrings; docs/rl.md has the short version.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from corridor_env import dynamics
from corridor_env.backends import ARRAY
from corridor_env.batch_plant import BatchPlant
from corridor_env.costs import stage_cost
from corridor_env.env import (
    CorridorTrackingEnv,
    corridor_checks,
    reference_table,
    start_state,
)
from corridor_env.footprint import body_reach, clearance_kind, outline_local
from corridor_env.geometry import tracking_errors_of
from corridor_env.params import check_bool, check_integer
from corridor_env.paths import CirclePath, LinePath, ReferencePath, path_parameter_names
from corridor_env.plant import PlantEffects
from corridor_env.scenarios import get_scenario
from corridor_env.tube import TubeGrid, TubeStack, circle_clearance, straight_clearance, tube_clearance

#: Info keys of the single env, in its order (``info_keys="all"`` computes every one).
ENV_INFO_KEYS = ("k", "t", "e_lat", "e_lon", "e_psi", "violation", "cost", "slack", "collision",
                 "state", "reference", "torque", "stage_cost", "applied_torque", "wall_clearance",
                 "body_collision")
#: Info keys of the training distribution: at reset, and on a step that ends off the path.
RESET_INFO_KEYS = ("path_config", "plant", "validation_index")
OFF_PATH_INFO_KEYS = ("terminated_off_path", "remaining_samples")
#: Largest number of robots of one batched env.
MAX_ROBOTS = 1_000_000
AUTORESET_MODES = {"next_step": AutoresetMode.NEXT_STEP, "same_step": AutoresetMode.SAME_STEP}
#: The scenarios whose paths the training distribution draws (lines, circles, curving aisles).
_DRAWN_SCENARIOS = ("recovery_line", "recovery_circle", "s_curve")


def autoreset_mode(value: Any) -> AutoresetMode:
    """An :class:`~gymnasium.vector.AutoresetMode` from the mode, its value (``"NextStep"``,
    ``"SameStep"``) or ``"next_step"``, ``"same_step"``; ValueError naming ``autoreset_mode``
    otherwise (``DISABLED`` is not supported)."""
    if isinstance(value, str):
        value = AUTORESET_MODES.get(value, value)
        try:
            value = AutoresetMode(value)
        except ValueError:
            pass
    if isinstance(value, AutoresetMode) and value in AUTORESET_MODES.values():
        return value
    raise ValueError(f"autoreset_mode must be one of {sorted(AUTORESET_MODES)} (or the AutoresetMode, "
                     f"but not DISABLED), got {value!r}")


#: Reference rows computed at a robot's reset (then doubled as its episode goes on).
FIRST_ROWS = 64


@dataclass
class Episode:
    """One robot's new episode, as its reset sets it up."""

    path: ReferencePath | None       # None: the env's shared path and reference table
    e_lat0: float
    e_psi0: float
    plant_values: dict[str, Any]
    rng: np.random.Generator
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass
class StepArrays:
    """One step of every robot as arrays (what the gymnasium and SB3 interfaces are built from)."""

    obs: np.ndarray
    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    info: dict[str, np.ndarray]
    final_obs: np.ndarray | None = None     # SAME_STEP: the last observations of the ended episodes
    final_info: dict[str, np.ndarray] | None = None
    reset_info: dict[str, np.ndarray] | None = None
    step_info: dict[str, np.ndarray] | None = None   # every robot's info of the step (no reset's)


class TrackingVectorEnv(VectorEnv):
    """``CorridorTracking-v0`` for ``num_envs`` robots stepped at once (module docstring).

    Every robot runs the scenario's episode of :class:`~corridor_env.env.CorridorTrackingEnv` (its
    spaces, reward, episode end and keywords, all validated as the single env validates them); the
    robots differ in their seeds: initial errors drawn from ``initial_error_range`` and plant effects
    given as ranges are drawn per robot and episode.

    ## Action Space

    ``Box(-1, 1, (num_envs, 2), float32)``: each robot's wheel torques divided by ``torque_limit``
    (finite values clipped; NaN or inf raise ``ValueError``).

    ## Observation Space

    ``Box(-inf, inf, (num_envs, obs_dim), float32)``, each row the single env's observation
    (``obs_frame="global"`` or ``"robot"``).

    ## Rewards

    The single env's ``-reward_scale * stage_cost`` per robot.

    ## Starting State

    As the single env's, per robot; ``reset(seed=s)`` seeds robot ``i`` with ``s + i`` (a list of
    seeds, one per robot, also works), ``options`` apply to every robot, and
    ``options={"reset_mask": mask}`` resets only the robots of a boolean mask (as ``SyncVectorEnv``).

    ## Episode End

    Per robot, as the single env; the robot then resets itself (``autoreset_mode``):
    ``"next_step"`` (gymnasium's default) resets it on its next step, which ignores its action and
    returns its reset observation with reward 0; ``"same_step"`` (what stable-baselines3 needs)
    resets it in the step that ended the episode, returning the reset observation and the ended
    episode's last observation and info in ``info["final_obs"]``, ``info["final_info"]``.
    ``metadata["autoreset_mode"]`` holds the mode.

    ## Info

    gymnasium's vector layout: per key an array of one entry per robot and a boolean mask
    ``"_key"``. By default only what training reads is computed each step: ``cost`` (1.0 on a
    corridor violation, else 0.0) and, with ``contact_cost=True``, ``contact_cost`` (1.0 with the
    centre past the wall clearance or the body through a wall; the wall clearance is then computed).
    ``info_keys`` names the keys to compute (any of the single env's info keys,
    :data:`ENV_INFO_KEYS`, and ``contact_cost``); ``info_keys="all"`` computes every one.

    ## Arguments

    ``gym.make_vec("CorridorTracking-v0", num_envs=N, vectorization_mode="vector_entry_point",
    scenario="recovery_line", **kwargs)``

    * ``num_envs``: the number of robots.
    * ``autoreset_mode``: ``"next_step"`` (default) or ``"same_step"``.
    * ``info_keys``: None (the default keys above), a sequence of keys, or ``"all"``.
    * ``contact_cost``: add ``contact_cost`` (what the training wrapper
      :class:`corridor_env.wrappers.ContactCost` adds to the single env's info).
    * every keyword of :class:`~corridor_env.env.CorridorTrackingEnv` but ``render_mode``.

    A bad keyword raises ``ValueError`` naming it, as the single env's do.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, *, autoreset_mode: Any = "next_step",
                 info_keys: Sequence[str] | str | None = None, contact_cost: bool = False,
                 max_episode_steps: int | None = None, **env_kwargs: Any) -> None:
        self._setup(num_envs, autoreset_mode, info_keys, contact_cost, max_episode_steps, env_kwargs)
        self._template = CorridorTrackingEnv(**self._env_kwargs)
        self._init_common(self._template, self._template.plant_effects, extra_keys=())
        t = self._template
        # every robot shares the scenario's reference table
        n_ref = self.n_samples + self.horizon + 1
        rows, heading = reference_table(t.path, t.params, n_ref, t.heading_reference)
        self._rows[:] = rows
        self._heading[:] = heading
        self._obs_rows[:] = t._encoder.prepare_rows(rows)
        self._shared_path = t.path
        self._set_paths_all(t.path)

    # ------------------------------------------------------------------ construction
    def _setup(self, num_envs: Any, mode: Any, info_keys: Any, contact_cost: Any, max_episode_steps: Any,
               env_kwargs: dict[str, Any]) -> None:
        self.num_envs = check_integer("num_envs", num_envs, 1, MAX_ROBOTS)
        self.autoreset_mode = globals()["autoreset_mode"](mode)
        self.metadata = {**type(self).metadata, "autoreset_mode": self.autoreset_mode}
        self.contact_cost = check_bool("contact_cost", contact_cost)
        if max_episode_steps is not None:
            raise ValueError("max_episode_steps: the batched env ends episodes after n_samples samples; "
                             "give n_samples instead")
        if "render_mode" in env_kwargs:
            raise ValueError("render_mode: the batched env does not render (render a single env)")
        self._info_request = info_keys
        self._env_kwargs = dict(env_kwargs)
        self.render_mode = None

    def _check_info_keys(self, available: tuple[str, ...]) -> tuple[str, ...]:
        value = self._info_request
        if value is None:
            return ("cost", "contact_cost") if self.contact_cost else ("cost",)
        if isinstance(value, str):
            if value != "all":
                raise ValueError(f"info_keys must be None, 'all' or a sequence of keys of {available}, "
                                 f"got {value!r}")
            return tuple(k for k in available if k != "contact_cost" or self.contact_cost)
        keys = tuple(value)
        for key in keys:
            if not isinstance(key, str) or key not in available:
                raise ValueError(f"info_keys: {key!r} is not an info key; valid: {available}")
            if key == "contact_cost" and not self.contact_cost:
                raise ValueError("info_keys: 'contact_cost' needs contact_cost=True")
        return keys

    def _init_common(self, template: CorridorTrackingEnv, effects: PlantEffects | Sequence[PlantEffects],
                     extra_keys: tuple[str, ...]) -> None:
        n = self.num_envs
        t = template
        self.params = t.params
        self.horizon = t.horizon
        self.obs_frame = t.obs_frame
        self.n_samples = t.n_samples
        self.heading_reference = t.heading_reference
        self.reward_scale = t.reward_scale
        self.terminate_on_collision = t.terminate_on_collision
        self._weights, self._penalty = t._weights, t._penalty
        self._encoder = t._encoder
        self._d_safe, self._wall_clearance = self.params.d_safe, self.params.wall_clearance
        available = ENV_INFO_KEYS + extra_keys + ("contact_cost",)
        self.info_keys = self._check_info_keys(available)
        self.single_action_space = t.action_space
        self.single_observation_space = t.observation_space
        self.action_space = batch_space(self.single_action_space, n)
        self.observation_space = batch_space(self.single_observation_space, n)
        n_ref = self.n_samples + self.horizon + 1
        self._L = n_ref
        self._rows = np.zeros((n, n_ref, 7))
        self._heading = np.zeros((n, n_ref))
        self._obs_rows = np.zeros((n, n_ref, 7))
        self._ref_len = np.full(n, n_ref, dtype=np.int64)    # rows computed (per robot, on demand)
        self._paths: list[ReferencePath | None] = [None] * n
        self._window = np.arange(self.horizon + 1)
        self._X = np.zeros((5, n))
        self._k = np.zeros(n, dtype=np.int64)
        self._torque = np.zeros((n, 2))
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._needs_reset = True
        self._autoreset = np.zeros(n, dtype=bool)
        all_effects = [effects] if isinstance(effects, PlantEffects) else list(effects)
        upper = {name: max(_upper(getattr(e, name)) for e in all_effects)
                 for name in ("input_delay", "sensing_delay")}
        self._plant = BatchPlant(n, self.params, int(upper["input_delay"]), int(upper["sensing_delay"]))
        self._plant_on = any(not e.is_nominal for e in all_effects)
        # wall clearance: the path kind and parameters of each robot's path
        self._kind = np.zeros(n, dtype=np.int8)           # 0 line, 1 circle, 2 tube
        self._line = np.zeros((3, n))
        self._circle = np.ones((3, n))
        self._tubes = TubeStack(n)
        self._tube_slot = np.zeros(n, dtype=np.int64)
        self._local = outline_local(self.params)
        self._reach = body_reach(self.params)
        self.closed = False

    def _set_path(self, i: int, path: ReferencePath, slot: int | None = None) -> None:
        kind = clearance_kind(path)
        self._kind[i] = ("line", "circle", "tube").index(kind)
        if kind == "line":
            self._line[:, i] = (path.x0, path.y0, path.angle)  # type: ignore[attr-defined]
        elif kind == "circle":
            self._circle[:, i] = (path.cx, path.cy, path.radius)  # type: ignore[attr-defined]
        elif slot is None:
            self._tubes.set(i, TubeGrid(path, self.params))
            self._tube_slot[i] = i

    def _set_paths_all(self, path: ReferencePath) -> None:
        for i in range(self.num_envs):
            self._set_path(i, path, slot=0 if i else None)
        self._tube_slot[:] = 0

    def _extend_reference(self, i: int, n: int) -> None:
        """Robot ``i``'s reference rows ``0 .. n-1`` computed (the ones missing)."""
        have = int(self._ref_len[i])
        if n <= have:
            return
        path = self._paths[i]
        assert path is not None
        rows, heading = reference_table(path, self.params, n - have, self.heading_reference, start=have)
        self._rows[i, have:n], self._heading[i, have:n] = rows, heading
        self._obs_rows[i, have:n] = self._encoder.prepare_rows(rows)
        self._ref_len[i] = n

    def _ensure_rows(self) -> None:
        """Every robot's rows up to its preview's end (Python per robot only where a table grows)."""
        need = self._k + self.horizon + 1
        for i in np.flatnonzero(need > self._ref_len).tolist():
            self._extend_reference(i, min(self._L, max(int(need[i]), 2 * int(self._ref_len[i]))))

    # ------------------------------------------------------------------ episodes
    def _new_episode(self, i: int, options: dict[str, Any]) -> Episode:
        """Robot ``i``'s next episode (its generator seeded or continued), as the single env's reset."""
        t = self._template
        rng = self._rngs[i]
        assert rng is not None
        self._plant.streams.rewind(i)          # the episode's noise draws, as the single env made them
        e_lat0, e_psi0 = t.initial_lateral_error, t.initial_heading_error
        if t.initial_error_range is not None:
            lat, psi = t.initial_error_range
            e_lat0 = float(rng.uniform(-lat, lat))
            e_psi0 = float(rng.uniform(-psi, psi))
        e_lat0 = options.get("initial_lateral_error", e_lat0)
        e_psi0 = options.get("initial_heading_error", e_psi0)
        values = self._plant_values(i, t.plant_effects, rng)
        return Episode(None, e_lat0, e_psi0, values, rng)

    def _plant_values(self, i: int, effects: PlantEffects, rng: np.random.Generator) -> dict[str, Any]:
        """One episode's plant values (only ranges draw, as :class:`~corridor_env.plant.Plant`)."""
        if _has_range(effects):
            return effects.sample(rng, self.params)
        return self._fixed_values(effects)

    def _fixed_values(self, effects: PlantEffects) -> dict[str, Any]:
        cache = self.__dict__.setdefault("_fixed_cache", {})
        if id(effects) not in cache:
            cache[id(effects)] = (effects, effects.sample(None, self.params))
        return dict(cache[id(effects)][1])

    def _check_reset_options(self, options: dict[str, Any]) -> dict[str, Any]:
        return self._template.check_reset_arguments(None, options)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | Sequence[int | None] | None = None,
              options: dict[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        """Reset every robot (or those of ``options["reset_mask"]``); see the class docstring."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is None:
            robots = np.arange(self.num_envs)
        else:
            mask = np.asarray(mask)
            if mask.dtype != np.bool_ or mask.shape != (self.num_envs,) or not mask.any():
                raise ValueError(f"reset_mask must be a boolean array of shape ({self.num_envs},) with a "
                                 f"True entry, got {mask!r}")
            if self._needs_reset:
                raise ResetNeeded("reset every robot once before a reset_mask reset")
            robots = np.flatnonzero(mask)
        seeds = self._seeds(seed)
        checked = self._check_reset_options(options)
        for i in robots.tolist():
            if seeds[i] is not None or self._rngs[i] is None:
                self._rngs[i] = self._seed_robot(i, seeds[i])
        obs, info = self._reset_robots(robots, checked)
        self._autoreset[robots] = False
        self._needs_reset = False
        if mask is None:
            self._obs = obs
        else:
            self._obs[robots] = obs[robots]
        return self._obs.copy(), info

    def _seeds(self, seed: Any) -> list[int | None]:
        n = self.num_envs
        if seed is None:
            return [None] * n
        if isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            base = check_integer("seed", seed, 0, 2**128)
            return [base + i for i in range(n)]
        if isinstance(seed, (str, bytes)) or not isinstance(seed, Sequence):
            raise ValueError(f"seed must be None, an integer or a list of num_envs seeds, got {seed!r}")
        seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(f"seed: a list of seeds must have num_envs = {n} entries, got {len(seeds)}")
        return [None if s is None else check_integer("seed", s, 0, 2**128) for s in seeds]

    def _seed_robot(self, i: int, seed: int | None) -> np.random.Generator:
        """Robot ``i``'s episode generator, seeded as ``gym.Env.reset(seed=...)`` seeds it."""
        return seeding.np_random(seed)[0]

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        arrays = self.step_arrays(actions)
        info = dict(arrays.info)
        if arrays.final_obs is not None:
            done = arrays.terminated | arrays.truncated
            final_obs = np.full(self.num_envs, None, dtype=object)
            for i in np.flatnonzero(done).tolist():
                final_obs[i] = arrays.final_obs[i]
            info["final_obs"], info["_final_obs"] = final_obs, done.copy()
            info["final_info"], info["_final_info"] = arrays.final_info, done.copy()
        return arrays.obs, arrays.reward, arrays.terminated, arrays.truncated, info

    def close_extras(self, **kwargs: Any) -> None:
        self._needs_reset = True

    # ------------------------------------------------------------------ the step
    def step_arrays(self, actions: Any) -> StepArrays:
        """One step of every robot (the class docstring), as arrays."""
        if self._needs_reset:
            raise ResetNeeded("call reset() before step(): the batched env has no episodes yet")
        a = np.asarray(actions)
        if a.dtype.kind not in "iuf" or a.shape != (self.num_envs, 2):
            raise ValueError(f"actions must be {self.num_envs} pairs of real numbers, shape "
                             f"({self.num_envs}, 2), got {a.dtype} of shape {a.shape}")
        a = a.astype(np.float64)
        if not np.isfinite(a).all():
            raise ValueError("actions must be finite")
        tau = np.minimum(np.maximum(a, -1.0), 1.0) * self.params.torque_limit
        every = np.arange(self.num_envs)
        tau_ref = self._ref_at(every, self._k)[:, 5:]
        noise = self._plant.streams.current() if self._plant_on else None
        if noise is not None:
            X_next = self._plant.step(list(self._X), tau, self._k, noise)
        else:
            X_next = dynamics.euler_step(list(self._X), (tau[:, 0], tau[:, 1]), self.params, np.cos, np.sin)
        self._X = np.array(X_next)
        self._torque = tau
        self._k = self._k + 1
        self._ensure_rows()
        ref = self._ref_at(every, self._k)
        e = self._errors(every, list(self._X), ref)
        x, y, th, v, w = self._X
        dX = (x - ref[:, 0], y - ref[:, 1], th - ref[:, 2], v - ref[:, 3], w - ref[:, 4])
        dtau = (tau[:, 0] - tau_ref[:, 0], tau[:, 1] - tau_ref[:, 1])
        stage = stage_cost(dX, dtau, np.abs(e[0]) - self._d_safe, self._weights, self._penalty)
        info, collision = self._info(every, e, stage, ref)
        terminated = self.terminate_on_collision & collision
        truncated = self._k >= self.n_samples - 1
        reward, terminated, partial = self._reward(stage, info, terminated, truncated, e[0])
        obs = self._observe(every, e, noise)
        if noise is not None:
            self._plant.streams.advance()
        return self._finish(obs, reward, terminated, truncated, info, partial)

    def _reward(self, stage: np.ndarray, info: dict[str, np.ndarray], terminated: np.ndarray,
                truncated: np.ndarray, e_lat: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]]]:
        """Rewards, terminations and the info keys present for some robots only ((values, mask))."""
        return -self.reward_scale * stage, terminated, {}

    def _ref_at(self, sel: np.ndarray, k: np.ndarray) -> np.ndarray:
        """Reference rows (m, 7) of robots ``sel`` at their samples ``k``."""
        return self._rows.reshape(-1, 7).take(sel * self._L + k, axis=0)

    def _errors(self, sel: np.ndarray, state: list[np.ndarray], ref: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        heading = self._heading.reshape(-1).take(sel * self._L + self._k[sel])
        return tracking_errors_of(state[0], state[1], state[2], ref[:, 0], ref[:, 1], heading, ARRAY)

    def _clearance(self, sel: np.ndarray, e: tuple[np.ndarray, np.ndarray, np.ndarray], ref: np.ndarray
                   ) -> np.ndarray:
        """Wall clearance (the single env's ``wall_clearance``) of robots ``sel``."""
        x, y, th = self._X[0, sel], self._X[1, sel], self._X[2, sel]
        kinds = self._kind[sel]
        out = np.empty(len(sel))
        for kind in np.unique(kinds).tolist():
            g = slice(None) if kinds[0] == kinds[-1] == kind and (kinds == kind).all() \
                else np.flatnonzero(kinds == kind)
            r = sel[g]
            if kind == 0:
                x0, y0, angle = self._line[:, r]
                out[g] = straight_clearance(x[g], y[g], th[g], x0, y0, angle, self.params, ARRAY)
            elif kind == 1:
                cx, cy, radius = self._circle[:, r]
                out[g] = circle_clearance(x[g], y[g], th[g], cx, cy, radius, self.params, ARRAY)
            else:
                out[g] = tube_clearance(self._tubes, self._tube_slot[r], x[g], y[g], th[g],
                                        self._k[r] * self.params.dt, ref[g, 3], e[1][g], e[0][g],
                                        self._local, self._reach, self.params.aisle_width)
        return out

    def _info(self, sel: np.ndarray, e: tuple[np.ndarray, np.ndarray, np.ndarray], stage: np.ndarray,
              ref: np.ndarray, reset: bool = False) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The requested info arrays of robots ``sel`` at their current samples, and their centre
        collisions. A reset's info has no ``contact_cost`` (the training wrapper adds it to steps)."""
        keys = tuple(k for k in self.info_keys if k != "contact_cost") if reset else self.info_keys
        need = not {"wall_clearance", "body_collision", "contact_cost"}.isdisjoint(keys)
        clearance = self._clearance(sel, e, ref) if need else np.zeros(len(sel))
        violation, slack, collision, body = corridor_checks(e[0], clearance, self._d_safe,
                                                            self._wall_clearance)
        plant = self._plant
        values = {
            "cost": lambda: violation.astype(np.float64),
            "contact_cost": lambda: (collision | body).astype(np.float64),
            "k": lambda: self._k[sel].copy(),
            "t": lambda: self._k[sel] * self.params.dt,
            "e_lat": lambda: e[0],
            "e_lon": lambda: e[1],
            "e_psi": lambda: e[2],
            "violation": lambda: violation,
            "slack": lambda: slack,
            "collision": lambda: collision,
            "state": lambda: self._X[:, sel].T.copy(),
            "reference": lambda: ref[:, :5].copy(),
            "torque": lambda: self._torque[sel].copy(),
            "stage_cost": lambda: np.asarray(stage, dtype=np.float64),
            "applied_torque": lambda: np.where(plant.active[sel, None], plant.applied[sel],
                                               self._torque[sel]),
            "wall_clearance": lambda: clearance,
            "body_collision": lambda: body,
        }
        return {key: values[key]() for key in keys if key in values}, collision

    def _observe(self, sel: np.ndarray, e: tuple[np.ndarray, np.ndarray, np.ndarray],
                 noise: np.ndarray | None) -> np.ndarray:
        """Observations of robots ``sel`` at their current samples (the measured state where the
        plant alters it; ``noise`` their draws)."""
        state = [x[sel] for x in self._X]
        if noise is not None and self._plant.observes[sel].any():
            state = self._plant.measure(state, self._k[sel], noise, sel)
            e = self._errors(sel, state, self._ref_at(sel, self._k[sel]))
        idx = (sel * self._L + self._k[sel])[:, None] + self._window
        return self._encoder.encode_batch(state, e, self._obs_rows.reshape(-1, 7).take(idx, axis=0))

    def _reset_robots(self, robots: np.ndarray, options: dict[str, Any]) -> tuple[np.ndarray, dict[str, Any]]:
        """Start the next episode of ``robots`` (Python per robot); their observations (rows of a
        full (n, dim) array, the others unset) and reset infos (gymnasium's layout)."""
        extras: dict[str, list[Any]] = {}
        noise = np.zeros((len(robots), 7))
        for j, i in enumerate(robots.tolist()):
            ep = self._new_episode(i, options)
            if ep.path is not None:
                self._paths[i] = ep.path
                self._ref_len[i] = 0
                # closed-form paths at once; others (their rows cost more) as the episode goes on
                closed = isinstance(ep.path, (LinePath, CirclePath))
                self._extend_reference(i, self._L if closed else min(self._L, FIRST_ROWS + self.horizon + 1))
                self._set_path(i, ep.path)
            X0 = start_state(self._rows[i, 0], ep.e_lat0, ep.e_psi0)
            self._X[:, i] = X0
            first = self._plant.set_robot(i, ep.plant_values, ep.rng, X0[:3])
            if first is not None:
                noise[j, 2:] = first
            for key, value in ep.extra.items():
                extras.setdefault(key, [None] * len(robots))[j] = value
        self._k[robots] = 0
        self._torque[robots] = 0.0
        ref = self._ref_at(robots, self._k[robots])
        e = self._errors(robots, [x[robots] for x in self._X], ref)
        info, _ = self._info(robots, e, np.zeros(len(robots)), ref, reset=True)
        obs = np.zeros((self.num_envs, self.single_observation_space.shape[0]), dtype=np.float32)
        obs[robots] = self._observe(robots, e, noise if self._plant_on else None)
        mask = np.zeros(self.num_envs, dtype=bool)
        mask[robots] = True
        out: dict[str, Any] = {}
        for key, value in info.items():
            full = np.zeros((self.num_envs, *value.shape[1:]), dtype=value.dtype)
            full[robots] = value
            out[key], out[f"_{key}"] = full, mask.copy()
        for key, values in extras.items():
            arr = np.full(self.num_envs, None, dtype=object)
            for i, val in zip(robots.tolist(), values, strict=True):
                arr[i] = val
            out[key], out[f"_{key}"] = _typed(arr, mask), mask.copy()
        return obs, out

    def _finish(self, obs: np.ndarray, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray,
                info: dict[str, np.ndarray], partial: dict[str, tuple[np.ndarray, np.ndarray]]) -> StepArrays:
        """Autoreset (the class docstring) and the info layout."""
        n = self.num_envs
        ones = np.ones(n, dtype=bool)
        step_info: dict[str, Any] = {}
        for key, value in info.items():
            step_info[key], step_info[f"_{key}"] = value, ones
        for key, (value, mask) in partial.items():
            step_info[key], step_info[f"_{key}"] = value, mask
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            pending = np.flatnonzero(self._autoreset)
            if len(pending):
                if self._plant_on:                 # their step past the episode's end drew nothing
                    undo = np.zeros(n, dtype=np.int64)
                    undo[pending] = -1
                    self._plant.streams.advance(undo)
                reset_obs, reset_info = self._reset_robots(pending, {})
                obs[pending] = reset_obs[pending]
                reward[pending] = 0.0
                terminated[pending] = False
                truncated[pending] = False
                step_info = _merge(step_info, reset_info, pending)
            self._autoreset = terminated | truncated
            self._obs = obs
            return StepArrays(obs, reward, terminated, truncated, step_info)
        done = terminated | truncated
        if not done.any():
            self._obs = obs
            return StepArrays(obs, reward, terminated, truncated, step_info, step_info=step_info)
        ended = np.flatnonzero(done)
        final_obs = obs.copy()
        final_info = _select(step_info, done)
        reset_obs, reset_info = self._reset_robots(ended, {})
        obs[ended] = reset_obs[ended]
        merged = _merge(step_info, reset_info, ended)
        self._obs = obs
        return StepArrays(obs, reward, terminated, truncated, merged, final_obs, final_info, reset_info,
                          step_info)


class RandomTrackingVectorEnv(TrackingVectorEnv):
    """``CorridorTrackingRandom-v0`` for ``num_envs`` robots stepped at once (module docstring).

    Each robot draws its episodes of the training distribution
    (:class:`~corridor_env.training_distribution.RandomTrackingEnv`: paths, initial errors, plant)
    from its own generator in the single env's order, with the distribution's reward (``reward=``:
    ``"log_cost"`` or ``"env"``) and early termination off the path (``terminate_lateral``, the
    discounted tail of the reward and the remaining samples added to the costs) built in.
    ``validation_episodes > 0`` replays the validation draws (``options={"validation_index": i}``
    picks one for every reset robot). Spaces, autoreset, seeding and the info layout are those of
    :class:`TrackingVectorEnv`; the reset infos add ``path_config``, ``plant`` (object arrays of the
    dicts) and ``validation_index`` when asked for (``info_keys``), and a step that ends off the path
    ``terminated_off_path`` and ``remaining_samples``.

    ## Arguments

    ``gym.make_vec("CorridorTrackingRandom-v0", num_envs=N, vectorization_mode="vector_entry_point",
    **kwargs)``: ``num_envs``, ``autoreset_mode``, ``info_keys``, ``contact_cost`` as for
    :class:`TrackingVectorEnv`, and every keyword of ``RandomTrackingEnv``. The robot parameters
    and the parameter set are the same for every draw (as in the training distribution).
    """

    def __init__(self, num_envs: int = 1, *, autoreset_mode: Any = "next_step",
                 info_keys: Sequence[str] | str | None = None, contact_cost: bool = False,
                 max_episode_steps: int | None = None, **dist_kwargs: Any) -> None:
        from corridor_env.training_distribution import RandomTrackingEnv

        self._setup(num_envs, autoreset_mode, info_keys, contact_cost, max_episode_steps, dist_kwargs)
        self.distribution = RandomTrackingEnv(**self._env_kwargs)
        d = self.distribution
        ranges = {k: tuple(v) if isinstance(v, list) else v for k, v in d.plant_ranges.items()}
        templates = {name: d._build({"scenario": name}) for name in _DRAWN_SCENARIOS}
        templates["plant"] = d._build({"scenario": _DRAWN_SCENARIOS[0], "plant_effects": ranges})
        base = templates[_DRAWN_SCENARIOS[0]]
        for name, env in templates.items():
            if env.params != base.params or env.parameter_set.name != base.parameter_set.name:
                raise ValueError(f"{name}: the batched training env needs one robot and parameter set "
                                 "for every draw")
        self._template = base
        self._effects = {"nominal": base.plant_effects, "plant": templates["plant"].plant_effects}
        self._init_common(base, list(self._effects.values()), extra_keys=RESET_INFO_KEYS + OFF_PATH_INFO_KEYS)
        self._path_names = {name: path_parameter_names(get_scenario(name).make_path())
                            for name in _DRAWN_SCENARIOS}
        self._log_cost = d.reward == "log_cost"
        self._episodes = np.zeros(self.num_envs, dtype=np.int64)
        self._outer: list[np.random.Generator | None] = [None] * self.num_envs

    def config(self) -> dict[str, Any]:
        """The training distribution's keywords (:meth:`RandomTrackingEnv.config`)."""
        return self.distribution.config()

    def eval_env_kwargs(self) -> dict[str, Any]:
        """Keywords of the evaluation env (:meth:`RandomTrackingEnv.eval_env_kwargs`)."""
        return self.distribution.eval_env_kwargs()

    def _seed_robot(self, i: int, seed: int | None) -> np.random.Generator:
        self._outer[i] = seeding.np_random(seed)[0]
        return self._outer[i]  # type: ignore[return-value]

    def _check_reset_options(self, options: dict[str, Any]) -> dict[str, Any]:
        options = dict(options)
        index = options.pop("validation_index", None)
        d = self.distribution
        if index is not None and (isinstance(index, bool) or not isinstance(index, (int, np.integer))
                                  or index < 0 or d.validation_episodes == 0):
            raise ValueError("validation_index must be a non-negative integer and needs "
                             f"validation_episodes > 0, got {index!r}")
        checked = self._template.check_reset_arguments(None, options)
        if index is not None:
            checked["validation_index"] = int(index)
        return checked

    def _new_episode(self, i: int, options: dict[str, Any]) -> Episode:
        d = self.distribution
        outer = self._outer[i]
        assert outer is not None
        extra: dict[str, Any] = {}
        if d.validation_episodes > 0:
            index = options.get("validation_index")
            j = (int(self._episodes[i]) if index is None else index) % d.validation_episodes
            rng = d.validation_rng(j)
            extra["validation_index"] = j
        else:
            rng = outer
        self._episodes[i] += 1
        config = d.draw_config(rng)
        name = config["scenario"]
        names = self._path_names[name]
        path = get_scenario(name).make_path(**{k: v for k, v in config.items() if k in names})
        inner = seeding.np_random(int(rng.integers(2**31 - 1)))[0]
        lat, psi = d.initial_error_range
        e_lat0 = float(inner.uniform(-lat, lat))
        e_psi0 = float(inner.uniform(-psi, psi))
        e_lat0 = options.get("initial_lateral_error", e_lat0)
        e_psi0 = options.get("initial_heading_error", e_psi0)
        effects = self._effects["plant" if "plant_effects" in config else "nominal"]
        values = self._plant_values(i, effects, inner)
        extra["path_config"] = {k: v for k, v in config.items() if k != "plant_effects"}
        extra["plant"] = dict(values)
        extra = {k: v for k, v in extra.items() if k in self.info_keys}
        return Episode(path, e_lat0, e_psi0, values, inner, extra)

    def _reward(self, stage: np.ndarray, info: dict[str, np.ndarray], terminated: np.ndarray,
                truncated: np.ndarray, e_lat: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]]]:
        d = self.distribution
        reward = -np.log1p(np.maximum(stage, 0.0)) if self._log_cost else -self.reward_scale * stage
        if d.terminate_lateral is None:
            return reward, terminated, {}
        off = ~(terminated | truncated) & (np.abs(e_lat) > d.terminate_lateral)
        if not off.any():
            return reward, terminated, {}
        remaining = self.n_samples - 1 - self._k
        g = d.gamma
        tail = g * (1.0 - g ** remaining) / (1.0 - g) if g > 0 else np.zeros(self.num_envs)
        reward = np.where(off, reward * (1.0 + tail), reward)
        for key in ("cost", "contact_cost"):
            if key in info:
                info[key] = np.where(off, info[key] + remaining, info[key])
        partial = {}
        if "terminated_off_path" in self.info_keys:
            partial["terminated_off_path"] = (off.copy(), off.copy())
        if "remaining_samples" in self.info_keys:
            partial["remaining_samples"] = (np.where(off, remaining, 0), off.copy())
        return reward, terminated | off, partial


# ---------------------------------------------------------------------------- info layout helpers
def _typed(arr: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """An object array of ints, floats or bools as the typed array ``SyncVectorEnv`` would build."""
    values = [v for v, m in zip(arr.tolist(), mask.tolist(), strict=True) if m]
    if values and all(type(v) is type(values[0]) for v in values) and type(values[0]) in (int, float, bool):
        out = np.zeros(len(arr), dtype=type(values[0]))
        out[mask] = values
        return out
    return arr


def _select(info: dict[str, Any], mask: np.ndarray) -> dict[str, Any]:
    """``info`` of the robots of ``mask`` only (the others zeroed, their masks false)."""
    out: dict[str, Any] = {}
    for key, value in info.items():
        if key.startswith("_"):
            out[key] = value & mask
        else:
            arr = np.array(value, copy=True)
            if arr.dtype != object:
                arr[~mask] = 0
            else:
                arr[~mask] = None
            out[key] = arr
    return out


def _merge(step_info: dict[str, Any], reset_info: dict[str, Any], robots: np.ndarray) -> dict[str, Any]:
    """The infos of a step in which ``robots`` were reset: theirs are their reset infos only (as
    ``SyncVectorEnv`` builds them: a key of the step alone is absent for them)."""
    out: dict[str, Any] = {}
    for key, value in step_info.items():
        if key.startswith("_") or key in reset_info:
            continue
        arr, mask = np.array(value, copy=True), step_info[f"_{key}"].copy()
        arr[robots] = None if arr.dtype == object else 0
        mask[robots] = False
        out[key], out[f"_{key}"] = arr, mask
    for key, value in reset_info.items():
        if key.startswith("_"):
            continue
        if key in step_info:
            arr = np.array(step_info[key], copy=True)
            if arr.dtype != object and np.asarray(value).dtype == object:
                arr = arr.astype(object)
            arr[robots] = np.asarray(value)[robots]
            out[key], out[f"_{key}"] = arr, step_info[f"_{key}"] | reset_info[f"_{key}"]
        else:
            out[key], out[f"_{key}"] = value, reset_info[f"_{key}"].copy()
    return out


def _upper(value: Any) -> float:
    return value[1] if isinstance(value, tuple) else value


def _has_range(effects: PlantEffects) -> bool:
    from corridor_env.plant import _has_range as has_range

    return has_range(effects)
