"""Hostile inputs, as a new user would try them: each is refused with exit code 2 and at most two
lines of stderr naming the key, file or value, and every file that existed before is unchanged.
"""

from __future__ import annotations

import hashlib
import shutil
from pathlib import Path

import pytest

from zsrl_bench.cli import main
from zsrl_bench.launch.grid import GRID_DIR


def _md5s(root: Path) -> dict[str, str]:
    return {str(p.relative_to(root)): hashlib.md5(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


def refused(capsys, args: list[str], watch: list[Path], expect: str, code: int = 2) -> str:
    """Run ``zsrl args``; assert the exit code, at most two stderr lines containing ``expect``,
    and that no file under ``watch`` changed or vanished. Returns stderr."""
    before = {str(w): _md5s(w) if w.is_dir() else {"": hashlib.md5(w.read_bytes()).hexdigest()}
              for w in watch}
    capsys.readouterr()
    assert main(args) == code, args
    err = capsys.readouterr().err.strip()
    lines = err.splitlines()
    assert 1 <= len(lines) <= 2, err
    assert expect in err, err
    for w in watch:
        now = _md5s(w) if w.is_dir() else {"": hashlib.md5(w.read_bytes()).hexdigest()}
        assert {k: v for k, v in now.items() if k in before[str(w)]} == before[str(w)], w
    return err


@pytest.fixture
def other_grid(tmp_path: Path) -> Path:
    path = tmp_path / "mine.yaml"
    path.write_text("name: mine\nmethods: [fb]\ndomains: [walker]\ndatasets: [rnd]\nseeds: [0]\n")
    return path


def test_save_grid_does_not_replace_an_existing_file(capsys, other_grid: Path) -> None:
    for extra in ([], ["dry_run=true"]):
        refused(capsys, ["train", "-m", "seed=0,1", f"save_grid={other_grid}", *extra],
                [other_grid], "the file exists with other contents; pass overwrite=true")


def test_save_grid_never_writes_a_shipped_grid(capsys) -> None:
    shipped = GRID_DIR / "demo.yaml"
    refused(capsys, ["train", "-m", "seed=0,1", f"save_grid={shipped}", "overwrite=true",
                     "dry_run=true"], [shipped], "grid shipped with zsrl-bench")


def test_a_dry_run_writes_no_grid_file(capsys, tmp_path: Path) -> None:
    path = tmp_path / "new.yaml"
    assert main(["train", "-m", "seed=0,1", f"save_grid={path}", "dry_run=true"]) == 0
    assert not path.exists()


def test_run_dir_refuses_a_dataset_folder(capsys, collected: dict[str, Path],
                                          tmp_path: Path) -> None:
    dataset = tmp_path / "walker"
    shutil.copytree(collected["walker"], dataset)
    (dataset / "meta.json").write_text('{"policy": "random", "episodes": 2}\n')
    refused(capsys, ["train", "algorithm=uniform", "domain=walker", "dataset=random",
                     "source=local", f"data_root={collected['walker'].parents[2]}", "steps=2",
                     f"run_dir={dataset}"], [dataset],
            "not a zsrl-bench run record (buffer, meta.json)")
    assert not (dataset / ".lock").exists()
