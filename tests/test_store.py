"""The results store: reading run directories, the round trip, pooling checks, diagnostics."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from analysis.store import (
    RETURN_COLUMNS,
    check_poolable,
    check_unique_runs,
    collect_runs,
    load_store,
    read_diagnostics,
    read_store,
    save_store,
)
from tests.synthetic_runs import run_dir, write_grid, write_run
from zsrl_bench.core.errors import UserError


@pytest.fixture
def grid(tmp_path: Path) -> Path:
    write_grid(tmp_path, ["fb", "breeze"], ["walker", "jaco"], ["rnd"], [0, 1], [10, 20],
               episodes=3)
    return tmp_path


def test_collect_runs_reads_every_episode(grid: Path) -> None:
    df = collect_runs(grid)
    assert list(df.columns) == RETURN_COLUMNS
    assert len(df) == 2 * 2 * 2 * 4 * 2 * 3  # methods x domains x seeds x tasks x steps x eps
    for name in ("run", "method", "domain", "dataset", "regime", "task"):
        assert isinstance(df[name].dtype, pd.CategoricalDtype), name
    assert df["return"].dtype == np.float64 and df["step"].dtype == np.int64
    one = run_dir(grid, "fb", "jaco", "rnd", "full", 1)
    written = pd.read_csv(one / "eval.csv", float_precision="round_trip")
    mine = df[df["run"] == "jaco/exorl-rnd/full/fb/seed_1"]
    assert set(mine["method"]) == {"fb"} and set(mine["seed"]) == {1}
    np.testing.assert_array_equal(mine["return"].to_numpy(), written["return"].to_numpy())
    assert mine["task"].astype(str).tolist() == written["task"].tolist()


def test_runs_table_and_any_depth(tmp_path: Path) -> None:
    write_run(tmp_path, "fb", "walker", "rnd", 0, [10, 20, 30], steps=100, status="running",
              tasks=["stand"], path=tmp_path / "runs" / "sweeps" / "a" / "b" / "c" / "my_run")
    (tmp_path / "runs" / "not_a_run").mkdir()
    (tmp_path / "runs" / "not_a_run" / "config.yaml").write_text("train: {}\n")  # no meta.json
    store = load_store(tmp_path)
    assert len(store.runs) == 1
    run = store.runs.iloc[0]
    assert run["run"] == "sweeps/a/b/c/my_run" and run["status"] == "running"
    assert (run["step"], run["steps"], run["evals"], run["last_eval"]) == (30, 100, 3, 30)
    assert store.configs["sweeps/a/b/c/my_run"]["train"]["steps"] == 100


def test_grid_filter(grid: Path) -> None:
    wanted = [("fb", "walker", "rnd", "full", 0), ("breeze", "jaco", "rnd", "full", 1)]
    df = collect_runs(grid, wanted)
    assert df["run"].nunique() == 2
    assert set(map(tuple, df[["method", "domain", "seed"]].astype(object).drop_duplicates()
                   .to_numpy())) == {("fb", "walker", 0), ("breeze", "jaco", 1)}
    only_fb = collect_runs(grid, lambda row: row["method"] == "fb")
    assert set(only_fb["method"]) == {"fb"} and only_fb["run"].nunique() == 4


def test_store_round_trip(grid: Path, tmp_path: Path) -> None:
    store = load_store(grid)
    paths = save_store(store.returns, tmp_path / "out", store.runs)
    assert sorted(p.name for p in paths.values()) == ["returns.csv", "returns.parquet",
                                                       "runs.csv"]
    assert not list((tmp_path / "out").glob(".*.tmp"))  # atomic writes leave no temp file
    for path in (paths["parquet"], paths["csv"]):
        back = read_store(path)
        pd.testing.assert_frame_equal(back, store.returns)  # floats exactly, dtypes too


def test_check_poolable_refuses_differing_config(tmp_path: Path) -> None:
    a = write_run(tmp_path, "fb", "walker", "rnd", 0, [10], tasks=["stand"])
    b = write_run(tmp_path, "fb", "walker", "rnd", 1, [10], tasks=["stand"],
                  config_overrides={"algorithm.lr": 3e-4, "train.device": "cuda",
                                    "train.run_dir": "/elsewhere"})
    configs = {str(p): yaml.safe_load((p / "config.yaml").read_text()) for p in (a, b)}
    with pytest.raises(UserError) as err:
        check_poolable(configs)
    message = str(err.value)
    assert "fb/walker/rnd/full" in message and "algorithm.lr" in message
    assert str(a) in message and str(b) in message
    assert "train.device" not in message and "train.run_dir" not in message


def test_check_poolable_ignores_seed_paths_device(tmp_path: Path) -> None:
    a = write_run(tmp_path, "fb", "walker", "rnd", 0, [10], tasks=["stand"])
    b = write_run(tmp_path / "other", "fb", "walker", "rnd", 1, [10], tasks=["stand"],
                  config_overrides={"train.device": "cuda:1", "train.data_root": "/data",
                                    "train.run_dir": "/x/y"})
    c = write_run(tmp_path, "fb", "walker", "rnd", 0, [10], tasks=["stand"], regime="100k")
    configs = {str(p): yaml.safe_load((p / "config.yaml").read_text()) for p in (a, b, c)}
    check_poolable(configs)  # seed, results_root, data_root, run_dir, device; 100k: own cell


def test_check_poolable_names_steps(tmp_path: Path) -> None:
    a = write_run(tmp_path, "fb", "walker", "rnd", 0, [10], steps=1000, tasks=["stand"])
    b = write_run(tmp_path, "fb", "walker", "rnd", 1, [10], steps=2000, tasks=["stand"])
    configs = {str(p): yaml.safe_load((p / "config.yaml").read_text()) for p in (a, b)}
    with pytest.raises(UserError, match=r"train\.steps .*1000.* vs .*2000"):
        check_poolable(configs)


def test_check_unique_runs(tmp_path: Path) -> None:
    write_run(tmp_path, "fb", "walker", "rnd", 0, [10], tasks=["stand"])
    write_run(tmp_path, "fb", "walker", "rnd", 0, [10], tasks=["stand"],
              path=tmp_path / "runs" / "copy")
    with pytest.raises(UserError, match="2 run directories for fb/walker/rnd/full/0"):
        check_unique_runs(load_store(tmp_path).runs)


def test_read_diagnostics_last_step(tmp_path: Path) -> None:
    path = write_run(tmp_path, "fb", "walker", "rnd", 0, [10, 20], tasks=["stand", "walk"],
                     diagnostics="all")
    write_run(tmp_path, "sf_lap", "walker", "rnd", 0, [10, 20], tasks=["stand"],
              diagnostics="none")
    samples = read_diagnostics(load_store(tmp_path).runs)
    assert set(samples["step"]) == {20} and set(samples["method"]) == {"fb"}
    with np.load(path / "diagnostics" / "step_20.npz") as npz:
        for name in npz.files:
            task, kind = name.split("/")
            mine = samples[(samples["task"] == task) & (samples["kind"] == kind)]
            np.testing.assert_array_equal(mine["value"].to_numpy(), npz[name])


def test_real_trainer_record(tmp_path: Path) -> None:
    """A run written by the real trainer (tiny preset) reads as the synthetic ones do."""
    from zsrl_bench.data.collect import collect
    from zsrl_bench.training.trainer import TrainConfig, Trainer

    collect("walker", "random", 1, tmp_path / "data", seed=0)
    Trainer(TrainConfig(algorithm="fb", domain="walker", dataset="random", source="local",
                        seed=2, steps=10, eval_every=10, eval_episodes=2, log_every=10,
                        tasks=["flip"], preset="tiny", reward_set_size=200,
                        progress=False, data_root=str(tmp_path / "data"),
                        results_root=str(tmp_path / "results"))).run()
    store = load_store(tmp_path / "results")
    run = store.runs.iloc[0]
    assert (run["method"], run["dataset"], run["source"], run["regime"]) == (
        "fb", "random", "local", "full")
    assert (run["status"], run["steps"], run["evals"]) == ("finished", 10, 1)
    assert len(store.returns) == 2 and set(store.returns["task"]) == {"flip"}
    samples = read_diagnostics(store.runs)
    assert set(samples["kind"]) == {"M", "Q"} and set(samples["step"]) == {10}
