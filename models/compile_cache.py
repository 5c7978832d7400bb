"""The compile cache on disk: what is in it, and pruning what has not been used.

Every compiled artefact lives under :func:`wievle_ocp.models.codegen.cache_dir`
(``$WIEVLE_CACHE_DIR``,
default ``~/.cache/wievle-ocp``), named by a hash of what it was built from, so nothing in
it is ever stale, only unused: a tuning run that tries 200 MPC weightings leaves 200 step
libraries of about 5 MB. Each use of an entry touches its modification time
(:func:`mark_used`), so the time since it was last used is known and the least recently
used entries can go first.

Entries (one line each in ``wievle cache``):

- ``library``: an MPC step library ``wvctrl_<key>.so`` (:mod:`wievle_ocp.controllers.native`);
- ``object``: an object file in ``objects/`` (one per source text: OSQP's, DAQP's, a
  shooting map's, a step's);
- ``model code``: a folder of CasADi-generated C in ``model-src/``;
- ``function``: another shared library, a Function compiled by
:func:`wievle_ocp.models.codegen.compiled`;
- ``unfinished``: a temporary folder a build left behind when it was killed.

Removing an entry is always safe for the results: it is rebuilt, identically, when next
needed (at the cost of the compile). Pruning while another process builds can make that
build fail once; run it between jobs.
"""

from __future__ import annotations

import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

#: A build's temporary folder older than this is a leftover of a killed build [s].
UNFINISHED_AGE_S = 3600.0

KINDS = ("library", "object", "model code", "function", "unfinished")


@dataclass(frozen=True)
class CacheEntry:
    """One artefact of the compile cache.

    Attributes
    ----------
    path : Path
        The file, or the folder (model code, unfinished builds).
    kind : str
        One of :data:`KINDS`.
    size_bytes : int
    last_used : float
        Modification time [s since the epoch]: the build, or the last use.
    """

    path: Path
    kind: str
    size_bytes: int
    last_used: float


def mark_used(path: Path) -> None:
    """Record a use of a cache entry (its modification time := now); a missing file or a
    read-only cache is not an error (the entry is then only older than it is)."""
    try:
        os.utime(path)
    except OSError:
        pass


def entries(root: Path) -> list[CacheEntry]:
    """Every entry of the cache at ``root`` (none if it does not exist)."""
    if not root.is_dir():
        return []
    found: list[CacheEntry] = []
    for path in root.iterdir():
        if path.is_dir() and path.name.startswith("tmp"):
            found.append(_folder_entry(path, "unfinished"))
        elif path.is_file() and path.suffix == ".so":
            kind = "library" if path.name.startswith("wvctrl_") else "function"
            found.append(_file_entry(path, kind))
    objects = root / "objects"
    if objects.is_dir():
        found += [_file_entry(p, "object") for p in objects.iterdir() if p.is_file()]
    model_src = root / "model-src"
    if model_src.is_dir():
        found += [_folder_entry(p, "model code") for p in model_src.iterdir() if p.is_dir()]
    return found


def _file_entry(path: Path, kind: str) -> CacheEntry:
    stat = path.stat()
    return CacheEntry(path, kind, stat.st_size, stat.st_mtime)


def _folder_entry(path: Path, kind: str) -> CacheEntry:
    files = [p for p in path.rglob("*") if p.is_file()]
    size = sum(p.stat().st_size for p in files)
    # the files' times: the folder's own changes whenever a file is added to it
    last = max(p.stat().st_mtime for p in files) if files else path.stat().st_mtime
    return CacheEntry(path, kind, size, last)


def select_for_pruning(found: list[CacheEntry], now: float, older_than_days: float | None,
                       max_bytes: int | None) -> list[CacheEntry]:
    """The entries to remove: unfinished builds older than :data:`UNFINISHED_AGE_S` (a
    younger one may be a build in progress: never removed here), the finished entries not
    used for ``older_than_days``, then the least recently used finished ones until the
    rest fits in ``max_bytes`` (None: no such limit).

    Raises
    ------
    ValueError
        For a negative age or size.
    """
    if older_than_days is not None and not older_than_days >= 0.0:
        raise ValueError(f"older_than_days: must be >= 0, got {older_than_days}")
    if max_bytes is not None and max_bytes < 0:
        raise ValueError(f"max_bytes: must be >= 0, got {max_bytes}")
    doomed = {e.path for e in found
              if e.kind == "unfinished" and now - e.last_used > UNFINISHED_AGE_S}
    finished = [e for e in found if e.kind != "unfinished"]
    if older_than_days is not None:
        doomed |= {e.path for e in finished if now - e.last_used > older_than_days * 86400.0}
    if max_bytes is not None:
        kept = sorted((e for e in finished if e.path not in doomed), key=lambda e: e.last_used)
        total = sum(e.size_bytes for e in kept)
        for entry in kept:               # oldest first
            if total <= max_bytes:
                break
            doomed.add(entry.path)
            total -= entry.size_bytes
    return [e for e in found if e.path in doomed]


def remove(selected: list[CacheEntry]) -> int:
    """Delete the entries; returns the bytes freed (an entry already gone counts 0)."""
    freed = 0
    for entry in selected:
        try:
            if entry.path.is_dir():
                shutil.rmtree(entry.path)
            else:
                entry.path.unlink()
            freed += entry.size_bytes
        except FileNotFoundError:
            continue
    return freed


def summary_lines(found: list[CacheEntry], now: float | None = None) -> list[str]:
    """One line per kind: count, size and the age of the least recently used entry."""
    now = time.time() if now is None else now
    lines = []
    for kind in KINDS:
        of_kind = [e for e in found if e.kind == kind]
        if not of_kind:
            continue
        size = sum(e.size_bytes for e in of_kind)
        oldest = (now - min(e.last_used for e in of_kind)) / 86400.0
        lines.append(f"  {kind:11s} {len(of_kind):5d}  {size / 1e6:9.1f} MB  "
                     f"least recently used {oldest:.1f} days ago")
    total = sum(e.size_bytes for e in found)
    lines.append(f"  {'total':11s} {len(found):5d}  {total / 1e6:9.1f} MB")
    return lines
