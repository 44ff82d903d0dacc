"""The fixed reward-inference set: 10,000 labelled transitions per task, drawn once.

Rewards are those of the *next* state (physics row r of transition r), never across an episode
boundary (every transition lies inside one episode by construction). The draw uses its own seed,
independent of the run seed, so every method and seed infers z from the same samples.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch

from zsrl_bench.data import REWARD_SET_SIZE
from zsrl_bench.data.dataset import OfflineDataset
from zsrl_bench.data.relabel import PhysicsRewarder, load_rewards

REWARD_SET_SEED = 0


def reward_set_rows(dataset: OfflineDataset, size: int = REWARD_SET_SIZE,
                    seed: int = REWARD_SET_SEED) -> np.ndarray:
    """[n] sorted next-state rows of the reward set (n = min(size, transitions))."""
    count = min(size, len(dataset))
    picks = np.random.default_rng(seed).choice(len(dataset), count, replace=False)
    return np.sort(dataset.rows_np[picks])


def reward_sets(dataset: OfflineDataset, dataset_path: Path, domain: str, tasks: Sequence[str],
                size: int = REWARD_SET_SIZE, seed: int = REWARD_SET_SEED
                ) -> dict[str, tuple[torch.Tensor, torch.Tensor]]:
    """{task: (next_obs [n, o], rewards [n])} on the dataset's device.

    Rewards come from the relabeled reward files when they exist, else from the stored physics.
    """
    rows = reward_set_rows(dataset, size, seed)
    next_obs = dataset.observations[torch.as_tensor(rows, device=dataset.device)]
    out: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}
    missing = []
    for task in tasks:
        stored = load_rewards(dataset_path, dataset.raw.files, task)
        if stored is None:
            missing.append(task)
        else:
            out[task] = (next_obs, torch.as_tensor(stored[rows], device=dataset.device))
    if missing:
        computed = PhysicsRewarder(domain)(np.asarray(dataset.raw.physics[rows]), missing)
        for task in missing:
            out[task] = (next_obs, torch.as_tensor(computed[task], device=dataset.device))
    return {task: out[task] for task in tasks}
