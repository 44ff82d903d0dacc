"""The TD3-style actor steps: the FB family's and SF methods' (min over heads), and the Meta
Motivo family's (TD-JEPA, RLDP, BYOL, ICVF: mean over the ensemble)."""

from __future__ import annotations

from collections.abc import Callable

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


def mean_q_actor_step(actor: nn.Module, critic: Callable[..., torch.Tensor],
                      optimizer: torch.optim.Optimizer, x: torch.Tensor, z: torch.Tensor,
                      noise_std: float, noise_clip: float, generator: torch.Generator
                      ) -> dict[str, torch.Tensor]:
    """One actor step of the Meta Motivo family: -mean_i mean_k critic_k(x_i, z_i, a_i)^T z_i.

    ``actor.sample(x, z, std, clip, generator)`` gives the noisy action a_i (straight-through
    clamp); critic(x [N, i], z [N, d], action [N, a]) -> [k, N, d] (TD-JEPA's predictor, RLDP's F,
    the SF net). The ensemble mean is the reference's ``get_targets_uncertainty`` at pessimism 0.
    Only the actor's weights get gradients; no clamp. Returns {"actor_loss", "q"} 0-dim tensors.
    """
    action = actor.sample(x, z, noise_std, noise_clip, generator)
    q = q_from_f(critic(x, z, action), z).mean(0)  # N
    loss = -q.mean()
    optimizer.zero_grad(set_to_none=True)
    params = list(actor.parameters())
    loss.backward(inputs=params)
    optimizer.step()
    return {"actor_loss": loss.detach(), "q": q.detach().mean()}
