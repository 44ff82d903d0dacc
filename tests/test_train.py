"""The trainer and its run records: schema, resume, failure path, evaluation records."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from tests.agent_checks import interrupt_at_update
from zsrl_bench import cli
from zsrl_bench.data.collect import collect
from zsrl_bench.records.runs import RunRecord
from zsrl_bench.training.summary import summarize
from zsrl_bench.training.trainer import TrainConfig, Trainer


@pytest.fixture(scope="module")
def walker_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("data")
    collect("walker", "random", 2, root, seed=0)
    return root


def tiny_config(root: Path, run_dir: Path, **overrides) -> TrainConfig:
    values = dict(algorithm="fb", domain="walker", dataset="random", source="local", seed=3,
                  steps=40, eval_every=20, eval_episodes=2, log_every=10, tasks=["stand", "flip"],
                  preset="tiny", reward_set_size=500, progress=False, run_dir=str(run_dir),
                  data_root=str(root))
    values.update(overrides)
    return TrainConfig(**values)


def read_csv(path: Path) -> list[dict[str, str]]:
    with path.open() as handle:
        return list(csv.DictReader(handle))


def test_run_record_schema(walker_root: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    Trainer(tiny_config(walker_root, run)).run()
    meta = json.loads((run / "meta.json").read_text())
    assert meta["status"] == "finished" and meta["step"] == 40
    for key in ("git_commit", "packages", "device", "dataset_id", "dataset_size", "started",
                "ended", "algorithm", "domain", "dataset", "regime", "seed"):
        assert key in meta, key
    assert meta["torch_threads"] == torch.get_num_threads()
    assert meta["packages"]["torch"] == torch.__version__
    assert meta["dataset_size"]["episodes"] == 2 and meta["dataset_size"]["transitions"] == 1998
    config = yaml.safe_load((run / "config.yaml").read_text())
    assert config["train"]["steps"] == 40 and config["algorithm"]["z_dim"] == 8
    train_rows = read_csv(run / "train.csv")
    assert [int(r["step"]) for r in train_rows] == [10, 20, 30, 40]
    assert {"fb_loss", "ortho_loss", "actor_loss", "updates_per_s"} <= set(train_rows[0])
    eval_rows = read_csv(run / "eval.csv")
    assert list(eval_rows[0]) == ["step", "task", "episode", "return"]
    assert sorted({(int(r["step"]), r["task"]) for r in eval_rows}) == [
        (20, "flip"), (20, "stand"), (40, "flip"), (40, "stand")]
    assert len(eval_rows) == 8 and all(0 <= float(r["return"]) <= 1000 for r in eval_rows)
    final = json.loads((run / "final.json").read_text())
    assert final["last"]["step"] == 40 and final["best"]["step"] in (20, 40)
    stand = [float(r["return"]) for r in eval_rows if r["task"] == "stand" and r["step"] == "40"]
    assert final["last"]["tasks"]["stand"]["mean"] == pytest.approx(np.mean(stand))
    diag = np.load(run / "diagnostics" / "step_40.npz")
    assert diag["stand/M"].shape == (2 * 40,) and diag["stand/Q"].shape == (1000,)
    assert (run / "checkpoints" / "latest.pt").is_file()


def test_rerun_of_finished_run_does_nothing(walker_root: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    Trainer(tiny_config(walker_root, run, steps=10, eval_every=10)).run()
    before = (run / "eval.csv").read_text()
    Trainer(tiny_config(walker_root, run, steps=10, eval_every=10)).run()
    assert (run / "eval.csv").read_text() == before


def test_resume_after_interruption_matches_uninterrupted(walker_root: Path, tmp_path: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    full = tmp_path / "full"
    Trainer(tiny_config(walker_root, full)).run()

    interrupted = tmp_path / "interrupted"
    # the run starts at step 1: update 35 is step 35
    interrupt_at_update(Trainer(tiny_config(walker_root, interrupted)), 35, monkeypatch)
    # the interruption left rows after the step-20 checkpoint; resuming drops and redoes them
    Trainer(tiny_config(walker_root, interrupted)).run()
    assert json.loads((interrupted / "meta.json").read_text())["resumed_at"] == 20
    for name in ("train.csv", "eval.csv"):
        a, b = read_csv(full / name), read_csv(interrupted / name)
        keys = [k for k in a[0] if k != "updates_per_s"]
        assert [[r[k] for k in keys] for r in a] == [[r[k] for k in keys] for r in b], name
    assert summarize(RunRecord(full)) == summarize(RunRecord(interrupted))


def test_nan_loss_records_failure_and_exits_nonzero(walker_root: Path, tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch,
                                                    capsys: pytest.CaptureFixture) -> None:
    from algorithms.fb import FBAgent

    original = FBAgent.update

    calls = []

    def nan_after_15(self, batch):
        metrics = original(self, batch)
        calls.append(batch)
        if len(calls) >= 15:
            metrics["fb_loss"] = torch.tensor(float("nan"))
        return metrics

    monkeypatch.setattr(FBAgent, "update", nan_after_15)
    run = tmp_path / "run"
    code = cli.main(["train", "algorithm=fb", "domain=walker", "dataset=random", "source=local",
                     "steps=40", "eval_every=20", "eval_episodes=1", "log_every=10",
                     "preset=tiny", "tasks=[stand]", "reward_set_size=100", "progress=false",
                     f"run_dir={run}", f"data_root={walker_root}"])
    assert code == 1
    meta = json.loads((run / "meta.json").read_text())
    assert meta["status"] == "failed" and meta["step"] == 20
    assert "non-finite fb_loss" in meta["error"]
    assert "run failed at step 20" in capsys.readouterr().err


def test_changed_config_in_same_run_dir_is_refused(walker_root: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    Trainer(tiny_config(walker_root, run, steps=10, eval_every=10)).run()
    code = cli.main(["train", "algorithm=fb", "domain=walker", "dataset=random", "source=local",
                     "steps=10", "eval_every=10", "preset=tiny", "tasks=[stand,flip]", "seed=4",
                     "eval_episodes=2", "log_every=10", "reward_set_size=500", "progress=false",
                     f"run_dir={run}", f"data_root={walker_root}"])
    assert code == 2


def test_unknown_algorithm_and_preset(capsys: pytest.CaptureFixture) -> None:
    assert cli.main(["train", "algorithm=nope"]) == 2
    assert "unknown algorithm 'nope'; known: " in capsys.readouterr().err
    assert cli.main(["train", "algorithm=fb", "preset=huge"]) == 2
    assert "unknown preset 'huge' for fb; known: demo" in capsys.readouterr().err


def test_eval_command_reevaluates_checkpoint(walker_root: Path, tmp_path: Path,
                                             capsys: pytest.CaptureFixture) -> None:
    run = tmp_path / "run"
    Trainer(tiny_config(walker_root, run, steps=10, eval_every=10)).run()
    assert cli.main(["eval", f"run_dir={run}"]) == 0
    rows = read_csv(run / "reeval" / "step_10.csv")
    original = read_csv(run / "eval.csv")
    # same checkpoint, same episode seeds: the same returns
    assert [r["return"] for r in rows] == [r["return"] for r in original]
    assert "re-evaluated" in capsys.readouterr().out


def test_threads_and_matmul_precision_are_set_and_recorded(walker_root: Path, tmp_path: Path,
                                                           capsys) -> None:
    before = (torch.get_num_threads(), torch.get_float32_matmul_precision())
    try:
        meta = Trainer(tiny_config(walker_root, tmp_path / "run", steps=2, eval_every=2,
                                   threads=1, matmul_precision="high")).run()
    finally:
        torch.set_num_threads(before[0])
        torch.set_float32_matmul_precision(before[1])
    assert meta["torch_threads"] == 1 and meta["matmul_precision"] == "high"
    config = yaml.safe_load((tmp_path / "run" / "config.yaml").read_text())["train"]
    assert config["matmul_precision"] == "high" and "threads" not in config  # not identity
    assert cli.main(["train", "matmul_precision=tf32", f"run_dir={tmp_path / 'x'}"]) == 2
    assert "matmul_precision=tf32: use highest, high or medium" in capsys.readouterr().err
