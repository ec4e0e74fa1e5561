"""The corridor-tracking Gymnasium environment on the paper's discrete model."""

from __future__ import annotations

import math
import numbers
from typing import Any, SupportsFloat

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import EnvSpec
from gymnasium.error import ResetNeeded

from corridor_env import dynamics
from corridor_env.costs import ParameterSet, get_parameter_set, stage_cost
from corridor_env.footprint import AisleClearance
from corridor_env.geometry import HEADING_REFERENCES, chord_headings, tracking_errors_of
from corridor_env.observation import (  # noqa: F401  (the layout names, importable from here too)
    GLOBAL_HEADER,
    OBS_FRAMES,
    PREVIEW_COLUMNS,
    ROBOT_HEADER,
    ObservationEncoder,
    obs_size,
)
from corridor_env.params import (
    LENGTH_TOL,
    MAX_HORIZON,
    MAX_N_SAMPLES,
    ROBOT_PARAM_NAMES,
    ParameterTypeError,
    RobotParams,
    check_bool,
    check_choice,
    check_integer,
    check_real,
    is_real,
)
from corridor_env.paths import ReferencePath, path_parameter_names
from corridor_env.plant import PLANT_EFFECT_NAMES, Plant, PlantEffects
from corridor_env.scenarios import Scenario, get_scenario

_RESET_OPTIONS = ("initial_lateral_error", "initial_heading_error")
_SCENARIO_OVERRIDES = ("initial_lateral_error", "initial_heading_error", "n_samples")
#: Largest |initial heading error|, rad: one full turn. The cost and the global-frame observation use
#: the unwrapped heading difference, so e_psi,0 = 2 pi is a start of its own (one turn behind).
MAX_INITIAL_HEADING_ERROR = 2.0 * math.pi
#: Largest reward_scale accepted: with the costs' saturation (corridor_env.costs.COST_CAP = 1e30)
#: every reward is finite, in float32 too (|r| <= 1e36).
MAX_REWARD_SCALE = 1e6


def corridor_checks(e_lat: Any, clearance: Any, d_safe: float, wall_clearance: float
                    ) -> tuple[Any, Any, Any, Any]:
    """``(violation, slack, collision, body_collision)`` of the env's info at lateral error
    ``e_lat`` and body clearance ``clearance`` (floats, or arrays of one entry per robot): the
    checks allow ``LENGTH_TOL`` of round-off (the class docstring), ``slack`` is the exact
    excess ``max(0, |e_lat| - d_safe)``."""
    over = abs(e_lat) - d_safe
    slack = (over if over > 0.0 else 0.0) if type(over) is float else np.maximum(over, 0.0)
    return (over > LENGTH_TOL, slack, abs(e_lat) > wall_clearance + LENGTH_TOL,
            clearance < -LENGTH_TOL)


def start_state(ref: Any, e_lat0: float, e_psi0: float) -> np.ndarray:
    """The initial state (docs/formulation.md §3): the reference point ``ref`` (x, y, theta, v,
    omega) shifted by ``e_lat0`` along the left normal of its heading, heading ``theta + e_psi0``,
    the reference's v and omega."""
    return np.array([ref[0] - e_lat0 * math.sin(ref[2]), ref[1] + e_lat0 * math.cos(ref[2]),
                     ref[2] + e_psi0, ref[3], ref[4]])


def reference_table(path: ReferencePath, params: RobotParams, n: int, heading_reference: str,
                    start: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Reference rows ``(n, 7)`` = ``[x, y, theta, v, omega, tau_r, tau_l]_ref`` of samples
    ``start .. start + n - 1`` and the headings ``(n,)`` of their tracking errors (chord [2.6] or
    tangent [3.3]); each row is the same whatever ``start`` and ``n`` it was computed with."""
    states, torques = path.preview(start, n + 1, params)
    heading = chord_headings(states[:, :2]) if heading_reference == "chord" else states[:-1, 2]
    return np.concatenate([states[:-1], torques[:-1]], axis=1), heading


class CorridorTrackingEnv(gym.Env):
    """Torque-level trajectory tracking of a differential-drive robot in a narrow aisle.

    The plant is the paper's forward-Euler model [1.19]; the robot must follow a reference
    path (line or circle, docs/formulation.md §3) while its centre stays within ``±d_safe`` of the path
    (the virtual safety corridor, [2.5]: ``d_safe = W_aisle/2 - W_robot/2 - d_margin = 0.05 m``).

    ## Action Space

    ``Box(-1, 1, (2,), float32)``: wheel torques divided by ``torque_limit``.

    | Num | Action                  | Min | Max |
    |-----|-------------------------|-----|-----|
    | 0   | tau_r / torque_limit    | -1  | 1   |
    | 1   | tau_l / torque_limit    | -1  | 1   |

    Finite out-of-range actions are clipped (``info["torque"]`` is the applied torque in N·m);
    NaN or inf raise ``ValueError``. Integers and floats of any numpy precision are accepted (in an
    array, list or tuple of size 2); bools, complex numbers and strings (numeric ones too) raise
    ``TypeError``. ``step`` before the first successful ``reset`` raises
    ``gymnasium.error.ResetNeeded``.

    ## Observation Space

    ``Box(-inf, inf, (H + (horizon + 1) * 7,), float32)``. A header of ``H`` entries is followed
    by ``horizon + 1`` preview rows ``i = 0 .. horizon`` (the NMPC needs ``X_ref,0 .. X_ref,N_p``).
    With ``obs_frame="global"`` (default, ``H = 6``) an NMPC acting on the observation alone gets
    the results it gets from the global state: the dynamics are translation invariant, and the
    preview carries everything the cost and the corridor need relative to the robot's position.

    | Index                  | Observation (``obs_frame="global"``)               | Unit  |
    |------------------------|----------------------------------------------------|-------|
    | 0                      | theta, global heading wrapped into (-pi, pi]       | rad   |
    | 1                      | v                                                  | m/s   |
    | 2                      | omega                                              | rad/s |
    | 3                      | e_lat [2.7] (chord heading)                        | m     |
    | 4                      | e_lon                                              | m     |
    | 5                      | e_psi                                              | rad   |
    | 6 + 7i + 0             | x_ref,k+i - x                                      | m     |
    | 6 + 7i + 1             | y_ref,k+i - y                                      | m     |
    | 6 + 7i + 2             | theta_ref,k+i - theta (unwrapped difference)       | rad   |
    | 6 + 7i + 3             | v_ref,k+i                                          | m/s   |
    | 6 + 7i + 4             | omega_ref,k+i                                      | rad/s |
    | 6 + 7i + 5             | tau_r,ref,k+i (feed-forward [1.16])                | N·m   |
    | 6 + 7i + 6             | tau_l,ref,k+i                                      | N·m   |

    With ``obs_frame="robot"`` (for RL, ``H = 7``) the header is
    ``[cos theta, sin theta, v, omega, e_lat, e_lon, e_psi]`` and each preview row holds dx, dy
    rotated into the robot frame, ``wrap(theta_ref - theta)``, v_ref, omega_ref and the
    feed-forward torques divided by ``torque_limit``. The global heading is still there (cos, sin)
    because the paper's cost weights x and y differently.

    ## Rewards

    ``r_k = -reward_scale * l(X_{k+1}, tau_k)`` with the improved NMPC's stage cost [2.3, 2.13]

    ``l = ||X_{k+1} - X_ref,k+1||²_Q + ||tau_k - tau_ref,k||²_R``
    ``+ lambda_lin S + rho_base S² + rho_base gamma S³``,

    ``S = max(0, |e_lat,k+1| - d_safe)``, with the weights of the scenario's paper parameter set
    (the heading error is the unwrapped global difference, as in the NMPC). The state term is
    taken after the action so that it depends on it; summed over an episode this is the NMPC's
    objective but for the constant initial-state term and the terminal weight. Each cost term and
    the stage cost saturate at ``corridor_env.costs.COST_CAP`` = 1e30 (reached only by a robot
    thousands of kilometres off the path), so every reward is finite, in float32 too.

    ## Starting State

    The reference point at t = 0 shifted by ``initial_lateral_error`` along the left normal of the
    reference heading, heading ``theta_ref(0) + initial_heading_error``, ``v = v_ref(0)``,
    ``omega = omega_ref(0)`` (docs/formulation.md §3). Initial errors come, in priority order, from
    ``reset(options=...)``, from uniform draws of ``self.np_random`` when ``initial_error_range``
    is set, and from the scenario. ``theta_ref(0)`` here is the analytic tangent [3.3]; the errors
    in ``info`` use the chord heading [2.6], so on a circle the reset reports
    ``e_lat = e_lat,0 cos(omega T_s / 2)`` (within 2e-6 m of ``e_lat,0`` on the paper's circles)
    and ``e_psi = e_psi,0 - omega T_s / 2`` (exact with ``heading_reference="tangent"``).

    ## Episode End

    Truncation after the scenario's ``n_samples`` samples (initial state included: 631 samples =
    630 steps for the paper's simulations, 1280 for the hardware ones). With
    ``terminate_on_collision=True`` the episode terminates when the centre is beyond the wall
    clearance ``W_aisle/2 - W_robot/2`` (off in the paper's scenarios).

    ## Info

    At reset and every step: ``k``, ``t``, ``e_lat``, ``e_lon``, ``e_psi``, ``violation``
    (``|e_lat| > d_safe``), ``cost`` (safety-gymnasium convention: ``1.0`` on violation, else
    ``0.0``), ``slack`` (``max(0, |e_lat| - d_safe)``, m), ``collision``, ``state`` (global X),
    ``reference`` (X_ref), ``torque`` (applied, N·m; zeros at reset), ``stage_cost``,
    ``applied_torque`` (the torque acting on the wheels after input delay, actuator lag and torque
    disturbances, before friction; equal to ``torque`` on the nominal plant), ``wall_clearance``
    (smallest distance from the ``robot_length`` x ``robot_width`` body to either aisle wall at
    ``±W_aisle/2`` from the path, negative when through one; see :mod:`corridor_env.footprint`)
    and ``body_collision`` (``wall_clearance < 0``). ``collision`` is ``|e_lat| > W_aisle/2 - W_robot/2``.
    The three boolean checks (and ``cost``) allow ``LENGTH_TOL`` = 1e-9 m of round-off, so a centre
    exactly on a boundary (the paper's 0.10 m recovery start) counts as on it, not past it.

    ## Plant effects (mismatch; off by default)

    The controllers keep the nominal model; the plant can differ (:mod:`corridor_env.plant`):
    payload, rolling resistance and viscous friction, constant or random wheel-torque disturbances,
    first-order actuator lag, input delay in samples, measurement noise on the observation only
    (info, reward and metrics use the true state) and RK4 integration with sub-steps. Pass
    ``plant_effects=PlantEffects(...)`` (or a dict) and/or the same-named keywords
    (``payload_mass``, ``payload_inertia``, ``rolling_resistance``, ``viscous_friction``,
    ``torque_bias_r``, ``torque_bias_l``, ``torque_noise_std``, ``actuator_lag``, ``input_delay``,
    ``noise_position``, ``noise_heading``, ``noise_velocity``, ``noise_yaw_rate``, ``integrator``,
    ``substeps``, ``torque_quantisation``, ``sensing_delay`` of the observed pose), or a preset
    (``plant_preset``). A ``(low, high)`` range instead of a value is drawn per episode from
    ``self.np_random`` at reset (domain randomisation); ``env.unwrapped.plant_values`` holds the
    episode's draws. With every effect off the env is bit-identical to the nominal one.

    ## Vectorized

    ``gym.make_vec("CorridorTracking-v0", num_envs=N, vectorization_mode="vector_entry_point",
    **kwargs)`` steps N robots of this env at once in numpy
    (:class:`corridor_env.vector_env.TrackingVectorEnv`, the same formulas and draws: equal to
    gymnasium's ``SyncVectorEnv`` of this env; ``autoreset_mode="next_step"`` or ``"same_step"``).

    ## Arguments

    ``gym.make("CorridorTracking-v0", scenario="recovery_line", **kwargs)``

    * ``scenario``: one of ``nominal_line``, ``nominal_circle``, ``recovery_line``,
      ``recovery_circle``, ``hardware_line``, ``hardware_circle``, or a curving aisle
      ``s_curve``, ``aisle_turn``, ``lane_change``.
    * ``plant_effects``: a :class:`~corridor_env.plant.PlantEffects` or a dict (see above).
    * ``plant_preset``: ``"hardware"`` (:data:`corridor_env.plant.PLANT_PRESETS`, docs/hardware.md):
      a preset of plant effects as the base; ``plant_effects`` (a dict) and the effect keywords
      override its values.
    * ``path``: a :class:`~corridor_env.paths.ReferencePath` replacing the scenario's path.
    * ``horizon``: number of preview steps (default 20, the paper's N_p).
    * ``obs_frame``: ``"global"`` or ``"robot"``.
    * ``heading_reference``: ``"chord"`` (default, [2.6]) or ``"tangent"`` ([3.3]) heading for
      the tracking errors.
    * ``parameter_set``: ``"simulation"`` or ``"hardware"`` weights for the reward
      (default: the scenario's).
    * ``reward_scale``: factor on the stage cost (default 1e-3; at most 1e6).
    * ``terminate_on_collision``: end the episode on a wall collision of the centre (a bool:
      ``"no"`` is an error, not False).
    * ``initial_error_range``: ``(max |e_lat,0|, max |e_psi,0|)`` for seeded uniform draws.
    * ``render_mode``: ``"rgb_array"`` or ``"human"`` (``gymnasium.wrappers.RecordVideo`` needs
      moviepy: ``pip install "corridor-nmpc[video]"``).
    * Overrides: any :class:`~corridor_env.params.RobotParams` field (``mass``, ``torque_limit``,
      ...), any parameter of the scenario's path (``speed``, ``angle``, ``radius``,
      ``angular_rate``, ...), ``initial_lateral_error``, ``initial_heading_error``, ``n_samples``.

    Every argument is validated on construction: a wrong type raises ``TypeError``
    (:class:`~corridor_env.params.ParameterTypeError`, also a ``ValueError``), a wrong value
    ``ValueError``, both naming the argument. Accepted ranges, chosen physical and such that no
    accepted input can give a non-finite observation or reward: the robot parameters'
    (:data:`~corridor_env.params.ROBOT_PARAM_RANGES`), the plant effects'
    (:data:`~corridor_env.plant.EFFECT_RANGES`), the paths' (:mod:`corridor_env.paths`), ``horizon``
    1-1000 steps, ``n_samples`` 2-100000 samples, ``|initial_lateral_error| <= aisle_width`` and
    ``|initial_heading_error| <= 2 pi`` (also as reset options and in ``initial_error_range``).
    ``reset`` checks its seed and options before it changes anything, so a rejected reset leaves
    the env as it was; through ``gym.make`` the outermost :class:`ResetArgumentCheck` rejects them
    before gymnasium's env checker is called.
    """

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 20}

    def __init__(
        self,
        scenario: str = "recovery_line",
        *,
        path: ReferencePath | None = None,
        horizon: int = 20,
        obs_frame: str = "global",
        heading_reference: str = "chord",
        parameter_set: str | None = None,
        reward_scale: float = 1e-3,
        terminate_on_collision: bool = False,
        initial_error_range: tuple[float, float] | None = None,
        render_mode: str | None = None,
        plant_effects: PlantEffects | dict[str, Any] | None = None,
        plant_preset: str | None = None,
        **overrides: Any,
    ) -> None:
        base: Scenario = get_scenario(scenario)
        horizon = check_integer("horizon", horizon, 1, MAX_HORIZON, unit="steps")
        check_choice("obs_frame", obs_frame, OBS_FRAMES)
        check_choice("heading_reference", heading_reference, HEADING_REFERENCES)
        if is_real(reward_scale) and reward_scale <= 0:
            raise ValueError(f"reward_scale must be positive and finite, got {reward_scale!r}")
        reward_scale = check_real("reward_scale", reward_scale, 0.0, MAX_REWARD_SCALE, low_open=True)
        terminate_on_collision = check_bool("terminate_on_collision", terminate_on_collision)
        if render_mode is not None:
            check_choice("render_mode", render_mode, tuple(self.metadata["render_modes"]))
        if parameter_set is not None:
            check_choice("parameter_set", parameter_set, ("simulation", "hardware"))

        robot_kw = {k: overrides.pop(k) for k in list(overrides) if k in ROBOT_PARAM_NAMES}
        scen_kw = {k: overrides.pop(k) for k in list(overrides) if k in _SCENARIO_OVERRIDES}
        if path is None:
            path_names = path_parameter_names(base.make_path())
            path_kw = {k: overrides.pop(k) for k in list(overrides) if k in path_names}
            path = base.make_path(**path_kw)
        elif not isinstance(path, ReferencePath):
            raise ValueError(f"path must be a ReferencePath, got {type(path).__name__}")
        else:
            path_kw = {k: overrides.pop(k) for k in list(overrides)
                       if k in path_parameter_names(path)}
            if path_kw:
                path = path.replace(**path_kw)
        plant_kw = {k: overrides.pop(k) for k in list(overrides) if k in PLANT_EFFECT_NAMES}
        if overrides:
            raise ValueError(f"unknown keyword argument(s) {sorted(overrides)}; valid overrides are "
                             f"robot parameters {list(ROBOT_PARAM_NAMES)}, path parameters, "
                             f"{list(_SCENARIO_OVERRIDES)} and plant effects {list(PLANT_EFFECT_NAMES)}")

        self.scenario: Scenario = base
        self.params: RobotParams = RobotParams(**{**base.robot_overrides, **robot_kw})
        self.path: ReferencePath = path
        self.plant_preset: str | None = plant_preset
        self.plant_effects: PlantEffects = PlantEffects.from_any(plant_effects, plant_preset, **plant_kw)
        self.plant: Plant = Plant(self.plant_effects, self.params)
        self.plant_values: dict[str, Any] = dict(self.plant.values)
        self._aisle = AisleClearance(self.path, self.params)
        self.horizon: int = int(horizon)
        self.obs_frame: str = obs_frame
        self.heading_reference: str = heading_reference
        self.parameter_set: ParameterSet = get_parameter_set(
            base.parameter_set if parameter_set is None else parameter_set)
        self.reward_scale: float = reward_scale
        self.terminate_on_collision: bool = terminate_on_collision
        self.n_samples: int = check_integer("n_samples", scen_kw.get("n_samples", base.n_samples),
                                            2, MAX_N_SAMPLES, unit="samples")
        self.initial_lateral_error: float = self._initial_error(
            "initial_lateral_error", scen_kw.get("initial_lateral_error", base.initial_lateral_error))
        self.initial_heading_error: float = self._initial_error(
            "initial_heading_error", scen_kw.get("initial_heading_error", base.initial_heading_error))
        if initial_error_range is not None:
            pair = isinstance(initial_error_range, (tuple, list, np.ndarray))
            if not pair or len(initial_error_range) != 2:
                raise ValueError("initial_error_range must be a pair (max |e_lat,0|, max |e_psi,0|), "
                                 f"got {initial_error_range!r}")
            lat, psi = initial_error_range
            for v in (lat, psi):
                if is_real(v) and v < 0:
                    raise ValueError(f"initial_error_range must be non-negative, got {initial_error_range}")
            try:
                initial_error_range = (self._initial_error("initial_lateral_error", lat),
                                       self._initial_error("initial_heading_error", psi))
            except ValueError as err:
                kind = ParameterTypeError if isinstance(err, TypeError) else ValueError
                raise kind(f"initial_error_range: {err}") from None
        self.initial_error_range: tuple[float, float] | None = initial_error_range
        self.render_mode = render_mode

        self._weights = self.parameter_set.weights
        self._penalty = self.parameter_set.penalty("improved")

        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        obs_dim = obs_size(obs_frame, self.horizon)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(obs_dim,), dtype=np.float32)
        self._encoder = ObservationEncoder(obs_frame, self.horizon, self.params.torque_limit)

        self._ref_states = np.zeros((0, 5))
        self._ref_torques = np.zeros((0, 2))
        self._ref_heading = np.zeros(0)
        self._ensure_reference(self.n_samples + self.horizon + 1)
        self._X = np.zeros(5)
        self._k = 0
        self._needs_reset = True          # step() before the first successful reset() raises
        self._renderer: Any = None
        self._d_safe = self.params.d_safe
        self._wall_clearance = self.params.wall_clearance

    # ------------------------------------------------------------------ reference
    def _ensure_reference(self, n: int) -> None:
        """Cache reference samples 0..n-1 (and the error heading for 0..n-2)."""
        if len(self._ref_states) >= n:
            return
        n = max(n, 2 * len(self._ref_states))
        self._ref_rows, heading = reference_table(self.path, self.params, n, self.heading_reference)
        self._ref_states, self._ref_torques = self._ref_rows[:, :5], self._ref_rows[:, 5:]
        self._ref_heading = heading
        # Plain-float copies for the per-step scalar arithmetic (same values, faster indexing).
        self._ref_list = self._ref_rows.tolist()
        self._ref_heading_list = heading.tolist()
        # Preview rows as the observation encoder takes them (robot frame: torques scaled).
        self._obs_rows = self._encoder.prepare_rows(self._ref_rows)

    def reference_window(self, k: int | None = None, n: int | None = None
                         ) -> tuple[np.ndarray, np.ndarray]:
        """Global reference states (n, 5) and torques (n, 2) from sample ``k`` (default: now)."""
        k, n = self._window(k, n)
        self._ensure_reference(k + n + 1)
        return self._ref_states[k:k + n].copy(), self._ref_torques[k:k + n].copy()

    def error_headings(self, k: int | None = None, n: int | None = None) -> np.ndarray:
        """Reference headings (n,) used for the tracking errors from sample ``k`` (chord or tangent,
        per ``heading_reference``)."""
        k, n = self._window(k, n)
        self._ensure_reference(k + n + 1)
        return self._ref_heading[k:k + n].copy()

    def _window(self, k: int | None, n: int | None) -> tuple[int, int]:
        """Validated sample window: ``k`` in [0, MAX_N_SAMPLES] (default: now), ``n`` in
        [1, MAX_N_SAMPLES] (default: the preview length)."""
        k = self._k if k is None else check_integer("k", k, 0, MAX_N_SAMPLES)
        n = self.horizon + 1 if n is None else check_integer("n", n, 1, MAX_N_SAMPLES)
        return k, n

    @property
    def state(self) -> np.ndarray:
        """Current global state X = [x, y, theta, v, omega] (a copy)."""
        return self._X.copy()

    @property
    def k(self) -> int:
        """Current sample index."""
        return self._k

    # ------------------------------------------------------------------ gym API
    def check_reset_arguments(self, seed: Any = None, options: Any = None) -> dict[str, float]:
        """Validate ``reset``'s arguments without touching the env: the reset options as floats.

        ``seed``: None or an integer >= 0. ``options``: None or a dict with at most
        ``initial_lateral_error`` (|e_lat,0| <= aisle_width) and ``initial_heading_error``
        (|e_psi,0| <= 2 pi). Errors name the argument (:class:`ResetArgumentCheck` calls this
        before any wrapper sees the reset)."""
        if seed is not None:
            check_integer("seed", seed, 0, 2**128)
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
        options = options or {}
        unknown = set(options) - set(_RESET_OPTIONS)
        if unknown:
            raise ValueError(f"unknown reset option(s) {sorted(unknown, key=str)}; valid: {_RESET_OPTIONS}")
        return {name: self._initial_error(name, value) for name, value in options.items()}

    def _initial_error(self, name: str, value: Any) -> float:
        """An initial lateral error within ±aisle_width (m) or heading error within ±2 pi (rad)."""
        if name == "initial_lateral_error":
            bound = self.params.aisle_width
            return check_real(name, value, -bound, bound, unit="m (|e_lat,0| <= aisle_width)")
        return check_real(name, value, -MAX_INITIAL_HEADING_ERROR, MAX_INITIAL_HEADING_ERROR,
                          unit="rad (|e_psi,0| <= 2 pi)")

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        # Every argument is checked before anything changes: a rejected reset leaves the env (its
        # RNG, state and episode) as it was.
        checked = self.check_reset_arguments(seed, options)
        self._needs_reset = True
        super().reset(seed=None if seed is None else int(seed))
        e_lat0, e_psi0 = self.initial_lateral_error, self.initial_heading_error
        if self.initial_error_range is not None:
            lat, psi = self.initial_error_range
            e_lat0 = float(self.np_random.uniform(-lat, lat))
            e_psi0 = float(self.np_random.uniform(-psi, psi))
        e_lat0 = checked.get("initial_lateral_error", e_lat0)
        e_psi0 = checked.get("initial_heading_error", e_psi0)
        self._X = start_state(self._ref_states[0], e_lat0, e_psi0)
        self._k = 0
        self._torque = np.zeros(2)
        self.plant_values = self.plant.reset(self.np_random)
        info = self._info(self._errors(), stage_cost=0.0)
        self._needs_reset = False
        if self.render_mode == "human":
            self.render()
        return self._obs(info), info

    def step(self, action: Any) -> tuple[np.ndarray, SupportsFloat, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise ResetNeeded("call reset() before step(): the env has no episode (never reset, or "
                              "its last reset failed)")
        # Plain-float arithmetic where numpy would only add call overhead on 2- and 5-vectors
        # (the same operations as np.clip / array subtraction, so the same values).
        if (type(action) is np.ndarray and action.shape == (2,) and action.dtype.kind == "f"
                and action.itemsize <= 8):
            a0, a1 = action.tolist()      # fast path (float32 -> float is exact, as via float64)
        else:
            a0, a1 = _action_pair(action)
        if not (math.isfinite(a0) and math.isfinite(a1)):
            raise ValueError(f"action must be finite, got {action!r}")
        lim = self.params.torque_limit
        t0 = min(max(a0, -1.0), 1.0) * lim
        t1 = min(max(a1, -1.0), 1.0) * lim
        tau = np.array((t0, t1))
        X_next = self._plant_step(self._X, tau)
        tau_ref = self._ref_list[self._k]  # row: x, y, theta, v, omega, tau_r, tau_l
        self._X = X_next
        self._k += 1
        if len(self._ref_states) < self._k + self.horizon + 2:
            self._ensure_reference(self._k + self.horizon + 2)
        self._torque = tau
        ref = self._ref_list[self._k]
        x, y, th, v, w = X_next.tolist()
        errors = tracking_errors_of(x, y, th, ref[0], ref[1], self._ref_heading_list[self._k])
        dX = (x - ref[0], y - ref[1], th - ref[2], v - ref[3], w - ref[4])
        dtau = (t0 - tau_ref[5], t1 - tau_ref[6])
        stage = stage_cost(dX, dtau, abs(errors[0]) - self._d_safe, self._weights, self._penalty)
        info = self._info(errors, stage_cost=stage, pose=(x, y, th))
        terminated = bool(self.terminate_on_collision and info["collision"])
        truncated = self._k >= self.n_samples - 1
        if self.render_mode == "human":
            self.render()
        return self._obs(info), -self.reward_scale * stage, terminated, truncated, info

    def _plant_step(self, X: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Advance the plant one period: the nominal model, or the plant with its effects."""
        if self.plant.active:
            return self.plant.step(X, tau)
        return dynamics.step(X, tau, self.params)

    # ------------------------------------------------------------------ helpers
    def _errors(self) -> tuple[float, float, float]:
        ref = self._ref_list[self._k]
        x, y, th = self._X.tolist()[:3]
        return tracking_errors_of(x, y, th, ref[0], ref[1], self._ref_heading_list[self._k])

    def _info(self, errors: tuple[float, float, float], stage_cost: float,
              pose: tuple[float, float, float] | None = None) -> dict[str, Any]:
        e_lat, e_lon, e_psi = errors
        t = self._k * self.params.dt
        x, y, th = self._X.tolist()[:3] if pose is None else pose
        clearance = self._aisle.clearance_of(x, y, th, t, self._ref_list[self._k][3], e_lon, e_lat)
        violation, slack, collision, body_collision = corridor_checks(
            e_lat, clearance, self._d_safe, self._wall_clearance)
        return {
            "k": self._k,
            "t": t,
            "e_lat": e_lat,
            "e_lon": e_lon,
            "e_psi": e_psi,
            "violation": violation,
            "cost": 1.0 if violation else 0.0,
            "slack": slack,
            "collision": collision,
            "state": self._X.copy(),
            "reference": self._ref_states[self._k].copy(),
            "torque": self._torque.copy(),
            "stage_cost": float(stage_cost),
            "applied_torque": (self.plant.applied_torque if self.plant.active else self._torque).copy(),
            "wall_clearance": clearance,
            "body_collision": body_collision,
        }

    def _obs(self, info: dict[str, Any]) -> np.ndarray:
        """The observation of the current state (corridor_env.observation; measurement noise,
        when on, acts on the observed state and errors only)."""
        x, y, th, v, w = self._X.tolist()
        errors = (info["e_lat"], info["e_lon"], info["e_psi"])
        if self.plant.observes:  # noise, sensing delay: the observation sees the measured state
            x, y, th, v, w = self.plant.measure(self._X).tolist()
            ref = self._ref_list[self._k]
            errors = tracking_errors_of(x, y, th, ref[0], ref[1], self._ref_heading_list[self._k])
        k = self._k
        return self._encoder.encode((x, y, th, v, w), errors, self._obs_rows[k:k + self.horizon + 1])

    # ------------------------------------------------------------------ rendering
    def render(self) -> np.ndarray | None:
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode to gym.make")
            return None
        if self._needs_reset:
            raise ResetNeeded("call reset() before render(): the env has no episode to draw")
        if self._renderer is None:
            from corridor_env.render import CorridorRenderer

            n = self.n_samples
            states, _ = self.reference_window(0, n)
            self._renderer = CorridorRenderer(self.params, states, self.error_headings(0, n),
                                              title=self.scenario.name,
                                              human=self.render_mode == "human",
                                              fps=self.metadata["render_fps"])
        return self._renderer.draw(self._X, self._k)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict[str, Any]:
        """Pickle / deep-copy everything but the renderer (a copy draws with its own figure)."""
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state


class ResetArgumentCheck(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Rejects bad ``reset`` arguments before any wrapper below sees the call (``gym.make`` adds it).

    ``gym.make`` puts gymnasium's ``PassiveEnvChecker`` directly around the env. In gymnasium 1.4
    its ``reset`` marks the first-reset check as done *before* calling the env and keeps the
    returned ``(obs, info)`` for its first-step check. A first ``reset`` that raises (say a NaN
    initial error) therefore leaves the checker with no data, and the first ``step`` after the next,
    valid reset fails inside the checker with ``TypeError: cannot unpack non-iterable NoneType
    object``. (``OrderEnforcing`` also sets its flag before calling.) Validating here, outermost,
    with the env's own :meth:`CorridorTrackingEnv.check_reset_arguments`, means the layers below
    only ever see valid resets; the env itself validates before it changes any state.
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)

    @property
    def spec(self) -> EnvSpec | None:
        """The env's spec as ``gym.make`` registered it: the entry point (:func:`make_checked_env`)
        builds this wrapper and the two inside it, so ``gym.make(env.spec)`` builds the same stack."""
        return self.env.unwrapped.spec

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[Any, dict[str, Any]]:
        self.env.unwrapped.check_reset_arguments(seed, options)
        return self.env.reset(seed=seed, options=options)


def make_checked_env(**kwargs: Any) -> gym.Env:
    """Entry point of ``CorridorTracking-v0``: :class:`CorridorTrackingEnv` inside gymnasium's
    ``PassiveEnvChecker`` and ``OrderEnforcing``, :class:`ResetArgumentCheck` outermost (what
    ``gym.make`` with the env checker and an additional wrapper would build; the registration has
    no additional wrappers because gymnasium's ``vector_entry_point`` mode refuses them)."""
    env = gym.wrappers.PassiveEnvChecker(CorridorTrackingEnv(**kwargs))
    return ResetArgumentCheck(gym.wrappers.OrderEnforcing(env))


def _action_pair(action: Any) -> tuple[float, float]:
    """The two entries of an action given as anything but a float ndarray of shape (2,).

    Accepted: integers and floats of any precision (Python or numpy) in an array, list or tuple
    (or an array-like such as a tensor) of size 2, e.g. shape (1, 2). Rejected: bools, complex
    numbers, strings (numeric strings too) and other objects
    (:class:`~corridor_env.params.ParameterTypeError`), other sizes and scalars (ValueError)."""
    bad = ParameterTypeError(f"action must be 2 real numbers (integers or floats; no bools, complex "
                             f"numbers or strings), got {action!r}")
    if isinstance(action, np.ndarray):
        arr = action
    elif isinstance(action, (list, tuple)):
        flat = np.asarray(action, dtype=object).ravel()
        if not all(is_real(x) or (isinstance(x, np.ndarray) and x.ndim == 0 and x.dtype.kind in "iuf")
                   for x in flat):
            raise bad
        arr = flat.astype(np.float64)
    elif isinstance(action, (str, bytes, numbers.Number, np.generic)) and not is_real(action):
        raise bad                                   # a real scalar fails the shape check below
    else:
        try:
            arr = np.asarray(action)
        except (TypeError, ValueError):
            raise bad from None
    if arr.dtype.kind not in "iuf":
        raise bad
    if arr.size != 2:
        raise ValueError(f"action must have shape (2,), got {np.shape(action)}")
    a0, a1 = arr.reshape(2).astype(np.float64).tolist()
    return a0, a1
