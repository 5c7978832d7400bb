"""All-or-nothing file writes: a file or a folder is this run's or the previous one's.

Every file is written to a temporary name in the target folder and renamed into place
(:func:`atomic_write`, :func:`atomic_write_text`); a whole output folder is staged beside
its target and renamed onto it (:func:`atomic_directory`). A crash or Ctrl-C never leaves
a half-written results file.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


def atomic_write(path: Path, write: Callable[[Any], None], mode: str = "wb") -> Path:
    """Write through ``write(fileobj)`` into a temporary file, then rename onto ``path``."""
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as handle:
            write(handle)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_text(path: Path, text: str) -> Path:
    """Atomically write a text file."""
    return atomic_write(path, lambda f: f.write(text), mode="w")


@contextmanager
def atomic_directory(path: Path) -> Iterator[Path]:
    """A staging folder that replaces ``path`` when the block ends without an exception.

    A study writes its files into the yielded folder; at the end the previous ``path``
    (if any) is moved aside, the staging folder renamed onto ``path`` and the old one
    removed. An exception (or Ctrl-C) removes the staging folder and leaves ``path`` as it
    was: the results are the previous run's or this run's, never a mixture.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".stage"))
    try:
        yield stage
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        raise
    old = None
    if path.exists():
        old = Path(tempfile.mkdtemp(dir=path.parent, prefix=f".{path.name}.", suffix=".old"))
        os.replace(path, old / path.name)
    os.replace(stage, path)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)
