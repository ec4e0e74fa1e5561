"""PPO-Lagrangian on stable-baselines3: PPO with the constraint cost ``info["cost"]`` as a Lagrangian
penalty on the reward.

The constrained problem is ``max_pi J_r(pi)  s.t.  J_c(pi) <= d`` with ``J_c`` the expected episode
cost (here: the number of samples with the centre outside the corridor, the env's safety-gymnasium
``cost``) and ``d`` the budget ``cost_limit``. Its Lagrangian ``J_r - lambda (J_c - d)`` is optimised
by alternating

* a primal step: PPO on the shaped reward ``r_t - lambda * c_t`` (the "reward-shaping" form of
  the Lagrangian; it is the same objective as combining a reward and a cost advantage,
  ``A_r - lambda A_c``, but with one critic for the shaped return instead of two critics);
* a dual step after every rollout: projected gradient ascent on the multiplier with the mean cost
  of the episodes that ended in that rollout,
  ``lambda <- clip(lambda + lagrange_lr * (mean_episode_cost - cost_limit), 0, lagrange_max)``,
  as the safety-gym PPO-Lagrangian baselines do (Ray, Achiam & Amodei 2019) with plain SGD on
  ``lambda`` instead of their softplus/Adam parametrisation.

Implementation: a :class:`CostShaping` vec-env wrapper is inserted directly above the base vec env
(below ``VecNormalize``, so normalisation sees the shaped reward) when learning starts; the
``Monitor`` inside still records the unshaped reward. The multiplier is saved with the model
(``lagrange``) and logged as ``lagrange/lambda`` and ``lagrange/ep_cost``.
"""

from __future__ import annotations

import logging
import math
from typing import Any

import numpy as np
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

logger = logging.getLogger(__name__)


def dual_update(lagrange: float, mean_cost: float, cost_limit: float, lr: float,
                lagrange_max: float = math.inf) -> float:
    """One projected dual-ascent step ``clip(lambda + lr * (mean_cost - cost_limit), 0, max)``."""
    return float(min(max(lagrange + lr * (mean_cost - cost_limit), 0.0), lagrange_max))


class CostShaping(VecEnvWrapper):
    """Reward ``r - lambda * info[cost_key]`` with ``lambda`` read from ``owner.lagrange`` each step;
    completed episode costs are appended to ``owner.episode_costs``."""

    def __init__(self, venv: VecEnv, owner: PPOLagrangian) -> None:
        super().__init__(venv)
        self.owner = owner
        self._ep_cost = np.zeros(self.num_envs)

    def reset(self) -> Any:
        self._ep_cost[:] = 0.0
        return self.venv.reset()

    def step_wait(self) -> Any:
        obs, rewards, dones, infos = self.venv.step_wait()
        cost = np.array([float(i.get(self.owner.cost_key, 0.0)) for i in infos])
        self._ep_cost += cost
        for j in np.flatnonzero(dones):
            self.owner.episode_costs.append(float(self._ep_cost[j]))
            self._ep_cost[j] = 0.0
        return obs, rewards - self.owner.lagrange * cost.astype(rewards.dtype), dones, infos


class PPOLagrangian(PPO):
    """PPO with a Lagrange multiplier on the episode cost (see the module docstring).

    :param cost_limit: budget ``d`` on the expected episode cost.
    :param lagrange_lr: dual step size (multiplier units per unit of episode cost, per rollout).
    :param lagrange_init: initial multiplier.
    :param lagrange_max: upper bound of the multiplier (keeps the shaped reward bounded).
    :param cost_key: key of the per-step cost in ``info``.
    Other arguments are PPO's.
    """

    def __init__(self, policy: Any, env: Any, *, cost_limit: float = 5.0, lagrange_lr: float = 0.01,
                 lagrange_init: float = 0.0, lagrange_max: float = 100.0, cost_key: str = "cost",
                 **kwargs: Any) -> None:
        for name, value in (("cost_limit", cost_limit), ("lagrange_lr", lagrange_lr),
                            ("lagrange_init", lagrange_init), ("lagrange_max", lagrange_max)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value < 0:
                raise ValueError(f"{name} must be a finite non-negative number, got {value!r}")
        if not isinstance(cost_key, str):
            raise TypeError(f"cost_key must be a str, got {type(cost_key).__name__}")
        self.cost_limit = float(cost_limit)
        self.lagrange_lr = float(lagrange_lr)
        self.lagrange_max = float(lagrange_max)
        self.lagrange = min(float(lagrange_init), self.lagrange_max)
        self.cost_key = cost_key
        self.episode_costs: list[float] = []
        self.lagrange_history: list[tuple[int, float, float]] = []
        super().__init__(policy, env, **kwargs)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "episode_costs"]

    def _install_shaping(self) -> None:
        """Insert :class:`CostShaping` directly above the base vec env (idempotent)."""
        if self.env is None:
            return
        outer: Any = None
        node: Any = self.env
        while isinstance(node, VecEnvWrapper):
            if isinstance(node, CostShaping):
                node.owner = self
                return
            outer, node = node, node.venv
        shaped = CostShaping(node, self)
        if outer is None:
            self.env = shaped
        else:
            outer.venv = shaped

    def _setup_learn(self, *args: Any, **kwargs: Any) -> Any:
        self._install_shaping()
        return super()._setup_learn(*args, **kwargs)

    def collect_rollouts(self, env: Any, callback: Any, rollout_buffer: Any, n_rollout_steps: int) -> bool:
        """PPO's rollout on the shaped reward, then one dual step on the episodes that ended."""
        self.episode_costs = []
        ok = super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        if self.episode_costs:
            mean_cost = float(np.mean(self.episode_costs))
            self.lagrange = dual_update(self.lagrange, mean_cost, self.cost_limit, self.lagrange_lr,
                                        self.lagrange_max)
            self.lagrange_history.append((int(self.num_timesteps), mean_cost, self.lagrange))
            self.logger.record("lagrange/ep_cost", mean_cost)
        self.logger.record("lagrange/lambda", self.lagrange)
        return ok
