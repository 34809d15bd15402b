"""`quadopt cache [info|prune --max-mb N|clear] [--json]`: the compiled-C cache on this machine."""

from __future__ import annotations

import argparse

import json
import time

from ..codegen.cache import (DEFAULT_MAX_MB, cache_entries, clear_cache, default_cache_dir, describe_dir,
                              max_cache_bytes, prune_cache)
from ..errors import QuadoptError


def register(sub) -> None:
    """Add `quadopt cache` to the subcommands `sub`."""
    p = sub.add_parser("cache", help="show, prune or clear the compiled-C cache",
                       epilog="examples:\n"
                              "  quadopt cache                      location, entries and size (same as `info`)\n"
                              "  quadopt cache prune --max-mb 200   drop least recently used entries down to 200 MB\n"
                              "  quadopt cache clear                remove every entry",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("action", nargs="?", choices=("info", "prune", "clear"), default="info",
                   help="info (default): location, entries, size; prune: drop least recently used "
                        "entries down to --max-mb; clear: remove every entry")
    p.add_argument("--max-mb", type=float, default=None,
                   help=f"size limit for prune in MB (default $QUADOPT_CACHE_MAX_MB or {DEFAULT_MAX_MB})")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(handler=_run)


def _run(args) -> int:
    directory = default_cache_dir()
    if directory.exists() and not directory.is_dir():
        raise QuadoptError(f"the cache directory {describe_dir(directory)} is not a directory")
    if args.action == "prune" and args.max_mb is not None and args.max_mb < 0:
        raise QuadoptError(f"--max-mb: expected a size >= 0 in MB, got {args.max_mb}")
    removed = 0
    try:
        if args.action == "clear":
            removed = clear_cache(directory)
        elif args.action == "prune":
            limit = int(args.max_mb * 1e6) if args.max_mb is not None else max_cache_bytes()
            removed = len(prune_cache(limit, directory))
    except OSError as e:  # a read-only cache
        raise QuadoptError(f"cannot {args.action} the cache directory {describe_dir(directory)}: "
                           f"{e.strerror or e}") from None
    entries = cache_entries(directory)
    total = sum(e["bytes"] for e in entries)
    info = {"directory": str(directory), "entries": len(entries), "megabytes": round(total / 1e6, 3),
            "removed": removed,
            "oldest_use": time.strftime("%Y-%m-%d %H:%M", time.localtime(entries[0]["last_used"]))
            if entries else None}
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    if args.action != "info":
        print(f"removed {removed} entries")
    print(f"{info['directory']}: {info['entries']} entries, {info['megabytes']:.1f} MB"
          + (f", least recently used {info['oldest_use']}" if entries else ""))
    return 0
