"""Provenance says when a checkout's sources differ from the commit it names."""

from __future__ import annotations

import shutil
import subprocess

import pytest

from slosh.provenance import git_dirty

pytestmark = pytest.mark.skipif(shutil.which("git") is None, reason="git is not installed")


def _git(root, *args: str) -> None:
    subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True)


def test_a_checkout_is_dirty_only_when_its_package_sources_differ(tmp_path):
    assert git_dirty(tmp_path) is None  # not a checkout
    (tmp_path / "slosh").mkdir()
    (tmp_path / "slosh" / "engine.py").write_text("RTOL = 1e-8\n")
    (tmp_path / "pyproject.toml").write_text("[project]\nname = 'x'\n")
    (tmp_path / "README.md").write_text("docs\n")
    _git(tmp_path, "init", "-q")
    _git(tmp_path, "add", ".")
    _git(tmp_path, "-c", "user.name=t", "-c", "user.email=t@t", "commit", "-qm", "first")
    assert git_dirty(tmp_path) is False
    (tmp_path / "README.md").write_text("other docs\n")  # not what computes
    (tmp_path / "slosh" / "new.py").write_text("x = 1\n")  # untracked: not imported by the commit's code
    assert git_dirty(tmp_path) is False
    (tmp_path / "slosh" / "engine.py").write_text("RTOL = 1e-6\n")
    assert git_dirty(tmp_path) is True
    _git(tmp_path, "add", "slosh/engine.py")  # staged is still not committed
    assert git_dirty(tmp_path) is True
    _git(tmp_path, "checkout", "-q", "HEAD", "--", "slosh/engine.py")
    (tmp_path / "pyproject.toml").write_text("[project]\nname = 'y'\n")
    assert git_dirty(tmp_path) is True
