"""Moved: PPO-Lagrangian lives in :mod:`controllers.ppo_lagrangian` (this alias warns, one release)."""

from controllers.ppo_lagrangian import CostRecorder, PPOLagrangian
from corridor_env.deprecation import warn_renamed

warn_renamed("corridor_nmpc", "ppo_lagrangian", "controllers.ppo_lagrangian")

__all__ = ["CostRecorder", "PPOLagrangian"]
