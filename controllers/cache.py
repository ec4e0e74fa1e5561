"""The on-disk cache of compiled NLP solvers: where it is, who may write it, one builder at a time.

The cache holds compiled code that the controllers load and run: ``$CORRIDOR_NMPC_CACHE``, else
``$XDG_CACHE_HOME/corridor-nmpc``, else ``~/.cache/corridor-nmpc``. A directory that other users
can write to is refused (the controllers then use their uncompiled functions): load only code you
trust. Builds take an exclusive file lock per artifact, so that one process compiles while the
others wait and then load its result; each build runs in a temporary directory of its own that is
removed afterwards, and its files are renamed into place. ``corridor-nmpc cache info|clear`` shows
(and verifies) and empties the cache.

Every artifact is checked before it is loaded (:func:`load_or_build`, the one load-or-build of
every compiled path): its manifest ``<artifact>.sha256`` (:func:`write_manifest`, written after the
artifact and every file its loader pulls in with it are complete) lists those files with their
sizes and SHA-256 digests. A missing manifest or a file that does not match it (truncated by a
full disk or a killed copy, overwritten, built elsewhere) is never loaded: it is built again, with
a one-line warning. Loading a damaged shared library can kill the process (a truncated file maps
pages past its end: SIGBUS), which is why the check comes before the loader.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import logging
import os
import shutil
import stat
import tempfile
import threading
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import TypeVar

__all__ = ["CACHE_ENV", "DAQP_LIBRARY_PREFIX", "MANIFEST_SUFFIX", "UnsafeCacheError", "cache_dir",
           "check_cache_dir", "build_lock", "build_directory", "cache_entries", "cache_libraries",
           "clear_cache", "load_or_build", "manifest_path", "verify_artifact", "write_manifest"]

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
#: Suffix of an artifact's manifest (its files, sizes and SHA-256 digests), next to it.
MANIFEST_SUFFIX = ".sha256"
#: Version of the manifest's format.
_MANIFEST_FORMAT = 1

T = TypeVar("T")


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
        if p.is_file() and p.name.endswith((*SUFFIXES, ".lock", ".tmp", ".so.json", MANIFEST_SUFFIX)):
            freed += p.stat().st_size
            p.unlink()
        elif p.is_dir() and (p.name.startswith("build") or p.name.endswith(".d")):
            freed += sum(f.stat().st_size for f in p.rglob("*") if f.is_file())
            shutil.rmtree(p, ignore_errors=True)
    return freed


# ---------------------------------------------------------------------- integrity
def manifest_path(artifact: Path) -> Path:
    """The manifest of ``artifact``: ``<artifact>.sha256`` next to it."""
    artifact = Path(artifact)
    return artifact.with_name(artifact.name + MANIFEST_SUFFIX)


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file in its directory and a rename."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def write_manifest(artifact: Path, companions: Iterable[Path] = (), pinned: bool = False) -> Path:
    """Write the manifest of ``artifact`` and of the ``companions`` its loader pulls in with it
    (paths relative to the artifact's directory); call it once they are complete and in place.
    ``pinned``: the artifact refers to its companions by absolute path (a saved CasADi function
    linking its libraries), so it is valid only in this directory. Returns the manifest's path."""
    artifact = Path(artifact)
    root = artifact.parent
    files = {}
    for f in (artifact, *companions):
        f = Path(f)
        files[f.relative_to(root).as_posix()] = [f.stat().st_size, _digest(f)]
    data: dict[str, object] = {"format": _MANIFEST_FORMAT, "files": files}
    if pinned:
        data["directory"] = str(root.resolve())
    path = manifest_path(artifact)
    _atomic_write(path, json.dumps(data, sort_keys=True) + "\n")
    _verified.pop(str(artifact), None)
    return path


#: Artifacts verified in this process: path -> the (inode, size, mtime) of each of its files
#: then, so that a file is hashed again only when it changed.
_verified: dict[str, tuple[tuple[int, int, int], ...]] = {}
_verified_lock = threading.Lock()


def _signature(files: Iterable[Path]) -> tuple[tuple[int, int, int], ...]:
    out = []
    for f in files:
        st = os.stat(f)
        out.append((st.st_ino, st.st_size, st.st_mtime_ns))
    return tuple(out)


def verify_artifact(artifact: Path) -> str | None:
    """None when ``artifact`` and every file of its manifest are there and match it, else why
    not (one line): missing, no manifest, unreadable manifest, a file missing, of another size or
    with another digest."""
    artifact = Path(artifact)
    if not artifact.is_file():
        return "missing"
    mpath = manifest_path(artifact)
    if not mpath.is_file():
        return "no manifest (an incomplete build, an earlier version's, or not the cache's)"
    try:
        data = json.loads(mpath.read_text())
        files = data["files"]
        if data.get("format") != _MANIFEST_FORMAT or not isinstance(files, dict) or not files:
            raise ValueError("unknown format")
        entries = [(artifact.parent / name, int(size), str(digest)) for name, (size, digest) in files.items()]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        return f"unreadable manifest ({exc})"
    if artifact.name not in files:
        return "the manifest does not list the artifact"
    pinned = data.get("directory")
    if pinned is not None and pinned != str(artifact.parent.resolve()):
        return f"moved from {pinned} (it links the libraries there by absolute path)"
    paths = [p for p, _, _ in entries]
    try:
        signature = _signature(paths)
    except OSError as exc:
        return f"a file is missing ({Path(exc.filename).name if exc.filename else exc})"
    key = str(artifact)
    with _verified_lock:
        if _verified.get(key) == signature:
            return None
    for (path, size, digest), (_, actual, _) in zip(entries, signature, strict=True):
        if actual != size:
            return f"{path.name}: {actual} bytes, built as {size} (truncated or overwritten)"
        if _digest(path) != digest:
            return f"{path.name}: its content differs from the build's (corrupted or foreign)"
    with _verified_lock:
        _verified[key] = signature
    return None


def _remove_artifact(artifact: Path, companions: Iterable[Path]) -> None:
    """Remove an artifact, its manifest and its companions (files or directories)."""
    for p in (artifact, manifest_path(artifact), *companions):
        p = Path(p)
        if p.is_dir():
            shutil.rmtree(p, ignore_errors=True)
        else:
            p.unlink(missing_ok=True)
    _verified.pop(str(artifact), None)


def load_or_build(artifact: Path, build: Callable[[Path], Iterable[Path]], load: Callable[[Path], T],
                  companions: Iterable[Path] = (), pinned: bool = False) -> tuple[T, bool]:
    """Load ``artifact`` after checking it against its manifest, or build it (under its build
    lock: another process building it meanwhile is waited for, then loaded) and load that.

    ``build(artifact)`` writes the artifact (through a temporary name and a rename) and returns
    the files its loader pulls in with it, for the manifest; ``load(artifact)`` returns the loaded
    object (an OSError or RuntimeError from it: damaged, built again once). ``companions``: what to
    remove with a damaged artifact (e.g. its library directory); ``pinned``: see
    :func:`write_manifest`. A damaged artifact is reported in one warning line naming it and why.
    Returns ``(loaded, built by this call)``."""
    artifact = Path(artifact)
    if verify_artifact(artifact) is None:
        try:
            return load(artifact), False
        except (OSError, RuntimeError):
            pass  # judged again under the lock, then built again
    with build_lock(artifact):
        again = verify_artifact(artifact)  # built by another process while this one waited?
        if again is None:
            try:
                return load(artifact), False
            except (OSError, RuntimeError) as exc:
                again = f"not loadable ({_first_line(exc)})"
        if artifact.exists() or manifest_path(artifact).exists():
            logger.warning("NMPC: cached %s is damaged (%s): building it again", artifact.name, again)
        _remove_artifact(artifact, companions)
        files = list(build(artifact))
        write_manifest(artifact, files, pinned=pinned)
        return load(artifact), True


def _first_line(exc: BaseException) -> str:
    text = str(exc)
    return text.splitlines()[0] if text else type(exc).__name__
