"""The "version" field of the reports (wievle_ocp/provenance.py): the installed version, and
the commit only from the toolkit's own checkout, whatever git does."""

import importlib.metadata
import json
import shutil
import subprocess
from pathlib import Path

import pytest

import wievle_ocp
from wievle_ocp import provenance
from wievle_ocp.studies import controllability

REPO = Path(__file__).resolve().parents[1]
needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def _git(cwd, *args):
    return subprocess.run(["git", *args], cwd=cwd, capture_output=True, text=True,
                          check=True).stdout.strip()


def test_version_is_the_installed_distributions(monkeypatch):
    """The distribution's version (the commit, against git, in tests/test_run_files.py)."""
    info = provenance.version_info()
    assert info["wievle-ocp"] == importlib.metadata.version("wievle-ocp")
    assert wievle_ocp.__version__ == info["wievle-ocp"]
    assert provenance.with_version({"a": 1}) == {"version": info, "a": 1}
    assert list(provenance.with_version({"a": 1})) == ["version", "a"]
    monkeypatch.setattr(provenance, "DISTRIBUTION", "wievle-ocp-never-installed")
    assert provenance.installed_version() == "0+unknown"


@needs_git
def test_commit_only_at_the_top_of_a_work_tree(tmp_path):
    """A repository's own HEAD; nothing for a folder inside someone else's repository (an
    installed copy in a project's virtualenv) or outside any."""
    repo = tmp_path / "repo"
    (repo / "site-packages").mkdir(parents=True)
    _git(repo, "init", "-q")
    (repo / "f").write_text("x")
    _git(repo, "add", "f")
    _git(repo, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-q", "-m", "one")
    assert provenance.commit_of(repo) == _git(repo, "rev-parse", "--short", "HEAD")
    assert provenance.commit_of(repo / "site-packages") is None
    (tmp_path / "plain").mkdir()
    assert provenance.commit_of(tmp_path / "plain") is None


def test_no_git_no_commit_and_no_error(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))          # no git on the PATH
    assert provenance.commit_of(REPO) is None
    monkeypatch.chdir(tmp_path)
    assert provenance.commit_of(tmp_path / "missing") is None      # no such folder either


def test_a_study_report_carries_the_version(tmp_path):
    controllability.write_report(["thesis"], tmp_path)
    data = json.loads((tmp_path / "report.json").read_text())
    assert data["version"] == provenance.version_info()
    assert [line.split(":")[0] for line in controllability.index_headlines(tmp_path)] == [
        "- `thesis`"]                                    # the field is not a preset
