"""The one route a grid cell takes, on this machine or on Slurm: ``run_cell(config)``.

A local worker is ``python -m zsrl_bench.launch.cell '<config as JSON>'`` (its own process:
its own threads, GPU and output file); a Slurm job is ``CellJob(config)``, which submitit
pickles and calls on the node. Both end in ``run_cell``, so a cell trains, fails, is interrupted
and is recorded the same way wherever it runs:

- exit 0: finished; 1: failed while training; 2: bad input (an option, the data, the run's own
  files), recorded ``failed`` with its one-line error even when the trainer never started;
  ``EXIT_LOCKED``: another process trains it; 130 / 143: stopped by SIGINT / SIGTERM, recorded
  ``interrupted`` at the last checkpoint.
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from zsrl_bench.core import signals
from zsrl_bench.core.config import ConfigError, build, to_dict
from zsrl_bench.core.errors import RunFailed, UserError
from zsrl_bench.records.lock import RunLocked
from zsrl_bench.records.runs import RunRecord
from zsrl_bench.training.config import TrainConfig, default_run_dir

EXIT_LOCKED = 3  # exit code when another process holds the run's lock
INTERRUPTED_CODES = (130, 143)  # a cell stopped by SIGINT / SIGTERM (its record says so)


def run_dir_of(config: TrainConfig) -> Path:
    return Path(config.run_dir) if config.run_dir else default_run_dir(config)


def record_failed(run_dir: Path, error: str, code: int) -> None:
    """Make a cell's record say failed, with ``error`` unless the trainer recorded its own."""
    record = RunRecord(run_dir)
    try:
        meta = record.read_meta()
    except UserError:  # an unreadable meta.json: the new one says what happened
        meta = {}
    recorded = meta.get("error") if meta.get("status") == "failed" else None
    record.update_meta(status="failed", step=int(meta.get("step") or 0), exit_code=code,
                       error=recorded or error)


def recorded_outcome(config: TrainConfig) -> str:
    """What a cell that did not finish left in its record: its error, else its status."""
    meta = RunRecord(run_dir_of(config)).read_meta()
    return meta.get("error") or meta.get("status") or "see its log"


def run_cell(config: TrainConfig) -> int:
    """Train one cell to its end in this process; returns its exit code (module docstring)."""
    from zsrl_bench.training.trainer import run_train  # torch: only in the cell's process

    try:
        with signals.handling():  # SIGTERM (Slurm's preemption) stops as Ctrl-C does
            run_train(dataclasses.replace(config, progress=False))
    except RunLocked as err:
        print(f"cell: {err}", file=sys.stderr)
        return EXIT_LOCKED
    except UserError as err:
        print(f"cell: error: {err}", file=sys.stderr)
        record_failed(run_dir_of(config), str(err), 2)
        return 2
    except RunFailed as err:  # the trainer recorded it (status, error, traceback)
        print(f"cell: {err}", file=sys.stderr)
        record_failed(run_dir_of(config), str(err), 1)
        return 1
    except signals.Interrupted as err:  # the trainer recorded `interrupted`
        print(f"cell: stopped by {err.name}; rerun the grid to resume", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        return INTERRUPTED_CODES[0]
    return 0


@dataclasses.dataclass
class CellJob:
    """A submitit job training one cell through ``run_cell``; a cell that did not finish raises
    (the scheduler marks the job failed), and on timeout or preemption the job requeues itself
    and resumes from the latest checkpoint."""

    config: TrainConfig

    def __call__(self) -> int:
        code = run_cell(self.config)
        if code not in (0, EXIT_LOCKED):
            raise RunFailed(f"cell ended with exit code {code}: {recorded_outcome(self.config)}")
        return code

    def checkpoint(self) -> object:
        import submitit

        return submitit.helpers.DelayedSubmission(CellJob(self.config))


@dataclasses.dataclass
class CellGroupJob:
    """A submitit job training several cells on one node and GPU at once (``cells_per_gpu``),
    each through ``run_cell`` in its own worker process; it raises when one did not finish."""

    configs: list[TrainConfig]

    def __call__(self) -> list[int]:
        import subprocess

        procs = [subprocess.Popen(worker_argv(config)) for config in self.configs]
        codes = [proc.wait() for proc in procs]
        failed = [(c, code) for c, code in zip(self.configs, codes, strict=True)
                  if code not in (0, EXIT_LOCKED)]
        if failed:
            config, code = failed[0]
            raise RunFailed(f"{len(failed)} of {len(codes)} cells did not finish (exit code "
                            f"{code}: {recorded_outcome(config)})")
        return codes

    def checkpoint(self) -> object:
        import submitit

        return submitit.helpers.DelayedSubmission(CellGroupJob(self.configs))


def worker_argv(config: TrainConfig) -> list[str]:
    """The command line of a local worker for ``config`` (the config travels as JSON, so the
    worker trains exactly the dataclass the launcher holds, as a Slurm job does)."""
    return [sys.executable, "-m", "zsrl_bench.launch.cell", json.dumps(to_dict(config))]


def config_from_json(text: str) -> TrainConfig:
    try:
        data: Any = json.loads(text)
        return build(TrainConfig, data, context="cell config")
    except (ValueError, ConfigError) as err:
        raise UserError(f"cell config: {' '.join(str(err).split())[:200]}") from None


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print("usage: python -m zsrl_bench.launch.cell '<TrainConfig as JSON>' (grid workers "
              "run this; people run `zsrl train`)", file=sys.stderr)
        return 2
    try:
        config = config_from_json(argv[0])
    except UserError as err:
        print(f"cell: error: {err}", file=sys.stderr)
        return 2
    return run_cell(config)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
