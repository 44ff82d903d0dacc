"""Future states of a batch's episodes: s_{t+k}, k ~ Geometric(1 - future) >= 1 (k = 1 is s').

HILP's goals, ICVF's goals and BYOL-gamma's prediction targets are such states. A method keeps
an :class:`EpisodeRows` from :meth:`Agent.prepare` and draws with :meth:`EpisodeRows.future_rows`.
"""

from __future__ import annotations

import math

import torch

from zsrl_bench.agents.protocol import TransitionData


class EpisodeRows:
    """The dataset rows a future state is drawn from, on the agent's device.

    observations [R, o]: every stored row; rows [T]: the sorted next-state rows of the
    transitions; episode_end [T]: the last row of each one's episode.
    """

    def __init__(self, dataset: TransitionData, device: torch.device) -> None:
        self.observations = dataset.observations.to(device)
        self.rows = dataset.rows.to(device).contiguous()
        self.episode_end = dataset.episode_end.to(device).contiguous()

    def future_rows(self, index: torch.Tensor, future: float,
                    generator: torch.Generator) -> torch.Tensor:
        """Rows [N] of s_{t+k} for next-state rows ``index`` [N] (s' of each transition),
        k ~ Geometric(1 - future) >= 1, clipped to the episode's last row.

        Only next-state rows of the dataset's transitions are returned: the future row is
        rounded down to the nearest one (at least the batch's own s'), so a subsampled dataset
        never uses states outside its subsample. One draw (``torch.rand``) per row; no host sync.
        """
        n, rows = index.shape[0], self.rows
        episode_end = self.episode_end[torch.searchsorted(rows, index)]  # N
        # k - 1 = floor(log U / log future), U ~ U(0, 1]: P(k - 1 >= m) = future^m
        uniform = 1.0 - torch.rand(n, generator=generator, device=index.device)  # N in (0, 1]
        offset = torch.floor(uniform.log() / math.log(future or 1e-30)) + 1
        offset = offset.clamp_max(float(2**30)).long()  # N, >= 1
        future_row = torch.minimum(index + offset - 1, episode_end)  # N
        return rows[torch.searchsorted(rows, future_row, right=True) - 1]  # N
