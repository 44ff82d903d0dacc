"""Grid commands of the ``zsrl`` CLI: grid (launch), status, report."""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from typing import Any

from zsrl_bench.core.config import check_counts, option, to_dict
from zsrl_bench.core.errors import UserError
from zsrl_bench.core.paths import data_root, data_root_option, results_root, results_root_option
from zsrl_bench.launch.grid import Cell, GridSpec, cells, load_grid, unregistered
from zsrl_bench.launch.runner import (
    ON_STALE,
    cell_state,
    failure_advice,
    launch_local,
    launch_slurm,
)
from zsrl_bench.records.runs import set_aside_records


def _say(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


GRID_HELP = "a shipped grid (zsrl_bench/launch/grids/) or a path to a grid YAML"


@dataclass
class LaunchOptions:
    """How a grid's or a sweep's cells run (``zsrl grid`` and ``zsrl train -m``)."""

    launcher: str = option("local", "local (worker processes here) | slurm (submitit)")
    workers: int | None = option(None, "local parallel runs; default: one per CPU core (one per "
                                       "GPU on cuda)")
    dry_run: bool = option(False, "print one `zsrl train ...` line per cell and exit")
    on_stale: str = option("refuse", "cells whose record holds another config: refuse | rerun "
                                     "(record moved aside) | keep")
    progress_every: float = option(30.0, "seconds between progress lines of running cells (in "
                                         "place on a terminal); 0: none")


@dataclass
class GridConfig(LaunchOptions):
    grid: str = option("demo", GRID_HELP)
    slurm: dict[str, Any] = option(help="Slurm settings over the grid file's, e.g. "
                                        "slurm.partition=gpu (`--cfg job` lists them)",
                                   factory=dict)
    results_root: str | None = results_root_option()
    data_root: str | None = data_root_option()


def grid_layer(composed: Any) -> dict[str, Any]:
    """The grid file's Slurm settings: what ``slurm.<key>=`` overrides apply to."""
    return {"slurm": to_dict(load_grid(composed.grid).slurm)}


def _grid_cells(cfg: Any) -> tuple[GridSpec, list[Cell], list[str]]:
    spec = load_grid(cfg.grid, slurm=getattr(cfg, "slurm", {}))
    missing = unregistered(spec)
    return spec, cells(spec, cfg.results_root, getattr(cfg, "data_root", None)), missing


def default_workers(cells: list[Cell]) -> int:
    """One worker per CPU core, or per GPU when the cells train on CUDA."""
    if any(str(c.config.device).startswith("cuda") for c in cells):
        import torch

        return max(1, torch.cuda.device_count())
    return max(1, os.cpu_count() or 1)


def check_launch_options(options: LaunchOptions) -> None:
    check_counts(options, ("workers",))
    if options.progress_every < 0:
        raise UserError(f"progress_every={options.progress_every}: must be >= 0 (0: no progress)")
    if options.launcher not in ("local", "slurm"):
        raise UserError(f"unknown launcher {options.launcher!r}; known: local, slurm")
    if options.on_stale not in ON_STALE:  # checked before a dry run or a Slurm submission too
        raise UserError(f"on_stale={options.on_stale!r}; known: {', '.join(ON_STALE)}")


def memory_note(cells: list[Cell], options: LaunchOptions) -> str:
    """The memory estimate line of a local launch (or why there is none yet)."""
    from zsrl_bench.launch.memory import estimate

    found = estimate(cells)
    if found is None:
        return "memory estimate: no dataset of the grid is on disk yet"
    return found.describe(options.workers or default_workers(cells))


def check_memory(cells: list[Cell], options: LaunchOptions) -> None:
    """Refuse a default worker count that the machine's memory cannot hold (an explicit
    ``workers=N`` is the user's call)."""
    from zsrl_bench.launch.memory import estimate

    if options.workers is not None:
        return
    found = estimate(cells)
    if found is None:
        return
    workers = default_workers(cells)
    if found.need_gib(workers) > found.available_gib:
        fit = found.max_workers()
        advice = (f"pass workers={fit} (what fits)" if fit >= 1 else
                  "free memory (not even one worker fits)")
        raise UserError(f"{found.describe(workers)}: more than this machine holds; {advice}, or "
                        f"workers={workers} to start them anyway")


def launch_cells(spec: GridSpec, runnable: list[Cell], options: LaunchOptions,
                 results_root_arg: str | None, errors_hint: str, kind: str = "grid") -> None:
    """Run the cells with the chosen launcher: local workers (skipping finished cells, resuming
    unfinished ones) or one submitit job array; a failed cell fails the command."""
    if options.launcher == "local":
        check_memory(runnable, options)
        codes: dict[int, int] = {}
        counts = launch_local(runnable, options.workers or default_workers(runnable), _say,
                              options.on_stale, codes, options.progress_every,
                              sys.stderr.isatty())
        _say(f"{kind} {spec.name}: {counts}")
        if counts["failed"]:
            raise UserError(f"{counts['failed']} cell(s) failed ({failure_advice(codes)}); "
                            f"{errors_hint}")
    else:
        launch_slurm(spec, runnable, results_root(results_root_arg), _say)


def check_cell_options(cells: list[Cell], missing: list[str] = ()) -> None:
    """Each cell's method options as its run will build them (unknown ``agent:`` keys, values
    out of range), before a dry run prints or a launch starts anything: one line naming the
    cell and the option."""
    from zsrl_bench.agents import registry  # the plug-ins import torch

    seen = set()
    for cell in cells:
        c = cell.config
        key = (c.algorithm, c.domain, c.dataset, cell.regime, c.preset, repr(c.agent))
        if c.algorithm in missing or key in seen:
            continue
        seen.add(key)
        try:
            registry.method_config(c.algorithm, c.domain, c.dataset, cell.regime, c.preset,
                                   c.agent)
        except UserError as err:
            raise UserError(f"{cell.label()}: {err}") from None


def run_grid(cfg: GridConfig) -> None:
    check_launch_options(cfg)
    spec, all_cells, missing = _grid_cells(cfg)
    check_cell_options(all_cells, missing)
    if cfg.dry_run:
        for cell in all_cells:
            print(cell.command())
        if cfg.launcher == "local":
            _say(memory_note([c for c in all_cells if c.method not in missing], cfg))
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
                _say(f"dataset local/{domain}/{dataset}: ensuring {spec.collect.episodes} episodes"
                     + (f" (policy {dataset}, preset {spec.collect.preset})"
                        if dataset != "random" else ""))
                collect(domain, dataset, spec.collect.episodes, root, spec.collect.seed,
                        preset=spec.collect.preset if dataset != "random" else None,
                        report=lambda r, name=f"{domain}/{dataset}": _say(
                            f"collect {name}: episode {r.done}/{r.total} "
                            f"({r.steps_per_second:,.0f} env steps/s)"))
    launch_cells(spec, runnable, cfg, cfg.results_root,
                 f"`zsrl status grid={cfg.grid}` shows each error")


@dataclass
class StatusConfig:
    grid: str = option("demo", GRID_HELP)
    results_root: str | None = results_root_option()


def run_status(cfg: StatusConfig) -> None:
    spec, all_cells, missing = _grid_cells(cfg)
    counts: dict[str, int] = {}
    width = max([8, *(len(c.method_label) for c in all_cells)])
    print(f"{'method':<{width}s} {'domain':<10s} {'dataset':<8s} {'regime':<6s} {'seed':>4s} "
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
        print(f"{cell.method_label:<{width}s} {cell.domain:<10s} {cell.dataset:<8s} "
              f"{cell.regime:<6s} {cell.seed:>4d} {state:<12s} {progress:>18s}  {error}")
    print("total: " + ", ".join(f"{n} {state}" for state, n in sorted(counts.items())))
    aside = sum(len(set_aside_records(c.run_dir)) for c in all_cells)
    if aside:
        print(f"{aside} stale record(s) moved aside (<run_dir>.stale-N) are history, not runs: "
              f"not counted")


@dataclass
class ReportConfig:
    grid: str = option("demo", GRID_HELP)
    results_root: str | None = results_root_option()
    reps: int = option(50_000, "bootstrap replications of the rliable CIs")


def run_report(cfg: ReportConfig) -> None:
    from analysis.report import build_report

    check_counts(cfg, ("reps",))
    spec, all_cells, missing = _grid_cells(cfg)
    stale = [c for c in all_cells if c.method not in missing and cell_state(c).state == "stale"]
    if stale:
        _say(f"report: leaving out {len(stale)} stale cell(s) whose records hold another config "
             f"than the grid (`zsrl status grid={cfg.grid}` lists them)")
    wanted = {(c.method_label, c.domain, c.dataset, c.regime, c.seed, c.config.source)
              for c in all_cells if c not in stale}
    out = build_report(results_root(cfg.results_root), spec.name, cells=wanted, reps=cfg.reps)
    print(f"report of grid {spec.name}: {out.get('out_dir', '')}")
    print(f"one-page report: {out.get('html', '')}")
