"""APS (Liu & Abbeel 2021) as URLB ran it: successor features + particle-based entropy.

A task vector w (unit norm, ``sf_dim``) is drawn at every episode start and whenever the env-step
counter is a multiple of ``update_task_every_step``; actor and critic see [s, w]. The critic's two
heads output successor features psi(s, a, w) [sf_dim] and Q = psi . w. State features phi(s') (an
MLP o-h-h-sf_dim) are trained to maximise w . normalize(phi(s')) (the discriminator / MLE term);
the reward is the APT-style particle entropy of phi(s') within the batch (k = 12 neighbours,
distances scaled by their running mean) plus w . normalize(phi(s')). s' is the sample's
n-step-ahead state. Each stored row carries its task under the key ``task`` (URLB's meta name).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from zsrl_bench.data.policies import register_policy
from zsrl_bench.envs import DomainSpec
from zsrl_bench.explore.backbone import (
    CPU_PRESETS,
    TINY,
    DDPGConfig,
    ExplorationAgent,
    ReplayBatch,
)
from zsrl_bench.explore.particle import RunningMeanStd, particle_entropy_reward
from zsrl_bench.nets.layers import mlp, orthogonal_init_


@dataclass
class APSConfig(DDPGConfig):
    """URLB's agent/aps.yaml (DDPG backbone fields as in ddpg.yaml)."""

    sf_dim: int = 10  # width of phi, psi and the task vector w
    update_task_every_step: int = 5  # env steps between task draws
    knn_k: int = 12  # neighbours of the particle entropy (the particle itself included)
    knn_avg: bool = True  # average over the k distances (else the k-th only)
    knn_rms: bool = True  # divide distances by their running mean
    knn_clip: float = 0.0001  # subtracted from the scaled distances, floored at 0

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "cpu": CPU_PRESETS["aps"], "tiny": {**TINY, "sf_dim": 4, "knn_k": 4}}


class StateFeatures(nn.Module):
    """phi(s): [N, o] -> [N, sf_dim] (unnormalised; the losses normalise it)."""

    def __init__(self, obs_dim: int, sf_dim: int, hidden_dim: int):
        super().__init__()
        self.net = mlp(obs_dim, [hidden_dim, hidden_dim], sf_dim)
        orthogonal_init_(self)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


def sf_reward(rep: torch.Tensor, task: torch.Tensor) -> torch.Tensor:
    """w . normalize(phi): [N, d], [N, d] -> [N, 1]."""
    return (F.normalize(rep, dim=-1) * task).sum(dim=-1, keepdim=True)


@register_policy("aps")
class APSAgent(ExplorationAgent):
    """DDPG with a successor-feature critic on APS's entropy + SF reward."""

    config_cls: ClassVar[type] = APSConfig
    meta_key: ClassVar[str | None] = "task"

    @property
    def meta_dim(self) -> int:
        return self.cfg.sf_dim

    @property
    def critic_out_dim(self) -> int:  # type: ignore[override]
        return self.cfg.sf_dim

    @property
    def meta_every(self) -> int | None:
        return self.cfg.update_task_every_step

    def sample_meta(self) -> np.ndarray:
        task = self.rng.standard_normal(self.cfg.sf_dim)
        return (task / np.linalg.norm(task)).astype(np.float32)

    def build(self, spec: DomainSpec, cfg: APSConfig) -> None:
        self.features = self.add_module(
            "features", StateFeatures(spec.obs_dim, cfg.sf_dim, cfg.hidden_dim))
        self.knn_rms = RunningMeanStd(device=self.device)

    def q_value(self, critic_out: torch.Tensor, meta: torch.Tensor) -> torch.Tensor:
        return (critic_out * meta).sum(dim=-1, keepdim=True)  # 2 x N x 1

    def reward_terms(self, next_obs: torch.Tensor, task: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor]:
        """(entropy reward [N, 1], successor-feature reward [N, 1]); updates the running mean."""
        cfg = self.cfg
        with torch.no_grad():
            rep = self.features(next_obs)  # N x sf_dim
            entropy = particle_entropy_reward(rep, cfg.knn_k, self.knn_rms if cfg.knn_rms else None,
                                              cfg.knn_avg, cfg.knn_clip)
            return entropy, sf_reward(rep, task)

    def intrinsic_reward(self, batch: ReplayBatch) -> torch.Tensor:
        loss = -sf_reward(self.features(batch.next_obs), batch.meta).mean()
        self.optimizers["features"].zero_grad(set_to_none=True)
        loss.backward()
        self.optimizers["features"].step()
        entropy, successor = self.reward_terms(batch.next_obs, batch.meta)
        return entropy + successor

    def extra_state(self) -> dict[str, Any]:
        return {"knn_rms": self.knn_rms.state_dict()}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        self.knn_rms.load_state_dict(state["knn_rms"])
