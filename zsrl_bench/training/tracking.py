"""Tracked runs: TensorBoard or Weights & Biases mirror what a run record holds.

``logger=tensorboard`` writes events to ``<run_dir>/tensorboard/``; ``logger=wandb`` logs to a
W&B run in ``<run_dir>/wandb/`` (``wandb_mode=offline`` by default: no network or account;
``wandb sync`` uploads it later). Both get the training rows and every evaluation when the run
record gets them (train.csv, eval.csv stay the canonical store), the run's config and its
provenance. A resumed run continues the same tracked run: TensorBoard purges the events after
the checkpoint it resumes from, W&B reopens the run by the id kept in meta.json.
Both packages are optional extras (``pip install -e .[tracking]``); asking for a missing one is
a one-line error naming the package.
"""

from __future__ import annotations

import importlib.util
import secrets
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Protocol

from zsrl_bench.core.errors import UserError
from zsrl_bench.records.runs import RunRecord

LOGGERS = ("none", "tensorboard", "wandb")
PACKAGES = {"tensorboard": "tensorboard", "wandb": "wandb"}  # logger -> the package it needs


class Tracker(Protocol):
    def train_rows(self, rows: Sequence[Mapping[str, float]]) -> None:
        """Rows of train.csv ({"step": N, metric: value, ...}) as they are written."""

    def evaluation(self, step: int, scores: Mapping[str, tuple[float, float]]) -> None:
        """One evaluation: {task: (IQM, mean) of its episode returns}."""

    def close(self) -> None: ...


def check_logger(logger: str) -> None:
    """The logger is known and its package installed (one line otherwise)."""
    if logger not in LOGGERS:
        raise UserError(f"logger={logger}: use one of {', '.join(LOGGERS)}")
    package = PACKAGES.get(logger)
    if package and importlib.util.find_spec(package) is None:
        raise UserError(f"logger={logger} needs the {package} package: pip install "
                        f"{package} (or pip install -e '.[tracking]')")


class TensorBoardTracker:
    """Scalars ``train/<metric>``, ``eval/<task>/iqm`` and ``eval/<task>/mean`` by update step;
    the config and provenance as text."""

    def __init__(self, folder: Path, start: int, config_yaml: str, provenance: str):
        from torch.utils.tensorboard import SummaryWriter

        # a resumed run drops what it logged after its checkpoint, as train.csv does
        self.writer = SummaryWriter(str(folder), purge_step=start + 1 if start else None)
        if not start:
            self.writer.add_text("config", f"```\n{config_yaml}\n```", 0)
            self.writer.add_text("provenance", f"```\n{provenance}\n```", 0)

    def train_rows(self, rows: Sequence[Mapping[str, float]]) -> None:
        for row in rows:
            for key, value in row.items():
                if key != "step":
                    self.writer.add_scalar(f"train/{key}", value, int(row["step"]))

    def evaluation(self, step: int, scores: Mapping[str, tuple[float, float]]) -> None:
        for task, (iqm, mean) in scores.items():
            self.writer.add_scalar(f"eval/{task}/iqm", iqm, step)
            self.writer.add_scalar(f"eval/{task}/mean", mean, step)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


class WandbTracker:
    """The same keys in one W&B run (``train/<metric>``, ``eval/<task>/iqm|mean``) at the
    update step; the config and provenance as the run's config. meta.json keeps the run's id
    (a resume reopens it) and the last step it was given (a resume redoes the updates after its
    checkpoint with the same numbers; W&B already has those up to that step)."""

    def __init__(self, record: RunRecord, name: str, project: str, mode: str,
                 config: Mapping[str, Any], provenance: Mapping[str, Any]):
        import wandb

        meta = record.read_meta()
        run_id = meta.get("wandb_id") or secrets.token_hex(4)  # W&B's: 8 lowercase characters
        self.record = record
        self.logged = int(meta.get("wandb_step") or 0)  # steps up to this one are in W&B
        self.run = wandb.init(project=project, id=run_id, name=name, resume="allow",
                              mode=mode, dir=str(record.path),
                              config={**config, "provenance": dict(provenance)},
                              settings=wandb.Settings(console="off", silent=True))
        record.update_meta(wandb_id=run_id)
        self.floor = self.logged

    def _log(self, values: Mapping[str, float], step: int) -> None:
        if step > self.floor:
            self.run.log(dict(values), step=step)
            self.logged = max(self.logged, step)

    def train_rows(self, rows: Sequence[Mapping[str, float]]) -> None:
        for row in rows:
            self._log({f"train/{k}": v for k, v in row.items() if k != "step"}, int(row["step"]))

    def evaluation(self, step: int, scores: Mapping[str, tuple[float, float]]) -> None:
        values = {}
        for task, (iqm, mean) in scores.items():
            values[f"eval/{task}/iqm"], values[f"eval/{task}/mean"] = iqm, mean
        self._log(values, step)
        self.record.update_meta(wandb_step=self.logged)

    def close(self) -> None:
        self.record.update_meta(wandb_step=self.logged)
        self.run.finish()


def make_tracker(logger: str, record: RunRecord, name: str, start: int, config_yaml: str,
                 config: Mapping[str, Any], provenance: Mapping[str, Any], project: str,
                 mode: str) -> Tracker | None:
    """The run's tracker (None for ``logger=none``)."""
    check_logger(logger)
    if logger == "tensorboard":
        import json

        return TensorBoardTracker(record.path / "tensorboard", start, config_yaml,
                                  json.dumps(dict(provenance), indent=1, default=str))
    if logger == "wandb":
        return WandbTracker(record, name, project, mode, config, provenance)
    return None
