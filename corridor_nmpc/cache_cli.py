"""``corridor-nmpc cache info|clear``: show or empty the cache of compiled NMPC solvers.

The cache (``controllers.cache``) holds compiled code that the controllers load and run; its
directory is ``$CORRIDOR_NMPC_CACHE``, else ``~/.cache/corridor-nmpc``. The first run of a
variant and solver mode compiles it (one artifact per variant and mode, for every scenario and
both parameter sets); later runs load it. ``info`` also checks every artifact against its
manifest (the sizes and SHA-256 digests written when it was built) and names the damaged ones:
a damaged artifact is never loaded, it is built again when next used.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from controllers.cache import (
    UnsafeCacheError,
    cache_dir,
    cache_entries,
    cache_libraries,
    check_cache_dir,
    clear_cache,
    verify_artifact,
)


def add_cache_command(sub: Any) -> None:
    """Register ``cache`` on the CLI's subparsers (``func(args, parser) -> exit status``)."""
    p = sub.add_parser("cache", help="show (info) or empty (clear) the cache of compiled NMPC solvers",
                       description=__doc__.replace("``", ""),
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("action", choices=("info", "clear"), help="info: list the cache; clear: empty it")
    p.set_defaults(func=run)


def _size(n: int) -> str:
    return f"{n / 1e6:.1f} MB" if n >= 1e5 else f"{n / 1e3:.1f} kB"


def run(args: argparse.Namespace, parser: argparse.ArgumentParser | None = None) -> int:
    """Print the cache's directory and artifacts (``info``) or empty it (``clear``)."""
    root = cache_dir()
    if args.action == "clear":
        freed = clear_cache(root)
        sys.stdout.write(f"cache {root}: removed {_size(freed)}\n")
        return 0
    sys.stdout.write(f"cache directory: {root}\n")
    if not root.is_dir():
        sys.stdout.write("  (empty: not created yet)\n")
        return 0
    try:
        check_cache_dir(root, create=False)
        sys.stdout.write("  access: yours only (compiled code is loaded from here)\n")
    except UnsafeCacheError as exc:
        sys.stdout.write(f"  REFUSED: {exc}\n")
    entries = cache_entries(root)
    total = sum(f.stat().st_size for f in root.rglob("*") if f.is_file())
    damaged = 0

    def state(path: Any) -> str:
        nonlocal damaged
        reason = verify_artifact(path)
        if reason is None:
            return "ok"
        damaged += 1
        return f"DAMAGED: {reason}"

    for path, size in entries:
        libs = path.with_name(path.name.removesuffix(".casadi") + ".d")
        lib_size = sum(f.stat().st_size for f in libs.glob("*") if f.is_file()) if libs.is_dir() else 0
        about = path.with_name(path.name + ".json")
        desc = ""
        if about.is_file():
            try:
                d = json.loads(about.read_text())
                desc = (f"  ({d['built_for']} {d['solver']}, {d['shooting']} shooting, N = {d['horizon']}, "
                        f"compiled in {d['compile_s']} s)")
            except (ValueError, KeyError, TypeError):
                desc = ""
        sys.stdout.write(f"  {path.name}  {_size(size + lib_size)}  {state(path)}{desc}\n")
    for path, size in cache_libraries(root):
        sys.stdout.write(f"  {path.name}  {_size(size)}  {state(path)}  "
                         f"(DAQP, linked by the generated solvers)\n")
    sys.stdout.write(f"  {len(entries)} artifact(s), {_size(total)} in all\n")
    if damaged:
        sys.stdout.write(f"  {damaged} damaged: never loaded, each is built again when next used "
                         f"(`corridor-nmpc cache clear` removes everything)\n")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry point: ``python -m corridor_nmpc.cache_cli info``."""
    parser = argparse.ArgumentParser(prog="corridor-nmpc cache", description=__doc__)
    parser.add_argument("action", choices=("info", "clear"))
    return run(parser.parse_args(argv), parser)


if __name__ == "__main__":
    raise SystemExit(main())
