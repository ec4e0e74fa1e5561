"""corridor-nmpc: the command line, the benchmarks and the shipped models of the project.

The environment lives in :mod:`corridor_env`, the controllers in :mod:`controllers`; this package
holds what sits on top of both (the ``corridor-nmpc`` command) and the package data of the trained
models (:func:`models_dir`).
"""

from __future__ import annotations

from pathlib import Path

from corridor_env._version import __version__
from corridor_env.deprecation import register, warn_renamed


def check_controllers() -> None:
    """ImportError with the fix when the importable ``controllers`` is not this distribution's (an
    unrelated distribution of that name shares ``site-packages/controllers/``; CHANGELOG.md, "The
    installed name `controllers`")."""
    import controllers

    if getattr(controllers, "DISTRIBUTION", None) != "corridor-nmpc":
        where = getattr(controllers, "__file__", None) or list(getattr(controllers, "__path__", []))
        raise ImportError(f"the package 'controllers' at {where} is not corridor-nmpc's: another "
                          "distribution installs the same top-level name. Install corridor-nmpc in its "
                          "own virtual environment (or pip uninstall the other one, then pip install "
                          "--force-reinstall corridor-nmpc)")


def models_dir() -> Path:
    """Deprecated alias of :func:`controllers.rl.models_dir` (the shipped models are package data of
    the layer that loads them); kept for one release."""
    from controllers.rl import models_dir as _models_dir

    warn_renamed("corridor_nmpc", "models_dir()", "controllers.rl.models_dir()")
    return _models_dir()


register("corridor_nmpc", "ppo_lagrangian", "controllers.ppo_lagrangian")
register("corridor_nmpc", "models_dir()", "controllers.rl.models_dir()")

__all__ = ["__version__", "check_controllers", "models_dir"]
