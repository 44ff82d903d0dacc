"""SF-LAP: successor features on Laplacian eigenfunction features (Touati et al. 2023).

phi(s) (sqrt(d)-normalised) is trained with the graph-Laplacian objective

    L_phi = mean ||phi(s) - phi(s')||^2 [/ d]
            + mean_{i != j} (phi_i^T phi_j)^2 - 2 mean_i phi_i^T phi_i,

psi(s, a, z) with the min-head SF target phi(s') + gamma psibar_k*(s', a', z) and the Q-only loss,
and a TD3 actor; the shared SF base is ``algorithms/successor_features.py``. z for a task is
lstsq(phi(s'), r), sqrt(d)-normalised. Formulas and deviations: ``docs/methods/sf_lap.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch

from algorithms.successor_features import SFAgentBase, SFConfig, SFModel
from zsrl_bench.agents import losses
from zsrl_bench.agents.launcher_defaults import maze_launcher_defaults
from zsrl_bench.agents.protocol import MemoryCost
from zsrl_bench.agents.ranges import WHOLE, Range
from zsrl_bench.agents.registry import register
from zsrl_bench.data.batch import Batch
from zsrl_bench.nets.forward_backward import StateEmbedding


def laplacian_loss(phi: torch.Tensor, next_phi: torch.Tensor, per_dim: bool = True
                   ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Laplacian feature loss: phi(s) [N, d], phi(s') [N, d] -> (total, temporal, ortho).

    temporal = mean_i ||phi_i - phi'_i||^2, divided by d when ``per_dim`` (the element mean both
    reference codebases take); ortho = mean_{i != j} (phi_i^T phi_j)^2 - 2 mean_i phi_i^T phi_i.
    """
    squared = (phi - next_phi).pow(2)  # N x d
    temporal = squared.mean() if per_dim else squared.sum(-1).mean()
    ortho = losses.orthonormality_loss(phi)
    return temporal + ortho, temporal, ortho


@dataclass
class SFLAPConfig(SFConfig):
    """SF-LAP hyperparameters. Defaults: zero-shot-rl's SF config (Laplacian features)."""
    MEMORY: ClassVar[MemoryCost] = MemoryCost(0.8)

    phi_hidden_dim: int = 256  # hidden width of phi
    phi_hidden_layers: int = 3  # hidden layers of phi (first is Linear-LayerNorm-Tanh)

    RANGES: ClassVar[dict[str, Range]] = {"phi_hidden_layers": WHOLE}
    # temporal term as the element mean (/ d, as both reference codebases) instead of the mean
    # squared norm of the written objective
    lap_loss_per_dim: bool = True

    @classmethod
    def for_run(cls, domain: str, dataset: str, regime: str) -> dict[str, Any]:
        """Per-run defaults: the maze's gamma 0.99 and z_dim 100, as zero-shot-rl's launcher
        (``main_exorl.py``'s point_mass_maze branch for SF) passes them; nothing elsewhere."""
        return maze_launcher_defaults(domain)



class SFLAPModel(SFModel):
    """Inference-only SF-LAP: Laplacian features phi (sqrt(d)-normalised), psi, actor."""

    def __init__(self, cfg: SFLAPConfig, obs_dim: int, action_dim: int) -> None:
        super().__init__(cfg, obs_dim, action_dim)
        # zero-shot-rl's LaplacianFeatures: AbstractMLP(layernorm=True), default init
        self.features = StateEmbedding(obs_dim, cfg.z_dim, cfg.phi_hidden_dim,
                                       cfg.phi_hidden_layers, normalize=True,
                                       layernorm_tanh_first=True)


@register("sf_lap", SFLAPConfig, "Successor features on Laplacian features (Touati et al. 2023)")
class SFLAPAgent(SFAgentBase):
    """SF-LAP training agent: the shared SF update with the Laplacian feature loss."""

    model_cls = SFLAPModel
    cfg: SFLAPConfig

    def feature_loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        n = len(batch)
        both = self.model.features(torch.cat([batch.obs, batch.next_obs]))  # 2N x d
        loss, temporal, ortho = laplacian_loss(both[:n], both[n:], self.cfg.lap_loss_per_dim)
        return loss, {"lap_temporal_loss": temporal, "lap_ortho_loss": ortho}
