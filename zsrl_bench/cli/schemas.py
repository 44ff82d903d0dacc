"""Every ``zsrl`` command's config schema for Hydra (see :mod:`zsrl_bench.cli.compose`).

``zsrl train`` has the config group ``algorithm`` (one option per registered method) and the
layer ``agent``: the chosen method's fields with its per-run rows (``for_run``) and preset
applied. ``zsrl collect`` layers the collection policy's fields under ``agent``; ``zsrl grid``
layers the grid file's Slurm settings under ``slurm``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, fields
from typing import Any

from omegaconf import OmegaConf

from zsrl_bench.cli.compose import Schema
from zsrl_bench.cli.data_commands import (
    CollectConfig,
    DatasetSummaryConfig,
    RelabelConfig,
    ReplayConfig,
    run_collect,
    run_dataset_summary,
    run_relabel,
    run_replay,
)
from zsrl_bench.cli.download_command import DownloadConfig, run_download
from zsrl_bench.cli.grid_commands import (
    GridConfig,
    LaunchOptions,
    ReportConfig,
    StatusConfig,
    grid_layer,
    run_grid,
    run_report,
    run_status,
)
from zsrl_bench.core.config import option, to_dict
from zsrl_bench.core.errors import UserError
from zsrl_bench.core.offscreen_gl import offscreen_gl_default
from zsrl_bench.launch.grid import SlurmSpec
from zsrl_bench.training.config import (
    EvalConfig,
    ExportConfig,
    TrainConfig,
    check_threads,
    check_train_config,
    regime,
)


@dataclass
class TrainCommand(LaunchOptions, TrainConfig):
    """``zsrl train``: one run's options, and (with ``-m``) how the sweep's cells run."""

    save_grid: str | None = option(None, "with -m: also write the sweep as a grid file (for zsrl "
                                         "status/report grid=<path>); not in a dry run")
    overwrite: bool = option(False, "with save_grid=: replace an existing grid file")
    slurm: SlurmSpec = option(help="with -m launcher=slurm: submitit settings, e.g. "
                                   "slurm.partition=gpu", factory=SlurmSpec)


SWEEP_FIELDS = tuple(f.name for f in fields(TrainCommand)
                     if f.name not in {g.name for g in fields(TrainConfig)})


def train_config(cmd: TrainCommand) -> TrainConfig:
    """The run options of a ``zsrl train`` command (its sweep options left out)."""
    return TrainConfig(**{f.name: getattr(cmd, f.name) for f in fields(TrainConfig)})


def _algorithms(group: str) -> list[str]:
    from zsrl_bench.agents import registry  # the plug-ins import torch: only when asked

    return registry.names()


def _agent_layer(first: Any) -> dict[str, Any]:
    """The method's every field for this run: defaults, per-run rows, preset."""
    from zsrl_bench.agents import registry

    return {"agent": to_dict(registry.method_config(first.algorithm, first.domain, first.dataset,
                                                    regime(first), first.preset))}


def _policy_layer(first: Any) -> dict[str, Any]:
    """The collection policy's every field (none for the random policy), with its preset."""
    from zsrl_bench.data.policies import policy_config

    config = policy_config(first.policy, first.preset)
    return {"agent": to_dict(config) if config is not None else {}}


@dataclass(frozen=True)
class Command:
    """One ``zsrl`` command: its one-line help, what runs it, and how its options compose
    (``schema``; None for a command without options)."""

    help: str
    run: Callable[[Any], None]
    schema: Schema | None = None


def _list_algorithms(_: Any) -> None:
    from zsrl_bench.agents import registry

    for name in registry.names():
        spec = registry.get(name)
        print(f"{name:<10s} {spec.description}{' [floor: learns nothing]' if spec.floor else ''}")


def run_train(cmd: TrainCommand) -> None:
    """One run of ``zsrl train`` (without -m): its sweep options must stay at their defaults."""
    default = TrainCommand()
    used = [k for k in SWEEP_FIELDS if getattr(cmd, k) != getattr(default, k)]
    if used:
        raise UserError(f"{used[0]}= is a sweep option: add -m (zsrl train -m ...) to run the "
                        f"command as a sweep through the launcher")
    cfg = train_config(cmd)
    check_train_config(cfg)  # a bad count fails before the heavy imports
    check_threads(cfg)  # this machine runs it
    from zsrl_bench.training.trainer import run_train as train  # torch: only when training

    train(cfg)


def run_eval(cfg: EvalConfig) -> None:
    if cfg.video:
        offscreen_gl_default()
    from zsrl_bench.training.reevaluate import run_eval as evaluate

    evaluate(cfg)


def run_export(cfg: ExportConfig) -> None:
    from zsrl_bench.training.export import export_run  # torch and the methods

    export_run(cfg)


# the one command table: name -> help, runner, option schema (the order of `zsrl --help`)
COMMANDS: dict[str, Command] = {
    "download": Command("download ExORL zips or Minari datasets into the data root",
                        run_download, Schema("download", DownloadConfig, positional="source")),
    "collect": Command("collect episodes in the ExORL format", run_collect,
                       Schema("collect", CollectConfig, layer=_policy_layer,
                              layer_keys=("agent",))),
    "relabel": Command("write per-task reward files from stored physics", run_relabel,
                       Schema("relabel", RelabelConfig)),
    "replay": Command("re-simulate an ExORL-format dataset under the installed MuJoCo",
                      run_replay, Schema("replay", ReplayConfig)),
    "dataset-summary": Command("coverage statistics and a figure of datasets",
                               run_dataset_summary,
                               Schema("dataset-summary", DatasetSummaryConfig)),
    "train": Command("train one method offline and evaluate it zero-shot", run_train,
                     Schema("train", TrainCommand, groups={"algorithm": TrainConfig.algorithm},
                            options=_algorithms, layer=_agent_layer, layer_keys=("agent",))),
    "eval": Command("re-evaluate a run's latest checkpoint", run_eval,
                    Schema("eval", EvalConfig)),
    "export": Command("write a run's latest checkpoint as a model folder (config.json, "
                      "model.safetensors, README.md)", run_export,
                      Schema("export", ExportConfig)),
    "grid": Command("run a grid of cells (local workers or Slurm)", run_grid,
                    Schema("grid", GridConfig, layer=grid_layer, layer_keys=("slurm",))),
    "status": Command("show a grid's cells: finished/running/failed", run_status,
                      Schema("status", StatusConfig)),
    "report": Command("build a grid's tables and figures", run_report,
                      Schema("report", ReportConfig)),
    "algorithms": Command("list the registered algorithms", _list_algorithms),
}
# each command's option schema, by name (a view of COMMANDS, for composition and completion)
SCHEMAS: dict[str, Schema] = {name: c.schema for name, c in COMMANDS.items()
                              if c.schema is not None}


def show_config(name: str, composed: Any) -> str:
    """The YAML of a composed config as it will run: layer fields in full (a method's every
    option with its per-run rows and preset applied)."""
    config = composed.config
    if name == "train":
        from zsrl_bench.training.trainer import algorithm_config

        train = train_config(config)
        data = {**to_dict(train), "agent": to_dict(algorithm_config(train))}
        return OmegaConf.to_yaml(data)
    data = to_dict(config)
    for key in SCHEMAS[name].layer_keys:
        data[key] = {**(composed.layer or {}).get(key, {}), **data[key]}
    return OmegaConf.to_yaml(data)
