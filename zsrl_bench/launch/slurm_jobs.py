"""Which Slurm job trains each cell, and that job's state (torch-free: ``zsrl status`` reads it).

``launch_slurm`` writes ``<run_dir>/slurm.json`` ({"job_id": "12_0", "submitted": ...}) for every
cell it submits; :func:`job_states` asks ``squeue`` (every state Slurm still holds: pending,
running, requeued, completing, and ended jobs within ``MinJobAge``) for those ids.
"""

from __future__ import annotations

import json
import shutil
import subprocess
from collections.abc import Iterable
from pathlib import Path

from zsrl_bench.core.atomic import write_json
from zsrl_bench.core.errors import UserError
from zsrl_bench.records.runs import now

SLURM_FILE = "slurm.json"


def write_slurm_job(run_dir: Path, job_id: str) -> None:
    """Record the job that trains the cell of ``run_dir`` (atomically; the folder is made)."""
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    write_json(Path(run_dir) / SLURM_FILE, {"job_id": job_id, "submitted": now()})


def slurm_job(run_dir: Path) -> str | None:
    """The recorded job id of ``run_dir``'s cell, or None."""
    try:
        return str(json.loads((Path(run_dir) / SLURM_FILE).read_text())["job_id"]) or None
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _ask(args: list[str]) -> str:
    """The stdout of a Slurm client command; "" when it is missing, fails or hangs."""
    if shutil.which(args[0]) is None:
        return ""
    try:
        return subprocess.run(args, capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.TimeoutExpired):
        return ""


def job_states(job_ids: Iterable[str]) -> dict[str, str]:
    """{job id: Slurm state} of the ids ``squeue`` still knows ({} without ``squeue``)."""
    ids = sorted({j for j in job_ids if j})
    if not ids:
        return {}
    out = _ask(["squeue", "-h", "-r", "-t", "all", "-o", "%i %T", "-j", ",".join(ids)])
    return dict(parts for parts in map(str.split, out.splitlines()) if len(parts) == 2)


def largest_node(partition: str | None = None) -> tuple[int, int] | None:
    """(CPUs, memory in MB), each the largest over the partition's nodes as ``sinfo`` reports
    them (a bound: a task above either fits no node); None when ``sinfo`` is missing or says
    nothing usable."""
    out = _ask(["sinfo", "-h", "-o", "%c %m", *(["-p", partition] if partition else [])])
    sizes = []
    for line in out.splitlines():
        parts = line.replace("+", "").split()
        if len(parts) == 2 and all(p.isdigit() for p in parts):
            sizes.append((int(parts[0]), int(parts[1])))
    return (max(c for c, _ in sizes), max(m for _, m in sizes)) if sizes else None


def check_fits(cpus: int, mem_gb: int, partition: str | None) -> None:
    """A job array asking more than any node has would pend forever: one line naming the
    setting instead."""
    node = largest_node(partition)
    if node is None:
        return
    where = f"partition {partition}" if partition else "the default partition"
    if cpus > node[0]:
        raise UserError(f"slurm.cpus={cpus}: the largest node of {where} has {node[0]} CPUs; "
                        f"set slurm.cpus<={node[0]} (the job would pend forever)")
    if mem_gb * 1024 > node[1]:
        raise UserError(f"slurm.mem_gb={mem_gb}: the largest node of {where} has "
                        f"{node[1] // 1024} GB; set slurm.mem_gb<={node[1] // 1024} (the job "
                        f"would pend forever)")
