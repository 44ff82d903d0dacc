"""A grid's cells run locally in parallel worker processes (``python -m zsrl_bench.launch.cell``),
one per cell, each with its share of the cores (or its GPU slot); a stop signal reaches every
worker and no further cell starts. The trainer holds a lock on its run directory, so two
launches never train a cell twice."""

from __future__ import annotations

import contextlib
import os
import queue
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

from zsrl_bench.core import signals
from zsrl_bench.core.errors import UserError
from zsrl_bench.launch.cell import (
    EXIT_LOCKED,
    INTERRUPTED_CODES,
    record_failed,
    worker_argv,
)
from zsrl_bench.launch.cell_state import ON_STALE, cell_state, set_aside
from zsrl_bench.launch.grid import Cell
from zsrl_bench.launch.progress_board import ProgressBoard
from zsrl_bench.records.runs import RunRecord, set_aside_records


def threads_per_worker(workers: int) -> int:
    return max(1, (os.cpu_count() or 1) // max(workers, 1))


def visible_gpus(cells: Sequence[Cell]) -> list[str]:
    """The GPUs that local workers spread ``device=cuda`` cells over: the entries of
    ``CUDA_VISIBLE_DEVICES`` when it is set, else every GPU torch sees; [] when no cell trains
    on plain ``cuda`` (``cuda:<i>`` cells keep the device they name)."""
    if not any(str(c.config.device) == "cuda" for c in cells):
        return []
    visible = os.environ.get("CUDA_VISIBLE_DEVICES")
    if visible is not None:
        return [gpu.strip() for gpu in visible.split(",") if gpu.strip()]
    import torch

    return [str(i) for i in range(torch.cuda.device_count())]


class Stopper:
    """A launch's stop switch: a stop signal sets it and goes on to every running worker (each
    records ``interrupted`` at its last checkpoint and exits); no cell starts after it."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._procs: set[subprocess.Popen] = set()
        self._lock = threading.Lock()

    @property
    def stopping(self) -> bool:
        return self.signum is not None

    def __call__(self, signum: int, frame: object) -> None:  # the signal handler
        with self._lock:
            first = self.signum is None
            self.signum = self.signum or signum
            procs = list(self._procs)
        if first:
            for proc in procs:
                _signal(proc, signum)

    def started(self, proc: subprocess.Popen) -> None:
        with self._lock:
            self._procs.add(proc)
            late = self.signum
        if late is not None:  # the signal came while this worker was starting
            _signal(proc, late)

    def ended(self, proc: subprocess.Popen) -> None:
        with self._lock:
            self._procs.discard(proc)


def _signal(proc: subprocess.Popen, signum: int) -> None:
    with contextlib.suppress(ProcessLookupError):  # it has just exited
        proc.send_signal(signum)


def run_cell_subprocess(cell: Cell, threads: int, gpu: str | None = None,
                        stopper: Stopper | None = None) -> tuple[Cell, int, float]:
    """Run one cell in a worker process (``launch/cell.py``); output goes to its train.log.

    ``gpu``: for a ``device=cuda`` cell, the one GPU the process sees (``CUDA_VISIBLE_DEVICES``),
    so parallel workers do not all land on GPU 0; the cell's config keeps ``device=cuda``.
    The worker runs in its own session, so a terminal's Ctrl-C reaches the launcher alone, which
    passes it on once (``stopper``).
    """
    cell.run_dir.mkdir(parents=True, exist_ok=True)
    threads = cell.config.threads or threads  # a cell's own threads= wins over the split
    env = {**os.environ, "OMP_NUM_THREADS": str(threads), "MKL_NUM_THREADS": str(threads)}
    if gpu is not None and str(cell.config.device) == "cuda":
        env["CUDA_VISIBLE_DEVICES"] = gpu
    began = time.perf_counter()
    with (cell.run_dir / "train.log").open("a") as log:
        log.write(f"# {cell.command()}\n")  # what the worker trains, as a command to rerun
        log.flush()
        proc = subprocess.Popen(worker_argv(cell.config), stdout=log, stderr=subprocess.STDOUT,
                                env=env, start_new_session=stopper is not None)
        if stopper is not None:
            stopper.started(proc)
        try:
            code = proc.wait()
        finally:
            if stopper is not None:
                stopper.ended(proc)
    stopped = stopper is not None and stopper.stopping  # its record says interrupted, if any
    if code not in (0, EXIT_LOCKED, *INTERRUPTED_CODES) and not stopped:
        record_failure(cell, code)
    return cell, code, time.perf_counter() - began



def record_failure(cell: Cell, code: int) -> None:
    """Make a failed cell's record say so also when its worker could not (killed, or dead
    before its first line): status failed, the log's last line as the error, the exit code."""
    log = cell.run_dir / "train.log"
    lines = [line for line in log.read_text().splitlines() if line.strip()] if log.is_file() else []
    record_failed(cell.run_dir, lines[-1] if lines else f"exit code {code}", code)


def failure_advice(codes: dict[int, int]) -> str:
    """What to do about failed cells, by exit code: 2 is bad input, 1 failed while training."""
    parts = []
    if codes.get(2):
        parts.append(f"{codes[2]} failed on their input (a grid option, the data or a run's "
                     f"own files: each error says which and what to do), then rerun")
    other = sum(n for code, n in codes.items() if code != 2)
    if other:
        parts.append(f"{other} failed while training: a rerun resumes them from their last "
                     f"checkpoint")
    return "; ".join(parts)




def gpu_of_slot(slot: int, gpus: Sequence[str], cells_per_gpu: int = 1) -> str:
    """The GPU of local worker slot ``slot``: slots 0..n-1 on the first GPU, the next n on the
    second, ... (n = ``cells_per_gpu``), round robin past the last."""
    return gpus[(slot // cells_per_gpu) % len(gpus)]


def launch_local(cells: Sequence[Cell], workers: int,
                 say: Callable[[str], None] = print, on_stale: str = "refuse",
                 failed_codes: dict[int, int] | None = None, progress_every: float = 0.0,
                 live: bool = False, cells_per_gpu: int = 1) -> dict[str, int]:
    """Run every unfinished, unlocked cell with ``workers`` parallel processes.

    A stale cell (its record holds another config) is refused by default (one error naming
    them), retrained after moving its record aside (``on_stale="rerun"``) or left alone
    (``"keep"``). ``failed_codes`` collects the exit codes of failed cells; ``progress_every``
    > 0 shows a :class:`ProgressBoard` every that many seconds. Returns counts:
    finished (now), failed, skipped_finished, skipped_running, skipped_stale.
    """
    if on_stale not in ON_STALE:
        raise UserError(f"on_stale={on_stale!r}; known: {', '.join(ON_STALE)}")
    counts = {"finished": 0, "failed": 0, "skipped_finished": 0, "skipped_running": 0,
              "skipped_stale": 0}
    todo, stale = [], []
    for cell in cells:
        state = cell_state(cell, exact=True)
        if state.state == "finished":
            counts["skipped_finished"] += 1
        elif state.state == "running":
            counts["skipped_running"] += 1
            say(f"skip (running elsewhere): {cell.label()}")
        elif state.state == "stale":
            stale.append((cell, state.error))
        else:
            todo.append(cell)
    if stale and on_stale == "refuse":
        cell, why = stale[0]
        raise UserError(f"{len(stale)} cell(s) are stale, their run records hold another config "
                        f"than the grid (e.g. {cell.label()}: {why}); rerun with "
                        f"on_stale=rerun to retrain them (old records move to "
                        f"<run_dir>.stale-N) or on_stale=keep to leave them and run the rest")
    for cell, _ in stale:
        if on_stale == "rerun":
            say(f"stale: {cell.label()}: record moved to {set_aside(cell.run_dir)}")
            todo.append(cell)
        else:
            counts["skipped_stale"] += 1
    aside = sum(len(set_aside_records(c.run_dir)) for c in cells)
    history = (f"; {aside} stale record(s) moved aside (<run_dir>.stale-N) are history, not "
               f"runs" if aside else "")
    say(f"{len(todo)} cell(s) to run with {workers} worker(s); {counts['skipped_finished']} "
        f"finished, {counts['skipped_running']} running elsewhere{history} (each cell's "
        f"output: <run_dir>/train.log)")
    threads = threads_per_worker(workers)
    gpus = visible_gpus(todo)
    slots: queue.SimpleQueue[int] = queue.SimpleQueue()  # a slot's GPU: gpu_of_slot
    for slot in range(max(1, workers)):
        slots.put(slot)
    stopper = Stopper()
    with signals.handling(stopper), ProgressBoard(say, progress_every, live) as board, \
            ThreadPoolExecutor(max_workers=max(1, workers)) as pool:

        def run(cell: Cell) -> tuple[Cell, int | None, float]:
            if stopper.stopping:  # told to stop: queued cells do not start
                return cell, None, 0.0
            board.started(cell)
            slot = slots.get()
            try:
                gpu = gpu_of_slot(slot, gpus, cells_per_gpu) if gpus else None
                return run_cell_subprocess(cell, threads, gpu, stopper)
            finally:
                slots.put(slot)
                board.finished(cell)

        futures = [pool.submit(run, cell) for cell in todo]
        stopped = {"interrupted": 0, "not started": 0}
        for done, future in enumerate(futures, 1):
            cell, code, seconds = future.result()
            if stopper.stopping and code != 0:
                stopped["not started" if code is None else "interrupted"] += 1
                continue
            if code == 0:
                counts["finished"] += 1
                outcome = "finished"
            elif code == EXIT_LOCKED:
                counts["skipped_running"] += 1
                outcome = "skipped (running elsewhere)"
            else:
                counts["failed"] += 1
                if failed_codes is not None:
                    failed_codes[code] = failed_codes.get(code, 0) + 1
                error = RunRecord(cell.run_dir).read_meta().get("error") or f"exit code {code}"
                outcome = f"FAILED: {error} (log: {cell.run_dir / 'train.log'})"
            say(f"[{done}/{len(todo)}] {cell.label()}: {outcome} ({seconds:.0f} s)")
    if stopper.signum is not None:
        raise signals.Interrupted(stopper.signum, f"{stopped['interrupted']} running cell(s) "
                                  f"stopped at their last checkpoint, {stopped['not started']} "
                                  f"not started, {counts['finished']} finished; rerun the same "
                                  f"command to resume")
    return counts
