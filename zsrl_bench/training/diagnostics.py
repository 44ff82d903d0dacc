"""M and Q value samples for the paper's Figure 1, taken at each evaluation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from zsrl_bench.agents.protocol import Agent
from zsrl_bench.core.atomic import atomic_open
from zsrl_bench.data.dataset import OfflineDataset


def value_samples(agent: Agent, dataset: OfflineDataset, z_by_task: dict[str, torch.Tensor],
                  seed: int, step: int, n_start: int = 25, n_future: int = 40,
                  n_states: int = 1000) -> dict[str, np.ndarray]:
    """{"<task>/M": [n_start*n_future], "<task>/Q": [n_states]} or {} if the agent has none.

    Start pairs (s0, a0) are episode starts (row 0 and the first action); s+ and the Q states
    are uniform dataset states. The draw depends only on (seed, step), never on training RNG.
    """
    rng = np.random.default_rng([seed, step, 0xD1A6])
    starts = dataset.raw.episode_starts[:-1]
    start_rows = rng.choice(starts, min(n_start, len(starts)), replace=False)
    future_rows = rng.choice(dataset.rows_np, min(n_future, len(dataset)), replace=False)
    state_rows = rng.choice(dataset.rows_np, min(n_states, len(dataset)), replace=False) - 1

    def rows(r: np.ndarray) -> torch.Tensor:
        return torch.as_tensor(r, device=dataset.device)

    start_obs = dataset.observations[rows(start_rows)]
    start_action = dataset.actions[rows(start_rows + 1)]
    future_obs = dataset.observations[rows(future_rows)]
    state_obs = dataset.observations[rows(state_rows)]
    out: dict[str, np.ndarray] = {}
    for task, z in z_by_task.items():
        values = agent.value_diagnostics(start_obs, start_action, future_obs, state_obs, z)
        if values is None:
            return {}
        for name, tensor in values.items():
            out[f"{task}/{name}"] = tensor.detach().float().cpu().numpy().ravel()
    return out


def save_samples(directory: Path, step: int, samples: dict[str, np.ndarray]) -> Path | None:
    """Write ``diagnostics/step_<step>.npz`` atomically (nothing when there are no samples)."""
    if not samples:
        return None
    path = directory / f"step_{step}.npz"
    with atomic_open(path, "wb") as handle:
        np.savez_compressed(handle, **samples)
    return path
