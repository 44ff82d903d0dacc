"""TD3+BC (Fujimoto & Gu 2021), a single-task reference, as ExORL runs it.

ExORL's ``agent/td3_bc.py`` at ``agent/td3_bc.yaml`` is offline TD3 (``algorithms/td3.py``: the
same actor and double-Q layouts, noisy target actions, Polyak target critic) with two changes,
which are all this file adds:

- the actor's loss is -lambda mean_i q_i + mean (mu(s) - a)^2 over every action element, with
  q = min_k Q_k(s, a~) at the noisy action and lambda = alpha / mean_i |q_i| (no gradient);
- every Linear layer starts orthogonal with zero bias (its ``utils.weight_init``).

Its defaults: alpha 2.5, learning rate 1e-4 for both networks, tau 0.01, width 1024, batch 1024,
noise 0.2 clipped at 0.3, discount 0.99 (the dataset's discount 1 times its ``discount``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from algorithms.td3 import TD3Agent, TD3Config
from zsrl_bench.agents.registry import register
from zsrl_bench.data.batch import Batch
from zsrl_bench.nets.layers import orthogonal_init_


@dataclass
class TD3BCConfig(TD3Config):
    alpha: float = 2.5  # weight of the Q term against behaviour cloning (lambda's numerator)
    gamma: float = 0.99  # ExORL's `discount` (TD3's default is zero-shot-rl's 0.98)

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = TD3Config.PRESETS


@register("td3_bc", TD3BCConfig, "TD3+BC, a single-task reference (ExORL's)")
class TD3BCAgent(TD3Agent):
    def init_network(self, network: nn.Module) -> nn.Module:
        return orthogonal_init_(network)

    def actor_objective(self, q: torch.Tensor, mean_action: torch.Tensor,
                        batch: Batch) -> torch.Tensor:
        lmbda = self.cfg.alpha / q.abs().mean().detach()
        return -lmbda * q.mean() + ((mean_action - batch.action) ** 2).mean()
