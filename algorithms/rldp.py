"""RLDP: FB's successor measure on features learned by latent next-state prediction.

As marbaga/td_jepa_public runs it (``metamotivo/agents/rldp/``, an FB subclass, launched by
``scripts/train/proprio/launch_rldp_dmc.py``):

- B(s) [N, d] is trained only by self-prediction, Pred_k(B(s), a) -> Bbar(s') (an ensemble of
  latent predictors), and the orthonormality regulariser on B(s);
- F_k(left(s), z, a) [k, N, d] learns the successor measure F^T B with B detached ("do not
  update B through the contrastive loss"), a left encoder left(s) [N, L] feeding F and the actor;
- the TD3-style actor pi(left(s), z) is greedy for Q = mean_k F_k^T z;
- training z: Gaussians on the sqrt(d) sphere, half replaced by B of permuted next states;
  a task's z: sqrt(d) * normalize(sum_i r_i B(s'_i)).

One update: z sampling -> one step of F, left encoder, B and predictor on L_FB + L_sp + c L_orth
-> actor step -> Polyak targets (F, left encoder, B). Formulas, values and the reference check:
``docs/methods/rldp.md``.

Shape letters: N = batch, k = ensemble, o = obs dim, a = action dim, L = left dim, d = z dim.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from zsrl_bench.agents import losses
from zsrl_bench.agents.actor import mean_q_actor_step
from zsrl_bench.agents.latent_family import latent_presets, launcher_values
from zsrl_bench.agents.protocol import Agent, MethodConfig, successor_diagnostics
from zsrl_bench.agents.registry import register
from zsrl_bench.data.batch import Batch
from zsrl_bench.nets.latent import LatentActor, ParallelForward, ParallelPredictor, encoder, init_
from zsrl_bench.nets.layers import polyak_update_, sqrt_d_normalize


@dataclass
class RLDPConfig(MethodConfig):
    """RLDP hyperparameters: ``launch_rldp_dmc.py``'s base config over the FB agent's class
    defaults (``fb/agent.py``); ``ortho_coef`` is a point of the launcher's sweep (below)."""

    # the reference samples its 10,000 reward-inference transitions anew at every evaluation
    # (metamotivo/evaluations/dmc.py)
    REDRAW_REWARD_SET: ClassVar[bool] = True

    batch_size: int = 1024
    z_dim: int = 50
    left_dim: int = 256  # L_dim: the left encoder's width
    left_hidden_dim: int = 256
    left_hidden_layers: int = 0  # Linear(o, L) then the sqrt(L) norm
    b_hidden_dim: int = 256
    b_hidden_layers: int = 2
    f_hidden_dim: int = 1024
    f_hidden_layers: int = 1
    predictor_hidden_dim: int = 1024
    predictor_hidden_layers: int = 1
    ensemble: int = 2  # members of F and of the predictor
    actor_hidden_dim: int = 1024
    actor_hidden_layers: int = 1
    lr_f: float = 1e-4  # F and the left encoder
    lr_b: float = 1e-4  # B and the predictor
    lr_actor: float = 1e-4
    gamma: float = 0.98
    f_tau: float = 0.001  # Polyak rate of the target F and left encoder
    b_tau: float = 0.001  # Polyak rate of the target B
    # the launcher's base config says 1, but every run of its sweep overrides it with one of
    # 0.001, 0.01, 0.1: the largest of them
    ortho_coef: float = 0.1
    z_mix_ratio: float = 0.5  # train_goal_ratio
    actor_noise_std: float = 0.2
    actor_noise_clip: float = 0.3
    # steps of the self-predictive roll-out; the reference's effective 1 (its launcher loads
    # horizon 5, but the loss never sees it: docs/methods/rldp.md)
    prediction_steps: int = 1

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = latent_presets(
        left_dim="narrow", left_hidden_dim="narrow", b_hidden_dim="narrow",
        f_hidden_dim="wide", predictor_hidden_dim="wide", actor_hidden_dim="wide")

    @classmethod
    def for_run(cls, domain: str, dataset: str, regime: str) -> dict[str, Any]:
        """The launcher's point-mass values (discount 0.99, lr_actor 1e-6); none elsewhere."""
        return launcher_values(domain)


class RLDPModel(nn.Module):
    """Inference-only RLDP: left encoder, F, B, actor and the latent predictor."""

    def __init__(self, cfg: RLDPConfig, obs_dim: int, action_dim: int) -> None:
        super().__init__()
        self.z_dim = cfg.z_dim
        self.left_encoder = encoder(obs_dim, cfg.left_dim, cfg.left_hidden_dim,
                                    cfg.left_hidden_layers)
        self.backward_net = encoder(obs_dim, cfg.z_dim, cfg.b_hidden_dim, cfg.b_hidden_layers)
        self.forward_net = ParallelForward(cfg.left_dim, cfg.z_dim, action_dim, cfg.z_dim,
                                           cfg.f_hidden_dim, cfg.f_hidden_layers, cfg.ensemble)
        self.actor = LatentActor(cfg.left_dim, cfg.z_dim, action_dim, cfg.actor_hidden_dim,
                                 cfg.actor_hidden_layers)
        self.predictor = ParallelPredictor(cfg.z_dim, action_dim, cfg.z_dim,
                                           cfg.predictor_hidden_dim,
                                           cfg.predictor_hidden_layers, cfg.ensemble)
        init_(self)

    @torch.no_grad()
    def infer_z_from_rewards(self, next_obs: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
        """z = sqrt(d) * normalize(sum_i r_i B(s'_i)): [n, o], [n] -> [d]."""
        return sqrt_d_normalize((rewards.unsqueeze(-1) * self.backward_net(next_obs)).sum(0))

    @torch.no_grad()
    def infer_z_from_goal(self, goal_obs: torch.Tensor) -> torch.Tensor:
        """z = sqrt(d) * normalize(B(g)): [o] -> [d]."""
        return sqrt_d_normalize(self.backward_net(goal_obs.unsqueeze(0))[0])

    @torch.no_grad()
    def act(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Mean action pi(left(s), z): [E, o], [E, d] -> [E, a]."""
        return self.actor(self.left_encoder(obs), z)

    @torch.no_grad()
    def m_values(self, obs: torch.Tensor, action: torch.Tensor, future_obs: torch.Tensor,
                 z: torch.Tensor) -> torch.Tensor:
        """mean_k F_k(left(s), z, a)^T B(s+): [n, o], [n, a], [m, o], [n, d] -> [n, m]."""
        f = self.forward_net(self.left_encoder(obs), z, action).mean(0)  # n x d
        return f @ self.backward_net(future_obs).T

    @torch.no_grad()
    def q_values(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """mean_k F_k(left(s), pi(left(s), z), z)^T z: [n, o], [n, d] -> [n]."""
        left = self.left_encoder(obs)
        return losses.q_from_f(self.forward_net(left, z, self.actor(left, z)), z).mean(0)


@register("rldp", RLDPConfig, "RLDP: FB on latent self-predictive features "
          "(td_jepa_public's rldp agent)")
class RLDPAgent(Agent):
    """RLDP's training state: model, target F / left encoder / B, three Adams."""

    cfg: RLDPConfig
    model: RLDPModel
    state_attributes = ("model", "target_forward", "target_left", "target_backward",
                        "forward_optimizer", "backward_optimizer", "actor_optimizer")

    def __init__(self, cfg: RLDPConfig, obs_dim: int, action_dim: int,
                 device: str | torch.device, seed: int) -> None:
        if cfg.prediction_steps != 1:
            raise ValueError(f"rldp: prediction_steps={cfg.prediction_steps} is not built "
                             f"(multi-step roll-outs need trajectory batches); use 1, the "
                             f"reference's effective value")
        super().__init__(cfg, obs_dim, action_dim, device, seed)
        m = self.build_model(lambda: RLDPModel(cfg, obs_dim, action_dim))
        self.target_forward = copy.deepcopy(m.forward_net).requires_grad_(False)
        self.target_left = copy.deepcopy(m.left_encoder).requires_grad_(False)
        self.target_backward = copy.deepcopy(m.backward_net).requires_grad_(False)
        self.forward_optimizer = torch.optim.Adam(
            [*m.forward_net.parameters(), *m.left_encoder.parameters()], lr=cfg.lr_f)
        self.backward_optimizer = torch.optim.Adam(
            [*m.backward_net.parameters(), *m.predictor.parameters()], lr=cfg.lr_b)
        self.actor_optimizer = torch.optim.Adam(m.actor.parameters(), lr=cfg.lr_actor)

    def _loss(self, batch: Batch, z: torch.Tensor
              ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """L_FB(F; B detached) + L_sp(B, Pred) + c * Orth(B(s)) (reference ``update_fb``)."""
        cfg, m = self.cfg, self.model
        with torch.no_grad():
            next_left = self.target_left(batch.next_obs)  # N x L
            next_action = m.actor.sample(next_left, z, cfg.actor_noise_std,
                                         cfg.actor_noise_clip, self.generator)
            target_f = self.target_forward(next_left, z, next_action)  # k x N x d
            target_b = self.target_backward(batch.next_obs)  # N x d
            target_m = losses.m_matrix(target_f, target_b).mean(0)  # N x N
        f = m.forward_net(m.left_encoder(batch.obs), z, batch.action)  # k x N x d
        b_next = m.backward_net(batch.next_obs).detach()  # N x d: no FB gradient into B
        fb, fb_diag, fb_offdiag = losses.latent_fb_loss(losses.m_matrix(f, b_next), target_m,
                                                        cfg.gamma)
        b = m.backward_net(batch.obs)  # N x d
        prediction = m.predictor(b, batch.action)  # k x N x d
        sp = (prediction - target_b).pow(2).sum(-1).mean()
        orth, _, _ = losses.latent_orthonormality_loss(b)
        loss = fb + sp + cfg.ortho_coef * orth
        return loss, {"fb_loss": loss, "fb_diag": fb_diag, "fb_offdiag": fb_offdiag,
                      "sp_loss": sp, "orth_loss": orth, "target_M": target_m.mean(),
                      "B_norm": b.norm(dim=-1).mean()}

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """z sampling -> F / B / predictor step -> actor step -> Polyak targets."""
        cfg, m = self.cfg, self.model
        z = losses.sample_z(len(batch), self.z_dim, self.generator, mix_obs=batch.next_obs,
                            embed=m.backward_net, mix_ratio=cfg.z_mix_ratio)  # N x d
        loss, metrics = self._loss(batch, z)
        self.forward_optimizer.zero_grad(set_to_none=True)
        self.backward_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.forward_optimizer.step()
        self.backward_optimizer.step()
        with torch.no_grad():
            left = m.left_encoder(batch.obs)  # N x L, after the step
        metrics.update(mean_q_actor_step(m.actor, m.forward_net, self.actor_optimizer, left, z,
                                         cfg.actor_noise_std, cfg.actor_noise_clip,
                                         self.generator))
        polyak_update_(self.target_forward, m.forward_net, cfg.f_tau)
        polyak_update_(self.target_backward, m.backward_net, cfg.b_tau)
        polyak_update_(self.target_left, m.left_encoder, cfg.f_tau)
        return {key: value.detach() for key, value in metrics.items()}

    @torch.no_grad()
    def value_diagnostics(self, start_obs: torch.Tensor, start_action: torch.Tensor,
                          future_obs: torch.Tensor, state_obs: torch.Tensor,
                          z: torch.Tensor) -> dict[str, torch.Tensor]:
        """{"M": mean_k F_k(left(s0), z, a0)^T B(s+), "Q": mean_k F_k(left(s), pi, z)^T z}."""
        return successor_diagnostics(self.model, start_obs, start_action, future_obs, state_obs,
                                     z)
