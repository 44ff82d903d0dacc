"""Uniform random actions: the floor every zero-shot method must beat (it learns nothing).

Registered as a *floor* (``register(..., floor=True)``): it runs through the trainer, the
evaluation and the report like a method (``zsrl train algorithm=uniform``, a grid column), but
the method contract's learning checks do not apply to it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch

from zsrl_bench.agents.protocol import Agent, MemoryCost, MethodConfig
from zsrl_bench.agents.registry import register
from zsrl_bench.data.batch import Batch


@dataclass
class UniformConfig(MethodConfig):
    MEMORY: ClassVar[MemoryCost] = MemoryCost(0.4)

    z_dim: int = 1  # z is unused; one dimension keeps the evaluation's shapes uniform
    batch_size: int = 1  # no learning: the trainer samples one transition per (empty) update

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {"demo": {}, "tiny": {}}


@register("uniform", UniformConfig, "Uniform random actions in [-1, 1] (the floor)", floor=True)
class UniformAgent(Agent):
    acting_generators = ("generator",)  # act() draws its actions from it

    def __init__(self, cfg: UniformConfig, obs_dim: int, action_dim: int,
                 device: str | torch.device, seed: int) -> None:
        super().__init__(cfg, obs_dim, action_dim, device, seed)
        self.build_model(torch.nn.Module)

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        return {}

    def infer_z_from_rewards(self, next_obs: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
        return torch.zeros(self.z_dim, device=self.device)

    def infer_z_from_goal(self, goal_obs: torch.Tensor) -> torch.Tensor:
        return torch.zeros(self.z_dim, device=self.device)

    def act(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Uniform actions [E, a] in [-1, 1] from the agent's seeded generator."""
        return torch.rand(len(obs), self.action_dim, generator=self.generator,
                          device=self.device) * 2 - 1
