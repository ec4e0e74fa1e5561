"""The optional extras of the distribution and the one message for a missing one.

``pip install "corridor-nmpc[rl]"`` (rl-zoo3: ``corridor-nmpc train``, ``bench rl``),
``[cluster]`` (dask[distributed] and ray: ``--backend dask|ray``), ``[video]`` (moviepy:
``gymnasium.wrappers.RecordVideo``). :func:`require` imports a module of an extra or raises
:class:`MissingExtraError` saying which extra to install; :func:`missing` only tells.
"""

from __future__ import annotations

import importlib
from types import ModuleType

#: Extra -> (the modules it brings, what needs it).
EXTRAS: dict[str, tuple[tuple[str, ...], str]] = {
    "rl": (("rl_zoo3",), "RL training (corridor-nmpc train, bench rl)"),
    "cluster": (("distributed", "ray"), "robustness sweeps on dask or ray (--backend dask|ray)"),
    "video": (("moviepy",), "videos of episodes (gymnasium.wrappers.RecordVideo)"),
}


class MissingExtraError(ImportError):
    """A module of an optional extra is not installed; the message says what to install."""

    def __init__(self, message: str, extra: str | None, module: str) -> None:
        super().__init__(message, name=module)
        self.extra, self.module = extra, module

    def __str__(self) -> str:
        return str(self.args[0])


def install_hint(extra: str) -> str:
    """``pip install "corridor-nmpc[EXTRA]"``."""
    if extra not in EXTRAS:
        raise ValueError(f"extra must be one of {tuple(EXTRAS)}, got {extra!r}")
    return f'pip install "corridor-nmpc[{extra}]"'


def message(what: str, module: str, extra: str | None = None, package: str | None = None) -> str:
    """``"WHAT needs MODULE: pip install ..."``: the extra's command, or ``pip install PACKAGE``
    for a package no extra brings (e.g. tensorboard)."""
    fix = install_hint(extra) if extra is not None else f"pip install {package or module}"
    return f"{what} needs {module}, which is not installed: {fix}"


def require(module: str, extra: str | None, what: str, package: str | None = None) -> ModuleType:
    """Import ``module`` (of ``extra``, or of ``package`` outside the extras) for ``what``;
    :class:`MissingExtraError` with :func:`message` when it is not installed."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        top = module.split(".")[0]
        # only the module itself missing is the extra's business; a broken install of it re-raises
        if exc.name not in (None, module, top) and not str(exc).startswith(f"import of {top}"):
            raise
        raise MissingExtraError(message(what, top, extra, package), extra, top) from exc


def missing(module: str) -> bool:
    """True when ``module`` cannot be imported (:func:`require` would raise)."""
    try:
        importlib.import_module(module)
    except ImportError:
        return True
    return False


__all__ = ["EXTRAS", "MissingExtraError", "install_hint", "message", "missing", "require"]
