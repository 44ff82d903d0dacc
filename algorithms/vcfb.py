"""VCFB: value-conservative forward-backward representations (Jeen et al. 2023).

FB (``algorithms/fb.py``) plus a CQL-style penalty (the conservative base of
``algorithms/conservative_fb.py``) on Q = F^T z: at S = 12 action samples per
state (6 uniform at s, 2 from pi(s, z), 2 from pi(s', z) evaluated as F(s', a', z), the dataset
action twice),

    penalty = sum_k [ mean_i logsumexp_n F_k^(n)(i)^T z_i - mean_i Q_k(s_i, a_i, z_i) ],

weighted by a Lagrange-tuned alpha (target 50). Formulas and deviations: ``docs/methods/vcfb.md``.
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
from zsrl_bench.agents import losses
from zsrl_bench.agents.protocol import MemoryCost
from zsrl_bench.agents.registry import register
from zsrl_bench.data.batch import Batch


@dataclass
class VCFBConfig(ConservativeFBConfig):
    """VCFB hyperparameters: every field of FB and of the conservative penalty (see there)."""

    MEMORY: ClassVar[MemoryCost] = MemoryCost(1.1)  # peak RSS, benchmarks/train_speed.py


@register("vcfb", VCFBConfig, "Value-conservative FB (Jeen et al. 2023)")
class VCFBAgent(ConservativeFBAgent):
    """Conservative FB whose penalty pushes Q = F^T z down on sampled actions, up on data."""

    def penalty(self, batch: Batch, z: torch.Tensor, f_samples: torch.Tensor, f: torch.Tensor,
                b: torch.Tensor, m_mat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """f_samples [k, S, N, d], f [k, N, d], z [N, d] -> (penalty, mean sampled Q)."""
        q_samples = torch.einsum("ksnd,nd->ksn", f_samples, z)  # k x S x N
        q_data = losses.q_from_f(f, z)  # k x N
        return logsumexp_penalty(q_samples, q_data), q_samples.detach().mean()
