"""argparse pieces shared by the command line and the benchmark scripts: argument types, output
directories checked before any work, missing extras and deprecated flag spellings as usage errors
and warnings."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from corridor_env.deprecation import REMOVAL, register

#: The release that removes the deprecated spellings of this one (CHANGELOG.md).
ALIAS_REMOVAL = REMOVAL
#: Deprecated spellings already warned about in this process (each warns once).
_warned: set[str] = set()


def integer(text: str) -> int:
    """An integer, or argparse's usage error."""
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None


def positive_int(text: str) -> int:
    """An integer >= 1, or argparse's usage error."""
    value = integer(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def non_negative_int(text: str) -> int:
    """An integer >= 0, or argparse's usage error."""
    value = integer(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {value}")
    return value


def worker_count(text: str) -> int:
    """A worker count: an integer >= 1, or -1 for all cores."""
    value = integer(text)
    if value == 0 or value < -1:
        raise argparse.ArgumentTypeError(f"must be a positive integer or -1 (all cores), got {value}")
    return value


def int_range(low: int, high: int, what: str = "") -> Any:
    """An argument type: an integer in ``[low, high]`` (``what``: why the bounds, for the message)."""
    def parse(text: str) -> int:
        value = integer(text)
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"must be between {low} and {high}{what}, got {value}")
        return value

    return parse


def out_dir(parser: argparse.ArgumentParser, path: Path, flag: str = "--out") -> Path:
    """An output directory that can be written: an existing directory, or a path whose nearest
    existing parent is a writable directory (tried: ``corridor_env.params.writable_dir_problem``).
    Checked before any work; created only when the results are written, so a failed run leaves
    nothing behind. A usage error naming ``flag`` otherwise."""
    from corridor_env.params import writable_dir_problem

    problem = writable_dir_problem(path)
    if problem is not None:
        parser.error(f"{flag} {path}: {problem}")
    return path


def writable_file(parser: argparse.ArgumentParser, path: Path, flag: str) -> Path:
    """An existing file that can be rewritten, or a usage error naming ``flag``."""
    import os

    if not path.is_file():
        parser.error(f"{flag} {path}: is not a file")
    if not os.access(path, os.W_OK):
        parser.error(f"{flag} {path}: is not writable")
    return path


def require_extra(parser: argparse.ArgumentParser, flag: str, module: str, extra: str | None, what: str,
                  package: str | None = None) -> None:
    """A usage error naming ``flag`` (none: ``""``, where the subcommand is the flag) and what to
    install (``corridor_env.extras.message``) unless ``module`` imports."""
    from corridor_env import extras

    try:
        extras.require(module, extra, what, package)
    except extras.MissingExtraError as exc:
        parser.error(f"{flag}: {exc}" if flag else str(exc))


class DeprecatedAlias(argparse.Action):
    """An old spelling of an option: parsed as the option it stands for (``canonical``), hidden from
    the help, with one warning per process on stderr naming the new spelling and the release that
    removes the old one."""

    def __init__(self, option_strings: Sequence[str], dest: str, canonical: argparse.Action,
                 removal: str = ALIAS_REMOVAL, **_: Any) -> None:
        super().__init__(option_strings, dest, nargs=canonical.nargs, const=canonical.const,
                         default=argparse.SUPPRESS, type=canonical.type, choices=canonical.choices,
                         required=False, help=argparse.SUPPRESS, metavar=canonical.metavar)
        self.canonical = canonical
        self.removal = removal

    def __call__(self, parser: argparse.ArgumentParser, namespace: argparse.Namespace, values: Any,
                 option_string: str | None = None) -> None:
        new = self.canonical.option_strings[0]
        old = option_string or self.option_strings[0]
        if old not in _warned:
            _warned.add(old)
            sys.stderr.write(f"{parser.prog}: warning: {old} is deprecated, use {new} ({old} is removed "
                             f"in {self.removal})\n")
        self.canonical(parser, namespace, values, new)


def add_deprecated_alias(parser: argparse.ArgumentParser, old: str, canonical: argparse.Action,
                         removal: str = ALIAS_REMOVAL) -> argparse.Action:
    """Register ``old`` as a :class:`DeprecatedAlias` of ``canonical`` (an action of ``parser``)."""
    register(parser.prog, old, canonical.option_strings[0])
    return parser.add_argument(old, action=DeprecatedAlias, dest=canonical.dest, canonical=canonical,
                               removal=removal)


def reset_deprecation_warnings() -> None:
    """Warn again about every deprecated spelling (tests)."""
    _warned.clear()
