"""Controllers for the corridor-tracking env, all with stable-baselines3's ``predict`` API."""

from controllers.kanayama import KanayamaPolicy
from controllers.nmpc import NMPCPolicy
from controllers.nmpc_settings import NMPCSettings, settings_from_env
from controllers.rl import RLPolicy
from controllers.solvers import SOLVERS, SolverOptions

__all__ = ["KanayamaPolicy", "NMPCPolicy", "NMPCSettings", "RLPolicy", "SOLVERS", "SolverOptions",
           "settings_from_env"]
