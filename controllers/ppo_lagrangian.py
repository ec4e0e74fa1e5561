"""PPO-Lagrangian (PPOLag) on stable-baselines3, in the standard form of OmniSafe's ``PPOLag``.

The constrained problem is ``max_pi J_r(pi)  s.t.  J_c(pi) <= d``: ``J_c`` the expected episode
cost (``info[cost_key]``; the project trains on :class:`corridor_env.wrappers.ContactCost`, wall or
body contact) and ``d`` the budget ``cost_limit``. As OmniSafe 0.5's ``PPOLag``:

* a **cost critic** ``V_c`` of its own (an MLP like the value head, its own Adam optimiser), fitted to
  the discounted cost returns, and GAE cost advantages ``A_c`` (same gamma and lambda as the reward);
* the **penalised advantage** ``(A_r - lambda A_c) / (1 + lambda)`` in PPO's clipped surrogate, with
  ``A_r`` standardised and ``A_c`` centred over the rollout (OmniSafe's buffer does the same;
  ``cost_advantage="standardise"`` also divides ``A_c`` by its standard deviation where that
  exceeds 1, one cost unit: a cost whose per-step values span hundreds, such as a termination
  charged its remaining samples, then does not swamp the reward's unit-scale advantage, and a
  rollout with almost no cost is not scaled up to unit size from its critic's noise);
* the **multiplier** ``lambda >= 0`` updated once per rollout, *before* the policy update, by its
  own Adam optimiser on the loss ``-lambda (J_c - d)`` (``J_c`` the mean cost of the episodes that
  ended in the rollout), then clamped at 0 (and at ``lagrange_max``). Its step size
  ``lagrange_lr`` is constant: the policy's learning rate may decay, but only to
  ``lr_floor`` times its initial value, so the two time scales never collapse.

The multiplier and the cost critic are saved with the model; ``lagrange/lambda``,
``lagrange/ep_cost`` and ``train/cost_value_loss`` are logged.
"""

from __future__ import annotations

import logging
import math
from collections import deque
from typing import Any

import numpy as np
import torch as th
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper

logger = logging.getLogger(__name__)


class CostRecorder(VecEnvWrapper):
    """Records ``info[cost_key]`` per step and env, the finished episodes' costs and the timeouts'
    terminal observations (for the cost critic's bootstrap), for :class:`PPOLagrangian`."""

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
        truncated = {}
        for j in np.flatnonzero(dones):
            self.owner.episode_costs.append(float(self._ep_cost[j]))
            self._ep_cost[j] = 0.0
            terminal = infos[j].get("terminal_observation")
            if infos[j].get("TimeLimit.truncated", False) and terminal is not None:
                truncated[int(j)] = np.asarray(terminal)
        self.owner._record_step(cost, truncated)
        return obs, rewards, dones, infos


def _mlp(n_in: int, hidden: tuple[int, ...]) -> th.nn.Module:
    layers: list[th.nn.Module] = []
    for h in hidden:
        layers += [th.nn.Linear(n_in, h), th.nn.Tanh()]
        n_in = h
    layers.append(th.nn.Linear(n_in, 1))
    return th.nn.Sequential(*layers)


#: How the cost advantage enters the penalised advantage: centred only (OmniSafe) or standardised.
COST_ADVANTAGES = ("centre", "standardise")


def _check_cost_advantage(value: Any) -> None:
    if value not in COST_ADVANTAGES:
        raise ValueError(f"cost_advantage must be one of {COST_ADVANTAGES}, got {value!r}")


class PPOLagrangian(PPO):
    """PPO with a cost critic and a Lagrange multiplier on the episode cost (module docstring).

    Arguments beyond PPO's: ``cost_limit`` (budget ``d``), ``lagrange_init``, ``lagrange_lr`` (the
    multiplier's Adam step), ``lagrange_max``, ``cost_key`` (key of the per-step cost in ``info``),
    ``cost_net_arch`` (hidden layers of the cost critic), ``lr_floor`` (the policy's learning-rate
    schedule is floored at ``lr_floor`` times its initial value), ``cost_advantage`` (``"centre"``,
    OmniSafe's default, or ``"standardise"``).
    """

    def __init__(self, policy: Any, env: Any, *, cost_limit: float = 25.0, lagrange_init: float = 0.001,
                 lagrange_lr: float = 0.035, lagrange_max: float = 100.0, cost_key: str = "contact_cost",
                 cost_net_arch: tuple[int, ...] | list[int] = (64, 64), lr_floor: float = 0.1,
                 cost_advantage: str = "centre", _init_setup_model: bool = True, **kwargs: Any) -> None:
        for name, value in (("cost_limit", cost_limit), ("lagrange_init", lagrange_init),
                            ("lagrange_lr", lagrange_lr), ("lagrange_max", lagrange_max),
                            ("lr_floor", lr_floor)):
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                    or value < 0:
                raise ValueError(f"{name} must be a finite non-negative number, got {value!r}")
        if not 0.0 <= lr_floor <= 1.0:
            raise ValueError(f"lr_floor must be in [0, 1], got {lr_floor!r}")
        if not isinstance(cost_key, str) or not cost_key:
            raise ValueError(f"cost_key must be a non-empty str, got {cost_key!r}")
        _check_cost_advantage(cost_advantage)
        arch = tuple(int(h) for h in cost_net_arch)
        if not arch or any(h < 1 for h in arch):
            raise ValueError(f"cost_net_arch must be positive layer sizes, got {cost_net_arch!r}")
        self.cost_limit = float(cost_limit)
        self.lagrange_lr = float(lagrange_lr)
        self.lagrange_max = float(lagrange_max)
        self.lagrange = min(float(lagrange_init), self.lagrange_max)
        self.cost_key = cost_key
        self.cost_net_arch = arch
        self.lr_floor = float(lr_floor)
        self.cost_advantage = cost_advantage
        self.episode_costs: list[float] = []
        self.lagrange_history: list[tuple[int, float, float]] = []
        self._step_costs: list[np.ndarray] = []
        self._step_truncated: list[dict[int, np.ndarray]] = []
        self._recent_costs: deque[float] = deque(maxlen=100)
        kwargs["normalize_advantage"] = False          # the penalised advantage is normalised here
        super().__init__(policy, env, _init_setup_model=_init_setup_model, **kwargs)

    # ------------------------------------------------------------------ model
    def _setup_model(self) -> None:
        super()._setup_model()
        base = self.lr_schedule
        floor = self.lr_floor * float(base(1.0))
        self.lr_schedule = _FlooredSchedule(base, floor)
        n_obs = int(np.prod(self.observation_space.shape))
        self.cost_critic = _mlp(n_obs, self.cost_net_arch).to(self.device)
        self.cost_optimizer = th.optim.Adam(self.cost_critic.parameters(), lr=float(base(1.0)))
        self._lagrange_param = th.nn.Parameter(th.tensor(float(self.lagrange)))
        self.lagrange_optimizer = th.optim.Adam([self._lagrange_param], lr=self.lagrange_lr)

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return [*state_dicts, "cost_critic", "cost_optimizer", "lagrange_optimizer"], variables

    def set_parameters(self, load_path_or_dict: Any, exact_match: bool = True, device: Any = "auto") -> None:
        """SB3's, but a model saved before the cost critic existed (policy parameters only) loads
        too: its cost critic and multiplier optimiser keep their fresh initialisation."""
        if isinstance(load_path_or_dict, dict) and "cost_critic" not in load_path_or_dict:
            exact_match = False
        super().set_parameters(load_path_or_dict, exact_match=exact_match, device=device)

    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), "episode_costs", "_step_costs", "_step_truncated",
                "_recent_costs", "cost_critic", "cost_optimizer", "lagrange_optimizer", "_lagrange_param"]

    def _install_recorder(self) -> None:
        """Insert :class:`CostRecorder` directly above the base vec env (idempotent)."""
        if self.env is None:
            return
        outer: Any = None
        node: Any = self.env
        while isinstance(node, VecEnvWrapper):
            if isinstance(node, CostRecorder):
                node.owner = self
                return
            outer, node = node, node.venv
        rec = CostRecorder(node, self)
        if outer is None:
            self.env = rec
        else:
            outer.venv = rec

    def _setup_learn(self, *args: Any, **kwargs: Any) -> Any:
        self._install_recorder()
        return super()._setup_learn(*args, **kwargs)

    def _record_step(self, cost: np.ndarray, truncated: dict[int, np.ndarray]) -> None:
        self._step_costs.append(cost.astype(np.float32))
        self._step_truncated.append(truncated)

    # ------------------------------------------------------------------ multiplier
    def update_lagrange(self, mean_cost: float) -> float:
        """One Adam step of the multiplier on ``-lambda (J_c - d)``, clamped to ``[0, lagrange_max]``."""
        self._lagrange_param.data.fill_(float(self.lagrange))
        self.lagrange_optimizer.zero_grad()
        loss = -self._lagrange_param * (float(mean_cost) - self.cost_limit)
        loss.backward()
        self.lagrange_optimizer.step()
        self._lagrange_param.data.clamp_(0.0, self.lagrange_max)
        self.lagrange = float(self._lagrange_param.item())
        return self.lagrange

    # ------------------------------------------------------------------ rollouts
    def _cost_values(self, obs: np.ndarray) -> np.ndarray:
        with th.no_grad():
            t = th.as_tensor(obs.reshape(len(obs), -1), dtype=th.float32, device=self.device)
            return self.cost_critic(t).cpu().numpy().ravel()

    def collect_rollouts(self, env: Any, callback: Any, rollout_buffer: Any, n_rollout_steps: int) -> bool:
        """PPO's rollout, then: multiplier step, cost GAE and the penalised advantage."""
        self.episode_costs = []
        self._step_costs, self._step_truncated = [], []
        ok = super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)
        if not ok or len(self._step_costs) != rollout_buffer.buffer_size:
            return ok
        self._recent_costs.extend(self.episode_costs)
        if self.episode_costs:
            mean_cost = float(np.mean(self.episode_costs))
            self.update_lagrange(mean_cost)
            self.lagrange_history.append((int(self.num_timesteps), mean_cost, self.lagrange))
            self.logger.record("lagrange/ep_cost", mean_cost)
        self.logger.record("lagrange/lambda", self.lagrange)
        self._cost_advantages(rollout_buffer)
        return ok

    def _cost_advantages(self, buf: Any) -> None:
        n, m = buf.buffer_size, buf.n_envs
        obs = buf.observations.reshape(n * m, -1)
        values = self._cost_values(obs).reshape(n, m)
        costs = np.stack(self._step_costs)                      # (n, m)
        vecnorm = self.get_vec_normalize_env()
        for step, truncated in enumerate(self._step_truncated):
            for j, terminal in truncated.items():               # bootstrap at time limits (as SB3)
                t_obs = vecnorm.normalize_obs(terminal) if vecnorm is not None else terminal
                costs[step, j] += self.gamma * float(self._cost_values(np.asarray(t_obs)[None])[0])
        last_values = self._cost_values(np.asarray(self._last_obs)).reshape(m)
        last_dones = np.asarray(self._last_episode_starts, dtype=np.float32)
        adv = np.zeros((n, m), dtype=np.float32)
        gae = np.zeros(m, dtype=np.float32)
        for step in reversed(range(n)):
            if step == n - 1:
                non_terminal, next_values = 1.0 - last_dones, last_values
            else:
                non_terminal, next_values = 1.0 - buf.episode_starts[step + 1], values[step + 1]
            delta = costs[step] + self.gamma * next_values * non_terminal - values[step]
            gae = delta + self.gamma * self.gae_lambda * non_terminal * gae
            adv[step] = gae
        self._cost_advantages_raw = adv
        self._cost_returns = (adv + values).astype(np.float32)
        a_r = buf.advantages
        a_r = (a_r - a_r.mean()) / (a_r.std() + 1e-8)
        a_c = adv - adv.mean()
        _check_cost_advantage(self.cost_advantage)  # load(..., cost_advantage=...) sets it unchecked
        if self.cost_advantage == "standardise":
            a_c = a_c / max(float(a_c.std()), 1.0)
        buf.advantages = ((a_r - self.lagrange * a_c) / (1.0 + self.lagrange)).astype(np.float32)

    # ------------------------------------------------------------------ training
    def train(self) -> None:
        """PPO's update on the penalised advantage, then the cost critic's epochs."""
        super().train()
        buf = self.rollout_buffer
        obs = th.as_tensor(buf.observations.reshape(buf.buffer_size * buf.n_envs, -1), dtype=th.float32,
                           device=self.device)
        target = th.as_tensor(self._cost_returns.reshape(-1), dtype=th.float32, device=self.device)
        for group in self.cost_optimizer.param_groups:
            group["lr"] = self.lr_schedule(self._current_progress_remaining)
        losses = []
        n = len(obs)
        for _ in range(self.n_epochs):
            perm = th.randperm(n, device=self.device)
            for start in range(0, n, self.batch_size):
                idx = perm[start:start + self.batch_size]
                loss = th.nn.functional.mse_loss(self.cost_critic(obs[idx]).squeeze(-1), target[idx])
                self.cost_optimizer.zero_grad()
                loss.backward()
                th.nn.utils.clip_grad_norm_(self.cost_critic.parameters(), self.max_grad_norm)
                self.cost_optimizer.step()
                losses.append(loss.item())
        self.logger.record("train/cost_value_loss", float(np.mean(losses)))


class _FlooredSchedule:
    """``max(floor, schedule(progress_remaining))`` (picklable)."""

    def __init__(self, schedule: Any, floor: float) -> None:
        self.schedule = schedule
        self.floor = float(floor)

    def __call__(self, progress_remaining: float) -> float:
        return max(self.floor, float(self.schedule(progress_remaining)))
