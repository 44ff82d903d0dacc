"""Running a grid's cells: locally in parallel workers, or on Slurm through submitit.

Each cell is one ``zsrl train`` run whose run directory is fixed by its config, so a rerun
skips finished cells and resumes unfinished ones from their checkpoints. The trainer holds a
lock on its run directory, so two launches of one grid never train a cell twice.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from zsrl_bench.launch.grid import Cell, GridSpec
from zsrl_bench.records.lock import RunLocked, is_locked
from zsrl_bench.records.runs import RunRecord

EXIT_LOCKED = 3  # `zsrl train` exit code when another process holds the run's lock


@dataclass
class CellState:
    """Where one cell stands: pending, running, interrupted, failed, finished."""

    state: str
    step: int
    steps: int
    error: str | None = None


def cell_state(cell: Cell) -> CellState:
    record = RunRecord(cell.run_dir)
    meta = record.read_meta()
    step, steps = int(meta.get("step") or 0), cell.config.steps
    if meta.get("status") == "finished" and record.final_path.is_file():
        return CellState("finished", step, steps)
    if is_locked(cell.run_dir):
        return CellState("running", step, steps)
    if meta.get("status") == "failed":
        return CellState("failed", step, steps, meta.get("error"))
    if meta.get("status") == "running":  # its process died without a word: resumable
        return CellState("interrupted", step, steps)
    return CellState("pending", step, steps)


def threads_per_worker(workers: int) -> int:
    return max(1, (os.cpu_count() or 1) // max(workers, 1))


def run_cell_subprocess(cell: Cell, threads: int) -> tuple[Cell, int, float]:
    """Run one cell as ``python -m zsrl_bench.cli train ...``; output goes to its train.log."""
    cell.run_dir.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    began = time.perf_counter()
    with (cell.run_dir / "train.log").open("a") as log:
        code = subprocess.call([sys.executable, "-m", "zsrl_bench.cli.app", "train", *cell.argv(),
                                "progress=false"], stdout=log, stderr=subprocess.STDOUT, env=env)
    return cell, code, time.perf_counter() - began


def launch_local(cells: Sequence[Cell], workers: int,
                 say: Callable[[str], None] = print) -> dict[str, int]:
    """Run every unfinished, unlocked cell with ``workers`` parallel processes.

    Returns counts: finished (now), failed, skipped_finished, skipped_running.
    """
    counts = {"finished": 0, "failed": 0, "skipped_finished": 0, "skipped_running": 0}
    todo = []
    for cell in cells:
        state = cell_state(cell).state
        if state == "finished":
            counts["skipped_finished"] += 1
        elif state == "running":
            counts["skipped_running"] += 1
            say(f"skip (running elsewhere): {cell.label()}")
        else:
            todo.append(cell)
    say(f"{len(todo)} cell(s) to run with {workers} worker(s); {counts['skipped_finished']} "
        f"finished, {counts['skipped_running']} running elsewhere")
    threads = threads_per_worker(workers)
    with ThreadPoolExecutor(max_workers=max(1, workers)) as pool:
        futures = [pool.submit(run_cell_subprocess, cell, threads) for cell in todo]
        for done, future in enumerate(futures, 1):
            cell, code, seconds = future.result()
            if code == 0:
                counts["finished"] += 1
                outcome = "finished"
            elif code == EXIT_LOCKED:
                counts["skipped_running"] += 1
                outcome = "skipped (running elsewhere)"
            else:
                counts["failed"] += 1
                error = RunRecord(cell.run_dir).read_meta().get("error") or f"exit code {code}"
                outcome = f"FAILED: {error} (log: {cell.run_dir / 'train.log'})"
            say(f"[{done}/{len(todo)}] {cell.label()}: {outcome} ({seconds:.0f} s)")
    return counts


class TrainJob:
    """A submitit job training one cell; on timeout or preemption it requeues itself and the
    trainer resumes from its latest checkpoint."""

    def __init__(self, argv: list[str]):
        self.argv = argv

    def __call__(self) -> int:
        """Train the cell in this process (the trainer directly, no CLI); a failed run raises
        ``RunFailed`` so that the job is marked failed. Returns 0, or EXIT_LOCKED when another
        process holds the run's lock."""
        from zsrl_bench.core.config import parse
        from zsrl_bench.training.trainer import TrainConfig, run_train

        try:
            run_train(parse(TrainConfig, [*self.argv, "progress=false"]))
        except RunLocked:
            return EXIT_LOCKED
        return 0

    def checkpoint(self) -> object:
        import submitit

        return submitit.helpers.DelayedSubmission(TrainJob(self.argv))


def launch_slurm(spec: GridSpec, cells: Sequence[Cell], results_root: Path,
                 say: Callable[[str], None] = print) -> list[object]:
    """Submit the unfinished cells as one submitit job array; returns the jobs."""
    import submitit

    todo = [c for c in cells if cell_state(c).state not in ("finished", "running")]
    folder = Path(spec.slurm.folder or results_root / "slurm" / spec.name)
    executor = submitit.AutoExecutor(folder=folder, cluster=spec.slurm.cluster,
                                     slurm_max_num_timeout=spec.slurm.max_requeues)
    params = dict(name=f"zsrl-{spec.name}", timeout_min=spec.slurm.time_min,
                  gpus_per_node=spec.slurm.gpus, cpus_per_task=spec.slurm.cpus,
                  mem_gb=spec.slurm.mem_gb, slurm_array_parallelism=spec.slurm.array_parallelism)
    if spec.slurm.partition:
        params["slurm_partition"] = spec.slurm.partition
    executor.update_parameters(**params)
    with executor.batch():
        jobs = [executor.submit(TrainJob(cell.argv())) for cell in todo]
    ids = [getattr(j, "job_id", "?") for j in jobs]
    say(f"submitted {len(jobs)} job(s) to {executor.cluster} (logs: {folder}); ids: "
        f"{', '.join(map(str, ids[:5]))}{' ...' if len(ids) > 5 else ''}")
    return jobs
