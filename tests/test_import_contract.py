"""The layering of docs/design.md ("Who may import whom"), checked by import-linter.

The contracts are ``[tool.importlinter]`` in pyproject.toml. import-linter (grimp) finds a
package's modules by walking the package's folder, but the layers install as
``wievle_ocp.models`` etc. from the repository's own folders
(``[tool.setuptools.package-dir]``), which the editable install maps with an import hook
grimp does not consult: run on the repository it sees only ``wievle_ocp/``. So the test lays
the package out as installed, a temporary ``wievle_ocp/`` of symbolic links (the entries of
``wievle_ocp/`` and each mapped folder under its subpackage name, read from pyproject.toml),
and runs ``lint-imports`` with that tree first on the path.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())
LINT_IMPORTS = Path(sys.executable).parent / "lint-imports"


def installed_layout(tmp: Path) -> Path:
    """A folder holding ``wievle_ocp/`` as pip installs it, made of links to the repository."""
    package = tmp / "wievle_ocp"
    package.mkdir()
    for entry in (ROOT / "wievle_ocp").iterdir():
        if entry.name != "__pycache__":
            (package / entry.name).symlink_to(entry)
    for name, folder in PYPROJECT["tool"]["setuptools"]["package-dir"].items():
        parent, _, sub = name.rpartition(".")
        assert parent == "wievle_ocp", f"package-dir {name!r}: not a subpackage of wievle_ocp"
        (package / sub).symlink_to(ROOT / folder, target_is_directory=True)
    return tmp


def lint_imports(tmp: Path) -> subprocess.CompletedProcess[str]:
    """``lint-imports`` on pyproject.toml's contracts, over the installed layout."""
    env = dict(os.environ, PYTHONPATH=str(installed_layout(tmp)))
    return subprocess.run([str(LINT_IMPORTS), "--no-cache", str(ROOT / "pyproject.toml")],
                          cwd=tmp, env=env, capture_output=True, text=True, timeout=300)


def test_layers_of_the_design_hold(tmp_path: Path) -> None:
    """Every contract is kept, over every module of every layer (the exhaustive layers
    contract fails on a module of wievle_ocp/ that no layer names)."""
    if not LINT_IMPORTS.exists():
        pytest.fail(f"{LINT_IMPORTS}: missing (pip install -e '.[test]' installs import-linter)")
    done = lint_imports(tmp_path)
    assert done.returncode == 0, done.stdout + done.stderr
    contracts = PYPROJECT["tool"]["importlinter"]["contracts"]
    assert f"Contracts: {len(contracts)} kept, 0 broken." in done.stdout, done.stdout
    # the layout really holds the layers: grimp analysed their modules, not only wievle_ocp/
    analysed = int(done.stdout.split("Analyzed ")[1].split(" files")[0])
    in_layers = sum(1 for folder in PYPROJECT["tool"]["setuptools"]["package-dir"].values()
                    for _ in (ROOT / folder).rglob("*.py"))
    assert analysed >= in_layers + len(list((ROOT / "wievle_ocp").glob("*.py"))), done.stdout
