"""RND (Burda et al. 2019) as URLB ran it: reward = prediction error against a fixed random net.

Intrinsic module: observations are normalised by a BatchNorm without affine parameters (batch
statistics during updates, as URLB's module stayed in train mode) and clipped to +-5; a predictor
MLP o-h-h-r learns to match a frozen, randomly initialised target MLP of the same shape. The
reward of a batch is rnd_scale * error / (running std of the errors + 1e-8), computed on the
sample's first state (URLB: ``compute_intr_reward(obs)``) after the predictor's step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch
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
from zsrl_bench.explore.particle import RunningMeanStd
from zsrl_bench.nets.layers import mlp, orthogonal_init_


@dataclass
class RNDConfig(DDPGConfig):
    """URLB's agent/rnd.yaml (DDPG backbone fields as in ddpg.yaml)."""

    rnd_rep_dim: int = 512  # output width of predictor and target
    rnd_scale: float = 1.0  # multiplies the normalised prediction error
    obs_clip: float = 5.0  # clip of the normalised observation (URLB's RND clip_val)

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "cpu": CPU_PRESETS["rnd"], "tiny": {**TINY, "rnd_rep_dim": 16}}


class RNDModule(nn.Module):
    """Prediction error of a trained predictor against a frozen random target.

    forward: obs [N, o] -> squared error averaged over the r outputs [N, 1].
    """

    def __init__(self, obs_dim: int, hidden_dim: int, rep_dim: int, obs_clip: float = 5.0):
        super().__init__()
        self.normalize = nn.BatchNorm1d(obs_dim, affine=False)
        self.predictor = mlp(obs_dim, [hidden_dim, hidden_dim], rep_dim)
        self.target = mlp(obs_dim, [hidden_dim, hidden_dim], rep_dim)
        self.target.requires_grad_(False)
        self.obs_clip = obs_clip
        orthogonal_init_(self)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = self.normalize(obs).clamp(-self.obs_clip, self.obs_clip)
        with torch.no_grad():
            target = self.target(x)  # N x r
        return (self.predictor(x) - target).square().mean(dim=-1, keepdim=True)

    @torch.no_grad()
    def error(self, obs: torch.Tensor) -> torch.Tensor:
        """Prediction error [N, 1] with the running observation statistics (no state change)."""
        was_training = self.training
        self.eval()
        try:
            return self(obs)
        finally:
            self.train(was_training)


@register_policy("rnd")
class RNDAgent(ExplorationAgent):
    """DDPG on RND's normalised prediction error."""

    config_cls: ClassVar[type] = RNDConfig

    def build(self, spec: DomainSpec, cfg: RNDConfig) -> None:
        self.rnd = self.add_module(
            "rnd", RNDModule(spec.obs_dim, cfg.hidden_dim, cfg.rnd_rep_dim, cfg.obs_clip))
        self.error_rms = RunningMeanStd(device=self.device)

    def intrinsic_reward(self, batch: ReplayBatch) -> torch.Tensor:
        loss = self.rnd(batch.obs).mean()
        self.optimizers["rnd"].zero_grad(set_to_none=True)
        loss.backward()
        self.optimizers["rnd"].step()
        with torch.no_grad():
            error = self.rnd(batch.obs)  # N x 1
            _, var = self.error_rms.update(error)
            return self.cfg.rnd_scale * error / (var.sqrt() + 1e-8)

    def extra_state(self) -> dict[str, Any]:
        return {"error_rms": self.error_rms.state_dict()}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        self.error_rms.load_state_dict(state["error_rms"])
