"""``wievle cache``: what the compile cache holds, and pruning it
(:mod:`wievle_ocp.models.compile_cache`)."""

from __future__ import annotations

import argparse
import time

from wievle_ocp.models import compile_cache
from wievle_ocp.models.codegen import cache_dir
from wievle_ocp.models.validation import InputError


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``wievle cache`` on the CLI's subparsers."""
    p = sub.add_parser("cache", help="show or prune the compile cache ($WIEVLE_CACHE_DIR)")
    p.add_argument("--older-than", type=float, metavar="DAYS",
                   help="remove what has not been used for this many days")
    p.add_argument("--max-size", type=float, metavar="MB",
                   help="then remove the least recently used until the rest fits in MB")
    p.add_argument("--clear", action="store_true", help="remove everything (not while "
                   "another wievle process builds)")
    p.add_argument("--dry-run", action="store_true", help="say what would go, remove nothing")
    p.set_defaults(func=_cmd_cache)


def _cmd_cache(args: argparse.Namespace) -> int:
    # checked here, in the user's units, before anything is printed
    if args.max_size is not None and not args.max_size >= 0.0:
        raise InputError(f"--max-size: must be >= 0 MB, got {args.max_size}")
    if args.older_than is not None and not args.older_than >= 0.0:
        raise InputError(f"--older-than: must be >= 0 days, got {args.older_than}")
    root = cache_dir()
    found = compile_cache.entries(root)
    now = time.time()
    print(f"compile cache {root}:")
    for line in compile_cache.summary_lines(found, now):
        print(line)
    if not (args.clear or args.older_than is not None or args.max_size is not None):
        return 0
    selected = (found if args.clear else compile_cache.select_for_pruning(
        found, now, args.older_than,
        None if args.max_size is None else int(args.max_size * 1e6)))
    size = sum(e.size_bytes for e in selected) / 1e6
    if args.dry_run:
        print(f"would remove {len(selected)} entries, {size:.1f} MB (--dry-run)")
        return 0
    freed = compile_cache.remove(selected) / 1e6
    print(f"removed {len(selected)} entries, {freed:.1f} MB; they are rebuilt when needed")
    return 0
