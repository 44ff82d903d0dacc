"""BREEZE's policies: the task-conditioned diffusion policy (``diffusion.py``) and the
``policy=gaussian`` ablation, behind one ``loss`` / ``sampling_noise`` / ``sample_from_noise``
interface.

Shape letters: N = batch, o = obs dim, a = action dim, d = z dim.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from algorithms.breeze.config import BreezeConfig
from algorithms.breeze.diffusion import DiffusionPolicy
from zsrl_bench.nets.layers import mlp


class GaussianPolicy(nn.Module):
    """The ``policy=gaussian`` ablation: pi(a | s, z) = N(mu, diag sigma^2) on standardised actions.

    mu, log sigma = MLP([s, z]) (ReLU; log sigma clamped to [-5, 2]). Trained by the same weighted
    regression as the diffusion policy, with the log-likelihood: -mean_b w_b log pi(a_b | s_b, z_b).
    Same ``loss`` / ``sample`` calls as :class:`algorithms.breeze.diffusion.DiffusionPolicy`.
    """

    def __init__(self, obs_dim: int, action_dim: int, z_dim: int, hidden_dim: int,
                 hidden_layers: int) -> None:
        super().__init__()
        self.action_dim = action_dim
        self.net = mlp(obs_dim + z_dim, [hidden_dim] * hidden_layers, 2 * action_dim)

    def _mean_log_std(self, obs: torch.Tensor, z: torch.Tensor
                      ) -> tuple[torch.Tensor, torch.Tensor]:
        mean, log_std = self.net(torch.cat([obs, z], dim=-1)).chunk(2, dim=-1)  # N x a each
        return mean, log_std.clamp(-5.0, 2.0)

    def loss(self, action: torch.Tensor, obs: torch.Tensor, z: torch.Tensor,
             weights: torch.Tensor | None = None,
             generator: torch.Generator | None = None) -> torch.Tensor:
        mean, log_std = self._mean_log_std(obs, z)
        log_prob = (-0.5 * ((action - mean) * torch.exp(-log_std)).pow(2) - log_std
                    - 0.5 * math.log(2 * math.pi)).sum(-1)  # B
        if weights is not None:
            log_prob = log_prob * weights.detach()
        return -log_prob.mean()

    def sampling_noise(self, rows: int, generator: torch.Generator | None = None,
                       device: torch.device | None = None,
                       dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """The one draw of :meth:`sample`: [1, rows, a]."""
        return torch.randn((1, rows, self.action_dim), generator=generator, device=device,
                           dtype=dtype)

    def sample(self, obs: torch.Tensor, z: torch.Tensor,
               generator: torch.Generator | None = None,
               bounds: tuple[torch.Tensor, torch.Tensor] | None = None) -> torch.Tensor:
        noise = self.sampling_noise(obs.shape[0], generator, obs.device, obs.dtype)
        return self.sample_from_noise(obs, z, noise, bounds)

    def sample_from_noise(self, obs: torch.Tensor, z: torch.Tensor, noise: torch.Tensor,
                          bounds: tuple[torch.Tensor, torch.Tensor] | None = None
                          ) -> torch.Tensor:
        """mu + sigma * noise[0], clipped to ``bounds``: [N, o], [N, d], [1, N, a] -> [N, a]."""
        mean, log_std = self._mean_log_std(obs, z)
        action = mean + torch.exp(log_std) * noise[0]
        if bounds is not None:
            action = torch.maximum(torch.minimum(action, bounds[1]), bounds[0])
        return action

    def compile_networks(self) -> None:
        self.net.compile()


def build_policy(cfg: BreezeConfig, obs_dim: int, action_dim: int) -> nn.Module:
    if cfg.policy == "gaussian":
        return GaussianPolicy(obs_dim, action_dim, cfg.z_dim, cfg.policy_hidden_dim,
                              cfg.gaussian_hidden_layers)
    return DiffusionPolicy(obs_dim, action_dim, cfg.z_dim, cfg.diffusion_steps,
                           cfg.policy_hidden_dim, cfg.policy_blocks, cfg.policy_ff_mult,
                           cfg.policy_dropout, cfg.time_dim, cfg.time_hidden_dim)
