"""Running a grid's cells: locally in parallel workers, or on Slurm through submitit.

Each cell is one training run whose run directory is fixed by its config, so a rerun skips
finished cells and resumes unfinished ones from their checkpoints. Either way a cell takes one
route, ``launch/cell.py``'s ``run_cell``: a local worker process runs it, a Slurm job runs it.
The trainer holds a lock on its run directory, so two launches never train a cell twice.
"""

from __future__ import annotations

import contextlib
import io
import os
import queue
import shutil
import subprocess
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

from zsrl_bench.core import signals
from zsrl_bench.core.errors import UserError
from zsrl_bench.launch.cell import (
    EXIT_LOCKED,
    INTERRUPTED_CODES,
    CellGroupJob,
    CellJob,
    record_failed,
    worker_argv,
)
from zsrl_bench.launch.grid import Cell, GridSpec
from zsrl_bench.launch.slurm_jobs import check_fits, write_slurm_job
from zsrl_bench.records.lock import is_locked
from zsrl_bench.records.runs import RunRecord, set_aside_records
from zsrl_bench.training.identity import config_difference, grid_difference


@dataclass
class CellState:
    """Where one cell stands: pending, running, interrupted, failed, finished."""

    state: str
    step: int
    steps: int
    error: str | None = None


def stale_keys(cell: Cell, exact: bool = False) -> list[str]:
    """Config keys in which the cell's run record differs from the cell ([] if none or no
    record): such a record is stale, another experiment than the grid now describes.

    By default the record is compared with what the cell states, which needs no method code
    (``zsrl status``, ``zsrl report``: no torch); ``exact=True`` also compares it with the file
    a run would write now, the method's current defaults included (``zsrl grid``, which loads
    the methods anyway). See ``training/identity.py``."""
    record = RunRecord(cell.run_dir)
    if not record.config_path.is_file():
        return []
    stated = grid_difference(record.config_path, cell.config)
    if stated or not exact:
        return stated
    from zsrl_bench.training.trainer import expected_config_yaml  # torch and the methods

    try:
        expected = expected_config_yaml(cell.config)
    except UserError:  # the cell itself is invalid (e.g. an unknown preset): training says so
        return []
    return config_difference(record.config_path, expected)


def cell_state(cell: Cell, exact: bool = False) -> CellState:
    """Where the cell stands by its run record (``exact``: as in ``stale_keys``)."""
    record = RunRecord(cell.run_dir)
    meta = record.read_meta()
    step, steps = int(meta.get("step") or 0), cell.config.steps
    stale = stale_keys(cell, exact)
    if stale:
        return CellState("stale", step, steps, f"record's config differs in {', '.join(stale)}")
    if meta.get("status") == "finished" and record.final_path.is_file():
        return CellState("finished", step, steps)
    if is_locked(cell.run_dir):
        return CellState("running", step, steps)
    if meta.get("status") == "failed":
        return CellState("failed", step, steps, meta.get("error"))
    if meta.get("status") in ("running", "interrupted"):  # stopped or died: resumable
        return CellState("interrupted", step, steps)
    return CellState("pending", step, steps)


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


ON_STALE = ("refuse", "rerun", "keep")


def progress_line(cell: Cell) -> str:
    """One cell's progress: state, step/total, updates/s and ETA from its progress.json."""
    progress = RunRecord(cell.run_dir).read_progress()
    step, steps = int(progress.get("step") or 0), cell.config.steps
    rate = float(progress.get("updates_per_s") or 0.0)
    if not progress:
        return f"{cell.label()}: starting (log: {cell.run_dir / 'train.log'})"
    eta = f", ETA {_duration((steps - step) / rate)}" if rate > 0 and step < steps else ""
    return (f"{cell.label()}: running {min(step, steps)}/{steps} "
            f"({100 * min(step, steps) / max(steps, 1):.0f}%), {rate:.1f} upd/s{eta}")


def _duration(seconds: float) -> str:
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m" if hours else f"{minutes}m{secs:02d}s"


class ProgressBoard:
    """Every ``every`` seconds, one line per running cell: rewritten in place on a terminal
    (``live``), printed as plain lines otherwise (a log)."""

    def __init__(self, say: Callable[[str], None], every: float, live: bool) -> None:
        self.say, self.every, self.live = say, every, live
        self.running: dict[Path, Cell] = {}
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.shown = 0
        self.thread = threading.Thread(target=self._loop, daemon=True)

    def __enter__(self) -> ProgressBoard:
        if self.every > 0:
            self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop.set()
        if self.thread.is_alive():
            self.thread.join()

    def started(self, cell: Cell) -> None:
        with self.lock:
            self.running[cell.run_dir] = cell

    def finished(self, cell: Cell) -> None:
        with self.lock:
            self.running.pop(cell.run_dir, None)
        self.shown = 0  # the next board starts below the finished cell's line

    def _loop(self) -> None:
        while not self.stop.wait(self.every):
            with self.lock:
                lines = [progress_line(cell) for cell in self.running.values()]
            if not lines:
                continue
            if self.live:  # move up over the previous board and clear each line
                prefix = f"\x1b[{self.shown}F" if self.shown else ""
                self.say(prefix + "\n".join(f"\x1b[2K{line}" for line in lines))
                self.shown = len(lines)
            else:
                for line in lines:
                    self.say(f"[progress] {line}")


def set_aside(run_dir: Path) -> Path:
    """Move a stale run directory out of the way (``<run_dir>.stale-<n>``); returns the new path."""
    n = 1
    while run_dir.with_name(f"{run_dir.name}.stale-{n}").exists():
        n += 1
    return run_dir.rename(run_dir.with_name(f"{run_dir.name}.stale-{n}"))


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


def _sbatch_reason(err: Exception) -> str:
    """sbatch's own error line out of submitit's exception text."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    errors = [line for line in lines if "error" in line.lower()]
    return (errors or lines or [type(err).__name__])[-1]


def check_slurm_launch(spec: GridSpec) -> None:
    """Before any work: ``sbatch`` is there and a node can hold one task of the grid."""
    if spec.slurm.cluster not in (None, "slurm"):  # submitit's local or debug executor
        return
    if shutil.which("sbatch") is None:
        raise UserError("launcher=slurm: no `sbatch` on this machine's PATH; run on a Slurm login "
                        "node, or try scripts/slurm_test_cluster.sh start (docs/cli.md), or use "
                        "launcher=local")
    check_fits(spec.slurm.cpus, spec.slurm.mem_gb, spec.slurm.partition)


def launch_slurm(spec: GridSpec, cells: Sequence[Cell], results_root: Path,
                 say: Callable[[str], None] = print, cells_per_gpu: int = 1) -> list[object]:
    """Submit the unfinished cells as one submitit job array, ``cells_per_gpu`` cells per job
    (they share its GPU, each in its own process); returns the jobs."""
    import submitit

    states = {c.run_dir: cell_state(c, exact=True).state for c in cells}
    stale = [c for c in cells if states[c.run_dir] == "stale"]
    if stale:
        raise UserError(f"{len(stale)} cell(s) are stale (their run records hold another config "
                        f"than the grid, e.g. {stale[0].label()}); run `zsrl status` for the "
                        f"keys, then move those run directories aside or change the grid")
    todo = [c for c in cells if states[c.run_dir] not in ("finished", "running")]
    if not todo:
        say("every cell is finished or running: nothing to submit")
        return []
    check_slurm_launch(spec)
    folder = Path(spec.slurm.folder or results_root / "slurm" / spec.name)
    executor = submitit.AutoExecutor(folder=folder, cluster=spec.slurm.cluster,
                                     slurm_max_num_timeout=spec.slurm.max_requeues)
    gpus = spec.slurm.gpus if any(str(c.config.device).startswith("cuda") for c in todo) else 0
    if gpus != spec.slurm.gpus:
        say(f"the cells run on the CPU: asking Slurm for no GPU (slurm.gpus={spec.slurm.gpus} "
            f"applies to device=cuda cells)")
    params = dict(name=f"zsrl-{spec.name}", timeout_min=spec.slurm.time_min,
                  cpus_per_task=spec.slurm.cpus, mem_gb=spec.slurm.mem_gb,
                  slurm_array_parallelism=spec.slurm.array_parallelism,
                  slurm_signal_delay_s=spec.slurm.signal_delay_s)
    if gpus:
        params["gpus_per_node"] = gpus
    if spec.slurm.partition:
        params["slurm_partition"] = spec.slurm.partition
    executor.update_parameters(**params)
    groups = [todo[i:i + cells_per_gpu] for i in range(0, len(todo), cells_per_gpu)]
    try:  # submitit prints sbatch's stderr itself on a refusal: the one line below says it
        with contextlib.redirect_stderr(io.StringIO()), executor.batch():
            jobs = [executor.submit(CellJob(group[0].config) if len(group) == 1 else
                                    CellGroupJob([c.config for c in group])) for group in groups]
    except submitit.core.utils.FailedJobError as err:  # sbatch refused: say why, in one line
        raise UserError(f"sbatch refused the job array: {_sbatch_reason(err)}; change the "
                        f"setting it names (slurm.gpus=, slurm.cpus=, slurm.mem_gb=, "
                        f"slurm.partition=, slurm.time_min=; `sinfo` lists what the cluster "
                        f"has)") from None
    if executor.cluster == "slurm":  # `zsrl status` shows each job's state (not local ids)
        for job, group in zip(jobs, groups, strict=True):
            for cell in group:
                write_slurm_job(cell.run_dir, str(getattr(job, "job_id", "")))
    ids = [getattr(j, "job_id", "?") for j in jobs]
    say(f"submitted {len(jobs)} job(s) to {executor.cluster} (logs: {folder}); ids: "
        f"{', '.join(map(str, ids[:5]))}{' ...' if len(ids) > 5 else ''}")
    return jobs
