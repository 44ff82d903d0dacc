"""The comparison with the paper marks every row like-for-like or not, with the reason, and
gives both "best" rules; a report over the correct and the replication grids' runs shows them."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis import like_for_like, scores, tables
from analysis.report import build_report
from analysis.store import load_store
from tests.synthetic_runs import run_dir, write_run

STEPS = [10, 20, 30]


def _returns(seed: int) -> np.ndarray:
    """[steps, tasks, episodes]: each seed peaks at another step, so the two best rules differ."""
    rng = np.random.default_rng(seed)
    peak = np.zeros(len(STEPS))
    peak[seed % len(STEPS)] = 60.0
    return np.clip(120 + peak[:, None, None] + rng.normal(0, 5, (len(STEPS), 4, 5)), 0, 250)


def _write(root: Path, method: str, domain: str, seed: int, variant: str | None = None,
           **train) -> None:
    overrides = {f"train.{k}": v for k, v in train.items()}
    path = None
    if variant:
        overrides["train.variant"] = variant
        plain = run_dir(root, method, domain, "rnd", "full", seed)
        path = plain.parent / variant / plain.name
    write_run(root, method, domain, "rnd", seed, STEPS, _returns(seed),
              config_overrides=overrides, path=path, episodes=5)


@pytest.fixture
def both_grids(tmp_path: Path) -> Path:
    """FB on jaco and quadruped as paper_full and paper_full_replication run them, HILP as both."""
    for seed in (0, 1, 2):
        _write(tmp_path, "fb", "jaco", seed)
        _write(tmp_path, "fb", "jaco", seed, "paper_code", replicate_jaco_top_right=True,
               replicate_stale_reward_set=True)
        _write(tmp_path, "fb", "quadruped", seed)
        _write(tmp_path, "fb", "quadruped", seed, "paper_code", replicate_unscaled_actions=True,
               replicate_stale_reward_set=True)
        _write(tmp_path, "hilp", "jaco", seed, reward_set_seed=0)
        _write(tmp_path, "hilp", "jaco", seed, "paper_code", max_episodes=20000)
    return tmp_path


STALE = "stale reward set: the paper's z came from samples re-simulated without mj_forward"


def test_gaps_name_the_reason() -> None:
    plain = {"replicate_jaco_top_right": False, "replicate_unscaled_actions": False,
             "replicate_stale_reward_set": False, "batch_size": 512, "max_episodes": None}
    stale = {**plain, "replicate_stale_reward_set": True}
    assert like_for_like.gaps("fb", "jaco", "reach_top_right", stale) == [
        "reward target: the paper's reach_top_right used reach_bottom_right's target"]
    assert like_for_like.gaps("fb", "jaco", "reach_top_left", stale) == []
    assert like_for_like.gaps("fb", "walker", "run", stale) == []
    for domain in ("walker", "quadruped", "jaco"):  # every task of these domains, and the mean
        assert STALE in like_for_like.gaps("sf_lap", domain, "whole_performance", plain)
    assert like_for_like.gaps("fb", "walker", "run", plain) == [STALE]
    assert like_for_like.gaps("fb", "point_mass_maze", "reach_top_left", plain) == []
    assert like_for_like.gaps("hilp", "walker", "run", {**stale, "max_episodes": 5000}) == [
        "stale reward set: replicate_stale_reward_set is on"]
    assert like_for_like.gaps("breeze[x]", "quadruped", "walk", stale) == [
        "unscaled actions: the paper's code evaluated quadruped unscaled"]
    assert like_for_like.gaps("hilp", "quadruped", "walk", {**plain, "batch_size": 1024}) == [
        "HILP batch: 1024, the paper's 512", "HILP data: all episodes, the paper's code the "
        "first 5,000"]
    assert like_for_like.gaps("hilp", "jaco", "whole_performance",
                              {**plain, "max_episodes": 20000}) == []
    assert like_for_like.gaps("hilp", "jaco", "reach_top_right",
                              {**plain, "max_episodes": 20000,
                               "replicate_jaco_top_right": True}) == [
        "reward target: replicate_jaco_top_right is on"]


def test_run_best_is_each_runs_own_best_step() -> None:
    rows = []
    for seed, curve in ((0, [1.0, 3.0, 2.0]), (1, [4.0, 1.0, 2.0])):
        for step, value in zip(STEPS, curve, strict=True):
            rows.append({"run": f"r{seed}", "method": "fb", "domain": "walker", "dataset": "rnd",
                         "regime": "full", "seed": seed, "step": step, "task": "walk",
                         "iqm": value, "episodes": 1})
    tasks = pd.DataFrame(rows)
    best = scores.run_best_results(tasks)
    whole = best[best["task"] == "whole_performance"].iloc[0]
    assert whole["mean"] == 3.5 and whole["n_seeds"] == 2  # 3 (seed 0) and 4 (seed 1)
    cells = scores.cell_results(tasks)
    paper_rule = cells[(cells["protocol"] == "best") & (cells["task"] == "walk")].iloc[0]
    assert paper_rule["mean"] == 2.5 and paper_rule["step"] == 10  # one step for both seeds


def test_report_over_both_grids_marks_like_for_like_and_both_best_rules(both_grids: Path
                                                                       ) -> None:
    result = build_report(both_grids, "both", reps=200, progress=False)
    comparison = pd.read_csv(result["out_dir"] / "tables" / "paper_comparison.csv")
    rows = comparison.set_index(["method", "domain", "task"])
    assert not rows.loc[("fb", "jaco", "reach_top_left"), "like_for_like"]
    assert rows.loc[("fb", "jaco", "reach_top_left"), "reasons"] == STALE
    assert not rows.loc[("fb", "jaco", "reach_top_right"), "like_for_like"]
    assert rows.loc[("fb[paper_code]", "jaco", "reach_top_left"), "like_for_like"]
    assert "reward target" in rows.loc[("fb", "jaco", "whole_performance"), "reasons"]
    assert rows.loc[("fb[paper_code]", "jaco", "reach_top_right"), "like_for_like"]
    assert not rows.loc[("fb", "quadruped", "walk"), "like_for_like"]
    assert rows.loc[("fb[paper_code]", "quadruped", "walk"), "like_for_like"]
    assert "HILP data" in rows.loc[("hilp", "jaco", "reach_top_left"), "reasons"]
    assert rows.loc[("hilp[paper_code]", "jaco", "reach_top_left"), "like_for_like"]
    assert rows.loc[("hilp", "jaco", "reach_top_left"), "reward_set"] == "fixed seed 0"
    assert rows.loc[("fb", "jaco", "reach_top_left"), "reward_set"] == "run seed"
    assert (comparison["ours_run_best_mean"] >= comparison["ours_mean"] - 1e-9).all()
    assert (comparison["ours_run_best_mean"] > comparison["ours_mean"] + 1e-9).any()
    row = comparison.iloc[0]
    assert math.isclose(row["diff_paper_std"], row["diff"] / row["paper_std"])
    half = (row["ci_high"] - row["ci_low"]) / 2
    assert math.isclose(row["diff_ci"], row["diff"] / half)
    md = (result["out_dir"] / "tables" / "paper_comparison.md").read_text()
    assert "ours (run best)" in md and "why not like-for-like" in md and "FB [paper_code]" in md
    html = result["html"].read_text()
    assert 'id="paper_comparison"' in html and "like-for-like" in html
    assert "reward target: the paper&#x27;s reach_top_right" in html
    report = result["report"].read_text()
    assert "like-for-like" in report


def test_variants_are_their_own_columns(both_grids: Path) -> None:
    store = load_store(both_grids)
    assert {"fb", "fb[paper_code]", "hilp", "hilp[paper_code]"} == set(
        store.runs["method"].astype(str))
    assert tables.ordered(["hilp[paper_code]", "fb[paper_code]", "hilp", "fb"], "method") == [
        "fb", "fb[paper_code]", "hilp", "hilp[paper_code]"]
    assert tables.display_method("sf_lap[paper_code]") == "SF-LAP [paper_code]"
