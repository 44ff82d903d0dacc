"""Tracked runs: the TensorBoard events and the W&B offline run of a tiny training hold the same
metrics as train.csv and the same evaluations as eval.csv; a resumed run continues them."""

from __future__ import annotations

import csv
import json
import struct
from pathlib import Path

import numpy as np
import pytest

from tests.agent_checks import interrupt_at_update
from zsrl_bench.training.evaluate import iqm
from zsrl_bench.training.trainer import TrainConfig, Trainer


@pytest.fixture(scope="module")
def data_root(collected_root: Path) -> Path:
    """The session's collected walker data (conftest), read only."""
    return collected_root


def config(data_root: Path, run: Path, logger: str) -> TrainConfig:
    return TrainConfig(algorithm="fb", domain="walker", dataset="random", source="local", seed=0,
                       steps=6, eval_every=3, eval_episodes=2, log_every=1, checkpoint_every=3,
                       tasks=["stand"], preset="tiny", reward_set_size=200, progress=False,
                       run_dir=str(run), data_root=str(data_root), logger=logger)


def csv_rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


def eval_iqms(run: Path) -> dict[int, float]:
    by_step: dict[int, list[float]] = {}
    for row in csv_rows(run / "eval.csv"):
        by_step.setdefault(int(row["step"]), []).append(float(row["return"]))
    return {step: iqm(values) for step, values in by_step.items()}


def tensorboard_scalars(folder: Path) -> dict[str, dict[int, float]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(folder))
    events.Reload()
    return {tag: {e.step: e.value for e in events.Scalars(tag)} for tag in
            events.Tags()["scalars"]}


def test_tensorboard_holds_train_csv_and_the_evaluations(data_root: Path, tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("tensorboard")
    run = tmp_path / "run"
    interrupted_then_resumed(data_root, run, "tensorboard", monkeypatch)  # redoes 4 and 5
    scalars = tensorboard_scalars(run / "tensorboard")
    rows = csv_rows(run / "train.csv")
    assert [int(r["step"]) for r in rows] == [1, 2, 3, 4, 5, 6]
    for key in ("fb_loss", "actor_loss", "updates_per_s"):
        logged = scalars[f"train/{key}"]
        assert sorted(logged) == [1, 2, 3, 4, 5, 6]  # once each: the resume purged 4 and 5
        for row in rows:
            assert logged[int(row["step"])] == pytest.approx(float(row[key]), rel=1e-6)
    assert scalars["eval/stand/iqm"] == pytest.approx(eval_iqms(run), rel=1e-6)


def wandb_history(run: Path) -> list[dict[str, float]]:
    """The history rows of the run's offline W&B files (LevelDB-style log of protobufs)."""
    from wandb.proto import wandb_internal_pb2 as pb

    rows = []
    for path in sorted(run.glob("wandb/offline-run-*/run-*.wandb")):
        data, pos, parts = path.read_bytes(), 7, b""
        assert data[:4] == b":W&B"
        while pos + 7 <= len(data):
            left = 32768 - pos % 32768
            _, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
            if left < 7 or (kind == 0 and length == 0):
                pos += left
                continue
            chunk, pos = data[pos + 7:pos + 7 + length], pos + 7 + length
            parts = chunk if kind in (1, 2) else parts + chunk
            if kind in (1, 4):
                record = pb.Record()
                record.ParseFromString(parts)
                if record.WhichOneof("record_type") == "history":
                    rows.append({item.key or "/".join(item.nested_key): json.loads(
                        item.value_json) for item in record.history.item})
    return rows


def interrupted_then_resumed(data_root: Path, run: Path, logger: str,
                             monkeypatch: pytest.MonkeyPatch) -> None:
    """Train with a stop at update 5 (after the step-3 checkpoint), then resume to the end."""
    interrupt_at_update(Trainer(config(data_root, run, logger)), 5, monkeypatch)
    Trainer(config(data_root, run, logger)).run()


def test_a_wandb_offline_run_holds_the_same_metrics(data_root: Path, tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("wandb")
    run = tmp_path / "run"
    interrupted_then_resumed(data_root, run, "wandb", monkeypatch)
    # One run id across both sessions; read from run-<id>.wandb, since W&B adds a suffix to the
    # folder name when the resumed session starts within the same second.
    assert len({p.stem for p in run.glob("wandb/offline-run-*/run-*.wandb")}) == 1
    steps = [int(row["_step"]) for row in wandb_history(run)]  # two sessions, one run id
    assert sorted(steps) == sorted(set(steps))  # every step once
    history = {int(row["_step"]): row for row in wandb_history(run)}
    rows = csv_rows(run / "train.csv")
    assert sorted(history) == [int(r["step"]) for r in rows]
    for row in rows:
        logged = history[int(row["step"])]
        assert logged["train/fb_loss"] == pytest.approx(float(row["fb_loss"]), rel=1e-6)
    for step, value in eval_iqms(run).items():
        assert history[step]["eval/stand/iqm"] == pytest.approx(value, rel=1e-6)
    meta = json.loads((run / "meta.json").read_text())
    assert meta["wandb_id"] and meta["wandb_step"] == 6
    assert np.isfinite(history[6]["train/actor_loss"])


def test_a_missing_tracking_package_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    import importlib.util

    from zsrl_bench.core.errors import UserError
    from zsrl_bench.training.tracking import check_logger

    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    with pytest.raises(UserError, match=r"logger=wandb needs the wandb package: pip install"):
        check_logger("wandb")
