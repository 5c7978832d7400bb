"""What ``pip install`` puts on a user's machine: one package, with its data.

Oracle: the repository itself. Its layer folders install as subpackages of ``wievle_ocp``
(``[tool.setuptools.package-dir]``); the wheel built from it must hold nothing beside
``wievle_ocp/`` and its ``.dist-info`` (no generic top-level name such as ``models``), every
module of every folder, and every data file a user's run reads (presets, thrust tables,
gains, MPC settings, scenarios, the C step's sources), found by globbing the folders, not
by reading the package-data patterns that are under test. The wheel is then installed
into a folder of its own and imported from there, away from the repository.
"""

from __future__ import annotations

import ast
import os
import re
import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGE_DIR: dict[str, str] = tomllib.loads((ROOT / "pyproject.toml").read_text())[
    "tool"]["setuptools"]["package-dir"]
# the repository's folders, by the name they install under: {"wievle_ocp.models": models/}
FOLDERS = {"wievle_ocp": ROOT / "wievle_ocp",
           **{name: ROOT / folder for name, folder in PACKAGE_DIR.items()}}
# the data a user's run reads, per installed package (globbed in the repository)
DATA = {"wievle_ocp": ["scenarios/*.toml"],
        "wievle_ocp.models": ["presets/*.toml", "data/*.csv"],
        "wievle_ocp.controllers": ["gains/*.toml", "mpc/*.toml", "native/**/*.c",
                                   "native/**/*.h", "native/daqp/LICENSE"]}
# build products and local state that are not part of the source tree
NOT_SOURCE = shutil.ignore_patterns(".git", ".venv", "build", "dist", "results", "*.egg-info",
                                    "__pycache__", ".pytest_cache", ".ruff_cache")


def _installed_name(package: str, path: Path) -> str:
    """The wheel entry of a repository file of ``package``'s folder."""
    return "/".join([*package.split("."), *path.relative_to(FOLDERS[package]).parts])


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The wheel pip builds from a copy of the source tree (a build in place would leave
    build/ and egg-info behind in the repository)."""
    tmp = tmp_path_factory.mktemp("wheel")
    source = tmp / "source"
    shutil.copytree(ROOT, source, ignore=NOT_SOURCE, symlinks=True)
    done = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                           "--no-build-isolation", "--quiet", "-w", str(tmp / "dist"),
                           str(source)], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stdout + done.stderr
    (built,) = (tmp / "dist").glob("wievle_ocp-*.whl")
    return built


def test_wheel_claims_only_its_own_name(wheel: Path) -> None:
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names}
    dist_info = {t for t in top if re.fullmatch(r"wievle_ocp-[^/]+\.dist-info", t)}
    assert len(dist_info) == 1 and top - dist_info == {"wievle_ocp"}, sorted(top)


def test_wheel_holds_every_module_and_the_data(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    modules = [(p, f) for p, folder in FOLDERS.items() for f in folder.rglob("*.py")
               if "__pycache__" not in f.parts]
    assert len(modules) > 50
    missing = [str(f.relative_to(ROOT)) for p, f in modules if _installed_name(p, f) not in names]
    assert not missing, f"modules left out of the wheel: {missing}"
    data = [(p, f) for p, patterns in DATA.items() for pattern in patterns
            for f in FOLDERS[p].glob(pattern)]
    for pattern in ("models/presets/", "models/data/", "controllers/gains/", "controllers/mpc/",
                    "wievle_ocp/scenarios/", "controllers/native/daqp/src/"):
        assert any(str(f.relative_to(ROOT)).startswith(pattern) for _, f in data), pattern
    missing = [str(f.relative_to(ROOT)) for p, f in data if _installed_name(p, f) not in names]
    assert not missing, f"data files left out of the wheel: {missing}"


def test_installed_wheel_runs_from_its_own_folder(wheel: Path, tmp_path: Path) -> None:
    """Installed into an empty folder and imported from there: the presets, a scenario,
    the gains, the MPC settings and the C step's sources load from the installed copy."""
    target = tmp_path / "site"
    done = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "--quiet",
                           "--target", str(target), str(wheel)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stdout + done.stderr
    probe = """
import sys
from pathlib import Path
import wievle_ocp, wievle_ocp.models.params as params
from wievle_ocp.controllers import cascade, mpc_config, native
from wievle_ocp.scenario import load_scenario
site = Path(sys.argv[1]).resolve()
for module in (wievle_ocp, params, cascade, mpc_config, native):
    assert Path(module.__file__).resolve().is_relative_to(site), module.__file__
params.load_params("physical")
load_scenario("hover")
cascade.load_pid_gains("physical")
mpc_config.load_mpc_config("physical")
sources = list((Path(native.__file__).parent / "native").rglob("*.c"))
assert any(s.name == "wievle_ctrl.c" for s in sources), sources
print("ok", wievle_ocp.__version__)
"""
    env = dict(os.environ, PYTHONPATH=str(target))
    run = subprocess.run([sys.executable, "-c", probe, str(target)], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.startswith("ok "), run.stdout


def test_no_module_imports_a_bare_layer_name() -> None:
    """Every import of a layer says ``wievle_ocp.<layer>``: ``import models`` would find
    nothing once installed (or another project's ``models``)."""
    bare = {Path(folder).name for folder in PACKAGE_DIR.values()}
    offenders = []
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT)
        if rel.parts[0] in {".venv", ".git", "build"}:
            continue
        for node in ast.walk(ast.parse(path.read_text(), str(rel))):
            if isinstance(node, ast.Import):
                heads = [a.name.split(".")[0] for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                heads = [node.module.split(".")[0]]
            else:
                continue
            offenders += [f"{rel}:{node.lineno}: {h}" for h in heads if h in bare]
    assert not offenders, offenders
