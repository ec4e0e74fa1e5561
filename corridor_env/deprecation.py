"""Deprecated names: a renamed keyword, attribute or module name keeps its old name for one
release, with a :class:`CorridorDeprecationWarning` naming the new one and the release that
removes the old (:data:`REMOVAL`). Every alias is registered in :data:`ALIASES` (the reference's
table of names, CHANGELOG.md's list)."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["ALIASES", "REMOVAL", "CorridorDeprecationWarning", "module_aliases", "register",
           "renamed_attribute", "warn_renamed"]

#: The release that removes the deprecated names of this one.
REMOVAL = "1.1.0"


class CorridorDeprecationWarning(DeprecationWarning):
    """A name of corridor-nmpc that is deprecated (shown by default: a ``FutureWarning`` would be
    too loud for library code, a plain ``DeprecationWarning`` is hidden outside ``__main__``)."""


warnings.simplefilter("default", CorridorDeprecationWarning)

#: ``(where, old, new)`` of every deprecated alias, registered where it is defined.
ALIASES: list[tuple[str, str, str]] = []


def register(where: str, old: str, new: str) -> None:
    """Record a deprecated alias (``where``: the function, class or module it belongs to)."""
    if (where, old, new) not in ALIASES:
        ALIASES.append((where, old, new))


def warn_renamed(where: str, old: str, new: str, stacklevel: int = 3) -> None:
    """Warn that ``old`` is deprecated in favour of ``new`` (removed in :data:`REMOVAL`)."""
    warnings.warn(f"{where}: {old!r} is deprecated, use {new!r} (removed in {REMOVAL})",
                  CorridorDeprecationWarning, stacklevel=stacklevel)


def module_aliases(module: str, aliases: Mapping[str, tuple[str, Callable[[], Any]]]) -> Callable[[str], Any]:
    """A module ``__getattr__`` that serves the deprecated names ``aliases`` (old name -> (new
    name, a function returning the value)) with a warning, and raises AttributeError otherwise."""
    for old, (new, _) in aliases.items():
        register(module, old, new)

    def __getattr__(name: str) -> Any:
        if name in aliases:
            new, value = aliases[name]
            warn_renamed(module, name, new)
            return value()
        raise AttributeError(f"module {module!r} has no attribute {name!r}")

    return __getattr__


def renamed_attribute(where: str, old: str, new: str) -> property:
    """A read-only property for the deprecated attribute ``old`` of class ``where``: it warns and
    returns ``self.<new>``; registered in :data:`ALIASES`."""
    register(where, old, new)

    def get(self: Any) -> Any:
        warn_renamed(where, old, new)
        return getattr(self, new)

    return property(get, doc=f"Deprecated: ``{new}`` (removed in {REMOVAL}).")
