"""The TD3-style actor step shared by the FB family and the successor-feature methods."""

from __future__ import annotations

import torch
from torch import nn

from zsrl_bench.agents.losses import q_from_f
from zsrl_bench.nets.forward_backward import ActorNet
from zsrl_bench.nets.layers import clamp_grads_


def deterministic_actor_step(actor: ActorNet, critic: nn.Module,
                             optimizer: torch.optim.Optimizer, obs: torch.Tensor,
                             z: torch.Tensor, noise_std: float, noise_clip: float,
                             generator: torch.Generator, grad_clamp: float
                             ) -> dict[str, torch.Tensor]:
    """One actor step on -mean_i min_k critic_k(s_i, a_i, z_i)^T z_i, a_i ~ pi(s_i, z_i) noisy.

    critic(obs [N, o], action [N, a], z [N, d]) -> [k, N, d] (F, or the SF methods' psi). The
    noisy action (as the references' ``sample=True``) passes its gradient straight through the
    clamp; only the actor's weights get gradients (``backward(inputs=...)``), clamped element-
    wise to +-grad_clamp, then one optimizer step. Returns {"actor_loss": 0-dim tensor}.
    """
    action = actor.sample(obs, z, noise_std, noise_clip, generator)
    loss = -q_from_f(critic(obs, action, z), z).min(0).values.mean()
    optimizer.zero_grad(set_to_none=True)
    params = list(actor.parameters())
    loss.backward(inputs=params)  # no weight gradients for the critic: only the actor steps
    clamp_grads_(params, grad_clamp)
    optimizer.step()
    return {"actor_loss": loss}


@torch.no_grad()
def policy_q(critic: nn.Module, actor: ActorNet, obs: torch.Tensor,
             z: torch.Tensor) -> torch.Tensor:
    """min_k critic_k(s, mu(s, z), z)^T z at the actor's mean action: obs [n, o], z [n, d] ->
    [n] (the Q diagnostic of the FB and SF families)."""
    return q_from_f(critic(obs, actor(obs, z), z), z).min(0).values
