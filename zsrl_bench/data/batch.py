"""The batch every algorithm's update step receives."""

from __future__ import annotations

from dataclasses import dataclass

import torch


@dataclass
class Batch:
    """A batch of N transitions (s, a, s', a') sampled from an offline dataset.

    All tensors live on the agent's device.

    Attributes:
        obs: [N, o] float32 observations s_t.
        action: [N, a] float32 actions a_t in [-1, 1].
        next_obs: [N, o] float32 observations s_{t+1}.
        next_action: [N, a] float32 dataset actions a_{t+1} (for in-sample methods).
        index: [N] int64 row of each transition in the dataset (for goal samplers that need
            episode structure, e.g. HILP's future-state goals).
        reward: [N, T] float32 rewards r(s_{t+1}) of the run's T tasks, in the run's task order,
            for single-task methods (a learner of ``task`` contexts); None for reward-free methods.
    """

    obs: torch.Tensor
    action: torch.Tensor
    next_obs: torch.Tensor
    next_action: torch.Tensor
    index: torch.Tensor
    reward: torch.Tensor | None = None

    def __len__(self) -> int:
        return self.obs.shape[0]
