"""MCFB: measure-conservative forward-backward representations (Jeen et al. 2023).

FB (``algorithms/fb.py``) plus a CQL-style penalty (the conservative base of
``algorithms/conservative_fb.py``) on the successor measure M = F^T B(s'): at
S = 12 action samples per state (6 uniform at s, 2 from pi(s, z), 2 from pi(s', z) evaluated as
F(s', a', z), the dataset action twice),

    penalty = sum_k [ mean_{i,j} logsumexp_n F_k^(n)(i)^T B(s'_j) - mean_{i,j} M_k,ij ]

(diagonal included), weighted by a Lagrange-tuned alpha (target 50). Formulas and deviations:
``docs/methods/mcfb.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import torch

from algorithms.conservative_fb import (
    ConservativeFBAgent,
    ConservativeFBConfig,
    logsumexp_penalty,
)
from zsrl_bench.agents.protocol import MemoryCost
from zsrl_bench.agents.registry import register
from zsrl_bench.data.batch import Batch


@dataclass
class MCFBConfig(ConservativeFBConfig):
    """MCFB hyperparameters: every field of FB and of the conservative penalty (see there)."""

    MEMORY: ClassVar[MemoryCost] = MemoryCost(1.2)  # peak RSS, benchmarks/train_speed.py


@register("mcfb", MCFBConfig, "Measure-conservative FB (Jeen et al. 2023)")
class MCFBAgent(ConservativeFBAgent):
    """Conservative FB whose penalty pushes M = F^T B down on sampled actions, up on data."""

    def penalty(self, batch: Batch, z: torch.Tensor, f_samples: torch.Tensor, f: torch.Tensor,
                b: torch.Tensor, m_mat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """f_samples [k, S, N, d], b [N, d], m_mat [k, N, N] -> (penalty, mean sampled M).

        B keeps its gradient here, as in zero-shot-rl (the same B(s') as the FB loss).
        """
        m_samples = torch.einsum("ksnd,md->ksnm", f_samples, b)  # k x S x N x N
        return logsumexp_penalty(m_samples, m_mat), m_samples.detach().mean()
