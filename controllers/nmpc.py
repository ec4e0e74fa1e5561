"""The NMPC variants (records in ``controllers.variants``; docs/formulation.md §4, §7) as one
stable-baselines3-style policy.

The NLP (:class:`controllers.nlp.NLPProblem`) is built once per controller (CasADi SX,
expanded) with the measured state and the reference window as its only parameters; every step
solves it from the previous solution shifted one step along the time axis (primal and dual), the
last step repeated.

Parameter vector ``P = [X_0 (5), rows i = 0..N_p of [x, y, theta, v, omega, tau_r, tau_l]_ref]``.
From a global-frame observation (``obs_frame="global"``) the policy sets ``X_0 = [0, 0, theta, v,
omega]`` and ``X_ref,i = [dx_i, dy_i, theta + dtheta_i, v_ref,i, omega_ref,i]``: the dynamics are
translation invariant and 2*pi periodic in theta, so this is the problem of the global state
(``NMPCPolicy.solve_global`` solves that one, for checks).

Solvers (``controllers.solvers``): the default is CasADi ``sqpmethod`` (exact Hessian,
convexified on the torques at their bounds, see ``NLPProblem._convexified_hessian``) with the
bundled dense active-set QP solver ``daqp`` on the single-shooting NLP (the body-row variants:
``qrqp`` on multiple shooting, their records' default); ``compiled``: the whole solver call
generated as C with its KKT check, compiled and cached on disk and called through ctypes
(``controllers.codegen``; its status is the KKT check, as generated code reports none;
uncompiled without a C compiler); ``solver="rti"`` is the
real-time iteration (one full SQP step per sample from the shifted previous solution);
``solver="ipopt"`` is the paper's IPOPT (MUMPS, 500 iterations, tol 1e-6) on the same NLP.
``corridor-nmpc bench solvers`` measures them side by side (closed loops, campaigns).

Evaluation is deterministic: without a deployment deadline (the default) every budget is an
iteration limit, so the same seed gives bitwise the same closed loop on a quiet or a loaded
machine. Deployment deadline (opt-in): ``deadline_s`` seconds of WALL time counted from the call
of ``predict`` (``deadline_s="variant"`` takes the variant record's, 0.4 T_s = 20 ms for most variants).
sqpmethod is bounded by its iteration limit (it has no time limit), a stepped SQP (below) also
stops its iterations once the deadline has passed; with a deadline the IPOPT
retry runs under ``max_wall_time = 0.75 * deadline_s`` and only starts while that much of the
deadline is left. ``last_info["deadline_missed"]`` says when a solver stopped on its time limit, a
retry or fallback solve was skipped for lack of time, or the wall time of the step exceeded the
deadline (a deadline that cannot be met is flagged on every step). A solution that arrives late
is still applied (it exists); a solve that is cut short or skipped falls through the chain below
to the shifted previous plan.

Solver modes (``controllers.modes``): each mode's object owns its options, the verdict on its own
call and its chain, the steps a warm-started step runs in order until one solves it (``sqp``:
the solve, SQP iterations when stepped, the IPOPT retry; ``rti``: the feedback, SQP iterations,
the IPOPT retry; ``ipopt``: the solve); then the variant's fallbacks below.

Real-time iteration (``solver="rti"``): one SQP iteration per step from the shifted previous
solution, split into a preparation before the measurement and a feedback after it for the
single-shooting NLPs (``controllers.rti``: ``preparation="auto"`` prepares at the end of
``predict``, ``"manual"`` when the loop calls :meth:`NMPCPolicy.prepare`); its iterate counts as a
solution only when it passes the KKT test with IPOPT's scaling (``controllers.kkt``:
stationarity, and no row, corridor rows included, beyond its bound with the slack the iterate
itself plans). Otherwise its detail is ``RTI_Not_Converged (...)`` and the step does what SQP
does: more SQP iterations from the iterate (up to SQP's limit), then the chain below.

Stepped SQP (``termination="kkt"``, the body-row variants' default, ``controllers.solvers``): the
SQP iterations run one per call of the one-iteration solver, and the step ends at the first
iterate that passes that KKT test, on a zero step, at ``max_iter``, or with a deployment deadline
once it has passed; an interrupted step falls through the chain below (its iterate is not a
solution) and the next step iterates on from that iterate (the previous-plan fallback stays the
last solution's plan). After a real-time iteration that is not a solution these are the SQP
iterations that follow.

Failure handling (never an exception, NaN or out-of-bounds action mid-episode), in this order
(the chain of the variant's record, ``controllers.variants.Variant.fallbacks``):

* ``precheck_fixed_rows`` (``hard``): the corridor rows i = 0 and i = 1 are fixed by the measured
  state (X_0 is measured, and the Euler step moves x, y with the measured v, theta), so no input
  can satisfy them if they are violated. They are checked before solving, on the NLP's own
  expressions of the two rows (``NLPProblem.fixed_lateral``; input independence asserted at
  build): ``|e_lat,0| > d_safe`` gives status ``"infeasible_initial_state"`` (the paper's N/A),
  ``|e_lat,1| > d_safe`` gives ``"infeasible_first_prediction"``; ``success`` is False.
* Cold starts (first step of an episode, after the hard plan was void, or after a failed cold
  start, whose last iterate is then kept as the next guess) are solved by IPOPT on the same NLP
  from ``NLPProblem.initial_guess`` (status ``"ipopt (cold start): ..."``, not a fallback; never
  under a time limit): measured from the paper's starts, SQP fails on 4-11 % of cold
  starts (an indefinite reduced Hessian far from the optimum), footprint more often. Every
  warm-started step uses the default solver; a solve that stops on a too small step or the
  iteration limit counts as solved when its KKT residual meets ``tol`` with IPOPT's scaling
  (``NLPProblem.converged``, status ``"Solve_Succeeded (scaled KKT; ...)"``); a failure is
  retried once on the same NLP with IPOPT from the same warm start (with a deployment deadline:
  if the time left allows); if that
  succeeds the step counts as solved (``success`` True, ``fallback`` True,
  ``fallback_source="ipopt"``).
* ``Fallback.FALLBACK_VARIANT`` (``hard``) infeasible or failed: the record's
  ``fallback_variant`` problem (the soft problem with the parameter set's ``improved`` penalty) is
  solved instead (``fallback_source="soft"``, ``success`` False; with a deadline only if time is
  left).
* Otherwise: the previous successful plan's input for this step (``"previous_plan"``), else the
  reference feed-forward torque tau_ref,0 (``"feedforward"``), clipped to the torque bounds. A
  non-finite observation gives zero torque (``"zero"``).

Dead-time compensation (``compensated_delay=d``, beyond the paper; 0 by default): a command sent
at step k acts at k + d (the plant's ``input_delay`` effect, which the controller is told, it does
not read it off the env). The policy keeps, per env index, the d
torques it sent and the plant has not applied yet (:meth:`NMPCPolicy.pending_inputs`; zeros after
``reset``/``episode_start``, as the plant's delay buffer), predicts X_{k+d} through them with the
nominal model [1.19] (``corridor_env.dynamics.step``), and solves from it against the reference
rows d .. d + N_p of the preview (so the env's preview ``horizon`` must be >= N_p + d).

Runtime parameters: the weights, penalty constants, d_safe and torque bounds are parameters of
the compiled NLP (``controllers.nlp.THETA_NAMES``), so every scenario and both parameter sets use
one artifact per variant and solver mode; :meth:`NMPCPolicy.set_torque_bounds` changes the torque
bounds of every problem of the chain for the next solves (e.g. limits shifted by an estimated
disturbance; tau_ref is in the preview rows of ``P``).

Offset-free NMPC (``offset_free=True``, beyond the paper; docs/formulation.md, "Offset-free
NMPC"): :class:`controllers.offset_free.OffsetFreeNMPCPolicy` estimates an additive wheel-torque
disturbance d (:mod:`controllers.estimator`) and sets :attr:`NMPCPolicy.torque_offset` to it before
each solve. With x+ = f(x, tau + d) the prediction model is the nominal one in the applied torque
a = tau + d, so the NLP is unchanged: it plans a within the bounds [-tau_max + d, tau_max + d]
(set for that solve through the runtime torque bounds) against the reference tau_ref (the nominal
model's applied torque), and the policy sends tau = a - d, clipped to the torque limits. With the
offset zero (the default) every step is the nominal controller's, bit for bit.

Every fallback and every IPOPT retry is logged at DEBUG level (detail and source).
``predicted_inputs()`` / ``last_solution()`` return the plan that was applied (main solve, soft
fallback or shifted previous plan), None after a feed-forward or zero-torque step.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers.base import PolicyInfo, as_batch, policy_info
from controllers.base import unbatch as finish
from controllers.estimator import DisturbanceEstimator, EstimatorSettings
from controllers.modes import IPOPTMode, Result, get_mode
from controllers.nlp import ROW, GeneratedStep, NLPProblem, StepCall
from controllers.nmpc_settings import NMPCSettings, renamed_overrides, settings_from_env
from controllers.rti import RTIState, RTIStep
from controllers.solvers import RETRY_SHARE, SolverOptions
from controllers.status import Status
from controllers.variants import Fallback, Variant
from corridor_env.deprecation import register, renamed_attribute, warn_renamed
from corridor_env.dynamics import ACTION_DIM, STATE_DIM, step
from corridor_env.observation import decode_global, obs_size
from corridor_env.params import is_integer

__all__ = ["NMPCPolicy", "OffsetFreeNMPCPolicy"]

logger = logging.getLogger(__name__)



def check_compensated_delay(value: Any) -> int:
    """A validated dead time in samples: a non-negative integer (numpy integers accepted, bools
    rejected); ValueError naming ``compensated_delay`` otherwise."""
    if not is_integer(value) or value < 0:
        raise ValueError(f"compensated_delay must be a non-negative integer (samples) or 'env', "
                         f"got {value!r}")
    return int(value)


register("NMPCPolicy.from_env", "input_delay", "compensated_delay")


class _Role(str, enum.Enum):
    """Which problem of the policy: the variant's own, or its fallback variant's (warm-start
    memories are kept per role)."""

    MAIN = "main"
    FALLBACK = "fallback"


@dataclass(frozen=True)
class _Companion:
    """A companion problem of the fallback chain: the problem of ``role`` solved by ``solver``
    (``ipopt``, ``sqp`` or ``rti``); ``time_limited``: IPOPT under ``max_wall_time`` (deployment
    deadline only)."""

    role: _Role
    solver: str
    time_limited: bool = False


@dataclass
class _Warm:
    """Warm start of one problem for one env: the shifted primal/dual guess, in the frame of the
    solve that produced it (``ref1`` = x, y, theta of its reference sample 1)."""

    w: np.ndarray
    lam_w: np.ndarray
    lam_g: np.ndarray
    ref1: np.ndarray
    solved: bool = True  # False: the last iterate of a failed cold start (a guess, not a plan)
    #: the last solution (primal, dual), shifted as ``w``, when ``w`` is the iterate of a stepped
    #: SQP stopped by the deadline: the next step iterates on from ``w``, the previous-plan
    #: fallback is ``plan[0]``, and a failure that is not an interruption restarts from ``plan``
    plan: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @classmethod
    def shifted(cls, prob: NLPProblem, x: tuple[np.ndarray, np.ndarray, np.ndarray],
                P: np.ndarray, solved: bool = True,
                plan: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> _Warm:
        """The warm start from the primal-dual triple ``x`` (and ``plan``) of the solve with
        parameters ``P``, shifted one step along the time axis."""
        return cls(*_shift(prob, x), P[STATE_DIM + ROW:STATE_DIM + ROW + 3].copy(), solved,
                   None if plan is None else _shift(prob, plan))


def _shift(prob: NLPProblem, x: tuple[np.ndarray, np.ndarray, np.ndarray]
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A primal-dual triple shifted one step along the time axis (last step repeated)."""
    return x[0][prob.shift_w], x[1][prob.shift_w], x[2][prob.shift_g]


class NMPCPolicy:
    """NMPC controller with stable-baselines3's ``predict`` API (docs/formulation.md §4).

    :meth:`predicted_inputs` / :meth:`last_solution` describe the plan whose first input was
    applied at the last step: the main solve, the hard variant's soft fallback (layout of that
    soft NLP), or the previous plan shifted (``previous_plan``); None after a feed-forward or zero
    torque step.

    Build it with :meth:`from_env`. It acts from the observation alone (``obs_frame="global"``)
    and keeps one warm-start memory per env index of a batch. ``last_info`` after each
    ``predict`` (a list for a batch) holds ``status`` (a :class:`controllers.status.Status`:
    ``solved``, ``not_solved``, ``infeasible_initial_state`` / ``infeasible_first_prediction``
    for the hard variant, ``invalid_observation``), ``detail`` (the solvers' words in the order
    they ran, quoted in the module doc), ``steps`` (the chain's steps that ran, e.g. ``("rti",
    "sqp")``), ``success``, ``solve_time_s`` (wall time of the solver calls), ``iterations``, ``slack_max``
    (largest predicted ``max(0, |e_lat,i| - d_safe)`` of the applied plan of a soft problem, m;
    None for ``standard`` and ``hard`` plans and when no plan was applied), ``fallback`` and
    ``fallback_source`` (None, ``ipopt``, ``soft``, ``previous_plan``, ``feedforward``, ``zero``)
    and ``deadline_missed`` (the step overran ``deadline_s``, see the module doc); the schema is
    :class:`controllers.base.PolicyInfo`.

    Threads: policies in different threads run in parallel and never affect each other; each
    thread's episodes give bitwise the actions they give run one after the other (tests/
    test_threads.py). A generated solver keeps its internal working memory per thread (CasADi's
    generated code has one static slot; the project's build makes it thread-local,
    :func:`controllers.codegen.thread_local_memory`) and the rest of each call's memory per policy,
    so no call waits for another. That was measured against a lock of the library around each
    compiled call (``python scripts/thread_safety.py``, docs/solvers/threads.md): four policies in
    four threads on two cores took 0.57-0.81x the sequential wall time with per-thread memory and
    1.00-1.58x with the lock (the lock hands the solver from thread to thread, and the threads'
    Python work no longer overlaps the solves). IPOPT (cold starts, retries) runs under one process-wide lock
    (``controllers.solvers.IPOPT_LOCK``: MUMPS is not thread-safe), and building an NLP under
    another (CasADi's symbolic construction is not thread-safe). One policy called from several
    threads runs its calls one at a time (a lock per policy); give each thread its own policy.
    """

    def __init__(self, settings: NMPCSettings, obs_horizon: int | None = None,
                 compensated_delay: int = 0, *, input_delay: int | None = None) -> None:
        if input_delay is not None:  # deprecated name
            warn_renamed("NMPCPolicy", "input_delay", "compensated_delay")
            if compensated_delay:
                raise ValueError("give compensated_delay or its deprecated alias input_delay, not both")
            compensated_delay = input_delay
        self.settings = settings
        self.compensated_delay = d = check_compensated_delay(compensated_delay)
        self.obs_horizon = settings.prediction_horizon + d if obs_horizon is None else int(obs_horizon)
        if self.obs_horizon < settings.prediction_horizon + d:
            if d:
                raise ValueError(f"compensated_delay={d} needs a preview of prediction_horizon + "
                                 f"compensated_delay = {settings.prediction_horizon + d} rows after the "
                                 f"current one, obs_horizon is {self.obs_horizon} (make the env with "
                                 f"horizon={settings.prediction_horizon + d})")
            raise ValueError(f"obs_horizon ({self.obs_horizon}) must be >= the prediction horizon "
                             f"({settings.prediction_horizon})")
        # one thread at a time per policy (its warm starts and buffers are its own; other
        # policies, in other threads, run in parallel: see the class doc)
        self._lock = threading.RLock()
        self._pending: dict[int, np.ndarray] = {}  # per env index: the d torques sent, not applied yet
        #: Wheel-torque disturbance (N·m, [r, l]) the model adds to the sent torque in the next
        #: solve (module doc, offset-free NMPC); zeros: the nominal controller.
        self.torque_offset = np.zeros(ACTION_DIM)
        self.obs_dim = obs_size("global", self.obs_horizon)
        # a stepped SQP (termination "kkt") calls the one-iteration solver up to max_iter times
        # (after a real-time iteration: SQP's own limit)
        self._stepped = settings.solver.stepped
        mode = self.mode = settings.solver.mode  # controllers.modes: options, judge, chain
        self._step_limit = (settings.solver.max_iter if mode.continues_with is None
                            else get_mode(mode.continues_with).default_max_iter)
        self.problem = NLPProblem(settings.replace(solver=settings.solver.one_iteration())
                                  if self._stepped and mode.continues_with is None else settings)
        self._extra: dict[_Companion, NLPProblem] = {}  # IPOPT twins, SQP after RTI, fallback
        self._torque_bounds: tuple[np.ndarray, np.ndarray] | None = None  # per-call bounds
        self._memory: dict[int, dict[_Role, _Warm]] = {}
        self._solutions: dict[int, np.ndarray] = {}
        # the real-time iteration's prepared states per (env index, role), and the preparations
        # left to prepare() (preparation="manual")
        self._rti_states: dict[tuple[int, _Role], RTIState] = {}
        self._pending_preparation: dict[int, tuple[Any, ...]] = {}
        self._P = np.zeros(self.problem.n_p)
        self._limit = settings.params.torque_limit
        self._budget = settings.solver.deadline  # deployment deadline (wall s), inf in evaluation
        self._d_safe = settings.params.d_safe
        self._t_start = time.perf_counter()  # wall clock at the call of predict / solve_global
        # qrqp takes the multipliers it is warm-started with as its initial working set: IPOPT's
        # interior multipliers of inactive constraints are cleared before they warm-start it
        # (NLPProblem.complementary_multipliers)
        self._clear_inactive = mode.local and settings.solver.resolve_qp_solver(settings.shooting) == "qrqp"
        # companion problems of the fallback chain, built now so that no step pays for them
        if mode.local:
            for companion in self._companions():
                self._extra_problem(companion)
        self.last_info: PolicyInfo | list[PolicyInfo] | dict[str, Any] = {}

    @classmethod
    def from_env(cls, env: Any, variant: str | Variant = "improved", solver: str = "sqp",
                 compensated_delay: int | str = 0, offset_free: bool = False,
                 estimator: Any = None, **overrides: Any) -> NMPCPolicy:
        """Controller for ``env`` (its model parameters, preview horizon, paper parameter set).

        ``compensated_delay``: the dead time to compensate, in samples (module doc). 0 by default:
        the paper's controllers assume none, and a real controller is told its delay, it does not
        read it off the plant. ``"env"`` takes the env's fixed ``input_delay`` plant effect
        (ValueError if the env draws it from a range). With a delay d the prediction horizon
        defaults to the env's preview ``horizon`` minus d: make the env with ``horizon=20 + d`` to
        keep the paper's N_p = 20; an explicit ``prediction_horizon`` needs
        ``prediction_horizon + d <=`` the env's ``horizon``.

        Overrides: ``prediction_horizon`` (<= the env's ``horizon``), ``Q``, ``R``, ``Q_T``,
        ``rho_base``, ``gamma``, ``lambda_lin`` (soft variants), ``shooting``, ``max_iter``,
        ``tol``, ``qp_solver``, ``convexify``, ``compiled``, ``compiler``, ``generate``,
        ``hot_start``, ``daqp``, ``deadline_s`` (seconds, or ``"variant"`` for the variant's
        deployment deadline), ``termination``, ``preparation``. The names of 0.3
        (``input_delay``, ``horizon``, ``qpsol``, ``jit``, ``realtime``) still work, with a
        :class:`~corridor_env.deprecation.CorridorDeprecationWarning`.
        """
        base = env.unwrapped
        if getattr(base, "obs_frame", None) != "global":
            raise ValueError(f"obs_frame must be 'global' for NMPCPolicy, got "
                             f"{getattr(base, 'obs_frame', None)!r}")
        if "input_delay" in overrides:  # deprecated name
            warn_renamed("NMPCPolicy.from_env", "input_delay", "compensated_delay")
            if compensated_delay != 0:
                raise ValueError("give compensated_delay or its deprecated alias input_delay, not both")
            compensated_delay = overrides.pop("input_delay")
        overrides = renamed_overrides(overrides)
        if isinstance(compensated_delay, str):
            if compensated_delay != "env":
                raise ValueError(f"compensated_delay must be a non-negative integer or 'env', got "
                                 f"{compensated_delay!r}")
            env_delay = base.plant_effects.input_delay
            if isinstance(env_delay, tuple):
                raise ValueError(f"compensated_delay='env' needs the env's fixed input_delay, but the "
                                 f"env draws it from {env_delay}; pass the delay to compensate as an "
                                 f"integer")
            compensated_delay = env_delay
        d = check_compensated_delay(compensated_delay)
        if d:
            if "prediction_horizon" not in overrides:
                if base.horizon - d < 2:
                    raise ValueError(f"compensated_delay={d} leaves a prediction horizon of "
                                     f"{base.horizon - d} in the env's preview of {base.horizon} rows; "
                                     f"make the env with horizon={20 + d}")
                overrides["prediction_horizon"] = base.horizon - d
            elif (is_integer(overrides["prediction_horizon"])
                  and overrides["prediction_horizon"] + d > base.horizon):
                raise ValueError(f"compensated_delay={d} with prediction_horizon="
                                 f"{overrides['prediction_horizon']} needs the env's preview horizon >= "
                                 f"{overrides['prediction_horizon'] + d}, got {base.horizon}")
        if not isinstance(offset_free, bool):
            raise ValueError(f"offset_free must be True or False, got {offset_free!r}")
        if offset_free:
            return OffsetFreeNMPCPolicy(settings_from_env(env, variant, solver, **overrides),
                                        obs_horizon=base.horizon, compensated_delay=d, estimator=estimator)
        if estimator is not None:
            raise ValueError("estimator: estimator settings apply to offset_free=True only")
        return cls(settings_from_env(env, variant, solver, **overrides), obs_horizon=base.horizon,
                   compensated_delay=d)

    input_delay = renamed_attribute("NMPCPolicy", "input_delay", "compensated_delay")  # deprecated

    @property
    def variant(self) -> str:
        """The variant's name (the record is ``settings.variant``)."""
        return self.settings.variant.name

    # ------------------------------------------------------------------ SB3 API
    def reset(self, index: int | None = None) -> None:
        """Forget the warm start (and the pending inputs) of one env index, or of all (then also
        ``last_info``, as every controller's ``reset``)."""
        with self._lock:
            if index is None:
                self.last_info = {}
                self._memory.clear()
                self._solutions.clear()
                self._pending.clear()
                self._rti_states.clear()
                self._pending_preparation.clear()
            else:
                i = int(index)
                self._memory.pop(i, None)
                self._solutions.pop(i, None)
                self._pending.pop(i, None)
                self._pending_preparation.pop(i, None)
                for role in _Role:
                    self._rti_states.pop((i, role), None)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Normalised torques ``tau / torque_limit`` (float32 in [-1, 1]) for one observation
        ``(dim,)`` or a batch ``(n, dim)``; ``state`` is passed through unchanged. Calls from
        several threads on one policy run one after the other."""
        with self._lock:
            return self._predict(observation, state, episode_start)

    def _predict(self, observation: Any, state: Any, episode_start: Any) -> tuple[np.ndarray, Any]:
        self._t_start = time.perf_counter()  # the deployment deadline counts from here (wall)
        obs, single = as_batch(observation, self.obs_dim, remedy="NMPCPolicy.from_env(env, ...)")
        n = obs.shape[0]
        starts = None if episode_start is None else np.asarray(episode_start, dtype=bool).reshape(-1)
        if starts is not None and starts.size not in (1, n):
            raise ValueError(f"episode_start must have 1 or {n} entries, got {starts.size}")
        actions = np.empty((n, ACTION_DIM), dtype=np.float32)
        infos = []
        for i in range(n):
            if starts is not None and starts[i if starts.size == n else 0]:
                self.reset(i)
            tau, info = self._act(obs[i], i)
            a0, a1 = float(tau[0]) / self._limit, float(tau[1]) / self._limit
            actions[i, 0] = min(max(a0, -1.0), 1.0)
            actions[i, 1] = min(max(a1, -1.0), 1.0)
            # the torque the env applies d samples from now (as the env computes it)
            if self.compensated_delay:
                q = self._pending_inputs(i)
                q[:-1] = q[1:]
                q[-1, 0] = float(actions[i, 0]) * self._limit
                q[-1, 1] = float(actions[i, 1]) * self._limit
            infos.append(info)
        action, self.last_info = finish(actions, infos, single)
        return action, state

    def solve_global(self, state: np.ndarray, ref_states: np.ndarray, ref_torques: np.ndarray,
                     index: int = 0) -> tuple[np.ndarray, PolicyInfo]:
        """Solve from a global state and a global reference window (rows 0..N_p, e.g.
        ``env.unwrapped.reference_window()``); returns the torque to apply (N·m) and the info
        dict. Uses and updates the warm start of ``index`` like ``predict``."""
        with self._lock:
            return self._solve_global(state, ref_states, ref_torques, index)

    def _solve_global(self, state: np.ndarray, ref_states: np.ndarray, ref_torques: np.ndarray,
                      index: int) -> tuple[np.ndarray, PolicyInfo]:
        self._t_start = time.perf_counter()
        N = self.settings.prediction_horizon
        P = np.empty(self.problem.n_p)
        P[:STATE_DIM] = state
        rows = P[STATE_DIM:].reshape(N + 1, ROW)
        rows[:, :STATE_DIM] = np.asarray(ref_states, dtype=np.float64)[:N + 1]
        rows[:, STATE_DIM:] = np.asarray(ref_torques, dtype=np.float64)[:N + 1]
        return self._solve_params(P, index)

    def predicted_inputs(self, index: int = 0) -> np.ndarray | None:
        """Torques tau_{k+i|k}, i = 0..N_p-1 (N·m, shape (N_p, 2)) of the plan applied at the last
        step of env ``index``: the solution of the main problem, of the hard variant's soft
        fallback, or the shifted previous plan; None if that step applied the feed-forward or
        zero torque (or before the first step)."""
        w = self._solutions.get(index)
        N = self.settings.prediction_horizon
        return None if w is None else w[:ACTION_DIM * N].reshape(N, ACTION_DIM).copy()

    def last_solution(self, index: int = 0) -> np.ndarray | None:
        """The unshifted decision vector of that plan (layout in :class:`NLPProblem`: the main
        problem's, or the soft fallback's when ``last_info["fallback_source"] == "soft"``)."""
        w = self._solutions.get(index)
        return None if w is None else w.copy()

    def set_torque_bounds(self, lower: Any, upper: Any) -> None:
        """Torque bounds (N m per wheel, r then l) of the next solves of every problem of the
        chain, e.g. the limits shifted by an estimated disturbance; the same compiled artifacts
        (the bounds are runtime parameters, ``NLPProblem.set_torque_bounds``). The action stays
        normalised by the robot's ``torque_limit``. ValueError unless finite with lower < upper."""
        with self._lock:
            self.problem.set_torque_bounds(lower, upper)
            self._torque_bounds = self.problem.torque_bounds()
            for prob in self._extra.values():
                prob.set_torque_bounds(*self._torque_bounds)

    def pending_inputs(self, index: int = 0) -> np.ndarray:
        """The ``compensated_delay`` torques (N·m, shape (d, 2), oldest first) sent to env ``index`` and
        not applied yet; the plant applies row 0 at the next step. Zeros after a reset (the
        plant's delay buffer starts with zero torque)."""
        return self._pending_inputs(index).copy()

    # ------------------------------------------------------------------ internals
    def _pending_inputs(self, index: int) -> np.ndarray:
        q = self._pending.get(index)
        if q is None:
            q = self._pending[index] = np.zeros((self.compensated_delay, ACTION_DIM))
        return q

    def _act(self, obs: np.ndarray, index: int) -> tuple[np.ndarray, PolicyInfo]:
        """Parameters from a global observation: X_0 = [0, 0, theta, v, omega], the preview rows
        with theta added to their dtheta (see the module doc), then the solve. With an input
        delay d: X_0 = the state predicted through the d pending inputs (in the same frame,
        position relative to the robot), the preview rows d .. d + N_p moved to that position."""
        d = self.compensated_delay
        theta, v, omega, rows = decode_global(obs, self.settings.prediction_horizon + 1 + d)
        P = self._P
        P[0] = 0.0
        P[1] = 0.0
        if d == 0:
            P[2], P[3], P[4] = theta, v, omega
            P[STATE_DIM:] = rows.ravel()
        else:
            X = np.array([0.0, 0.0, theta, v, omega])
            for tau in self._pending_inputs(index):
                # the nominal model [1.19]; offset-free: in the applied torque tau + d
                X = step(X, tau + self.torque_offset, self.settings.params)
            P[2], P[3], P[4] = X[2], X[3], X[4]
            P[STATE_DIM:] = rows[d:].ravel()
            P[STATE_DIM::ROW] -= X[0]
            P[STATE_DIM + 1::ROW] -= X[1]
        P[STATE_DIM + 2::ROW] += theta
        return self._solve_params(P, index)

    def _companions(self) -> list[_Companion]:
        """The companion problems the fallback chain of this variant and solver can use."""
        spec, name = self.settings.variant, self.settings.solver.name
        roles = [_Role.MAIN]
        if Fallback.FALLBACK_VARIANT in spec.fallbacks:
            roles.append(_Role.FALLBACK)
        out = []
        for role in roles:
            out.append(_Companion(role, "ipopt"))  # cold starts (and retries without a deadline)
            if math.isfinite(self._budget) and Fallback.IPOPT_RETRY in spec.fallbacks:
                out.append(_Companion(role, "ipopt", time_limited=True))
            if self.mode.continues_with is not None:  # SQP iterations after the mode's call
                out.append(_Companion(role, self.mode.continues_with))
            if role is _Role.FALLBACK:
                out.append(_Companion(role, name))
        return out

    def _extra_problem(self, companion: _Companion) -> NLPProblem:
        """A companion NLP (built with the policy): the main problem, or the variant's fallback
        problem (:attr:`~controllers.variants.Variant.fallback_variant` with
        ``fallback_penalty``), solved by IPOPT (cold starts, retries; under ``max_wall_time =
        RETRY_SHARE * deadline_s`` when ``time_limited``, deployment only), by SQP (after a real-
        time iteration that is not a solution: the one-iteration SQP of a stepped variant) or by
        the policy's own solver (one-iteration when stepped). They share the main solver's
        compilation settings and its ``termination``."""
        if companion not in self._extra:
            s = self.settings
            if companion.role is _Role.FALLBACK:
                spec = s.variant
                assert spec.fallback_variant is not None
                s = s.replace(variant=spec.fallback_variant, penalty=s.fallback_penalty,
                              fallback_penalty=None)
            main = s.solver
            if not get_mode(companion.solver).local:  # IPOPT: cold starts and retries
                budget = RETRY_SHARE * main.deadline if companion.time_limited else math.inf
                s = s.replace(solver=SolverOptions(
                    name="ipopt", compiled=main.compiled, compiler=main.compiler,
                    deadline_s=budget if math.isfinite(budget) else None))
            elif companion.solver != main.name:  # sqp after rti: sqp's own iteration limit
                s = s.replace(solver=main.one_iteration() if self._stepped else
                              dataclasses.replace(main, name=companion.solver, max_iter=None))
            elif self._stepped and self.mode.continues_with is None:  # the fallback problem, stepped too
                s = s.replace(solver=main.one_iteration())
            self._extra[companion] = prob = NLPProblem(s)
            if self._torque_bounds is not None:
                prob.set_torque_bounds(*self._torque_bounds)
        return self._extra[companion]

    # ------------------------------------------------------------------ real-time iteration
    def prepare(self, index: int | None = None) -> None:
        """The real-time iteration's preparation for the next step of env ``index`` (or of every
        env with one pending), when ``preparation="manual"``: call it after applying the action,
        before the next measurement; ``predict`` then does only the feedback. With
        ``preparation="auto"`` (the default) ``predict`` prepares at its end and this does
        nothing. Not calling it is never wrong: the next ``predict`` then prepares first, at the
        measured parameters. No effect for other solvers."""
        with self._lock:
            for i in ([index] if index is not None else list(self._pending_preparation)):
                job = self._pending_preparation.pop(i, None)
                if job is not None:
                    self._prepare(*job)

    def _rti_state(self, prob: NLPProblem, role: _Role, index: int) -> RTIState | None:
        """The prepared real-time iteration of (env ``index``, ``role``) when ``prob`` has the
        split (created on first use), else None."""
        if prob.rti is None:
            return None
        key = (index, role)
        state = self._rti_states.get(key)
        if state is None or state.backend is not prob.rti:
            state = self._rti_states[key] = prob.rti.new_state()
        return state

    def _schedule_preparation(self, P: np.ndarray, tau: np.ndarray, index: int) -> None:
        """After a step: the preparation of the next one at its predicted parameters (the model's
        state after ``tau``, the reference moved one sample on: :meth:`_next_parameters`) and
        the warm start the step left (the shifted solution or plan). Nothing to prepare after a
        step that left no solved plan (the next step starts cold)."""
        self._pending_preparation.pop(index, None)
        warm = self._memory.get(index, {}).get(_Role.MAIN)
        if warm is None or not warm.solved or not np.all(np.isfinite(tau)):
            return
        prob = self.problem
        state = self._rti_state(prob, _Role.MAIN, index)
        assert state is not None
        job = (state, (warm.w, warm.lam_w, warm.lam_g), P.copy(), np.array(tau, dtype=np.float64))
        if self.settings.solver.preparation == "auto":
            self._prepare(*job)
        else:
            self._pending_preparation[index] = job

    def _prepare(self, state: RTIState, guess: tuple[np.ndarray, np.ndarray, np.ndarray],
                 P: np.ndarray, tau: np.ndarray) -> None:
        """One preparation: at the guess and the parameters predicted from ``P`` and ``tau``."""
        state.prepare(*guess, np.concatenate([self._next_parameters(P, tau), self.problem.theta]))

    def _next_parameters(self, P: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """The parameters ``P`` of the next step as this step predicts them: ``X_0`` the nominal
        model's state after ``tau`` (the model's input, N m), the reference rows moved one
        sample on (the last one extrapolated along the last two), positions relative to the
        predicted one, the heading wrapped as the observation wraps it."""
        N = self.settings.prediction_horizon
        X1 = step(P[:STATE_DIM], tau, self.settings.params)
        rows = P[STATE_DIM:].reshape(N + 1, ROW)
        out = np.empty_like(P)
        nxt = out[STATE_DIM:].reshape(N + 1, ROW)
        nxt[:-1] = rows[1:]
        nxt[-1] = rows[-1]
        nxt[-1, :3] += rows[-1, :3] - rows[-2, :3]
        theta = math.remainder(float(X1[2]), 2.0 * math.pi)
        if theta == -math.pi:
            theta = math.pi  # (-pi, pi], as the observation
        nxt[:, 0] -= X1[0]
        nxt[:, 1] -= X1[1]
        nxt[:, 2] += theta - X1[2]
        out[:STATE_DIM] = (0.0, 0.0, theta, X1[3], X1[4])
        return out

    def _time_left(self) -> float:
        """Wall seconds of the deployment deadline ``deadline_s`` still left, counted from the
        call of ``predict`` (``inf`` without a deadline: evaluation)."""
        return self._budget - (time.perf_counter() - self._t_start)

    def _solve_robust(self, prob: NLPProblem, role: _Role, P: np.ndarray, mem: dict[_Role, _Warm],
                      index: int = 0
                      ) -> tuple[Result, tuple[np.ndarray, np.ndarray, np.ndarray], str | None]:
        """Solve ``prob`` from its warm start; returns the result, the guess used and the
        fallback source. With ``sqp``/``rti`` (local methods) a cold start (no solved previous
        plan) is solved by IPOPT on the same NLP, without a time limit (a controller computes
        its first plan before the robot moves); a real-time iteration that is not a solution
        continues with SQP iterations; a failed warm-started solve is retried once by IPOPT. Only
        with a deployment deadline does time decide anything: the retry runs under ``max_wall_time
        = RETRY_SHARE * deadline_s`` and is skipped when less than that is left."""
        warm = mem.get(role)
        guess = self._guess(prob, P, warm)
        mode = self.settings.solver.mode
        if mode.local and (warm is None or not warm.solved):
            res = self._solve(self._extra_problem(_Companion(role, "ipopt")), P, guess)
            res.detail = f"ipopt (cold start): {res.detail}"
            res.steps = ["ipopt_cold_start"]
            return res, guess, None
        res: Result | None = None
        source = None
        for name in mode.chain:  # each while the step is not solved (controllers.modes)
            if res is not None and res.success:
                break
            if name == "solve":
                res = self._solve(prob, P, guess, self._rti_state(prob, role, index))
                if self._stepped:  # one one-iteration call so far (generated code counts none)
                    res.iterations = 1
            elif name == "sqp_iterations":
                assert res is not None
                res = self._sqp_iterations(prob, role, P, res)
            elif name == "ipopt_retry":
                assert res is not None
                res, source = self._ipopt_retry(prob, role, P, guess, res)
            else:  # pragma: no cover - a mode's chain names only the steps above
                raise ValueError(f"unknown step {name!r} in the chain of solver {mode.name!r}")
        assert res is not None
        return res, guess, source

    def _sqp_iterations(self, prob: NLPProblem, role: _Role, P: np.ndarray, res: Result) -> Result:
        """SQP iterations from the iterate of ``res``: one per call until the scaled KKT test
        passes (``termination="kkt"``, :meth:`_iterate`), or, after a real-time iteration that is
        not a solution, one SQP solve from its iterate (within SQP's limit)."""
        then = self.mode.continues_with  # None: the mode's own problem iterates on
        if self._stepped:
            more = prob if then is None else self._extra_problem(_Companion(role, then))
            first, steps = res.detail, list(res.steps)
            res = self._iterate(more, P, res)
            if then is not None and res.iterations > 1:  # the first call's verdict first
                res.detail = f"{first}; {then}: {res.detail}"
                res.steps = [*steps, then]
            else:
                res.steps = steps
            return res
        if then is not None and not res.success and res.finite:
            # the iterate is not a solution: more (SQP) iterations from it, within the limit
            more = self._solve(self._extra_problem(_Companion(role, then)), P,
                               (res.w, res.lam_w, res.lam_g))
            more.detail = f"{res.detail}; {then}: {more.detail}"
            more.solve_time_s += res.solve_time_s
            more.iterations += res.iterations
            more.steps = [*res.steps, then]
            return more
        return res

    def _ipopt_retry(self, prob: NLPProblem, role: _Role, P: np.ndarray,
                     guess: tuple[np.ndarray, np.ndarray, np.ndarray], res: Result
                     ) -> tuple[Result, str | None]:
        """A failed warm-started step solved again by IPOPT from the same warm start, where the
        variant's chain has the retry; with a deployment deadline under ``max_wall_time =
        RETRY_SHARE * deadline_s`` and only while that much is left. Returns the result and the
        fallback source (``"ipopt"`` when it ran)."""
        name = self.settings.solver.name
        if Fallback.IPOPT_RETRY not in self.settings.variant.fallbacks:
            return res, None
        limited = math.isfinite(self._budget)
        if limited and self._time_left() < RETRY_SHARE * self._budget:
            res.out_of_time = True
            res.detail = f"{res.detail}; deadline: no time for the IPOPT retry"
            logger.debug("NMPC %s: %s failed (%s), no time left for the IPOPT retry",
                         prob.settings.name, name, res.detail)
            return res, None
        retry = self._solve(self._extra_problem(_Companion(role, "ipopt", limited)), P, guess)
        logger.debug("NMPC %s: %s failed (%s), IPOPT retry: %s", prob.settings.name,
                     name, res.detail, retry.detail)
        retry.detail = f"{res.detail}; ipopt: {retry.detail}"
        retry.solve_time_s += res.solve_time_s
        retry.iterations += res.iterations
        retry.steps = res.steps + ["ipopt_retry"]
        return retry, "ipopt"

    def _iterate(self, prob: NLPProblem, P: np.ndarray, res: Result) -> Result:
        """A stepped SQP (``termination="kkt"``): one-iteration calls of ``prob`` from the
        iterate of ``res`` until an iterate passes the scaled KKT test, an iterate is not finite,
        a call returns its own primal starting point (a zero step: sqpmethod's "search direction
        too small", no progress to wait for), or the calls reach ``max_iter``; with a deployment
        deadline also once it has passed, tested before each further call (``out_of_time`` and
        ``interrupted``: each further call starts before the deadline, so the step ends at most
        one call after it; the first call always runs; the next step iterates on from this
        iterate, :meth:`_keep_interrupted`, for the main problem only)."""
        limit = self._step_limit
        total, calls = res.solve_time_s, 1
        while not res.success and res.finite and calls < limit:
            if math.isfinite(self._budget) and self._time_left() <= 0.0:
                res.out_of_time = res.interrupted = True
                res.detail = f"{res.detail}; deadline: no time for SQP iteration {calls + 1}"
                break
            assert res.w is not None and res.lam_w is not None and res.lam_g is not None
            start = (res.w, res.lam_w, res.lam_g)
            res = self._solve(prob, P, start)
            total += res.solve_time_s
            calls += 1
            if not res.success and res.finite and np.array_equal(res.w, start[0]):
                res.detail = f"{res.detail}; zero step after {calls} iterations"
                break
        else:
            if not res.success and res.finite:
                res.detail = f"{res.detail}; iteration limit reached ({calls})"
        res.solve_time_s, res.iterations = total, calls
        return res

    def _hard_status(self, P: np.ndarray) -> str | None:
        """Pre-check of the hard corridor rows fixed by the measured state (i = 0 and 1)."""
        e0, e1 = self.problem.fixed_lateral_errors(P)
        d = self.settings.params.d_safe
        if abs(e0) > d:
            return "infeasible_initial_state"
        if abs(e1) > d:
            return "infeasible_first_prediction"
        return None

    def _solve_params(self, P: np.ndarray, index: int) -> tuple[np.ndarray, PolicyInfo]:
        d_hat = self.torque_offset
        offset = bool(d_hat[0] != 0.0 or d_hat[1] != 0.0)  # (NaN counts as an offset)
        if offset:
            # offset-free: plan the applied torque a = tau + d within the shifted bounds (module doc)
            nominal = self.problem.torque_bounds()
            self.set_torque_bounds(nominal[0] + self.torque_offset, nominal[1] + self.torque_offset)
        try:
            tau, info, out_of_time = self._solve_chain(P, index)
        finally:
            if offset:
                self.set_torque_bounds(*nominal)
        if offset and info["fallback_source"] != "zero":
            # send a - d, within the torque limits
            tau = np.clip(tau - self.torque_offset, nominal[0], nominal[1])
        # a deployment deadline overrun: a solver stopped on its time limit or a solve was
        # skipped (the plan applied is then the shifted previous one), or the wall time since
        # the call of predict exceeds the deadline
        info["deadline_missed"] = bool(out_of_time or self._time_left() < 0.0)
        return tau, info

    def _solve_chain(self, P: np.ndarray, index: int) -> tuple[np.ndarray, PolicyInfo, bool]:
        """The solve and the fallback chain of the module doc; the flag: out of time. With the
        real-time iteration's split, then the preparation of the next step (now, or at
        :meth:`prepare`)."""
        tau, info, late = self._solve_and_fall_back(P, index)
        if self.problem.rti is not None:
            self._schedule_preparation(P, tau, index)
        return tau, info, late

    def _solve_and_fall_back(self, P: np.ndarray, index: int) -> tuple[np.ndarray, PolicyInfo, bool]:
        """The solve and the fallback chain of the module doc; the flag: out of time."""
        if not math.isfinite(float(np.add.reduce(P))):  # NaN or inf anywhere
            self._solutions.pop(index, None)
            logger.debug("NMPC env %d: invalid observation, fallback zero torque", index)
            return (np.zeros(ACTION_DIM), policy_info(Status.INVALID_OBSERVATION, False, 0.0, 0, "zero",
                                                      detail="invalid_observation", steps=("zero",)),
                    False)
        spec = self.settings.variant
        mem = self._memory.setdefault(index, {})
        prob = self.problem
        pre = self._hard_status(P) if spec.precheck_fixed_rows else None
        source = None
        guess = None
        warm = mem.get(_Role.MAIN)
        if pre is not None:
            res = Result(pre, False, None, None, None, 0.0, 0, steps=["precheck"])
            mem.pop(_Role.MAIN, None)  # the plan is void: restart cold once feasible again
        else:
            res, guess, source = self._solve_robust(prob, _Role.MAIN, P, mem, index)
        if res.success:
            self._store(prob, res, P, mem, _Role.MAIN, index)
            return (res.w[:ACTION_DIM].copy(), policy_info(Status.SOLVED, True, res.solve_time_s,
                                                           res.iterations, source, res.slack_max,
                                                           detail=res.detail, steps=tuple(res.steps)),
                    res.out_of_time)
        failed = Status(pre) if pre is not None else Status.NOT_SOLVED
        plan = None if guess is None or warm is None else self._plan(prob, P, warm, guess)
        if plan is not None and res.interrupted and res.finite:
            self._keep_interrupted(prob, res, plan, P, mem, _Role.MAIN)
        elif plan is not None:
            self._keep_shifted(prob, plan, P, mem, _Role.MAIN)
        elif guess is not None:
            self._keep_iterate(prob, res, P, mem, _Role.MAIN)
        # ---- fallback chain (documented in the module docstring)
        elapsed, iters, late = res.solve_time_s, res.iterations, res.out_of_time
        if Fallback.FALLBACK_VARIANT in spec.fallbacks:
            if math.isfinite(self._budget) and self._time_left() <= 0.0:
                late = True
                res.detail = f"{res.detail}; deadline: no time for the {spec.fallback_variant} fallback"
            else:
                fb = self._extra_problem(_Companion(_Role.FALLBACK, self.settings.solver.name))
                fres, fguess, _ = self._solve_robust(fb, _Role.FALLBACK, P, mem, index)
                elapsed += fres.solve_time_s
                iters += fres.iterations
                late = late or fres.out_of_time
                if fres.success:
                    self._store(fb, fres, P, mem, _Role.FALLBACK, index)
                    logger.debug("NMPC env %d: %s, fallback %s (%s)", index, res.detail,
                                 Fallback.FALLBACK_VARIANT.value, fres.detail)
                    return (fres.w[:ACTION_DIM].copy(),
                            policy_info(failed, False, elapsed, iters, Fallback.FALLBACK_VARIANT.value,
                                        fres.slack_max, detail=res.detail,
                                        steps=(*res.steps, Fallback.FALLBACK_VARIANT.value)), late)
                fwarm = mem.get(_Role.FALLBACK)
                if fwarm is not None:
                    self._keep_shifted(fb, self._plan(fb, P, fwarm, fguess), P, mem, _Role.FALLBACK)
        if (Fallback.PREVIOUS_PLAN in spec.fallbacks and plan is not None and warm is not None
                and warm.solved and np.all(np.isfinite(plan[0][:ACTION_DIM]))):
            tau, source = plan[0][:ACTION_DIM].copy(), Fallback.PREVIOUS_PLAN.value
            self._solutions[index] = plan[0].copy()
        else:
            tau, source = P[2 * STATE_DIM:STATE_DIM + ROW].copy(), Fallback.FEEDFORWARD.value
            self._solutions.pop(index, None)
        logger.debug("NMPC env %d: %s, fallback %s", index, res.detail, source)
        lo, hi = self.problem.torque_bounds()
        tau = np.clip(np.nan_to_num(tau), lo, hi)
        return tau, policy_info(failed, False, elapsed, iters, source, detail=res.detail,
                                steps=(*res.steps, source)), late

    @staticmethod
    def _guess(prob: NLPProblem, P: np.ndarray, warm: _Warm | None
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cold start, or the stored shifted solution moved into this solve's frame."""
        if warm is None:
            return prob.initial_guess(P), np.zeros(prob.n_w), np.zeros(prob.n_g)
        return NMPCPolicy._moved(prob, P, warm, warm.w), warm.lam_w, warm.lam_g

    @staticmethod
    def _plan(prob: NLPProblem, P: np.ndarray, warm: _Warm,
              guess: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The previous plan (primal, dual) in this solve's frame: the guess, or the stored plan
        when the guess is an interrupted iterate."""
        if warm.plan is None:
            return guess
        w, lam_w, lam_g = warm.plan
        return NMPCPolicy._moved(prob, P, warm, w), lam_w, lam_g

    @staticmethod
    def _moved(prob: NLPProblem, P: np.ndarray, warm: _Warm, x0: np.ndarray) -> np.ndarray:
        """A stored decision vector (in the frame of ``warm.ref1``) moved into this solve's."""
        if prob.state_offset is not None:
            # Multiple shooting: the observation frame follows the robot; move the predicted
            # states by the offset of reference sample k+1 between the two frames.
            delta = warm.ref1 - P[STATE_DIM:STATE_DIM + 3]
            if np.any(delta != 0.0):
                x0 = x0.copy()
                o = prob.state_offset
                for j in range(3):
                    x0[o + j::STATE_DIM] -= delta[j]
        return x0

    def _store(self, prob: NLPProblem, res: Result, P: np.ndarray, mem: dict[_Role, _Warm],
               key: _Role, index: int | None) -> None:
        """Keep a successful solution, shifted one step along the time axis, as next warm start."""
        assert res.w is not None and res.lam_w is not None and res.lam_g is not None
        mem[key] = _Warm.shifted(prob, (res.w, res.lam_w, res.lam_g), P)
        if index is not None:
            self._solutions[index] = res.w

    @staticmethod
    def _keep_shifted(prob: NLPProblem, plan: tuple[np.ndarray, np.ndarray, np.ndarray],
                      P: np.ndarray, mem: dict[_Role, _Warm], key: _Role) -> None:
        """After a failure keep the previous plan, shifted once more, aligned in time (after an
        interrupted step: the plan, not the interrupted iterate, which did not converge)."""
        if key in mem:
            mem[key] = _Warm.shifted(prob, plan, P, mem[key].solved)

    @staticmethod
    def _keep_interrupted(prob: NLPProblem, res: Result,
                          plan: tuple[np.ndarray, np.ndarray, np.ndarray], P: np.ndarray,
                          mem: dict[_Role, _Warm], key: _Role) -> None:
        """A stepped SQP stopped by the deadline: the next step iterates on from its iterate
        (shifted), the plan stays the previous one (shifted once more)."""
        assert res.w is not None and res.lam_w is not None and res.lam_g is not None
        mem[key] = _Warm.shifted(prob, (res.w, res.lam_w, res.lam_g), P, plan=plan)

    @staticmethod
    def _keep_iterate(prob: NLPProblem, res: Result, P: np.ndarray, mem: dict[_Role, _Warm],
                      key: _Role) -> None:
        """After a failed cold start keep the solver's last iterate (shifted) as the next guess,
        so that the next step does not start from scratch again; it is never applied."""
        if res.w is None or not np.all(np.isfinite(res.w)):
            return
        lam_w = res.lam_w if res.lam_w is not None and np.all(np.isfinite(res.lam_w)) else None
        lam_g = res.lam_g if res.lam_g is not None and np.all(np.isfinite(res.lam_g)) else None
        w = np.clip(res.w, prob.lbw, prob.ubw)
        mem[key] = _Warm.shifted(prob, (w, np.zeros(prob.n_w) if lam_w is None else lam_w,
                                        np.zeros(prob.n_g) if lam_g is None else lam_g), P,
                                 solved=False)

    def _solve(self, prob: NLPProblem, P: np.ndarray,
               guess: tuple[np.ndarray, np.ndarray, np.ndarray], state: RTIState | None = None
               ) -> Result:
        """One solver call; never raises. ``state``: a real-time iteration's prepared state
        (its feedback; the preparation first, at these parameters, when it was not prepared
        from this guess)."""
        t0 = time.perf_counter()
        try:
            if state is not None:
                if not state.prepared_for(*guess):  # prepared now, at the measured parameters
                    state.prepare(guess[0], guess[1], guess[2], np.concatenate([P, prob.theta]))
                out = state.feedback(P, prob.theta)
                elapsed = time.perf_counter() - t0
                stats = state.stats()
            else:
                step = prob.step
                if isinstance(step, (StepCall, GeneratedStep, RTIStep)):  # the buffered fast paths
                    out = step.numpy(guess[0], P, guess[1], guess[2])
                else:
                    out = step(guess[0], P, guess[1], guess[2]).full().ravel()
                elapsed = time.perf_counter() - t0
                stats = prob.step.stats()
        except Exception as exc:  # noqa: BLE001 - never raise mid-episode
            logger.warning("NMPC solver raised %s", exc)
            return Result(f"exception: {exc}", False, None, None, None, time.perf_counter() - t0, 0,
                          steps=[prob.settings.solver.name])
        n_w, n_g = prob.n_w, prob.n_g
        status = str(stats.get("return_status", "unknown"))
        finite = math.isfinite(float(np.add.reduce(out)))
        success = bool(stats.get("success", False)) and finite
        w, lam_w, lam_g = out[:n_w], out[n_w:2 * n_w], out[2 * n_w:2 * n_w + n_g]
        mode = prob.settings.solver.mode  # its verdict on its own call (controllers.modes)
        success, status, w, lam_w, lam_g = mode.judge(prob, P, w, lam_w, lam_g, status, success, finite,
                                                      self._clear_inactive)
        return Result(status, success, w, lam_w, lam_g, elapsed, int(stats.get("iter_count", 0)),
                      max(0.0, float(out[-1]) - self._d_safe) if prob.soft else None,
                      out_of_time=IPOPTMode.out_of_time(status), finite=finite, steps=[mode.name])


class OffsetFreeNMPCPolicy(NMPCPolicy):
    """:class:`NMPCPolicy` with a disturbance estimator (the per-step procedure is in the docstring
    of :mod:`controllers.offset_free`; module doc here: the applied-torque formulation).

    ``estimator``: :class:`~controllers.estimator.EstimatorSettings`, a mapping of its fields, or
    None for the defaults. The estimator uses the prediction model's parameters
    (``settings.params``: nominal mass, inertia and torque limit).
    """

    def __init__(self, settings: NMPCSettings, obs_horizon: int | None = None, compensated_delay: int = 0,
                 estimator: EstimatorSettings | Mapping[str, Any] | None = None, *,
                 input_delay: int | None = None) -> None:
        self.estimator = DisturbanceEstimator(settings.params, estimator)
        self._last: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # per index: (torque, shift)
        super().__init__(settings, obs_horizon=obs_horizon, compensated_delay=compensated_delay,
                         input_delay=input_delay)

    def reset(self, index: int | None = None) -> None:
        """Forget the warm start, the pending inputs and the disturbance estimate of one env
        index, or of all."""
        with self._lock:
            super().reset(index)
            self.estimator.reset(index)
            if index is None:
                self._last.clear()
            else:
                self._last.pop(int(index), None)

    def disturbance(self, index: int = 0) -> np.ndarray:
        """The current disturbance estimate [d_r, d_l] (N·m) of env ``index``."""
        return self.estimator.disturbance(index)

    def _act(self, obs: np.ndarray, index: int) -> tuple[np.ndarray, PolicyInfo]:
        theta, v, omega, rows = decode_global(obs, 2)
        measured = np.array([-rows[0, 0], -rows[0, 1], theta, v, omega])
        last = self._last.pop(index, None)
        if last is not None:
            self.estimator.predict(index, *last)
        d_hat = self.estimator.update(index, measured)
        # the torque the wheels get from the controller over this sample
        head = self._pending_inputs(index)[0].copy() if self.compensated_delay else None
        self.torque_offset = d_hat
        try:
            tau, info = super()._act(obs, index)
        finally:
            self.torque_offset = np.zeros(2)
        if head is None:
            # the env applies the action as float32 in [-1, 1] times the limit (as predict sends it)
            lim = self._limit
            head = np.array([float(np.float32(min(max(float(t) / lim, -1.0), 1.0))) * lim for t in tau])
        shift = np.asarray(rows[1, :2] - rows[0, :2], dtype=np.float64)
        if np.all(np.isfinite(shift)) and np.all(np.isfinite(head)):
            self._last[index] = (head, shift)
        info["disturbance"] = [float(d_hat[0]), float(d_hat[1])]  # type: ignore[typeddict-unknown-key]
        return tau, info
