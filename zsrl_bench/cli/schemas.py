"""Every ``zsrl`` command's config schema for Hydra (see :mod:`zsrl_bench.cli.compose`).

``zsrl train`` has the config group ``algorithm`` (one option per registered method) and the
layer ``agent``: the chosen method's fields with its per-run rows (``for_run``) and preset
applied. ``zsrl collect`` layers the collection policy's fields under ``agent``; ``zsrl grid``
layers the grid file's Slurm settings under ``slurm``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from omegaconf import OmegaConf

from zsrl_bench.cli.compose import Schema
from zsrl_bench.cli.data_commands import CollectConfig, DatasetSummaryConfig, RelabelConfig
from zsrl_bench.cli.download_command import DownloadConfig
from zsrl_bench.cli.grid_commands import (
    GridConfig,
    LaunchOptions,
    ReportConfig,
    StatusConfig,
    grid_layer,
)
from zsrl_bench.core.config import option, to_dict
from zsrl_bench.launch.grid import SlurmSpec
from zsrl_bench.training.config import EvalConfig, TrainConfig, regime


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


SCHEMAS: dict[str, Schema] = {
    "download": Schema("download", DownloadConfig, positional="source"),
    "collect": Schema("collect", CollectConfig, layer=_policy_layer, layer_keys=("agent",)),
    "relabel": Schema("relabel", RelabelConfig),
    "dataset-summary": Schema("dataset-summary", DatasetSummaryConfig),
    "train": Schema("train", TrainCommand, groups={"algorithm": TrainConfig.algorithm},
                    options=_algorithms, layer=_agent_layer, layer_keys=("agent",)),
    "eval": Schema("eval", EvalConfig),
    "grid": Schema("grid", GridConfig, layer=grid_layer, layer_keys=("slurm",)),
    "status": Schema("status", StatusConfig),
    "report": Schema("report", ReportConfig),
}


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
