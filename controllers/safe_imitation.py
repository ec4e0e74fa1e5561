"""The safety-augmented imitation policy: a network's whole input sequence, checked, with fallbacks.

After Hose, Köhler, Zeilinger, Trimpe (2023), "Approximate non-linear MPC with safety-augmented
neural networks". The network of an :class:`controllers.imitation.ILPolicy` predicts the NMPC's
input sequence (N_p x 2 torques). Every step of env ``index``:

1. no previous plan (the first step of an episode, or the last step applied no plan): the NMPC
   solves (``fallback_source="nmpc"``, status ``nmpc: ... (no previous plan)``); a safe plan is
   needed to start from, as in Hose et al.;
2. otherwise the previous plan is shifted one step (last input repeated) and evaluated at the
   measured state; the network's sequence is checked by :class:`controllers.plan_check.PlanChecker`
   (torques within the limits, corridor excess never growing, cost at most the shifted plan's) and
   applied when it passes (status ``network``, no fallback);
3. else the shifted previous plan is applied when it passes the same check without the cost
   condition (``fallback_source="previous_plan"``);
4. else the NMPC solves (``fallback_source="nmpc"``; its own fallback chain covers a failed solve).

The plan applied (the accepted sequence, the shifted plan, or the NMPC's
``predicted_inputs()``) is the next step's previous plan. The NMPC is the registry's
``nmpc_<variant>`` with N_p = the network's ``plan_steps``; it keeps its own warm start from the last
step it solved, shifted once per call, so after steps the network or the previous plan acted it is
stale: only a first guess for the optimiser (an IPOPT retry follows a failed SQP step, as always).

:meth:`SafeILPolicy.stats` counts the steps per source and the rejections per reason, and the wall
time per ``predict`` (network, checks and any NMPC solve); ``last_info`` is the
:class:`controllers.base.PolicyInfo` of each step.
"""

from __future__ import annotations

import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from controllers.base import PolicyInfo, as_batch, policy_info, unbatch
from controllers.imitation import ILPolicy
from controllers.nmpc import NMPCPolicy
from controllers.plan_check import PlanCheck, PlanChecker, shift_plan
from corridor_env.dynamics import ACTION_DIM, STATE_DIM
from corridor_env.observation import ROW_SIZE

__all__ = ["SOURCES", "SafeILPolicy"]

#: Where an action comes from (``stats()["counts"]``): the network, the shifted previous plan, the
#: NMPC, or zero torque for a non-finite observation.
SOURCES = ("network", "previous_plan", "nmpc", "zero")


class SafeILPolicy:
    """The safety-augmented imitation policy (module doc) with the controllers' ``predict`` API;
    it acts on global-frame observations (the NMPC's)."""

    def __init__(self, il: ILPolicy, nmpc: NMPCPolicy, checker: PlanChecker | None = None) -> None:
        if nmpc.compensated_delay:
            raise ValueError(f"nmpc: the plan check predicts without dead time, got compensated_delay="
                             f"{nmpc.compensated_delay}")
        if il.plan_steps != nmpc.settings.prediction_horizon:
            raise ValueError(f"nmpc: prediction_horizon {nmpc.settings.prediction_horizon} differs from "
                             f"the network's plan_steps {il.plan_steps}")
        if nmpc.obs_horizon < il.horizon:
            raise ValueError(f"nmpc: the env previews {nmpc.obs_horizon} steps, the network needs "
                             f"{il.horizon}")
        self.il = il
        self.nmpc = nmpc
        self.checker = PlanChecker.from_nmpc(nmpc) if checker is None else checker
        self.limit = float(nmpc.settings.params.torque_limit)
        self.obs_dim = nmpc.obs_dim
        il.input_layout = ("global", nmpc.obs_horizon, self.limit)
        self._plans: dict[int, np.ndarray] = {}
        self.last_info: PolicyInfo | list[PolicyInfo] | dict[str, Any] = {}
        #: The last step's verdicts (``"network"``, ``"previous_plan"``) per env index.
        self.last_checks: dict[int, dict[str, PlanCheck]] = {}
        self.reset_stats()

    @classmethod
    def from_env(cls, env: Any, model: str | Path = "il_nmpc_improved", *, seed: int | None = None,
                 variant: str | None = None, torque_tolerance: float = 0.01,
                 slack_tolerance: float = 1e-6, **nmpc_overrides: Any) -> SafeILPolicy:
        """The imitation model ``model`` (a name or a directory, as :meth:`ILPolicy.load`) with
        the NMPC of its expert (``variant``: default the model's expert variant) on ``env``
        (``obs_frame="global"``); ``torque_tolerance`` and ``slack_tolerance`` go to the
        :class:`PlanChecker`, other keywords to :meth:`NMPCPolicy.from_env`."""
        il = ILPolicy.from_env(env, model, seed=seed)
        if variant is None:
            variant = str(il.meta.get("expert", "nmpc_improved")).removeprefix("nmpc_")
        if nmpc_overrides.get("compensated_delay", nmpc_overrides.get("input_delay")):
            raise ValueError("compensated_delay: the plan check predicts without dead time")
        if "horizon" not in nmpc_overrides:  # (the deprecated name, renamed by NMPCPolicy.from_env)
            nmpc_overrides.setdefault("prediction_horizon", il.plan_steps)
        nmpc = NMPCPolicy.from_env(env, variant=variant, **nmpc_overrides)
        checker = PlanChecker.from_nmpc(nmpc, torque_tolerance=torque_tolerance,
                                        slack_tolerance=slack_tolerance)
        return cls(il, nmpc, checker)

    # ------------------------------------------------------------------ counting
    def reset_stats(self) -> None:
        """Start counting afresh (:meth:`stats`)."""
        self.counts: Counter[str] = Counter({s: 0 for s in SOURCES})
        self.rejections: Counter[str] = Counter()
        self._time_total = 0.0
        self._time_max = 0.0

    def stats(self) -> dict[str, Any]:
        """Steps per source, the fallback rate (share of steps not acted by the network), the
        network's rejections per reason, and the mean and largest wall time per step (ms) since
        :meth:`reset_stats`."""
        steps = int(sum(self.counts.values()))
        return {
            "steps": steps, "counts": dict(self.counts), "rejections": dict(self.rejections),
            "fallback_rate": (steps - self.counts["network"]) / steps if steps else float("nan"),
            "mean_ms": 1e3 * self._time_total / steps if steps else float("nan"),
            "max_ms": 1e3 * self._time_max,
        }

    # ------------------------------------------------------------------ SB3 API
    def reset(self, index: int | None = None) -> None:
        """Forget the previous plan and the NMPC's warm start of one env index, or of all (then
        also ``last_info``)."""
        if index is None:
            self._plans.clear()
            self.last_checks.clear()
            self.last_info = {}
        else:
            self._plans.pop(int(index), None)
            self.last_checks.pop(int(index), None)
        self.nmpc.reset(index)

    def predict(self, observation: Any, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Normalised torques (float32 in [-1, 1]) for one global-frame observation or a batch."""
        t0 = time.perf_counter()
        batch, single = as_batch(observation, self.obs_dim, remedy="SafeILPolicy.from_env(env)")
        n = len(batch)
        starts = None if episode_start is None else np.asarray(episode_start, dtype=bool).reshape(-1)
        if starts is not None and starts.size not in (1, n):
            raise ValueError(f"episode_start must have 1 or {n} entries, got {starts.size}")
        finite = np.isfinite(batch).all(axis=1)
        plans = np.full((n, self.il.plan_steps, ACTION_DIM), np.nan)
        if finite.any():
            plans[finite] = self.il.predict_plan(batch[finite])
        shared = (time.perf_counter() - t0) / n  # conversion and forward pass, per row
        actions = np.zeros((n, ACTION_DIM), dtype=np.float32)
        infos: list[PolicyInfo] = []
        for i in range(n):
            t1 = time.perf_counter()
            if starts is not None and starts[i if starts.size == n else 0]:
                self.reset(i)
            tau, source, info = self._act(batch[i], plans[i], i, bool(finite[i]))
            actions[i] = np.clip(tau / self.limit, -1.0, 1.0)
            elapsed = shared + time.perf_counter() - t1
            info["solve_time_s"] = elapsed
            self.counts[source] += 1
            self._time_total += elapsed
            self._time_max = max(self._time_max, elapsed)
            infos.append(info)
        action, self.last_info = unbatch(actions, infos, single)
        return action, state

    # ------------------------------------------------------------------ internals
    def _act(self, obs: np.ndarray, candidate: np.ndarray, index: int, finite: bool
             ) -> tuple[np.ndarray, str, PolicyInfo]:
        if not finite:
            self._plans.pop(index, None)
            self.nmpc.reset(index)
            return np.zeros(ACTION_DIM), "zero", policy_info("invalid_observation", False, 0.0, 0, "zero")
        P = self.checker.parameters(obs)
        previous = self._plans.get(index)
        if previous is None:
            return self._nmpc(P, index, "no previous plan")
        shifted = self.checker.check(P, shift_plan(previous))
        reference = shifted.cost if np.isfinite(shifted.cost) else None
        net = self.checker.check(P, candidate, reference)
        self.last_checks[index] = {"network": net, "previous_plan": shifted}
        if net.ok:
            self._plans[index] = net.inputs
            status = "network (clipped)" if net.clipped else "network"
            return net.inputs[0], "network", policy_info(status, True, 0.0, 0, None, net.slack_max)
        self.rejections[net.reason] += 1
        if shifted.ok:
            self._plans[index] = shifted.inputs
            return shifted.inputs[0], "previous_plan", policy_info(
                f"previous_plan (network: {net.reason})", False, 0.0, 0, "previous_plan", shifted.slack_max)
        return self._nmpc(P, index, f"network: {net.reason}, previous plan: {shifted.reason}")

    def _nmpc(self, P: np.ndarray, index: int, why: str) -> tuple[np.ndarray, str, PolicyInfo]:
        rows = P[STATE_DIM:].reshape(-1, ROW_SIZE)
        tau, info = self.nmpc.solve_global(P[:STATE_DIM], rows[:, :STATE_DIM], rows[:, STATE_DIM:], index)
        plan = self.nmpc.predicted_inputs(index)
        if plan is None:
            self._plans.pop(index, None)
        else:
            self._plans[index] = plan
        self.last_checks.pop(index, None)
        inner = f"{info['status']}" + (f"; {info['fallback_source']}" if info["fallback"] else "")
        out = policy_info(f"nmpc: {inner} ({why})", info["success"], 0.0, info["iterations"], "nmpc",
                          info["slack_max"], info["deadline_missed"])
        return np.asarray(tau, dtype=np.float64), "nmpc", out
