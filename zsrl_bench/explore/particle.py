"""Particle-based (k-nearest-neighbour) entropy rewards and running statistics.

Shape letters: N = batch of particles, M = bank of reference particles, d = feature dim, k = number
of neighbours.

- :func:`knn_distances`: distances of every source particle to its k nearest bank particles.
- :func:`particle_entropy_reward`: APT/APS's reward, log(1 + kNN distance / running mean) with the
  batch as its own bank (URLB's ``PBE``).
- :class:`RunningMeanStd`: running mean and variance over batches (URLB's ``RMS``), used by RND to
  scale prediction errors and by the entropy reward to scale distances.
"""

from __future__ import annotations

import torch


class RunningMeanStd:
    """Running mean and (population) variance of a stream of batches, merged batch by batch.

    Starts as URLB's: mean 0, variance 1, a pseudo-count of ``epsilon``. ``update(x [N, ...])``
    merges the batch (Chan et al.'s parallel formula) and returns (mean, var), each of x's trailing
    shape.
    """

    def __init__(self, shape: tuple[int, ...] = (1,), epsilon: float = 1e-4,
                 device: torch.device | str = "cpu"):
        self.mean = torch.zeros(shape, device=device)
        self.var = torch.ones(shape, device=device)
        self.count = epsilon

    def update(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        n = x.shape[0]
        delta = x.mean(dim=0) - self.mean
        total = self.count + n
        # The batch's unbiased variance (torch.var's default), as URLB merged it.
        batch_var = x.var(dim=0) if n > 1 else torch.zeros_like(self.var)
        self.var = (self.var * self.count + batch_var * n
                    + delta.square() * self.count * n / total) / total
        self.mean = self.mean + delta * n / total
        self.count = total
        return self.mean, self.var

    def state_dict(self) -> dict:
        return {"mean": self.mean.clone(), "var": self.var.clone(), "count": self.count}

    def load_state_dict(self, state: dict) -> None:
        self.mean = state["mean"].to(self.mean.device)
        self.var = state["var"].to(self.var.device)
        self.count = float(state["count"])


def knn_distances(source: torch.Tensor, bank: torch.Tensor, k: int) -> torch.Tensor:
    """Euclidean distances to the k nearest bank particles, ascending: [N, d], [M, d] -> [N, k].

    When ``bank`` is ``source`` each particle is its own nearest neighbour (distance 0), as in
    URLB: with k = 12 the reward then sees 11 other particles.
    """
    if k > bank.shape[0]:
        raise ValueError(f"k={k} exceeds the bank's {bank.shape[0]} particles")
    # N x M; the matmul form of cdist can leave tiny negative squares: clamp before the sqrt.
    squared = (source.square().sum(-1, keepdim=True) + bank.square().sum(-1)
               - 2.0 * source @ bank.T).clamp_min(0.0)
    nearest = torch.topk(squared, k, dim=1, largest=False, sorted=True).values  # N x k
    return nearest.sqrt()


def particle_entropy_reward(rep: torch.Tensor, k: int, rms: RunningMeanStd | None = None,
                            average: bool = True, clip: float = 0.0) -> torch.Tensor:
    """APS's particle-based entropy reward of a batch of features: [N, d] -> [N, 1].

    d_j = distance to the j-th nearest neighbour within the batch (j = 1..k, the particle itself
    first). With ``average`` every d_j is divided by the running mean of all such distances
    (when ``rms`` is given), reduced by ``clip`` and floored at 0, then averaged over j;
    otherwise only the k-th distance is used. The reward is log(1 + that value), so it grows with
    the distance to the neighbours: a particle in an empty region earns more.
    """
    dist = knn_distances(rep, rep, k)  # N x k
    if not average:
        dist = dist[:, -1:]  # N x 1
    flat = dist.reshape(-1, 1)
    if rms is not None:
        mean, _ = rms.update(flat)
        flat = flat / mean
    if clip >= 0.0:
        flat = (flat - clip).clamp_min(0.0)
    reward = flat.reshape(dist.shape).mean(dim=1, keepdim=True)  # N x 1
    return torch.log1p(reward)
