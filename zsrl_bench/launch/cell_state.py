"""A grid cell's state from its run record: finished, running, stale (another config than the
grid's), ...; and a stale record moved aside."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from zsrl_bench.core.errors import UserError
from zsrl_bench.launch.grid import Cell
from zsrl_bench.records.lock import is_locked
from zsrl_bench.records.runs import RunRecord
from zsrl_bench.training.identity import config_difference, grid_difference

ON_STALE = ("refuse", "rerun", "keep")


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


def set_aside(run_dir: Path) -> Path:
    """Move a stale run directory out of the way (``<run_dir>.stale-<n>``); returns the new path."""
    n = 1
    while run_dir.with_name(f"{run_dir.name}.stale-{n}").exists():
        n += 1
    return run_dir.rename(run_dir.with_name(f"{run_dir.name}.stale-{n}"))
