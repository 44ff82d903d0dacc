"""Offline TD3 (Fujimoto et al. 2018), a single-task reference, as zero-shot-rl runs it.

Layer for layer zero-shot-rl's ``agents/td3/agent.py`` at ``agents/td3/config.yaml``:

- actor: Linear(o, h)-LayerNorm-Tanh, (Linear(h, h)-ReLU) x (layers - 1), Linear(h, a), tanh:
  the mean of a truncated normal of std ``std_dev`` (its ``std_dev_schedule``, a constant);
- critic: two Q networks, each Linear(o + a, h)-LayerNorm-Tanh, (Linear(h, h)-ReLU) x
  (layers - 1), Linear(h, 1), and a Polyak target of both (no target actor);
- one update: critic on (Q_k(s, a) - (r + gamma min_k Q'_k(s', a')))^2 summed over k, with
  a' = the actor's noisy action at s' (noise clipped to +-``std_dev_clip``); then the actor on
  -min_k Q_k(s, a~) at its noisy action (straight-through clamp, as its ``TruncatedNormal``);
  then the target critic moves by ``tau``. Adam, PyTorch's default init, no gradient clipping.

ExORL's data has no terminal states, so the bootstrap never stops (its ``not_dones`` are 1).
One run trains one learner per task (``zsrl_bench/agents/single_task.py``).
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from zsrl_bench.agents.protocol import MemoryCost, MethodConfig, build_seeded
from zsrl_bench.agents.registry import register
from zsrl_bench.agents.single_task import SingleTaskAgent, TaskPolicies
from zsrl_bench.data.batch import Batch
from zsrl_bench.nets.layers import clipped_gaussian_sample, mlp, polyak_update_


@dataclass
class TD3Config(MethodConfig):
    # peak RSS 531 MiB, one task; each further task adds ~13 MiB
    MEMORY: ClassVar[MemoryCost] = MemoryCost(0.6)

    batch_size: int = 1024
    hidden_dim: int = 1024  # actor's and critics' width (critic_/actor_hidden_dimension)
    hidden_layers: int = 2  # hidden layers of each network (critic_/actor_hidden_layers)
    lr_actor: float = 1e-4
    lr_critic: float = 1e-4
    # its `discount` as zero-shot-rl's launcher passes it (argparse 0.98 over the yaml's 0.99);
    # ExORL's own TD3 runs 0.99: agent.gamma=0.99 (docs/methods/td3.md)
    gamma: float = 0.98
    tau: float = 0.01  # its `critic_tau`: the target critic moves after every update
    std_dev: float = 0.2  # its `std_dev_schedule` (a constant)
    std_dev_clip: float = 0.3

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "demo": {"hidden_dim": 256, "batch_size": 256, "lr_actor": 1e-3, "lr_critic": 1e-3},
        "tiny": {"hidden_dim": 32, "batch_size": 64},
    }


class TD3Actor(nn.Module):
    """mu(s) = tanh(trunk(s)): obs [n, o] -> [n, a] (the truncated normal's mean)."""

    def __init__(self, obs_dim: int, action_dim: int, hidden_dim: int, hidden_layers: int):
        super().__init__()
        self.action_dim = action_dim
        self.trunk = mlp(obs_dim, [hidden_dim] * hidden_layers, action_dim,
                         layernorm_tanh_first=True)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.trunk(obs))


class DoubleQ(nn.Module):
    """Two Q networks on [s, a]: (obs [n, o], action [n, a]) -> [2, n]."""

    def __init__(self, obs_dim: int, action_dim: int, hidden_dim: int, hidden_layers: int,
                 layernorm_tanh_first: bool):
        super().__init__()
        self.q1, self.q2 = (mlp(obs_dim + action_dim, [hidden_dim] * hidden_layers, 1,
                                layernorm_tanh_first=layernorm_tanh_first) for _ in range(2))

    def forward(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        pair = torch.cat([obs, action], -1)
        return torch.stack([self.q1(pair).squeeze(-1), self.q2(pair).squeeze(-1)])


@register("td3", TD3Config, "Offline TD3, a single-task reference (zero-shot-rl's)")
class TD3Agent(SingleTaskAgent):
    def __init__(self, cfg: TD3Config, obs_dim: int, action_dim: int,
                 device: str | torch.device, seed: int, tasks: Sequence[str] = ("task",)):
        super().__init__(cfg, obs_dim, action_dim, device, seed, tasks)
        width, depth = cfg.hidden_dim, cfg.hidden_layers

        def build() -> tuple[TaskPolicies, nn.ModuleList]:  # one seeded stream: actors, critics
            actors = TaskPolicies([self.init_network(TD3Actor(obs_dim, action_dim, width, depth))
                                   for _ in tasks])
            return actors, nn.ModuleList(
                self.init_network(DoubleQ(obs_dim, action_dim, width, depth, True))
                for _ in tasks)

        policies, critics = build_seeded(seed, build)
        self.model = policies.to(self.device)
        self.critics = critics.to(self.device)
        self.critic_targets = copy.deepcopy(self.critics).requires_grad_(False)
        # one Adam over every task's weights: the tasks share no weight, so each steps as alone
        self.actor_opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr_actor)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=cfg.lr_critic)

    state_attributes = ("model", "critics", "critic_targets", "actor_opt", "critic_opt")

    def init_network(self, network: nn.Module) -> nn.Module:
        """Hook: a network's initialisation; TD3 keeps PyTorch's default, as its reference."""
        return network

    def actor_objective(self, q: torch.Tensor, mean_action: torch.Tensor,
                        batch: Batch) -> torch.Tensor:
        """Hook: one task's actor loss from q = min_k Q_k(s, a~) [N] at the noisy action and
        the actor's mean action [N, a]. TD3: -mean q."""
        return -q.mean()

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        cfg, rewards = self.cfg, self.task_rewards(batch)  # rewards [N, T]
        actors, critics, targets = self.model.policies, self.critics, self.critic_targets
        critic_losses, q_means = [], []
        for t in range(len(self.tasks)):
            with torch.no_grad():
                next_action = clipped_gaussian_sample(actors[t](batch.next_obs), cfg.std_dev,
                                                      cfg.std_dev_clip, self.generator)
                target_q = rewards[:, t] + cfg.gamma * targets[t](batch.next_obs,
                                                                  next_action).min(0).values
            q = critics[t](batch.obs, batch.action)  # [2, N]
            critic_losses.append(((q - target_q) ** 2).mean(1).sum())  # mse(Q1) + mse(Q2)
            q_means.append(q.mean())
        self.critic_opt.zero_grad(set_to_none=True)
        torch.stack(critic_losses).sum().backward()
        self.critic_opt.step()

        actor_losses = []
        for t in range(len(self.tasks)):
            mean_action = actors[t](batch.obs)
            action = clipped_gaussian_sample(mean_action, cfg.std_dev, cfg.std_dev_clip,
                                             self.generator)
            q = critics[t](batch.obs, action).min(0).values
            actor_losses.append(self.actor_objective(q, mean_action, batch))
        self.actor_opt.zero_grad(set_to_none=True)
        params = list(self.model.parameters())
        torch.stack(actor_losses).sum().backward(inputs=params)  # the critics do not step
        self.actor_opt.step()
        for critic, target in zip(critics, targets, strict=True):
            polyak_update_(target, critic, cfg.tau)
        return {"critic_loss": torch.stack(critic_losses).mean().detach(),
                "actor_loss": torch.stack(actor_losses).mean().detach(),
                "q": torch.stack(q_means).mean().detach()}
