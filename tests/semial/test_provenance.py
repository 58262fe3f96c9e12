import hashlib
import json
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from semial import provenance as prov_module
from semial.provenance import KEY_DEPENDENCIES, git_state, provenance, semial_version

REPO = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
needs_git = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")

# A commit with fixed content, names and dates has a fixed id (git's SHA-1 object format).
_AUTHOR = "A U Thor <author@example.org> 1700000000 +0000"
_GIT_ENV = {
    "GIT_AUTHOR_NAME": "A U Thor",
    "GIT_AUTHOR_EMAIL": "author@example.org",
    "GIT_AUTHOR_DATE": "1700000000 +0000",
    "GIT_COMMITTER_NAME": "A U Thor",
    "GIT_COMMITTER_EMAIL": "author@example.org",
    "GIT_COMMITTER_DATE": "1700000000 +0000",
}


def _git_object(kind: str, body: bytes) -> bytes:
    return hashlib.sha1(f"{kind} {len(body)}\0".encode() + body).digest()


def _expected_commit(name: str, content: bytes, message: str) -> str:
    """The id git gives a first commit of one file, computed from git's object format."""
    blob = _git_object("blob", content)
    tree = _git_object("tree", f"100644 {name}\0".encode() + blob)
    body = f"tree {tree.hex()}\nauthor {_AUTHOR}\ncommitter {_AUTHOR}\n\n{message}\n"
    return _git_object("commit", body.encode()).hex()


@pytest.fixture
def repo(tmp_path) -> Path:
    folder = tmp_path / "repo"
    folder.mkdir()
    (folder / "a.txt").write_bytes(b"hello\n")
    env = {"PATH": shutil.which("git").rsplit("/", 1)[0], "HOME": str(tmp_path), **_GIT_ENV}
    for args in (["init", "-q"], ["add", "a.txt"], ["commit", "-q", "-m", "first"]):
        cmd = ["git", "-c", "commit.gpgsign=false", "-C", str(folder), *args]
        subprocess.run(cmd, env=env, check=True, capture_output=True)
    return folder


def test_provenance_is_plain_data_from_the_metadata():
    got = provenance()
    assert json.loads(json.dumps(got)) == got
    assert set(got) == {"semial", "git_commit", "git_dirty", "python", "dependencies"}
    assert got["semial"] == semial_version() == PYPROJECT["version"]
    assert got["python"] == "{}.{}.{}".format(*sys.version_info[:3])
    assert list(got["dependencies"]) == list(KEY_DEPENDENCIES)
    assert got["dependencies"]["numpy"] == np.__version__
    # The environment `make` builds on Python 3.11 holds the lock's versions.
    if sys.version_info[:2] == (3, 11):
        lock = (REPO / "requirements" / "py311.txt").read_text().splitlines()
        pins = dict(line.split("==") for line in lock if "==" in line and line[0] != " ")
        for name, version in got["dependencies"].items():
            assert version == pins[name], name


def test_a_missing_distribution_is_none(monkeypatch):
    monkeypatch.setattr(prov_module, "KEY_DEPENDENCIES", ("numpy", "no-such-distribution"))
    deps = provenance()["dependencies"]
    assert deps == {"numpy": np.__version__, "no-such-distribution": None}


def test_recording_provenance_imports_no_heavy_library():
    code = (
        "import sys; from semial.provenance import provenance; provenance();"
        "print([m for m in ('numpy', 'torch', 'open3d', 'ompl', 'numba', 'scipy')"
        " if m in sys.modules])"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True
    )
    assert done.stdout.strip() == "[]"


@needs_git
def test_git_state_gives_the_commit_and_whether_tracked_files_changed(repo, monkeypatch):
    commit = _expected_commit("a.txt", b"hello\n", "first")
    assert git_state(repo) == (commit, False)
    (repo / "untracked.txt").write_text("new")
    assert git_state(repo) == (commit, False)  # untracked files do not make a tree dirty
    (repo / "a.txt").write_text("changed\n")
    assert git_state(repo) == (commit, True)
    # A GIT_DIR of the caller's shell does not redirect the question to another repository.
    monkeypatch.setenv("GIT_DIR", str(REPO / "nowhere"))
    assert git_state(repo) == (commit, True)


@needs_git
def test_no_commit_outside_a_checkout_and_no_failure_without_git(repo, tmp_path, monkeypatch):
    (repo / "sub").mkdir()
    assert git_state(repo / "sub") == (None, None)  # code below a checkout's top is no checkout
    plain = tmp_path / "plain"
    plain.mkdir()
    assert git_state(plain) == (None, None)
    (plain / ".git").write_text("gitdir: /no/such/folder\n")
    assert git_state(plain) == (None, None)  # git fails: no commit, no exception
    monkeypatch.setenv("PATH", str(tmp_path / "empty"))
    assert git_state(repo) == (None, None)  # no git program


@needs_git
def test_the_checkout_reports_its_own_commit():
    if not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    head = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()
    commit, dirty = git_state()
    assert commit == head and isinstance(dirty, bool)
    assert provenance()["git_commit"] == head


def test_the_citation_file_names_the_packages_version_and_licence():
    # CITATION.cff said MIT while LICENSE and pyproject.toml say BSD-3-Clause.
    top = {}
    for line in (REPO / "CITATION.cff").read_text().splitlines():
        if ":" in line and not line.startswith((" ", "-")):
            key, value = line.split(":", 1)
            top[key] = value.strip().strip('"')
    assert top["license"] == PYPROJECT["license"] == "BSD-3-Clause"
    assert (REPO / "LICENSE").read_text().startswith("BSD 3-Clause License")
    assert top["version"] == PYPROJECT["version"]
