"""VCFB: value-conservative forward-backward representations (Jeen et al. 2023).

FB (``zsrl_bench.fb_agent``) plus a CQL-style penalty on Q = F^T z: at S = 12 action samples per
state (6 uniform at s, 2 from pi(s, z), 2 from pi(s', z) evaluated as F(s', a', z), the dataset
action twice),

    penalty = sum_k [ mean_i logsumexp_n F_k^(n)(i)^T z_i - mean_i Q_k(s_i, a_i, z_i) ],

weighted by a Lagrange-tuned alpha (target 50). Formulas and deviations: ``docs/methods/vcfb.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from zsrl_bench import fb_losses
from zsrl_bench.batch import Batch
from zsrl_bench.fb_agent import ConservativeFBAgent, ConservativeFBConfig
from zsrl_bench.registry import register


@dataclass
class VCFBConfig(ConservativeFBConfig):
    """VCFB hyperparameters: every field of FB and of the conservative penalty (see there)."""


@register("vcfb", VCFBConfig, "Value-conservative FB (Jeen et al. 2023)")
class VCFBAgent(ConservativeFBAgent):
    """Conservative FB whose penalty pushes Q = F^T z down on sampled actions, up on data."""

    def penalty(self, batch: Batch, z: torch.Tensor, f_samples: torch.Tensor, f: torch.Tensor,
                b: torch.Tensor, m_mat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """f_samples [k, S, N, d], f [k, N, d], z [N, d] -> (penalty, mean sampled Q)."""
        q_samples = torch.einsum("ksnd,nd->ksn", f_samples, z)  # k x S x N
        q_data = fb_losses.q_from_f(f, z)  # k x N
        return fb_losses.logsumexp_penalty(q_samples, q_data), q_samples.detach().mean()
