"""corridor_env: the corridor-tracking Gymnasium environment of corridor-nmpc.

``import corridor_env`` registers ``CorridorTracking-v0`` (the scenarios) and
``CorridorTrackingRandom-v0`` (the RL training distribution,
:mod:`corridor_env.training_distribution`); the ids are defined in ``corridor_env.env_ids``.
``gym.make("corridor_env:CorridorTracking-v0")`` reaches them without a prior import, and rl-zoo3
with ``--gym-packages corridor_env``. Both have a vector entry point (:mod:`corridor_env.vector_env`):
``gym.make_vec(ID, num_envs=N, vectorization_mode="vector_entry_point")`` steps N robots at once.
"""

from gymnasium.envs.registration import register, registry

from corridor_env._version import __version__  # one version for the three packages
from corridor_env.costs import (
    HARDWARE,
    PAPER_VARIANTS,
    PARAMETER_SETS,
    SIMULATION,
    VARIANT_NAMES,
    CostWeights,
    ParameterSet,
    SlackPenalty,
    get_parameter_set,
)
from corridor_env.env import CorridorTrackingEnv
from corridor_env.env_ids import ENV_ID, RANDOM_ENV_ID
from corridor_env.params import RobotParams
from corridor_env.paths import CirclePath, LinePath, ReferencePath, WaypointPath, make_path
from corridor_env.scenarios import MULTI_IC_PAIRS, MULTI_IC_STUDIES, SCENARIOS, Scenario, get_scenario

if ENV_ID not in registry:
    # The entry point builds the env inside gymnasium's env checker and order enforcing with
    # ResetArgumentCheck outermost (it rejects bad reset arguments before the checker sees them, see
    # its docstring), so that the spec needs no additional wrappers, which gymnasium's
    # vector_entry_point mode refuses.
    register(id=ENV_ID, entry_point="corridor_env.env:make_checked_env", disable_env_checker=True,
             order_enforce=False, vector_entry_point="corridor_env.vector_env:TrackingVectorEnv")
if RANDOM_ENV_ID not in registry:
    register(id=RANDOM_ENV_ID, entry_point="corridor_env.training_distribution:RandomTrackingEnv",
             vector_entry_point="corridor_env.vector_env:RandomTrackingVectorEnv")

__all__ = [
    "__version__",
    "ENV_ID",
    "HARDWARE",
    "MULTI_IC_PAIRS",
    "MULTI_IC_STUDIES",
    "PARAMETER_SETS",
    "RANDOM_ENV_ID",
    "SCENARIOS",
    "SIMULATION",
    "PAPER_VARIANTS",
    "VARIANT_NAMES",
    "CirclePath",
    "CorridorTrackingEnv",
    "CostWeights",
    "LinePath",
    "ParameterSet",
    "ReferencePath",
    "RobotParams",
    "Scenario",
    "SlackPenalty",
    "WaypointPath",
    "get_parameter_set",
    "get_scenario",
    "make_path",
]

from corridor_env.deprecation import module_aliases as _aliases  # noqa: E402

__getattr__ = _aliases(__name__, {"VARIANTS": ("PAPER_VARIANTS", lambda: PAPER_VARIANTS)})
