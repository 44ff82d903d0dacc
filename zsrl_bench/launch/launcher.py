"""Launching a grid's or a sweep's cells: the launch options, the checks before anything runs
(options, each cell's method config, memory for local workers) and the choice of launcher (local
workers or a submitit job array). The CLI's ``zsrl grid`` and ``zsrl train -m`` call this."""

from __future__ import annotations

import os
import signal
import sys
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass

from zsrl_bench.core import signals
from zsrl_bench.core.config import check_counts, option
from zsrl_bench.core.errors import UserError
from zsrl_bench.core.paths import results_root
from zsrl_bench.core.plugins import declared_names
from zsrl_bench.launch.cell_state import ON_STALE
from zsrl_bench.launch.grid import Cell, GridSpec
from zsrl_bench.launch.local_workers import (
    failure_advice,
    gpu_of_slot,
    launch_local,
    visible_gpus,
)
from zsrl_bench.launch.slurm_launch import launch_slurm
from zsrl_bench.records.runs import check_run_folder
from zsrl_bench.training.config import check_threads, check_train_config


@dataclass
class LaunchOptions:
    """How a grid's or a sweep's cells run (``zsrl grid`` and ``zsrl train -m``)."""

    launcher: str = option("local", "local (worker processes here) | slurm (submitit)")
    workers: int | None = option(None, "local parallel runs; default: one per CPU core "
                                       "(cells_per_gpu per GPU on cuda)")
    cells_per_gpu: int = option(1, "cuda cells sharing one GPU, each its own process (local "
                                   "workers per GPU; on Slurm, cells per job and GPU)")
    dry_run: bool = option(False, "print one `zsrl train ...` line per cell (its run "
                                          "folder as a trailing # comment) and exit")
    on_stale: str = option("refuse", "cells whose record holds another config: refuse | rerun "
                                     "(record moved aside) | keep")
    progress_every: float = option(30.0, "seconds between progress lines of running cells (in "
                                         "place on a terminal); 0: none")


# what a stopped dry run says instead of "rerun the same command to resume"
DRY_RUN_STOPPED = "a dry run writes nothing, so there is nothing to resume; rerun it to print " \
                  "every cell"


@contextmanager
def dry_run_interrupts() -> Iterator[None]:
    """Ctrl-C or SIGTERM within a dry run: the CLI's line says nothing was written (its usual
    advice, that a rerun resumes, is for runs)."""
    try:
        yield
    except signals.Interrupted as err:
        raise signals.Interrupted(err.signum, DRY_RUN_STOPPED) from None
    except KeyboardInterrupt:  # outside the CLI's handlers: a plain Ctrl-C
        raise signals.Interrupted(signal.SIGINT, DRY_RUN_STOPPED) from None


def default_workers(cells: list[Cell], cells_per_gpu: int = 1) -> int:
    """One worker per CPU core, or ``cells_per_gpu`` per GPU when the cells train on CUDA."""
    if any(str(c.config.device).startswith("cuda") for c in cells):
        import torch

        # plain `cuda` cells: the GPUs they are spread over; `cuda:<i>` cells: torch's count
        return max(1, len(visible_gpus(cells)) or torch.cuda.device_count()) * cells_per_gpu
    return max(1, os.cpu_count() or 1)


def check_launch_options(options: LaunchOptions) -> None:
    check_counts(options, ("workers", "cells_per_gpu"))
    if options.progress_every < 0:
        raise UserError(f"progress_every={options.progress_every}: must be >= 0 (0: no progress)")
    if options.launcher not in ("local", "slurm"):
        raise UserError(f"unknown launcher {options.launcher!r}; known: local, slurm")
    if options.on_stale not in ON_STALE:  # checked before a dry run or a Slurm submission too
        raise UserError(f"on_stale={options.on_stale!r}; known: {', '.join(ON_STALE)}")


def gpu_slots(cells: list[Cell], options: LaunchOptions) -> str | None:
    """Which local worker slots train on which GPU (None when no cell trains on plain cuda)."""
    gpus = visible_gpus(cells)
    if not gpus:
        return None
    workers = options.workers or default_workers(cells, options.cells_per_gpu)
    owner = {slot: gpu_of_slot(slot, gpus, options.cells_per_gpu) for slot in range(workers)}
    return "GPU slots: " + "; ".join(
        f"GPU {gpu} <- worker {', '.join(str(s) for s, g in owner.items() if g == gpu)}"
        for gpu in dict.fromkeys(owner.values()))


def memory_note(cells: list[Cell], options: LaunchOptions) -> str:
    """The memory estimate line of a local launch (or why there is none yet), and the GPU
    memory line when its cells train on CUDA."""
    from zsrl_bench.launch.memory import estimate, gpu_estimate

    found = estimate(cells)
    if found is None:
        return "memory estimate: no dataset of the grid is on disk yet"
    note = found.describe(options.workers or default_workers(cells, options.cells_per_gpu))
    on_gpu = gpu_estimate(cells, options.cells_per_gpu)
    return note if on_gpu is None else f"{note}\n{on_gpu.describe()}"


def check_memory(cells: list[Cell], options: LaunchOptions) -> None:
    """Refuse a default worker count that the machine's memory cannot hold (an explicit
    ``workers=N`` is the user's call), and ``cells_per_gpu`` cells that one GPU cannot hold."""
    from zsrl_bench.launch.memory import estimate, gpu_estimate

    on_gpu = gpu_estimate(cells, options.cells_per_gpu)
    if on_gpu is not None and not on_gpu.fits():
        fit = int(on_gpu.gpu_gib // on_gpu.per_cell_gib) if on_gpu.gpu_gib else 0
        raise UserError(f"{on_gpu.describe()}: more than one GPU holds; pass cells_per_gpu="
                        f"{max(fit, 1)}" + ("" if fit >= 1 else " (even one may not fit)"))
    if options.workers is not None:
        return
    found = estimate(cells)
    if found is None:
        return
    workers = default_workers(cells, options.cells_per_gpu)
    if found.need_gib(workers) > found.available_gib:
        fit = found.max_workers()
        advice = (f"pass workers={fit} (what fits)" if fit >= 1 else
                  "free memory (not even one worker fits)")
        raise UserError(f"{found.describe(workers)}: more than this machine holds; {advice}, or "
                        f"workers={workers} to start them anyway")


def launch_cells(spec: GridSpec, runnable: list[Cell], options: LaunchOptions,
                 results_root_arg: str | None, errors_hint: str, say: Callable[[str], None],
                 kind: str = "grid") -> None:
    """Run the cells with the chosen launcher: local workers (skipping finished cells, resuming
    unfinished ones) or one submitit job array; a failed cell fails the command. ``say``
    prints a progress line (the CLI: stderr)."""
    if options.launcher == "local":
        for cell in runnable:  # threads are this machine's: a Slurm task checks its node's
            try:
                check_threads(cell.config)
            except UserError as err:
                raise UserError(f"{cell.label()}: {err}") from None
        check_memory(runnable, options)
        codes: dict[int, int] = {}
        counts = launch_local(runnable, options.workers or default_workers(
            runnable, options.cells_per_gpu), say, options.on_stale, codes,
            options.progress_every, sys.stderr.isatty(), options.cells_per_gpu)
        say(f"{kind} {spec.name}: {counts}")
        if counts["failed"]:
            raise UserError(f"{counts['failed']} cell(s) failed ({failure_advice(codes)}); "
                            f"{errors_hint}")
    else:
        launch_slurm(spec, runnable, results_root(results_root_arg), say, options.cells_per_gpu)


def check_cell_options(cells: list[Cell], missing: Sequence[str] = ()) -> None:
    """Every check ``zsrl train`` runs before it trains, on every cell, before a dry run prints
    or a launch starts anything (a cell refused at start-up would record its refusal in its run
    folder): the train options (``check_train_config``), explicit tasks of the domain, the
    method's options as its run will build them (unknown ``agent:`` keys, values out of range)
    and the run folder (empty, new or a run record). One line naming the cell and the option;
    the cells of ``missing`` methods (declared, not registered: skipped) get the first check
    only."""
    from zsrl_bench.agents import registry  # the plug-ins import torch
    from zsrl_bench.envs import check_tasks  # the simulators: known tasks per domain
    from zsrl_bench.training.task_contexts import check_heldout, context_kind

    methods, tasks = set(), set()
    for cell in cells:
        c = cell.config
        # the same method options and tasks recur in every seed: resolve each once
        method_key = (c.algorithm, c.domain, c.dataset, cell.regime, c.preset, repr(c.agent))
        task_key = (c.domain, tuple(c.tasks))
        try:
            check_train_config(c)
            if c.algorithm in missing:
                continue
            check_run_folder(cell.run_dir)
            if task_key not in tasks:
                check_tasks(c.domain, c.tasks)
                tasks.add(task_key)
            if method_key not in methods:
                registry.method_config(c.algorithm, c.domain, c.dataset, cell.regime, c.preset,
                                       c.agent)
                methods.add(method_key)
            registry.check_compilable(c.algorithm, c.compile_update)
            if c.reward_set_source != "train":
                check_heldout(c, context_kind(c))
        except UserError as err:
            raise UserError(f"{cell.label()}: {err}") from None


def check_methods(spec: GridSpec) -> list[str]:
    """The grid's methods that a plug-in declares but did not register (their cells are
    skipped, with a note); a name that no plug-in declares is a typo, refused naming the
    registered methods."""
    from zsrl_bench.agents import registry  # the plug-ins import torch

    known = registry.names()
    declared = declared_names()
    for method in spec.methods:
        if method not in known and method not in declared:
            raise UserError(f"grid {spec.name}: unknown method {method!r} in methods:; known: "
                            f"{', '.join(known)} (`zsrl algorithms` lists them)")
    return [m for m in spec.methods if m not in known]
