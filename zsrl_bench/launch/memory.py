"""What a local grid's workers need in memory, against what the machine has.

A worker's dataset arrays and transition index (two int64 per transition) are memory-mapped
from the dataset's cache, so workers on one dataset share them (``benchmarks/scale.py``): the
estimate counts the grid's largest dataset once, plus per worker its private part: the process
with its networks and optimizer state and, for a method whose ``prepare`` computes the dataset's
statistics, their one-off copy of the observations and actions of every transition. What a
method costs is stated beside it (``MethodConfig.MEMORY``); this module names no method.

On a GPU nothing is shared: each cell's process copies its dataset arrays and index onto its
device and holds its own CUDA context, so ``cells_per_gpu`` cells need that many times one
cell's GPU memory (:func:`gpu_estimate`).
"""

from __future__ import annotations

import os
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from zsrl_bench.agents.protocol import MemoryCost
from zsrl_bench.core.paths import data_root
from zsrl_bench.launch.grid import Cell

GIB = 2**30
# a preset (smaller networks) run's process, whatever its method
PRESET_PROCESS_GIB = 0.5
# A CPU process's RSS without tensors (interpreter, torch, simulators), measured with a uniform
# run's peak: a method's MemoryCost.process_gib less it approximates the method's tensors
# (weights, optimizer state, activations), which a CUDA run holds on its GPU; not yet measured
# on a GPU (gpu_check)
PROCESS_BASE_GIB = 0.35
CUDA_CONTEXT_GIB = 0.5  # a process's CUDA context and cuBLAS workspace, typical
_EPISODE_NAME = re.compile(r".*_(\d+)\.npz$")  # ExORL: <time>_<index>_<length>.npz


@dataclass(frozen=True)
class MemoryEstimate:
    """GiB a local launch needs: ``shared`` once, ``per_worker`` for each worker."""

    shared_gib: float
    per_worker_gib: float
    available_gib: float
    largest: str  # the dataset the estimate is sized on

    def need_gib(self, workers: int) -> float:
        return self.shared_gib + workers * self.per_worker_gib

    def max_workers(self) -> int:
        return max(0, int((self.available_gib - self.shared_gib) // self.per_worker_gib))

    def describe(self, workers: int) -> str:
        return (f"memory estimate for {workers} worker(s): {self.need_gib(workers):.1f} GiB "
                f"({self.shared_gib:.1f} GiB of {self.largest}, shared, + {workers} x "
                f"{self.per_worker_gib:.1f} GiB per worker) of {self.available_gib:.1f} GiB "
                f"available")


def available_gib() -> float:
    """MemAvailable from /proc/meminfo (the total from sysconf where that is missing)."""
    meminfo = Path("/proc/meminfo")
    if meminfo.is_file():
        for line in meminfo.read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024 / GIB
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / GIB


def dataset_rows(folder: Path) -> int | None:
    """Stored rows of an ExORL-layout dataset from its file names (None when it is absent)."""
    buffer = folder / "buffer"
    if not buffer.is_dir():
        return None
    rows = 0
    for name in os.listdir(buffer):
        match = _EPISODE_NAME.match(name)
        if match and not name.startswith("."):
            rows += int(match.group(1)) + 1
    return rows or None


def _costs() -> dict[str, MemoryCost]:
    """Every registered method's stated memory cost."""
    from zsrl_bench.agents import registry  # the plug-ins import torch

    return {name: registry.get(name).config_cls.MEMORY for name in registry.names()}


def process_gib(method: str) -> float:
    """One trainer process of ``method`` at its default settings (its ``MEMORY``); a method
    that states none, or an unregistered name, gets the largest any method states."""
    costs = _costs()
    measured = [c.process_gib for c in costs.values() if c.process_gib is not None]
    own = costs[method].process_gib if method in costs else None
    return own if own is not None else max(measured, default=PRESET_PROCESS_GIB)


def copies_observations(method: str) -> bool:
    """Whether the method's ``prepare`` copies the observations (its ``MEMORY``); an
    unregistered name counts as one that does."""
    costs = _costs()
    return costs[method].copies_observations if method in costs else True


@dataclass(frozen=True)
class GpuMemoryEstimate:
    """GiB one cuda cell needs on its GPU (dataset copy + tensors + CUDA context), the cells
    that share a GPU, and the GPU's size (None where torch sees no GPU)."""

    dataset_gib: float
    tensors_gib: float
    cells_per_gpu: int
    gpu_gib: float | None

    @property
    def per_cell_gib(self) -> float:
        return self.dataset_gib + self.tensors_gib + CUDA_CONTEXT_GIB

    def need_gib(self) -> float:
        return self.cells_per_gpu * self.per_cell_gib

    def fits(self) -> bool:
        return self.gpu_gib is None or self.need_gib() <= self.gpu_gib

    def describe(self) -> str:
        size = f"{self.gpu_gib:.1f} GiB" if self.gpu_gib is not None else "(GPU size unknown here)"
        return (f"GPU memory estimate: {self.cells_per_gpu} cell(s) per GPU x "
                f"{self.per_cell_gib:.1f} GiB ({self.dataset_gib:.1f} dataset copy + "
                f"{self.tensors_gib:.1f} tensors + {CUDA_CONTEXT_GIB:.1f} CUDA context) = "
                f"{self.need_gib():.1f} GiB of {size}")


def _largest_dataset(cells: Sequence[Cell]) -> tuple[int, int, str] | None:
    """(rows, bytes per row, "source/domain/dataset") of the largest dataset on disk."""
    from zsrl_bench.envs import get_domain

    sized: dict[tuple[str, str, str], tuple[int, int]] = {}
    for cell in cells:
        key = (cell.config.source, cell.domain, cell.dataset)
        if key in sized or cell.config.source not in ("exorl", "local"):
            continue
        root = data_root(cell.config.data_root)
        rows = dataset_rows(root / cell.config.source / cell.domain / cell.dataset)
        if rows is not None:
            spec = get_domain(cell.domain).spec
            sized[key] = (rows, 4 * (spec.obs_dim + spec.action_dim))
    if not sized:
        return None
    largest = max(sized, key=lambda k: sized[k][0] * sized[k][1])
    return (*sized[largest], "/".join(largest))


def _process_gib(cells: Sequence[Cell]) -> float:
    # once per method, not per cell: a grid repeats each method over domains, datasets, seeds
    methods = {c.method for c in cells if not c.config.preset}
    presets = [PRESET_PROCESS_GIB] if any(c.config.preset for c in cells) else []
    return max([*presets, *map(process_gib, methods)])


def gpu_total_gib() -> float | None:
    """The first visible GPU's memory, or None where torch sees no GPU."""
    import torch

    if not torch.cuda.is_available():
        return None
    return torch.cuda.get_device_properties(0).total_memory / GIB


def gpu_estimate(cells: Sequence[Cell], cells_per_gpu: int,
                 gpu_gib: float | None = None) -> GpuMemoryEstimate | None:
    """What ``cells_per_gpu`` cuda cells need on one GPU; None when no cell trains on CUDA or
    no dataset's size is known yet. ``gpu_gib``: the GPU's size (default: asked of torch)."""
    cuda = [c for c in cells if str(c.config.device).startswith("cuda")]
    found = _largest_dataset(cuda) if cuda else None
    if found is None:
        return None
    rows, row_bytes, _ = found
    tensors = max(_process_gib(cuda) - PROCESS_BASE_GIB, 0.1)
    return GpuMemoryEstimate(rows * (row_bytes + 16) / GIB, tensors, cells_per_gpu,
                             gpu_total_gib() if gpu_gib is None else gpu_gib)


def estimate(cells: Sequence[Cell]) -> MemoryEstimate | None:
    """The estimate for running ``cells`` locally; None when no dataset's size is known yet."""
    found = _largest_dataset(cells)
    if found is None:
        return None
    rows, row_bytes, largest = found
    process = _process_gib(cells)
    copies = any(copies_observations(m) for m in {c.method for c in cells})
    per_worker = process + (rows * row_bytes / GIB if copies else 0.0)
    return MemoryEstimate(rows * (row_bytes + 16) / GIB, per_worker, available_gib(), largest)
