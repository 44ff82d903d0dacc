"""Grid commands of the ``zsrl`` CLI: grid (launch), status, report."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass, field
from typing import Any

from zsrl_bench.core.config import check_counts
from zsrl_bench.core.errors import UserError
from zsrl_bench.core.paths import data_root, results_root
from zsrl_bench.launch.grid import Cell, GridSpec, cells, load_grid, unregistered
from zsrl_bench.launch.runner import cell_state, failure_advice, launch_local, launch_slurm


def _say(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


@dataclass
class GridConfig:
    grid: str = "demo"  # a shipped grid (zsrl_bench/launch/grids/) or a path to a grid YAML
    launcher: str = "local"  # local | slurm
    workers: int | None = None  # local parallel runs; default: one per CPU core (GPU on cuda)
    dry_run: bool = False  # print one `zsrl train ...` line per cell and exit
    # cells whose run record holds another config: refuse | rerun (record moved aside) | keep
    on_stale: str = "refuse"
    # seconds between progress lines of the running cells (in place on a terminal); 0: none
    progress_every: float = 30.0
    slurm: dict[str, Any] = field(default_factory=dict)  # overrides: slurm.partition=gpu
    results_root: str | None = None
    data_root: str | None = None


def _grid_cells(cfg: Any) -> tuple[GridSpec, list[Cell], list[str]]:
    overrides = [f"slurm.{k}={v}" for k, v in getattr(cfg, "slurm", {}).items()]
    spec = load_grid(cfg.grid, overrides)
    missing = unregistered(spec)
    return spec, cells(spec, cfg.results_root, getattr(cfg, "data_root", None)), missing


def default_workers(spec: GridSpec) -> int:
    if str(spec.train.get("device", "cpu")).startswith("cuda"):
        import torch

        return max(1, torch.cuda.device_count())
    return max(1, os.cpu_count() or 1)


def run_grid(cfg: GridConfig) -> None:
    check_counts(cfg, ("workers",))
    if cfg.progress_every < 0:
        raise UserError(f"progress_every={cfg.progress_every}: must be >= 0 (0: no progress)")
    spec, all_cells, missing = _grid_cells(cfg)
    if cfg.dry_run:
        for cell in all_cells:
            print(cell.command())
        if missing:
            _say(f"note: not registered yet (their cells would be skipped): {', '.join(missing)}")
        return
    if missing:
        _say(f"skipping {sum(c.method in missing for c in all_cells)} cell(s) of methods not "
             f"registered yet: {', '.join(missing)}")
    runnable = [c for c in all_cells if c.method not in missing]
    if spec.source == "local" and spec.collect.episodes > 0:
        from zsrl_bench.data.collect import collect  # dm_control and torch: only when collecting

        root = data_root(cfg.data_root)
        for domain in spec.domains:
            for dataset in spec.datasets:
                _say(f"dataset local/{domain}/{dataset}: ensuring {spec.collect.episodes} episodes")
                collect(domain, dataset, spec.collect.episodes, root, spec.collect.seed)
    if cfg.launcher == "local":
        codes: dict[int, int] = {}
        counts = launch_local(runnable, cfg.workers or default_workers(spec), _say,
                              cfg.on_stale, codes, cfg.progress_every, sys.stderr.isatty())
        _say(f"grid {spec.name}: {counts}")
        if counts["failed"]:
            raise UserError(f"{counts['failed']} cell(s) failed ({failure_advice(codes)}); "
                            f"`zsrl status grid={cfg.grid}` shows each error")
    elif cfg.launcher == "slurm":
        launch_slurm(spec, runnable, results_root(cfg.results_root), _say)
    else:
        raise UserError(f"unknown launcher {cfg.launcher!r}; known: local, slurm")


@dataclass
class StatusConfig:
    grid: str = "demo"
    results_root: str | None = None


def run_status(cfg: StatusConfig) -> None:
    spec, all_cells, missing = _grid_cells(cfg)
    counts: dict[str, int] = {}
    print(f"{'method':<8s} {'domain':<10s} {'dataset':<8s} {'regime':<6s} {'seed':>4s} "
          f"{'state':<12s} {'progress':>18s}  error")
    for cell in all_cells:
        if cell.method in missing:
            state, progress, error = "unregistered", "", ""
        else:
            s = cell_state(cell)
            state, error = s.state, s.error or ""
            if state == "stale":  # the record's steps belong to another config
                progress = f"{s.step} (other cfg)"
            else:
                done = min(s.step, s.steps)
                progress = f"{done}/{s.steps} ({100 * done / max(s.steps, 1):.0f}%)"
        counts[state] = counts.get(state, 0) + 1
        print(f"{cell.method:<8s} {cell.domain:<10s} {cell.dataset:<8s} {cell.regime:<6s} "
              f"{cell.seed:>4d} {state:<12s} {progress:>18s}  {error}")
    print("total: " + ", ".join(f"{n} {state}" for state, n in sorted(counts.items())))


@dataclass
class ReportConfig:
    grid: str = "demo"
    results_root: str | None = None
    reps: int = 50_000  # bootstrap replications of the rliable CIs


def run_report(cfg: ReportConfig) -> None:
    from analysis.report import build_report

    check_counts(cfg, ("reps",))
    spec, all_cells, missing = _grid_cells(cfg)
    stale = [c for c in all_cells if c.method not in missing and cell_state(c).state == "stale"]
    if stale:
        _say(f"report: leaving out {len(stale)} stale cell(s) whose records hold another config "
             f"than the grid (`zsrl status grid={cfg.grid}` lists them)")
    wanted = {(c.method, c.domain, c.dataset, c.regime, c.seed, c.config.source)
              for c in all_cells if c not in stale}
    out = build_report(results_root(cfg.results_root), spec.name, cells=wanted, reps=cfg.reps)
    print(f"report of grid {spec.name}: {out.get('out_dir', '')}")
