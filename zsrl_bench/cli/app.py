"""The ``zsrl`` command: ``zsrl <command> key=value ...``."""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

import zsrl_bench.cli.data_commands as commands
from zsrl_bench.cli.grid_commands import (
    GridConfig,
    ReportConfig,
    StatusConfig,
    run_grid,
    run_report,
    run_status,
)
from zsrl_bench.core.config import parse
from zsrl_bench.core.errors import RunFailed, UserError
from zsrl_bench.launch.runner import EXIT_LOCKED
from zsrl_bench.records.lock import RunLocked
from zsrl_bench.training.config import EvalConfig, TrainConfig, check_train_config


@dataclass(frozen=True)
class Command:
    config_cls: type | None
    run: Callable[[Any], None]
    help: str


@dataclass
class _NoConfig:
    pass


def _list_algorithms(_: Any) -> None:
    from zsrl_bench.agents import registry

    for name in registry.names():
        spec = registry.get(name)
        print(f"{name:<10s} {spec.description}")


def run_train(cfg: TrainConfig) -> None:
    check_train_config(cfg)  # a bad count fails before the heavy imports
    from zsrl_bench.training.trainer import run_train as train  # torch: only when training

    train(cfg)


def run_eval(cfg: EvalConfig) -> None:
    from zsrl_bench.training.trainer import run_eval as evaluate

    evaluate(cfg)


COMMANDS: dict[str, Command] = {
    "collect": Command(commands.CollectConfig, commands.run_collect,
                       "collect episodes in the ExORL format"),
    "relabel": Command(commands.RelabelConfig, commands.run_relabel,
                       "write per-task reward files from stored physics"),
    "dataset-summary": Command(commands.DatasetSummaryConfig, commands.run_dataset_summary,
                               "coverage statistics and a figure of datasets"),
    "train": Command(TrainConfig, run_train, "train one method offline and evaluate it zero-shot"),
    "eval": Command(EvalConfig, run_eval, "re-evaluate a run's latest checkpoint"),
    "grid": Command(GridConfig, run_grid, "run a grid of cells (local workers or Slurm)"),
    "status": Command(StatusConfig, run_status, "show a grid's cells: finished/running/failed"),
    "report": Command(ReportConfig, run_report, "build a grid's tables and figures"),
    "algorithms": Command(_NoConfig, _list_algorithms, "list the registered algorithms"),
}


def _usage() -> str:
    lines = ["usage: zsrl <command> [key=value ...]", "", "commands:"]
    lines += [f"  {name:<16s} {cmd.help}" for name, cmd in COMMANDS.items()]
    lines += ["", "`zsrl <command> --help` lists a command's options."]
    return "\n".join(lines)


def _command_help(name: str, cmd: Command) -> str:
    lines = [f"usage: zsrl {name} [key=value ...]", "", "options (default):"]
    for f in fields(cmd.config_cls):  # type: ignore[arg-type]
        default = f.default_factory() if callable(f.default_factory) else f.default
        lines.append(f"  {f.name}={default}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if not args or args[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    name, rest = args[0], args[1:]
    if name not in COMMANDS:
        print(f"zsrl: unknown command {name!r}; known: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    cmd = COMMANDS[name]
    if rest and rest[0] in ("-h", "--help"):
        print(_command_help(name, cmd))
        return 0
    try:
        cmd.run(parse(cmd.config_cls, rest))  # type: ignore[arg-type]
    except BrokenPipeError:  # e.g. `zsrl grid dry_run=true | head`
        sys.stderr.close()
        return 0
    except RunLocked as err:
        print(f"zsrl {name}: {err}", file=sys.stderr)
        return EXIT_LOCKED
    except UserError as err:
        print(f"zsrl {name}: error: {err}", file=sys.stderr)
        return 2
    except RunFailed as err:
        print(f"zsrl {name}: {err}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"zsrl {name}: interrupted; rerun the same command to resume (a run continues from "
              f"its last checkpoint)", file=sys.stderr)
        return 130
    except OSError as err:  # e.g. a full disk while collecting: say which file, not a traceback
        where = f" ({err.filename})" if err.filename else ""
        print(f"zsrl {name}: error: {err.strerror or err}{where}; free space or fix the path and "
              f"rerun the same command", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
