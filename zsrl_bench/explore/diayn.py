"""DIAYN (Eysenbach et al. 2019) as URLB ran it: skills a discriminator can tell apart.

A one-hot skill z of ``skill_dim`` is drawn uniformly at every episode start and whenever the
env-step counter is a multiple of ``update_skill_every_step``; actor and critic see [s, z]. The
discriminator q(z | s') (an MLP o-h-h-skill_dim) is trained by cross-entropy on the sample's
n-step-ahead state, and the reward is diayn_scale * (log q(z | s') - log p(z)), p uniform.
Each stored row carries its skill under the key ``skill`` ([T+1, skill_dim] float32).
"""

from __future__ import annotations

import math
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
from zsrl_bench.nets.layers import mlp, orthogonal_init_


@dataclass
class DIAYNConfig(DDPGConfig):
    """URLB's agent/diayn.yaml (DDPG backbone fields as in ddpg.yaml)."""

    skill_dim: int = 16  # number of discrete skills (one-hot width)
    diayn_scale: float = 1.0  # multiplies the reward
    update_skill_every_step: int = 50  # env steps between skill draws

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "cpu": CPU_PRESETS["diayn"],
        "tiny": {**TINY, "skill_dim": 4, "update_skill_every_step": 20}}


class Discriminator(nn.Module):
    """Skill logits of a state: [N, o] -> [N, skill_dim]."""

    def __init__(self, obs_dim: int, skill_dim: int, hidden_dim: int):
        super().__init__()
        self.net = mlp(obs_dim, [hidden_dim, hidden_dim], skill_dim)
        orthogonal_init_(self)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.net(obs)


def discriminator_loss(logits: torch.Tensor, skill: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of one-hot skills [N, K] under logits [N, K] (scalar)."""
    return F.cross_entropy(logits, skill.argmax(dim=-1))


def diayn_reward(logits: torch.Tensor, skill: torch.Tensor) -> torch.Tensor:
    """log q(z | s) - log(1 / K) for one-hot skills: [N, K], [N, K] -> [N, 1]."""
    log_q = F.log_softmax(logits, dim=-1)
    picked = log_q.gather(1, skill.argmax(dim=-1, keepdim=True))  # N x 1
    return picked + math.log(skill.shape[-1])


@register_policy("diayn")
class DIAYNAgent(ExplorationAgent):
    """DDPG on DIAYN's discriminator reward, conditioned on a one-hot skill."""

    config_cls: ClassVar[type] = DIAYNConfig
    meta_key: ClassVar[str | None] = "skill"

    @property
    def meta_dim(self) -> int:
        return self.cfg.skill_dim

    @property
    def meta_every(self) -> int | None:
        return self.cfg.update_skill_every_step

    def sample_meta(self) -> np.ndarray:
        skill = np.zeros(self.cfg.skill_dim, np.float32)
        skill[self.rng.integers(self.cfg.skill_dim)] = 1.0
        return skill

    def build(self, spec: DomainSpec, cfg: DIAYNConfig) -> None:
        self.discriminator = self.add_module(
            "discriminator", Discriminator(spec.obs_dim, cfg.skill_dim, cfg.hidden_dim))

    def intrinsic_reward(self, batch: ReplayBatch) -> torch.Tensor:
        loss = discriminator_loss(self.discriminator(batch.next_obs), batch.meta)
        self.optimizers["discriminator"].zero_grad(set_to_none=True)
        loss.backward()
        self.optimizers["discriminator"].step()
        with torch.no_grad():
            logits = self.discriminator(batch.next_obs)
            return self.cfg.diayn_scale * diayn_reward(logits, batch.meta)
