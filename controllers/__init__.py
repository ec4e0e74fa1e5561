"""Controllers for the corridor-tracking env, all with stable-baselines3's ``predict`` API.

Build one by name with :func:`make_controller` (names in :data:`CONTROLLERS`), or use the classes.
"""

from controllers.kanayama import KanayamaPolicy
from controllers.nmpc import NMPCPolicy
from controllers.nmpc_settings import NMPCSettings, settings_from_env
from controllers.registry import CONTROLLERS, ControllerSpec, controller_spec, make_controller
from controllers.rl import RLPolicy
from controllers.solvers import SOLVERS, SolverOptions
from corridor_nmpc import __version__  # one version for the three packages

__all__ = ["__version__", "CONTROLLERS", "ControllerSpec", "KanayamaPolicy", "NMPCPolicy", "NMPCSettings",
           "RLPolicy", "SOLVERS", "SolverOptions", "controller_spec", "make_controller", "settings_from_env"]
