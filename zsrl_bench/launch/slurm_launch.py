"""A grid's cells on Slurm through submitit: a job array (one job per cell, or per group of cells
sharing a GPU), checked before anything is submitted; each job runs ``launch/cell.py``'s
``run_cell``, as a local worker does."""

from __future__ import annotations

import contextlib
import io
import shutil
from collections.abc import Callable, Sequence
from pathlib import Path

from zsrl_bench.core.errors import UserError
from zsrl_bench.launch.cell import (
    CellGroupJob,
    CellJob,
)
from zsrl_bench.launch.cell_state import cell_state
from zsrl_bench.launch.grid import Cell, GridSpec
from zsrl_bench.launch.slurm_jobs import check_fits, write_slurm_job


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
