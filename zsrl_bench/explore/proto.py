"""ProtoRL (Yarats et al. 2021) as URLB ran it: prototypes + a kNN entropy reward.

Representation (states: no encoder): a linear predictor o -> pred_dim with a Polyak target
(``encoder_target_tau``), a projector pred-proj-pred, and ``num_protos`` unit-norm prototypes.
Loss: the projected online embedding of s, scored against the prototypes at temperature tau,
predicts the Sinkhorn-Knopp assignment of the target embedding of s' (3 iterations), i.e.
-sum q_t log softmax(scores_s / tau).

Reward on s' (the sample's n-step-ahead state), in the prototype-projected space
z = normalize(predictor(s')): every prototype picks one batch state (sampled from a softmax over
the batch of its scores) into a FIFO queue of ``queue_size`` candidates, and the reward is the
distance from z to its ``topk``-th nearest queued candidate (no log, no scaling).
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, ClassVar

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
from zsrl_bench.explore.particle import knn_distances
from zsrl_bench.nets.layers import orthogonal_init_, polyak_update_


@dataclass
class ProtoConfig(DDPGConfig):
    """URLB's agent/proto.yaml (DDPG backbone fields as in ddpg.yaml)."""

    pred_dim: int = 128  # predictor output width (the prototype space)
    proj_dim: int = 512  # projector hidden width
    num_protos: int = 512  # number of prototypes
    tau: float = 0.1  # softmax temperature of the prototype scores
    topk: int = 3  # the reward is the distance to the topk-th nearest queued candidate
    queue_size: int = 2048  # candidates kept (FIFO)
    encoder_target_tau: float = 0.05  # Polyak rate of the predictor target
    sinkhorn_iterations: int = 3  # Sinkhorn-Knopp iterations (URLB: 3, hard-coded)

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "cpu": CPU_PRESETS["proto"],
        "tiny": {**TINY, "pred_dim": 8, "proj_dim": 16, "num_protos": 8, "queue_size": 32}}


def sinkhorn_knopp(scores: torch.Tensor, iterations: int = 3) -> torch.Tensor:
    """Balanced soft assignment of B samples to P prototypes: scores [N, P] -> [N, P].

    Q = exp(scores) normalised to total mass 1, then alternately scaled so every prototype holds
    mass 1/P and every sample 1/B; the result is returned with rows summing to 1.
    """
    q = torch.exp(scores - scores.max()).T  # P x N
    q = q / q.sum()
    protos, batch = q.shape
    for _ in range(iterations):
        q = q * ((1.0 / protos) / q.sum(dim=1, keepdim=True))
        q = q * ((1.0 / batch) / q.sum(dim=0, keepdim=True))
    return (q / q.sum(dim=0, keepdim=True)).T


class ProtoModules(nn.Module):
    """Predictor (+ target), projector and prototypes (P x pred_dim, rows kept unit-norm)."""

    def __init__(self, obs_dim: int, pred_dim: int, proj_dim: int, num_protos: int):
        super().__init__()
        self.predictor = nn.Linear(obs_dim, pred_dim)
        self.projector = nn.Sequential(nn.Linear(pred_dim, proj_dim), nn.ReLU(),
                                       nn.Linear(proj_dim, pred_dim))
        self.protos = nn.Linear(pred_dim, num_protos, bias=False)
        orthogonal_init_(self)
        self.predictor_target = copy.deepcopy(self.predictor).requires_grad_(False)

    @torch.no_grad()
    def normalize_protos(self) -> None:
        self.protos.weight.copy_(F.normalize(self.protos.weight, dim=1))

    def embed(self, obs: torch.Tensor, target: bool = False) -> torch.Tensor:
        """normalize(predictor(obs)): [N, o] -> [N, pred_dim]."""
        predictor = self.predictor_target if target else self.predictor
        return F.normalize(predictor(obs), dim=1)


@register_policy("proto")
class ProtoAgent(ExplorationAgent):
    """DDPG on ProtoRL's kNN reward in prototype space."""

    config_cls: ClassVar[type] = ProtoConfig

    def build(self, spec: DomainSpec, cfg: ProtoConfig) -> None:
        modules = ProtoModules(spec.obs_dim, cfg.pred_dim, cfg.proj_dim, cfg.num_protos)
        trained = [*modules.predictor.parameters(), *modules.projector.parameters(),
                   *modules.protos.parameters()]
        self.proto = self.add_module("proto", modules, params=trained)
        self.queue = torch.zeros(cfg.queue_size, cfg.pred_dim, device=self.device)
        self.queue_ptr = 0

    def proto_loss(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        cfg, m = self.cfg, self.proto
        m.normalize_protos()
        s = F.normalize(m.projector(m.predictor(obs)), dim=1)  # N x pred
        log_p = F.log_softmax(m.protos(s) / cfg.tau, dim=1)  # N x P
        with torch.no_grad():
            q_t = sinkhorn_knopp(m.protos(m.embed(next_obs, target=True)) / cfg.tau,
                                 cfg.sinkhorn_iterations)  # N x P
        return -(q_t * log_p).sum(dim=1).mean()

    @torch.no_grad()
    def queue_reward(self, next_obs: torch.Tensor) -> torch.Tensor:
        """Enqueue one candidate per prototype, then the topk-th queue distance [N, 1]."""
        cfg, m = self.cfg, self.proto
        m.normalize_protos()
        z = m.embed(next_obs)  # N x pred
        prob = F.softmax(m.protos(z).T, dim=1)  # P x N: each prototype's choice over the batch
        candidates = torch.multinomial(prob, 1, generator=self.generator)[:, 0]  # P
        ptr = self.queue_ptr
        chosen = z[candidates][: cfg.queue_size - ptr]  # URLB's slice stops at the queue end
        self.queue[ptr:ptr + len(chosen)] = chosen
        self.queue_ptr = (ptr + cfg.num_protos) % cfg.queue_size
        return knn_distances(z, self.queue, cfg.topk)[:, -1:]

    def intrinsic_reward(self, batch: ReplayBatch) -> torch.Tensor:
        loss = self.proto_loss(batch.obs, batch.next_obs)
        self.optimizers["proto"].zero_grad(set_to_none=True)
        loss.backward()
        self.optimizers["proto"].step()
        return self.queue_reward(batch.next_obs)

    def after_update(self) -> None:
        polyak_update_(self.proto.predictor_target, self.proto.predictor,
                       self.cfg.encoder_target_tau)

    def extra_state(self) -> dict[str, Any]:
        return {"queue": self.queue.clone(), "queue_ptr": self.queue_ptr}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        self.queue = state["queue"].to(self.device)
        self.queue_ptr = int(state["queue_ptr"])
