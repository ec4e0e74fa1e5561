"""Controllers for the corridor-tracking env, all with stable-baselines3's ``predict`` API."""

from controllers.nmpc import NMPCPolicy
from controllers.nmpc_settings import NMPCSettings, settings_from_env
from controllers.solvers import SOLVERS, SolverOptions

__all__ = ["NMPCPolicy", "NMPCSettings", "SOLVERS", "SolverOptions", "settings_from_env"]
