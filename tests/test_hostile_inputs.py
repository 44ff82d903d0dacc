"""Hostile inputs, as a new user would try them: each is refused with exit code 2 and at most two
lines of stderr naming the key, file or value, and every file that existed before is unchanged.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time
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


SLOW_GRID = """name: slow
methods: [fb]
domains: [walker]
datasets: [random]
seeds: [0, 1]
source: local
train: {{steps: 100000, eval_every: 50000, checkpoint_every: 20, log_every: 20, preset: tiny,
        reward_set_size: 200, tasks: [stand], eval_episodes: 1, data_root: {root}}}
"""


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return Path(f"/proc/{pid}").exists() and "zombie" not in _state(pid)


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/status").read_text().lower()
    except OSError:
        return "zombie"


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_stops_the_grid_at_once(tmp_path: Path, collected_root: Path, signum: int,
                                         code: int) -> None:
    """The running cell records `interrupted` at its last checkpoint, the queued one never
    starts, the launcher says so in one line and exits 128 + signal; no process is left; a
    rerun resumes."""
    grid = tmp_path / "slow.yaml"
    grid.write_text(SLOW_GRID.format(root=collected_root))
    results = tmp_path / "results"
    args = [sys.executable, "-m", "zsrl_bench.cli", "grid", f"grid={grid}",
            f"results_root={results}", "workers=1", "progress_every=0"]
    launcher = subprocess.Popen(args, stderr=subprocess.PIPE, text=True)
    first = results / "runs/walker/local-random/full/fb/seed_0"
    deadline = time.monotonic() + 120
    while not (first / "checkpoints" / "latest.pt").is_file():  # training, one checkpoint in
        assert time.monotonic() < deadline and launcher.poll() is None, launcher.stderr.read()
        time.sleep(0.2)
    worker = int((first / ".lock").read_text().split()[1])
    launcher.send_signal(signum)
    _, err = launcher.communicate(timeout=60)
    assert launcher.returncode == code, err
    after = err.split("worker(s);", 1)[1].strip().splitlines()[1:]  # lines after the start line
    assert len(after) == 1 and "interrupted (SIG" in after[0], err
    assert "1 running cell(s) stopped at their last checkpoint, 1 not started" in after[0]
    meta = json.loads((first / "meta.json").read_text())
    assert meta["status"] == "interrupted" and meta["step"] > 0
    assert not (results / "runs/walker/local-random/full/fb/seed_1").exists()
    deadline = time.monotonic() + 10
    while _alive(worker):
        assert time.monotonic() < deadline, f"worker {worker} still running"
        time.sleep(0.1)
    status = subprocess.run([sys.executable, "-m", "zsrl_bench.cli", "status", f"grid={grid}",
                             f"results_root={results}"], capture_output=True, text=True)
    assert "interrupted" in status.stdout and "1 pending" in status.stdout
