"""Wrappers for any corridor env: the training reward and the training contact cost.

* :class:`LogCostReward`: reward ``-log(1 + stage_cost)`` from ``info["stage_cost"]``.
* :class:`ContactCost`: ``info["contact_cost"]`` = 1 on a sample with the centre past the wall
  clearance or the body through a wall (``info["collision"] or info["body_collision"]``), else 0;
  an episode that the training distribution ends off the path adds its remaining samples (as
  ``info["cost"]`` does), so leaving never lowers an episode's contact cost. The env's own
  ``info["cost"]`` (the corridor indicator, safety-gymnasium style) keeps its meaning.

``RandomTrackingEnv`` moved to :mod:`corridor_env.training_distribution`; importing it from here
still works for one release, with a ``DeprecationWarning``.
"""

from __future__ import annotations

from typing import Any, SupportsFloat

import gymnasium as gym

from corridor_env.deprecation import register, warn_renamed
from corridor_env.training_distribution import log_cost_reward

#: Key of the contact cost that :class:`ContactCost` adds to ``info``.
CONTACT_COST_KEY = "contact_cost"


class LogCostReward(gym.Wrapper):
    """Reward ``-log(1 + stage_cost)`` from ``info["stage_cost"]`` on any corridor env (the same
    reward as ``RandomTrackingEnv(reward="log_cost")``)."""

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, _, terminated, truncated, info = self.env.step(action)
        return obs, log_cost_reward(info["stage_cost"]), terminated, truncated, info


def contact_cost(info: dict[str, Any]) -> float:
    """The contact cost of one step's ``info`` (see the module docstring)."""
    cost = 1.0 if (info.get("collision") or info.get("body_collision")) else 0.0
    return cost + float(info.get("remaining_samples", 0))


class ContactCost(gym.Wrapper):
    """Adds ``info["contact_cost"]`` (wall or body contact, see the module docstring)."""

    def step(self, action: Any) -> tuple[Any, SupportsFloat, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        info[CONTACT_COST_KEY] = contact_cost(info)
        return obs, reward, terminated, truncated, info


for _name in ("RandomTrackingEnv", "RANDOM_ENV_ID", "VALIDATION_SEED"):
    register("corridor_env.wrappers", _name, f"corridor_env.training_distribution.{_name}")


def __getattr__(name: str) -> Any:
    if name in ("RandomTrackingEnv", "RANDOM_ENV_ID", "VALIDATION_SEED"):
        warn_renamed("corridor_env.wrappers", name, f"corridor_env.training_distribution.{name}")
        from corridor_env import training_distribution

        return getattr(training_distribution, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
