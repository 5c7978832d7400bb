"""Which toolkit wrote a file: the ``"version"`` field of every report's JSON.

``{"version": {"wievle-ocp": "0.1.0", "commit": "a8b2768"}}``: the installed
distribution's version (:func:`installed_version`, also ``wievle_ocp.__version__``) and,
when the toolkit runs from a git checkout, the short hash of its ``HEAD``. The commit is
absent for an installed copy, and when git is missing or fails: a report is written
whatever git does.
"""

from __future__ import annotations

import functools
import importlib.metadata
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

DISTRIBUTION = "wievle-ocp"
VERSION_KEY = "version"
#: The repository root when the toolkit runs from a checkout (wievle_ocp/ sits in it).
CHECKOUT_ROOT = Path(__file__).resolve().parents[1]
GIT_TIMEOUT_S = 5.0


def installed_version() -> str:
    """The version of the installed distribution (its metadata, from pyproject.toml);
    ``"0+unknown"`` for a source tree that was never installed."""
    try:
        return importlib.metadata.version(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        return "0+unknown"


def commit_of(root: Path) -> str | None:
    """Short hash of ``HEAD`` of the git work tree whose top folder is ``root``.

    Parameters
    ----------
    root : Path
        The folder expected at the top of the work tree.

    Returns
    -------
    str or None
        ``git rev-parse --short HEAD``; None when ``root`` is not the top of a work tree
        (an installed copy inside someone else's repository), git is not installed, or it
        fails.
    """
    try:
        done = subprocess.run(["git", "rev-parse", "--show-toplevel", "--short", "HEAD"],
                              cwd=root, capture_output=True, text=True,
                              timeout=GIT_TIMEOUT_S, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    lines = done.stdout.split()
    if done.returncode != 0 or len(lines) != 2:
        return None
    top, commit = lines
    return commit if Path(top).resolve() == Path(root).resolve() else None


@functools.cache
def version_info() -> dict[str, str]:
    """The ``"version"`` field: ``{"wievle-ocp": version, "commit": hash}``, the commit
    only from a checkout (module docstring). Asked of git once per process."""
    info = {DISTRIBUTION: installed_version()}
    commit = commit_of(CHECKOUT_ROOT)
    if commit is not None:
        info["commit"] = commit
    return info


def with_version(data: Mapping[str, Any]) -> dict[str, Any]:
    """``data`` with the ``"version"`` field first (the JSON a report writes)."""
    return {VERSION_KEY: version_info(), **data}


def version_line() -> str:
    """The version for prose: ``wievle-ocp 0.1.0 (commit a8b2768)``."""
    info = version_info()
    commit = f" (commit {info['commit']})" if "commit" in info else ""
    return f"{DISTRIBUTION} {info[DISTRIBUTION]}{commit}"
