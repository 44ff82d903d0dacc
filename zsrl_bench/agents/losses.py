"""Loss terms and z sampling shared by the methods: FB, VCFB, MCFB, BREEZE and the SF methods.

Pure tensor functions, no modules or optimizers, so each can be checked on hand-computed values.
Shape letters: k = number of F heads, N = batch, d = z dim.
"""

from __future__ import annotations

from collections.abc import Callable

import torch

from zsrl_bench.nets.layers import sqrt_d_normalize


def diag_mean(x: torch.Tensor) -> torch.Tensor:
    """Mean of the diagonal of each square matrix: [..., N, N] -> [...]."""
    return torch.diagonal(x, dim1=-2, dim2=-1).mean(-1)


def offdiag_mean(x: torch.Tensor) -> torch.Tensor:
    """Mean of the N*(N-1) off-diagonal entries of each square matrix: [..., N, N] -> [...]."""
    n = x.shape[-1]
    # total minus diagonal avoids building an N x N mask each step
    off_sum = x.sum(dim=(-2, -1)) - torch.diagonal(x, dim1=-2, dim2=-1).sum(-1)
    return off_sum / (n * (n - 1))


def m_matrix(forward: torch.Tensor, backward: torch.Tensor) -> torch.Tensor:
    """Successor-measure matrix M_k[i, j] = F_k(i)^T B(j): F [k, N, d], B [M, d] -> [k, N, M]."""
    return torch.einsum("knd,md->knm", forward, backward)


def q_from_f(forward: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """Q_k[i] = F_k(i)^T z_i: F [k, N, d], z [N, d] -> [k, N]."""
    return torch.einsum("knd,nd->kn", forward, z)


def fb_loss(m: torch.Tensor, target_m: torch.Tensor, gamma: float) -> torch.Tensor:
    """Forward-backward TD loss, summed over heads: M [k, N, N], target M [N, N] -> scalar.

    L = sum_k [ 1/2 * mean_{i != j} (M_k,ij - gamma * Mbar_ij)^2 - mean_i M_k,ii ].
    The diagonal pairs (s_i, s'_i) carry the one-step occupancy; the off-diagonal pairs are the
    Bellman target on independent states.
    """
    td = (m - gamma * target_m).pow(2)  # k x N x N
    per_head = 0.5 * offdiag_mean(td) - diag_mean(m)  # k
    return per_head.sum()


def orthonormality_loss(backward: torch.Tensor) -> torch.Tensor:
    """Push E[B B^T] towards identity: B [N, d] -> scalar.

    C = B B^T (N x N); L = mean_{i != j} C_ij^2 - 2 * mean_i C_ii.
    """
    cov = backward @ backward.T  # N x N
    return offdiag_mean(cov.pow(2)) - 2.0 * diag_mean(cov)


def sample_z(n: int, z_dim: int, generator: torch.Generator, *,
             mix_obs: torch.Tensor | None = None,
             embed: Callable[[torch.Tensor], torch.Tensor] | None = None,
             mix_ratio: float = 0.0) -> torch.Tensor:
    """Training z's: sqrt(d)-normalised Gaussians, some rows replaced by embedded dataset states.

    Each row is, with probability ``mix_ratio``, replaced by sqrt(d) * normalize(embed(s)) for a
    randomly permuted row s of ``mix_obs`` [n, o] (embed = B for FB; SF-LAP passes its
    pinv-whitened phi). The embedding runs without gradient on the whole permuted batch and rows
    are chosen with ``torch.where`` so the step has no data-dependent shapes (no host sync).
    All draws use ``generator`` (on the target device). Returns [n, d].
    """
    device = generator.device
    z = sqrt_d_normalize(torch.randn(n, z_dim, generator=generator, device=device))
    if mix_obs is None or embed is None or mix_ratio <= 0.0:
        return z
    if mix_obs.shape[0] != n:
        raise ValueError(f"mix_obs has {mix_obs.shape[0]} rows, expected {n}")
    perm = torch.randperm(n, generator=generator, device=device)
    with torch.no_grad():
        mixed = sqrt_d_normalize(embed(mix_obs[perm]))  # n x d
    replace = torch.rand(n, 1, generator=generator, device=device) < mix_ratio
    return torch.where(replace, mixed, z)


def implicit_reward(backward: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """The reward that z encodes at each state: r_i = B_i^T Cov^-1 z_i, Cov = B^T B / N.

    B [N, d], z [N, d] -> [N]. Uses ``linalg.solve_ex`` (no error check) so that no host sync
    happens; N should be at least d for Cov to be invertible.
    """
    cov = backward.T @ backward / backward.shape[0]  # d x d
    cov_inv_z = torch.linalg.solve_ex(cov, z.T)[0]  # d x N
    return (backward * cov_inv_z.T).sum(-1)


def q_loss(q: torch.Tensor, target_q: torch.Tensor) -> torch.Tensor:
    """Half the sum over heads of the MSE to a shared target: Q [k, N], target [N] -> scalar."""
    return 0.5 * (q - target_q).pow(2).mean(-1).sum()


def latent_orthonormality_loss(embedding: torch.Tensor
                               ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """td_jepa_public's orthonormality regulariser: E [N, d] -> (loss, diag, offdiag) scalars.

    C = E E^T (N x N); diag = -mean_i C_ii; offdiag = 1/2 * mean_{i != j} C_ij^2; loss = diag +
    offdiag (half of :func:`orthonormality_loss`; the form TD-JEPA, RLDP and BYOL use,
    ``metamotivo/agents/td_jepa/agent.py`` ``_orth_loss``).
    """
    cov = embedding @ embedding.T  # N x N
    diag = -diag_mean(cov)
    offdiag = 0.5 * offdiag_mean(cov.pow(2))
    return diag + offdiag, diag, offdiag


def latent_fb_loss(m: torch.Tensor, target_m: torch.Tensor, discount: float | torch.Tensor
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Meta Motivo's FB loss on D = M_k - discount * Mbar: M [k, N, N], target [N, N] ->
    (loss, diag, offdiag) scalars.

    offdiag = 1/2 * sum_k mean_{i != j} D_k,ij^2; diag = -sum_k mean_i D_k,ii (the diagonal of
    the difference, not of M: the same gradient as :func:`fb_loss`, another value).
    """
    diff = m - discount * target_m  # k x N x N
    offdiag = 0.5 * offdiag_mean(diff.pow(2)).sum()
    diag = -diag_mean(diff).sum()
    return diag + offdiag, diag, offdiag
