"""Run provenance: which code a run ran, untracked source files and the diff's hash included."""

from __future__ import annotations

import subprocess
from pathlib import Path

from zsrl_bench.records.runs import source_state


def git(repo: Path, *args: str) -> None:
    subprocess.run(["git", "-c", "user.email=t@t", "-c", "user.name=t", *args], cwd=repo,
                   check=True, capture_output=True)


def test_source_state_sees_untracked_files_and_hashes_the_diff(tmp_path: Path):
    git(tmp_path, "init", "-q")
    (tmp_path / ".gitignore").write_text("results/\n")
    (tmp_path / "fb.py").write_text("x = 1\n")
    git(tmp_path, "add", ".")
    git(tmp_path, "commit", "-q", "-m", "c")
    clean = source_state(tmp_path)
    assert clean["git_diff_sha256"] is None and not clean["git_commit"].endswith("-dirty")
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "run.csv").write_text("ignored\n")  # ignored files do not count
    assert source_state(tmp_path) == clean
    (tmp_path / "uniform.py").write_text("y = 2\n")  # a new, untracked method
    untracked = source_state(tmp_path)
    assert untracked["git_commit"] == clean["git_commit"] + "-dirty"
    assert len(untracked["git_diff_sha256"]) == 64
    (tmp_path / "uniform.py").write_text("y = 3\n")
    assert source_state(tmp_path)["git_diff_sha256"] != untracked["git_diff_sha256"]
    (tmp_path / "uniform.py").unlink()
    (tmp_path / "fb.py").write_text("x = 2\n")  # a tracked change
    edited = source_state(tmp_path)
    assert edited["git_commit"].endswith("-dirty") and edited["git_diff_sha256"] not in (
        None, untracked["git_diff_sha256"])


def test_source_state_outside_a_checkout(tmp_path: Path):
    assert source_state(tmp_path / "nowhere") == {"git_commit": "unknown",
                                                   "git_diff_sha256": "unknown"}
