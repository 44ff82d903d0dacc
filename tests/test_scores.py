"""Scores: IQM per task, the best/last protocols, rliable aggregates (against rliable itself)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from rliable import library as rly
from rliable import metrics
from scipy.stats import trim_mean

from analysis import scores
from analysis.store import load_store
from tests.synthetic_runs import write_run


def _iqm(x: np.ndarray) -> np.ndarray:
    return np.array([metrics.aggregate_iqm(x)])


def test_aggregate_iqm_hand_value() -> None:
    x = np.arange(8, dtype=float).reshape(4, 2)  # 0..7: drop 0, 1 and 6, 7 -> mean(2..5)
    assert metrics.aggregate_iqm(x) == pytest.approx(3.5)
    frame = scores.aggregate_iqm({"a": x}, reps=100)
    assert frame.loc[0, "iqm"] == pytest.approx(3.5)
    assert (frame.loc[0, "runs"], frame.loc[0, "tasks"]) == (4, 2)


@pytest.mark.filterwarnings("ignore:random_state is deprecated:FutureWarning")
def test_aggregate_iqm_cis_equal_rliable() -> None:
    rng = np.random.default_rng(0)
    matrices = {"a": rng.random((5, 6)), "b": rng.random((3, 6)) + 0.2}
    ours = scores.aggregate_iqm(matrices, reps=300, seed=7).set_index("method")
    for method, x in matrices.items():
        key_seed = scores._key_seed(7, method)
        np.random.seed(key_seed)  # rliable 1.2.0 resamples with the global np.random
        point, interval = rly.get_interval_estimates(
            {method: x}, _iqm, reps=300, random_state=np.random.RandomState(key_seed))
        assert ours.loc[method, "iqm"] == pytest.approx(point[method][0])
        assert ours.loc[method, "ci_low"] == pytest.approx(interval[method][0, 0])
        assert ours.loc[method, "ci_high"] == pytest.approx(interval[method][1, 0])
        assert ours.loc[method, "ci_low"] <= ours.loc[method, "iqm"] <= ours.loc[method, "ci_high"]


def test_bootstrap_is_seeded_and_leaves_global_rng_alone() -> None:
    x = {"a": np.random.default_rng(1).random((4, 3))}
    np.random.seed(123)
    before = np.random.get_state()[1].copy()
    first = scores.aggregate_iqm(x, reps=200, seed=3)
    assert (np.random.get_state()[1] == before).all()
    pd.testing.assert_frame_equal(first, scores.aggregate_iqm(x, reps=200, seed=3))
    assert not first.equals(scores.aggregate_iqm(x, reps=200, seed=4))


def test_probability_of_improvement_equals_rliable() -> None:
    rng = np.random.default_rng(2)
    x = rng.integers(0, 4, (5, 7)).astype(float)  # small integers: many ties
    y = rng.integers(0, 4, (3, 7)).astype(float)
    assert scores.poi_vectorised(x, y)[0] == pytest.approx(
        metrics.probability_of_improvement(x, y))
    assert scores.poi_vectorised(x, x)[0] == pytest.approx(0.5)
    frame = scores.probability_of_improvement({"y": y, "x": x}, reps=200)
    row = frame.iloc[0]
    assert (row["x"], row["y"]) == ("x", "y")  # the later method is X
    assert row["poi"] == pytest.approx(metrics.probability_of_improvement(x, y))
    assert row["ci_low"] <= row["poi"] <= row["ci_high"]
    assert scores.probability_of_improvement({"x": x}, reps=10).empty


def test_performance_profile_equals_rliable() -> None:
    x = np.random.default_rng(3).random((4, 5))
    taus = np.linspace(0, 1, 11)
    ours = scores.performance_profiles({"a": x}, taus, reps=50)
    theirs, _ = rly.create_performance_profile({"a": x}, taus, reps=50)
    np.testing.assert_allclose(ours["fraction"], theirs["a"])
    assert (ours["ci_low"] <= ours["fraction"] + 1e-12).all()


def test_task_scores_equal_trim_mean_per_group() -> None:
    rng = np.random.default_rng(4)
    rows = []
    for run, sizes in (("r0", [1, 2, 4]), ("r1", [5, 10, 7])):
        for step, n in enumerate(sizes):
            for task in ("a", "b"):
                for e, v in enumerate(rng.normal(0, 100, n)):
                    rows.append((run, "fb", "walker", "rnd", "full", 0, step, task, e, v))
    columns = ["run", "method", "domain", "dataset", "regime", "seed", "step", "task", "episode",
               "return"]
    returns = pd.DataFrame(rows, columns=columns).sample(frac=1, random_state=0)
    for name in ("run", "method", "domain", "dataset", "regime", "task"):
        returns[name] = returns[name].astype("category")
    ours = scores.task_scores(returns).set_index(["run", "step", "task"])["iqm"]
    expected = returns.groupby(["run", "step", "task"], observed=True)["return"].apply(
        lambda v: trim_mean(v.to_numpy(), 0.25))
    pd.testing.assert_series_equal(ours.sort_index(), expected.sort_index(), check_names=False,
                                   check_index_type=False, atol=1e-9, rtol=0)


def hand_grid(root: Path) -> None:
    """2 methods x walker (2 tasks) x rnd x 2 seeds x 2 steps; 4 episodes [0, v, v, 5000] whose
    IQM is v (the outliers are trimmed). fb is best at step 10, breeze at step 20 (see below)."""
    values = {  # (method, seed): [[stand, walk] at step 10, [stand, walk] at step 20]
        ("fb", 0): [[100, 200], [300, 100]], ("fb", 1): [[200, 400], [100, 200]],
        ("breeze", 0): [[100, 100], [250, 250]], ("breeze", 1): [[100, 100], [150, 150]]}
    for (method, seed), v in values.items():
        v = np.asarray(v, float)[..., None]
        episodes = np.concatenate([np.zeros_like(v), v, v, np.full_like(v, 5000)], axis=-1)
        write_run(root, method, "walker", "rnd", seed, [10, 20], episodes,
                  tasks=["stand", "walk"])


@pytest.fixture
def hand_cells(tmp_path: Path) -> pd.DataFrame:
    hand_grid(tmp_path)
    store = load_store(tmp_path)
    return scores.cell_results(scores.task_scores(store.returns), store.runs)


def test_protocols_by_hand(hand_cells: pd.DataFrame) -> None:
    cells = hand_cells.set_index(["method", "protocol", "task"]).sort_index()
    # fb: seed-averaged domain score 225 at step 10, 175 at step 20 -> best 10, last 20
    best = cells.loc[("fb", "best")]
    assert set(best["step"]) == {10}
    assert best.loc["stand", "mean"] == pytest.approx(150)
    assert best.loc["stand", "std"] == pytest.approx(np.std([100, 200], ddof=1))
    assert best.loc["walk", "mean"] == pytest.approx(300)
    assert best.loc["whole_performance", "mean"] == pytest.approx(225)
    assert best.loc["whole_performance", "std"] == pytest.approx(np.std([150, 300], ddof=1))
    last = cells.loc[("fb", "last")]
    assert set(last["step"]) == {20}
    assert last.loc["whole_performance", "mean"] == pytest.approx(175)
    assert last.loc["whole_performance", "std"] == pytest.approx(np.std([200, 150], ddof=1))
    # breeze: 100 at step 10, 200 at step 20 -> best == last == 20
    for protocol in ("best", "last"):
        row = cells.loc[("breeze", protocol, "whole_performance")]
        assert (row["step"], row["mean"]) == (20, pytest.approx(200))
        assert row["std"] == pytest.approx(np.std([250, 150], ddof=1))
        assert row["n_seeds"] == 2 and row["n_finished"] == 2


def test_best_step_uses_only_steps_all_seeds_reached(tmp_path: Path) -> None:
    write_run(tmp_path, "fb", "walker", "rnd", 0, [10, 20, 30], np.array([100, 200, 900.0]),
              tasks=["stand"], status="running")
    write_run(tmp_path, "fb", "walker", "rnd", 1, [10, 20], np.array([100, 300.0]),
              tasks=["stand"], status="running")
    store = load_store(tmp_path)
    cells = scores.cell_results(scores.task_scores(store.returns), store.runs)
    by = cells[cells["task"] == "whole_performance"].set_index("protocol")
    assert by.loc["best", "step"] == 20 and by.loc["last", "step"] == 20
    assert by.loc["best", "mean"] == pytest.approx(250)
    assert by.loc["best", "max_step"] == 30 and by.loc["best", "n_finished"] == 0


def test_single_seed_has_no_std(tmp_path: Path) -> None:
    write_run(tmp_path, "fb", "walker", "rnd", 0, [10], np.array([100.0]), tasks=["stand"])
    store = load_store(tmp_path)
    cells = scores.cell_results(scores.task_scores(store.returns), store.runs)
    assert cells["std"].isna().all() and (cells["n_seeds"] == 1).all()


def test_score_matrices_normalise_and_equalise_seeds(tmp_path: Path) -> None:
    for seed in (0, 1, 2):
        write_run(tmp_path, "fb", "walker", "rnd", seed, [10], np.array([[500.0, 250.0]]),
                  tasks=["stand", "walk"])
    for seed in (0, 1):  # jaco has 2 seeds only: alone, fb keeps 2 runs of every task
        write_run(tmp_path, "fb", "jaco", "rnd", seed, [10], np.array([125.0]),
                  tasks=["reach_top_left"])
    write_run(tmp_path, "breeze", "walker", "rnd", 0, [10], np.array([[1000.0, 0.0]]),
              tasks=["stand", "walk"])
    tasks = scores.task_scores(load_store(tmp_path).returns)
    alone = scores.score_matrices(tasks, "full", "best", ["fb"])
    assert alone.tasks == [("jaco", "rnd", "reach_top_left"), ("walker", "rnd", "stand"),
                           ("walker", "rnd", "walk")]
    np.testing.assert_allclose(alone.scores["fb"], [[0.5, 0.5, 0.25]] * 2)  # jaco: 125 / 250
    assert alone.runs["fb"] == 2 and alone.dropped["fb"] == 1
    both = scores.score_matrices(tasks, "full", "best", ["fb", "breeze"])
    assert both.tasks == [("walker", "rnd", "stand"), ("walker", "rnd", "walk")]  # common
    np.testing.assert_allclose(both.scores["fb"], [[0.5, 0.25]] * 3)  # jaco left out: 3 seeds
    assert both.left_out["fb"] == 1 and both.dropped["fb"] == 0 and both.runs["breeze"] == 1
    np.testing.assert_allclose(both.scores["breeze"], [[1.0, 0.0]])


def test_learning_curves(hand_cells: pd.DataFrame, tmp_path: Path) -> None:
    curves = scores.learning_curves(scores.task_scores(load_store(tmp_path).returns))
    fb = curves[curves["method"] == "fb"].set_index("step")
    assert fb.loc[10, "mean"] == pytest.approx(225) and fb.loc[20, "mean"] == pytest.approx(175)
    assert fb.loc[10, "std"] == pytest.approx(np.std([150, 300], ddof=1))
