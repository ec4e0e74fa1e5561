"""Controllers for the corridor-tracking env, each a :class:`Controller` (stable-baselines3's ``predict``).

Build one by name with :func:`make_controller` (names in :data:`CONTROLLERS`, records in
:data:`REGISTRY`), or use the classes. The names below load on first use, so ``import controllers``
(and the registry) does not import CasADi or torch.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from corridor_env._version import __version__  # one version for the three packages

#: The distribution this package belongs to: another distribution that installs a top-level
#: ``controllers`` would replace this file, and ``corridor_nmpc.check_controllers`` says so.
DISTRIBUTION = "corridor-nmpc"

#: Public name -> the module that defines it.
_HOME = {
    "Controller": "controllers.base", "PolicyInfo": "controllers.base",
    "KanayamaPolicy": "controllers.kanayama",
    "NMPCPolicy": "controllers.nmpc",
    "NMPCSettings": "controllers.nmpc_settings", "settings_from_env": "controllers.nmpc_settings",
    "CONTROLLERS": "controllers.registry", "REGISTRY": "controllers.registry",
    "ControllerSpec": "controllers.registry", "controller_spec": "controllers.registry",
    "make_controller": "controllers.registry",
    "RLPolicy": "controllers.rl",
    "ILPolicy": "controllers.imitation", "SafeILPolicy": "controllers.safe_imitation",
    "SOLVERS": "controllers.solvers", "SolverOptions": "controllers.solvers",
}

if TYPE_CHECKING:
    from controllers.base import Controller, PolicyInfo
    from controllers.imitation import ILPolicy
    from controllers.kanayama import KanayamaPolicy
    from controllers.nmpc import NMPCPolicy
    from controllers.nmpc_settings import NMPCSettings, settings_from_env
    from controllers.registry import CONTROLLERS, REGISTRY, ControllerSpec, controller_spec, make_controller
    from controllers.rl import RLPolicy
    from controllers.safe_imitation import SafeILPolicy
    from controllers.solvers import SOLVERS, SolverOptions


def __getattr__(name: str) -> Any:
    if name not in _HOME:
        raise AttributeError(f"module 'controllers' has no attribute {name!r}")
    value = getattr(importlib.import_module(_HOME[name]), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_HOME])


__all__ = ["__version__", "DISTRIBUTION", "CONTROLLERS", "REGISTRY", "Controller", "ControllerSpec",
           "ILPolicy", "KanayamaPolicy", "NMPCPolicy", "NMPCSettings", "PolicyInfo", "RLPolicy", "SOLVERS",
           "SafeILPolicy",
           "SolverOptions", "controller_spec", "make_controller", "settings_from_env"]
