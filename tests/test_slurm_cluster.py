"""Grids on a real Slurm cluster (`scripts/slurm_test_cluster.sh start`, which `.ci/run` starts):
cells submitted with `launcher=slurm` finish through the same route as a local worker with the
same numbers, survive a requeue and a scancel by resuming from their checkpoint, fail their
Slurm task when they fail, share a task with `cells_per_gpu`, and get the resources the grid
asks for; a refusal by sbatch is one line. Skipped where no cluster answers."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from zsrl_bench.cli import main
from zsrl_bench.launch.slurm_jobs import job_states, slurm_job


def _cluster_answers() -> bool:
    if shutil.which("sbatch") is None or shutil.which("sinfo") is None:
        return False
    try:  # without a controller sinfo retries for a while: give up after 20 s
        done = subprocess.run(["sinfo", "-h", "-o", "%t"], capture_output=True, text=True,
                              timeout=20)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return done.returncode == 0 and any(s in done.stdout for s in ("idle", "mix", "alloc"))


pytestmark = pytest.mark.skipif(not _cluster_answers(),
                                reason="no Slurm cluster answers (scripts/slurm_test_cluster.sh "
                                       "start, then export SLURM_CONF)")

RESOURCES = ["slurm.cpus=1", "slurm.mem_gb=2", "slurm.time_min=5"]  # unless a test gives its own


def _grid(path: Path, method: str = "uniform", seeds: str = "[0, 1]", **train: object) -> Path:
    options = {"steps": 20, "eval_every": 10, "eval_episodes": 1, "log_every": 10,
               "preset": "tiny", "reward_set_size": 300, "device": "cpu", "tasks": ["stand"],
               "threads": 1, **train}  # one thread: the same float sums in a task and locally
    body = ", ".join(f"{k}: {json.dumps(v)}" for k, v in options.items())
    path.write_text(f"name: {path.stem}\nprotocol: 2\nmethods: [{method}]\ndomains: [walker]\n"
                    f"datasets: [random]\nseeds: {seeds}\nsource: local\ntrain: {{{body}}}\n")
    return path


def _launch(grid: Path, results: Path, data: Path, *extra: str) -> int:
    given = {option.split("=")[0] for option in extra}
    defaults = [r for r in RESOURCES if r.split("=")[0] not in given]
    return main(["grid", f"grid={grid}", "launcher=slurm", f"results_root={results}",
                 f"data_root={data}", *defaults, *extra])


def _runs(results: Path) -> list[Path]:
    return sorted(p.parent for p in (results / "runs").rglob("slurm.json"))


def _meta(run: Path) -> dict:
    try:
        return json.loads((run / "meta.json").read_text())
    except (OSError, ValueError):
        return {}


def _wait(check: Callable[[], bool], what: str, timeout: float = 180) -> None:
    deadline = time.monotonic() + timeout
    while not check():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.5)


def _step(run: Path) -> int:
    try:
        return int(json.loads((run / "progress.json").read_text())["step"])
    except (OSError, ValueError, KeyError):
        return 0


def _local_twin(grid: Path, tmp_path: Path, data: Path) -> Path:
    results = tmp_path / "local"
    assert main(["grid", f"grid={grid}", "workers=1", f"results_root={results}",
                 f"data_root={data}"]) == 0
    return results


def _same_evaluations(slurm_run: Path, local_results: Path) -> None:
    local = local_results / slurm_run.relative_to(slurm_run.parents[5])
    assert (slurm_run / "eval.csv").read_text() == (local / "eval.csv").read_text()


def _stopped_mid_run(grid_path: Path, data: Path, steps: int, eval_every: int,
                     stop: list[str]) -> tuple[Path, Path, Path, str]:
    """A one-cell FB grid (checkpoint every 50 updates) on Slurm, stopped by ``stop + [job]``
    once it passed 100 updates, its record `interrupted`: (grid, results, run, job)."""
    grid = _grid(grid_path, "fb", "[0]", steps=steps, eval_every=eval_every,
                 checkpoint_every=50, log_every=50)
    results = grid_path.parent / "slurm"
    assert _launch(grid, results, data) == 0
    [run] = _runs(results)
    _wait(lambda: _step(run) >= 100, "100 updates")
    job = slurm_job(run)
    subprocess.run([*stop, job], check=True)
    _wait(lambda: _meta(run).get("status") == "interrupted", "the interrupted record")
    return grid, results, run, job


def test_a_grid_finishes_on_slurm_with_the_local_numbers(tmp_path: Path,
                                                         collected_root: Path) -> None:
    grid = _grid(tmp_path / "two.yaml")
    results = tmp_path / "slurm"
    assert _launch(grid, results, collected_root, "slurm.array_parallelism=1") == 0
    runs = _runs(results)
    assert len(runs) == 2
    _wait(lambda: all(_meta(r).get("status") == "finished" for r in runs), "two finished cells")
    local = _local_twin(grid, tmp_path, collected_root)
    for run in runs:
        _same_evaluations(run, local)
    # the resources reach Slurm as the grid gives them
    shown = subprocess.run(["scontrol", "show", "job", slurm_job(runs[0])], capture_output=True,
                           text=True).stdout
    for field in ("NumCPUs=1", "TimeLimit=00:05:00", "Partition=debug", "ArrayTaskThrottle=1"):
        assert field in shown, (field, shown)
    assert "mem=2G" in shown or "MinMemoryNode=2G" in shown, shown


def test_a_requeued_cell_resumes_with_the_same_numbers(tmp_path: Path,
                                                       collected_root: Path) -> None:
    """`scontrol requeue` of a running task: SIGTERM, the run records `interrupted` at its
    checkpoint, Slurm runs the task again and it resumes there, training no step twice."""
    grid, results, run, job = _stopped_mid_run(tmp_path / "long.yaml", collected_root, 600, 300,
                                               ["scontrol", "requeue"])
    # a requeued job waits for its begin time; start it now
    _wait(lambda: job_states([job]).get(job) == "PENDING", "the requeued job pending", 60)
    subprocess.run(["scontrol", "update", f"JobId={job}", "StartTime=now"], check=True)
    _wait(lambda: _meta(run).get("status") == "finished", "the resumed cell finished")
    meta = _meta(run)
    assert meta["resumed_at"] and meta["resumed_at"] % 50 == 0 and meta["step"] == 600
    rows = (run / "eval.csv").read_text().splitlines()[1:]
    assert len(rows) == len(set(rows))  # no evaluation written twice
    _same_evaluations(run, _local_twin(grid, tmp_path, collected_root))


def test_a_cell_past_its_time_limit_is_requeued_and_finishes(tmp_path: Path,
                                                            collected_root: Path) -> None:
    """slurm.time_min=1 with Slurm's warning 30 s before: submitit checkpoints and requeues the
    task (up to slurm.max_requeues), each run resumes the cell, and it finishes."""
    grid = _grid(tmp_path / "limit.yaml", "fb", "[0]", steps=12_000, eval_every=6_000,
                 checkpoint_every=200, log_every=100)
    results = tmp_path / "slurm"
    assert _launch(grid, results, collected_root, "slurm.time_min=1", "slurm.signal_delay_s=30",
                   "slurm.max_requeues=5") == 0
    [run] = _runs(results)
    job = slurm_job(run)

    def finished_or_started() -> bool:  # a requeued task waits for its begin time: start it
        if job_states([job]).get(job) == "PENDING":
            subprocess.run(["scontrol", "update", f"JobId={job}", "StartTime=now"])
        return _meta(run).get("status") == "finished"

    _wait(finished_or_started, "the cell finished across requeues", 300)
    shown = subprocess.run(["scontrol", "show", "job", job], capture_output=True,
                           text=True).stdout
    assert "Restarts=0" not in shown, shown
    meta = _meta(run)
    assert meta["step"] == 12_000 and meta["resumed_at"] and meta["resumed_at"] % 200 == 0
    rows = (run / "eval.csv").read_text().splitlines()[1:]
    assert len(rows) == len(set(rows))


def test_scancel_records_interrupted_and_a_rerun_resumes(tmp_path: Path, collected_root: Path,
                                                         capsys) -> None:
    grid, results, run, job = _stopped_mid_run(tmp_path / "cancel.yaml", collected_root, 400, 400,
                                               ["scancel"])
    capsys.readouterr()
    assert main(["status", f"grid={grid}", f"results_root={results}"]) == 0
    row = capsys.readouterr().out.splitlines()[1]
    assert "interrupted" in row and f"slurm {job}" in row
    assert _launch(grid, results, collected_root) == 0  # a new task resumes the cell
    _wait(lambda: _meta(run).get("status") == "finished", "the resumed cell finished")
    assert _meta(run)["resumed_at"] >= 100


def test_a_failing_cell_fails_its_slurm_task(tmp_path: Path, collected_root: Path) -> None:
    grid = _grid(tmp_path / "fails.yaml", seeds="[0]", reward_set_size=100_000_000)
    results = tmp_path / "slurm"
    assert _launch(grid, results, collected_root) == 0
    [run] = _runs(results)
    _wait(lambda: _meta(run).get("status") == "failed", "the failed record")
    assert "exceeds the dataset's" in _meta(run)["error"]
    job = slurm_job(run)
    _wait(lambda: job_states([job]).get(job) == "FAILED", "the FAILED task", 60)


def test_cells_per_gpu_puts_two_cells_in_one_task(tmp_path: Path, collected_root: Path) -> None:
    grid = _grid(tmp_path / "pair.yaml")
    results = tmp_path / "slurm"
    assert _launch(grid, results, collected_root, "cells_per_gpu=2") == 0
    runs = _runs(results)
    assert len(runs) == 2 and slurm_job(runs[0]) == slurm_job(runs[1])
    _wait(lambda: all(_meta(r).get("status") == "finished" for r in runs), "both cells")


@pytest.mark.parametrize(("option", "words"), [
    ("slurm.partition=nosuch", "sbatch refused the job array"),
    ("slurm.cpus=4096", "slurm.cpus=4096: the largest node"),
])
def test_an_sbatch_refusal_is_one_line(tmp_path: Path, collected_root: Path, option: str,
                                       words: str) -> None:
    # in a process of its own: submitit's logging handler keeps the stderr it first saw
    grid = _grid(tmp_path / "bad.yaml")
    results = tmp_path / "slurm"
    done = subprocess.run([sys.executable, "-m", "zsrl_bench.cli", "grid", f"grid={grid}",
                           "launcher=slurm", f"results_root={results}",
                           f"data_root={collected_root}", *RESOURCES, option],
                          capture_output=True, text=True, timeout=120)
    err = [line for line in done.stderr.strip().splitlines()
           if not line.startswith("the cells run on the CPU")]
    assert done.returncode == 2 and len(err) == 1 and words in err[0], done.stderr
    assert not _runs(results)
