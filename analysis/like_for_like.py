"""Which cells of a grid were made the way the paper's numbers were: one place for what the
paper's code did that a run can differ in (docs/replication.md has the sources).

    cell_settings   per cell (method, domain, dataset, regime): the options that decide it, read
                    from the runs' config.yaml (the seeds of a cell share them: check_poolable)
    gaps            per (cell, task): why it is not like-for-like with the paper ([] when it is)

What the paper's numbers came from:
- SF-LAP, FB, VCFB, MCFB (zero-shot-rl) and BREEZE (its official code): jaco's reach_top_right
  rewarded with reach_bottom_right's target (``rewards/jaco/reach_top_right.py``), quadruped
  evaluated with unscaled actions (``custom_dmc_tasks.make``, no ``action_scale.Wrapper``), and
  the reward-inference samples of walker, quadruped and jaco re-simulated from stale physics
  (``rewards/__init__.py`` ``process_timesteps``: ``set_state`` without ``mj_forward``, in the
  draw's order, with the fresh environment's hidden resets).
- HILP (seohongpark/HILP): batch 512 (the paper's appendix; the code's default is 1024) and the
  code's ``replay_buffer_episodes``: the first 5,000 episodes of a dataset (jaco 20,000).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import pandas as pd

from analysis.scores import WHOLE
from analysis.store import POOL_KEY, base_method
from zsrl_bench.records.runs import reward_set_rule, with_legacy_values

ZERO_SHOT_RL_CODE = ("sf_lap", "fb", "vcfb", "mcfb", "breeze")  # the references' quirks apply
HILP_BATCH = 512  # the paper's appendix: every baseline at batch 512
HILP_EPISODES = {"jaco": 20_000}  # seohongpark/HILP's README commands; 5,000 elsewhere
HILP_DEFAULT_EPISODES = 5_000
TOP_RIGHT = "reach_top_right"
# domains whose paper cells inferred z from process_timesteps' samples (the maze: goal states)
STALE_SAMPLE_DOMAINS = ("walker", "quadruped", "jaco")
SETTING_COLUMNS = ["replicate_jaco_top_right", "replicate_unscaled_actions",
                   "replicate_stale_reward_set", "batch_size", "max_episodes", "reward_set"]


def cell_settings(runs: pd.DataFrame, configs: Mapping[str, Mapping[str, Any]]) -> pd.DataFrame:
    """One row per cell: POOL_KEY, then ``SETTING_COLUMNS`` from the first run's config.yaml.

    runs: the store's runs table; configs: {run: parsed config.yaml}.
    """
    rows = {}
    for row in runs.itertuples():
        key = tuple(str(getattr(row, k)) for k in POOL_KEY)
        if key in rows:
            continue
        config = configs[str(row.run)]
        train = with_legacy_values(dict(config.get("train") or {}))
        algorithm = config.get("algorithm") or {}
        rows[key] = {**dict(zip(POOL_KEY, key, strict=True)),
                     "replicate_jaco_top_right": bool(train.get("replicate_jaco_top_right")),
                     "replicate_unscaled_actions": bool(train.get("replicate_unscaled_actions")),
                     "replicate_stale_reward_set": bool(train.get("replicate_stale_reward_set")),
                     "batch_size": algorithm.get("batch_size"),
                     "max_episodes": train.get("max_episodes"),
                     "reward_set": reward_set_rule(train, bool(getattr(row, "reward_set_redraw",
                                                                       False)))}
    return pd.DataFrame(list(rows.values()), columns=[*POOL_KEY, *SETTING_COLUMNS])


def gaps(method: str, domain: str, task: str, setting: Mapping[str, Any]) -> list[str]:
    """Why the cell ``method`` (a table label) on ``domain``/``task`` was not made as the
    paper's number was; [] when it was. ``setting``: a ``cell_settings`` row."""
    base = base_method(method)
    reference_code = base in ZERO_SHOT_RL_CODE
    out = []
    scored = task in (TOP_RIGHT, WHOLE)
    if domain == "jaco" and scored and bool(setting["replicate_jaco_top_right"]) != reference_code:
        out.append("reward target: the paper's reach_top_right used reach_bottom_right's target"
                   if reference_code else "reward target: replicate_jaco_top_right is on")
    if domain == "quadruped" and bool(setting["replicate_unscaled_actions"]) != reference_code:
        out.append("unscaled actions: the paper's code evaluated quadruped unscaled"
                   if reference_code else "unscaled actions: replicate_unscaled_actions is on")
    stale = bool(setting.get("replicate_stale_reward_set", False))
    if domain in STALE_SAMPLE_DOMAINS and stale != reference_code:
        out.append("stale reward set: the paper's z came from samples re-simulated without "
                   "mj_forward" if reference_code
                   else "stale reward set: replicate_stale_reward_set is on")
    if "held out" in str(setting.get("reward_set", "")):
        out.append("held-out reward set: the paper's z came from training samples, and it "
                   "trained on every transition")
    if base == "hilp":
        batch = setting["batch_size"]
        if not pd.isna(batch) and int(batch) != HILP_BATCH:
            out.append(f"HILP batch: {int(batch)}, the paper's {HILP_BATCH}")
        cut = HILP_EPISODES.get(domain, HILP_DEFAULT_EPISODES)
        episodes = setting["max_episodes"]
        if pd.isna(episodes) or int(episodes) != cut:
            kept = "all episodes" if pd.isna(episodes) else f"{int(episodes):,} episodes"
            out.append(f"HILP data: {kept}, the paper's code the first {cut:,}")
    return out


def mark(comparison: pd.DataFrame, settings: pd.DataFrame | None) -> pd.DataFrame:
    """``comparison`` with ``like_for_like`` (bool), ``reasons`` ('; '-joined gaps) and
    ``reward_set`` per row; without settings every row is unknown (like_for_like NA)."""
    out = comparison.copy()
    if settings is None or out.empty:
        out["like_for_like"] = pd.Series([pd.NA] * len(out), dtype="boolean")
        out["reasons"] = "" if settings is not None else "settings unknown"
        out["reward_set"] = ""
        return out
    by_cell = {tuple(r[k] for k in POOL_KEY): r for r in settings.to_dict("records")}
    likes, reasons, rules = [], [], []
    for row in out.to_dict("records"):
        setting = by_cell.get(tuple(str(row[k]) for k in POOL_KEY))
        if setting is None:
            likes.append(pd.NA)
            reasons.append("settings unknown")
            rules.append("")
            continue
        found = gaps(row["method"], row["domain"], row["task"], setting)
        likes.append(not found)
        reasons.append("; ".join(found))
        rules.append(setting["reward_set"])
    out["like_for_like"] = pd.array(likes, dtype="boolean")
    out["reasons"] = reasons
    out["reward_set"] = rules
    return out
