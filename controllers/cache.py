"""The on-disk cache of compiled NLP solvers: where it is, who may write it, one builder at a time.

The cache holds compiled code that the controllers load and run: ``$CORRIDOR_NMPC_CACHE``, else
``$XDG_CACHE_HOME/corridor-nmpc``, else ``~/.cache/corridor-nmpc``. A directory that other users
can write to is refused (the controllers then use their uncompiled functions): load only code you
trust. Builds take an exclusive file lock per artifact, so that one process compiles while the
others wait and then load its result; each build runs in a temporary directory of its own that is
removed afterwards. ``corridor-nmpc cache info|clear`` shows and empties the cache.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import shutil
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path

__all__ = ["CACHE_ENV", "DAQP_LIBRARY_PREFIX", "UnsafeCacheError", "cache_dir", "check_cache_dir",
           "build_lock", "build_directory", "cache_entries", "cache_libraries", "clear_cache"]

logger = logging.getLogger(__name__)

#: Environment variable naming the cache directory of the compiled NLP functions.
CACHE_ENV = "CORRIDOR_NMPC_CACHE"
#: Suffix of a cached artifact: a saved CasADi function linking compiled NLP functions.
SUFFIX = ".casadi"
#: Suffixes of every kind of cached artifact (the generated solvers are shared libraries).
SUFFIXES = (SUFFIX, ".so")
#: Name prefix of the shared DAQP library that the generated solvers of a cache link
#: (``controllers.codegen.build_daqp_library``): support code, not an artifact of its own.
DAQP_LIBRARY_PREFIX = "libcorridor_daqp_"


class UnsafeCacheError(RuntimeError):
    """The cache directory can be written by other users (group or world writable, or owned by
    another user), so code loaded from it could be anyone's."""


def cache_dir() -> Path:
    """Directory of the compiled NLP functions: ``$CORRIDOR_NMPC_CACHE``, else
    ``~/.cache/corridor-nmpc`` (``$XDG_CACHE_HOME/corridor-nmpc`` when set)."""
    env = os.environ.get(CACHE_ENV)
    if env:
        return Path(env).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "corridor-nmpc"


def check_cache_dir(path: Path | None = None, create: bool = True) -> Path:
    """The cache directory, created (mode 0700) if missing; :class:`UnsafeCacheError` if another
    user owns it or it is writable by group or others."""
    path = cache_dir() if path is None else Path(path)
    if create:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
    st = path.stat()
    if hasattr(os, "getuid") and st.st_uid != os.getuid():
        raise UnsafeCacheError(f"cache directory {path} belongs to another user (uid {st.st_uid}); "
                               f"set {CACHE_ENV} to a directory of your own")
    if st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise UnsafeCacheError(f"cache directory {path} is writable by other users (mode "
                               f"{stat.filemode(st.st_mode)}); the cache holds compiled code that is "
                               f"loaded and run: chmod go-w it or set {CACHE_ENV}")
    return path


@contextlib.contextmanager
def build_lock(artifact: Path) -> Iterator[None]:
    """Exclusive lock of one artifact's build (``<artifact>.lock``, flock): other processes
    building the same artifact wait here, then find it built."""
    lock = artifact.with_suffix(artifact.suffix + ".lock")
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        fcntl.flock(fd, fcntl.LOCK_UN)
        os.close(fd)


@contextlib.contextmanager
def build_directory(root: Path) -> Iterator[Path]:
    """A fresh temporary directory under ``root`` for one build, removed afterwards."""
    path = Path(tempfile.mkdtemp(prefix="build-", dir=root))
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


def cache_entries(path: Path | None = None) -> list[tuple[Path, int]]:
    """The cached artifacts (path, bytes), sorted by name: the solvers, without the libraries
    they link (:func:`cache_libraries`)."""
    return [(p, size) for p, size in _files(path, SUFFIXES) if not p.name.startswith(DAQP_LIBRARY_PREFIX)]


def cache_libraries(path: Path | None = None) -> list[tuple[Path, int]]:
    """The shared libraries the cached generated solvers link (path, bytes), sorted by name."""
    return [(p, size) for p, size in _files(path, (".so",)) if p.name.startswith(DAQP_LIBRARY_PREFIX)]


def _files(path: Path | None, suffixes: tuple[str, ...]) -> list[tuple[Path, int]]:
    path = cache_dir() if path is None else Path(path)
    if not path.is_dir():
        return []
    return sorted((p, p.stat().st_size) for p in path.iterdir()
                  if p.is_file() and p.name.endswith(suffixes))


def clear_cache(path: Path | None = None) -> int:
    """Remove every artifact (with its library directory ``*.d``), lock, temporary and build
    directory of the cache; returns the bytes freed. Only the cache's own kinds of files are
    removed."""
    path = cache_dir() if path is None else Path(path)
    if not path.is_dir():
        return 0
    freed = 0
    for p in path.iterdir():
        if p.is_file() and p.name.endswith((*SUFFIXES, ".lock", ".tmp", ".so.json")):
            freed += p.stat().st_size
            p.unlink()
        elif p.is_dir() and (p.name.startswith("build") or p.name.endswith(".d")):
            freed += sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
            shutil.rmtree(p, ignore_errors=True)
    return freed
