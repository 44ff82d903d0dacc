"""TD-JEPA: latent temporal-difference predictive representations (arXiv 2510.00739).

As marbaga/td_jepa_public runs it (``metamotivo/agents/td_jepa/``, launched by
``scripts/train/proprio/launch_td_jepa_dmc.py`` and ``launch_td_jepa_sym_dmc.py``):

- a state encoder phi(s) [N, p] and a task encoder psi(s) [N, d] (d = z dim);
- predictors P_phi(phi(s), a, z) [k, N, d] and P_psi(psi(s), a, z) [k, N, p], trained by latent
  TD regression onto the target encoders with their own target bootstrap:
  P_phi -> psibar(s') + gamma * mean_k Pbar_phi(phibar(s'), a', z), P_psi likewise with phi and
  psi exchanged, a' ~ pi(phibar(s'), z);
- the orthonormality regulariser on phi(s) and psi(s);
- a TD3-style actor pi(phi(s), z) greedy for Q = mean_k P_phi,k(phi(s), a, z)^T z;
- training z: Gaussians on the sqrt(d) sphere, half replaced by psi of permuted next states;
  a task's z: least squares of its rewards on psi(s'), on the sqrt(d) sphere.

The symmetric variant (``td_jepa_sym``) has one encoder phi = psi of width d and one predictor.
One update: z sampling -> representation step (both predictors, both encoders) -> actor step ->
Polyak targets. Formulas, values and the reference check: ``docs/methods/td_jepa.md``.

Shape letters: N = batch, k = ensemble, o = obs dim, a = action dim, p = phi dim, d = z dim.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from algorithms.successor_features import lstsq_z
from zsrl_bench.agents import losses
from zsrl_bench.agents.actor import mean_q_actor_step
from zsrl_bench.agents.latent_family import latent_presets, launcher_values
from zsrl_bench.agents.protocol import Agent, MethodConfig, successor_diagnostics
from zsrl_bench.agents.registry import register
from zsrl_bench.data.batch import Batch
from zsrl_bench.nets.latent import LatentActor, ParallelForward, encoder, init_
from zsrl_bench.nets.layers import polyak_update_, sqrt_d_normalize


@dataclass
class TDJEPAConfig(MethodConfig):
    """TD-JEPA hyperparameters: ``launch_td_jepa_dmc.py``'s base config over the agent's class
    defaults (``td_jepa/agent.py``, ``td_jepa/model.py``)."""

    # the reference samples its 10,000 reward-inference transitions anew at every evaluation
    # (metamotivo/evaluations/dmc.py)
    REDRAW_REWARD_SET: ClassVar[bool] = True

    batch_size: int = 1024
    z_dim: int = 50  # psi_dim: the task encoder's width, the dimension of z
    phi_dim: int = 256  # the state encoder's width (the symmetric variant: z_dim)
    phi_hidden_dim: int = 256
    phi_hidden_layers: int = 0  # 0: phi is Linear(o, p) then the sqrt(p) norm
    psi_hidden_dim: int = 256
    psi_hidden_layers: int = 2
    predictor_hidden_dim: int = 1024
    predictor_hidden_layers: int = 1
    predictor_ensemble: int = 2
    actor_hidden_dim: int = 1024
    actor_hidden_layers: int = 1
    lr_predictor: float = 1e-4
    lr_phi: float = 1e-4
    lr_psi: float = 1e-4
    lr_actor: float = 1e-4
    gamma: float = 0.98
    encoder_tau: float = 0.001  # Polyak rate of the target encoders
    predictor_tau: float = 0.001  # Polyak rate of the target predictors
    phi_ortho_coef: float = 0.1
    psi_ortho_coef: float = 0.1
    z_mix_ratio: float = 0.5  # train_goal_ratio
    actor_noise_std: float = 0.2  # actor_std
    actor_noise_clip: float = 0.3  # stddev_clip
    symmetric: bool = False  # one encoder phi = psi (td_jepa_sym)

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = latent_presets(
        phi_dim="narrow", phi_hidden_dim="narrow", psi_hidden_dim="narrow",
        predictor_hidden_dim="wide", actor_hidden_dim="wide")

    @classmethod
    def for_run(cls, domain: str, dataset: str, regime: str) -> dict[str, Any]:
        """The launcher's point-mass values (discount 0.99, lr_actor 1e-6); none elsewhere."""
        return launcher_values(domain)


@dataclass
class TDJEPASymConfig(TDJEPAConfig):
    """``launch_td_jepa_sym_dmc.py``: one encoder of width z_dim, 256 x 2 with LayerNorm-Tanh."""

    phi_hidden_layers: int = 2
    symmetric: bool = True


class TDJEPAModel(nn.Module):
    """Inference-only TD-JEPA: phi, psi (absent when symmetric), the two predictors, the actor."""

    def __init__(self, cfg: TDJEPAConfig, obs_dim: int, action_dim: int) -> None:
        super().__init__()
        self.z_dim, self.symmetric = cfg.z_dim, cfg.symmetric
        phi_dim = cfg.z_dim if cfg.symmetric else cfg.phi_dim
        self.phi_encoder = encoder(obs_dim, phi_dim, cfg.phi_hidden_dim, cfg.phi_hidden_layers)
        # P_phi(phi(s), a, z) predicts the discounted sum of psi: width d
        self.phi_predictor = ParallelForward(phi_dim, cfg.z_dim, action_dim, cfg.z_dim,
                                             cfg.predictor_hidden_dim,
                                             cfg.predictor_hidden_layers, cfg.predictor_ensemble)
        self.actor = LatentActor(phi_dim, cfg.z_dim, action_dim, cfg.actor_hidden_dim,
                                 cfg.actor_hidden_layers)
        if not cfg.symmetric:
            self.psi_encoder = encoder(obs_dim, cfg.z_dim, cfg.psi_hidden_dim,
                                       cfg.psi_hidden_layers)
            # P_psi(psi(s), a, z) predicts the discounted sum of phi: width p
            self.psi_predictor = ParallelForward(cfg.z_dim, cfg.z_dim, action_dim, phi_dim,
                                                 cfg.predictor_hidden_dim,
                                                 cfg.predictor_hidden_layers,
                                                 cfg.predictor_ensemble)
        init_(self)

    def psi(self, obs: torch.Tensor) -> torch.Tensor:
        """The task encoder: obs [N, o] -> [N, d] (phi when symmetric)."""
        return self.phi_encoder(obs) if self.symmetric else self.psi_encoder(obs)

    @torch.no_grad()
    def infer_z_from_rewards(self, next_obs: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
        """z = sqrt(d) * normalize(lstsq(psi(s'), r)): [n, o], [n] -> [d]."""
        return lstsq_z(self.psi(next_obs), rewards)

    @torch.no_grad()
    def infer_z_from_goal(self, goal_obs: torch.Tensor) -> torch.Tensor:
        """z = sqrt(d) * normalize(psi(g)): [o] -> [d] (as the training z's goal half)."""
        return sqrt_d_normalize(self.psi(goal_obs.unsqueeze(0))[0])

    @torch.no_grad()
    def act(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Mean action pi(phi(s), z): [E, o], [E, d] -> [E, a]."""
        return self.actor(self.phi_encoder(obs), z)

    @torch.no_grad()
    def m_values(self, obs: torch.Tensor, action: torch.Tensor, future_obs: torch.Tensor,
                 z: torch.Tensor) -> torch.Tensor:
        """mean_k P_phi,k(phi(s), a, z)^T psi(s+): [n, o], [n, a], [m, o], [n, d] -> [n, m]."""
        pred = self.phi_predictor(self.phi_encoder(obs), z, action).mean(0)  # n x d
        return pred @ self.psi(future_obs).T

    @torch.no_grad()
    def q_values(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """mean_k P_phi,k(phi(s), pi(phi(s), z), z)^T z: [n, o], [n, d] -> [n]."""
        phi = self.phi_encoder(obs)
        return losses.q_from_f(self.phi_predictor(phi, z, self.actor(phi, z)), z).mean(0)


@register("td_jepa", TDJEPAConfig, "TD-JEPA: latent TD predictive representations "
          "(Bagatella et al. 2025)")
class TDJEPAAgent(Agent):
    """TD-JEPA's training state: model, target encoders and predictors, five Adams."""

    cfg: TDJEPAConfig
    model: TDJEPAModel

    def __init__(self, cfg: TDJEPAConfig, obs_dim: int, action_dim: int,
                 device: str | torch.device, seed: int) -> None:
        super().__init__(cfg, obs_dim, action_dim, device, seed)
        m = self.build_model(lambda: TDJEPAModel(cfg, obs_dim, action_dim))
        # targets are copies taken after the init, as the reference's _prepare_for_train
        self.target_phi_encoder = copy.deepcopy(m.phi_encoder).requires_grad_(False)
        self.target_phi_predictor = copy.deepcopy(m.phi_predictor).requires_grad_(False)

        def adam(module: nn.Module, lr: float) -> torch.optim.Adam:
            return torch.optim.Adam(module.parameters(), lr=lr)

        self.phi_encoder_optimizer = adam(m.phi_encoder, cfg.lr_phi)
        self.phi_predictor_optimizer = adam(m.phi_predictor, cfg.lr_predictor)
        self.actor_optimizer = adam(m.actor, cfg.lr_actor)
        self.state_attributes = ("model", "target_phi_encoder", "target_phi_predictor",
                                 "phi_encoder_optimizer", "phi_predictor_optimizer",
                                 "actor_optimizer")
        if not cfg.symmetric:
            self.target_psi_encoder = copy.deepcopy(m.psi_encoder).requires_grad_(False)
            self.target_psi_predictor = copy.deepcopy(m.psi_predictor).requires_grad_(False)
            self.psi_encoder_optimizer = adam(m.psi_encoder, cfg.lr_psi)
            self.psi_predictor_optimizer = adam(m.psi_predictor, cfg.lr_predictor)
            self.state_attributes += ("target_psi_encoder", "target_psi_predictor",
                                      "psi_encoder_optimizer", "psi_predictor_optimizer")

    def _representation_optimizers(self) -> list[torch.optim.Optimizer]:
        opts = [self.phi_predictor_optimizer, self.phi_encoder_optimizer]
        if not self.cfg.symmetric:
            opts += [self.psi_predictor_optimizer, self.psi_encoder_optimizer]
        return opts

    def _representation_loss(self, batch: Batch, z: torch.Tensor
                             ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """L_phi [+ L_psi] + c_phi Orth(phi(s)) [+ c_psi Orth(psi(s))] (reference ``update_
        tdjepa_asym`` / ``_sym``): each predictor's squared error summed over features, averaged
        over ensemble and batch."""
        cfg, m, gamma = self.cfg, self.model, self.cfg.gamma
        with torch.no_grad():
            next_phi = self.target_phi_encoder(batch.next_obs)  # N x p
            next_psi = next_phi if cfg.symmetric else self.target_psi_encoder(batch.next_obs)
            next_action = m.actor.sample(next_phi, z, cfg.actor_noise_std,
                                         cfg.actor_noise_clip, self.generator)  # N x a
            target_phi = next_psi + gamma * self.target_phi_predictor(
                next_phi, z, next_action).mean(0)  # N x d
            if not cfg.symmetric:
                target_psi = next_phi + gamma * self.target_psi_predictor(
                    next_psi, z, next_action).mean(0)  # N x p
        phi = m.phi_encoder(batch.obs)  # N x p
        phi_loss = (m.phi_predictor(phi, z, batch.action) - target_phi).pow(2).sum(-1).mean()
        phi_orth, _, _ = losses.latent_orthonormality_loss(phi)
        loss = phi_loss + cfg.phi_ortho_coef * phi_orth
        metrics = {"phi_tdjepa_loss": phi_loss, "phi_orth_loss": phi_orth,
                   "td_target_phi": target_phi.mean(), "phi_norm": phi.norm(dim=-1).mean()}
        tdjepa = phi_loss
        if not cfg.symmetric:
            psi = m.psi_encoder(batch.obs)  # N x d
            psi_loss = (m.psi_predictor(psi, z, batch.action) - target_psi).pow(2).sum(-1).mean()
            psi_orth, _, _ = losses.latent_orthonormality_loss(psi)
            loss = loss + psi_loss + cfg.psi_ortho_coef * psi_orth
            tdjepa = tdjepa + psi_loss
            metrics.update(psi_tdjepa_loss=psi_loss, psi_orth_loss=psi_orth)
        metrics.update(tdjepa_loss=tdjepa, total_loss=loss)
        return loss, metrics

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """z sampling -> one step of encoders and predictors -> actor step -> Polyak targets."""
        cfg, m = self.cfg, self.model
        z = losses.sample_z(len(batch), self.z_dim, self.generator, mix_obs=batch.next_obs,
                            embed=m.psi, mix_ratio=cfg.z_mix_ratio)  # N x d
        loss, metrics = self._representation_loss(batch, z)
        optimizers = self._representation_optimizers()
        for opt in optimizers:
            opt.zero_grad(set_to_none=True)
        loss.backward()
        for opt in optimizers:
            opt.step()
        with torch.no_grad():
            phi = m.phi_encoder(batch.obs)  # after the step, as the reference's actor update
        metrics.update(mean_q_actor_step(m.actor, m.phi_predictor,
                                         self.actor_optimizer, phi, z, cfg.actor_noise_std,
                                         cfg.actor_noise_clip, self.generator))
        polyak_update_(self.target_phi_predictor, m.phi_predictor, cfg.predictor_tau)
        polyak_update_(self.target_phi_encoder, m.phi_encoder, cfg.encoder_tau)
        if not cfg.symmetric:
            polyak_update_(self.target_psi_predictor, m.psi_predictor, cfg.predictor_tau)
            polyak_update_(self.target_psi_encoder, m.psi_encoder, cfg.encoder_tau)
        return {key: value.detach() for key, value in metrics.items()}

    @torch.no_grad()
    def value_diagnostics(self, start_obs: torch.Tensor, start_action: torch.Tensor,
                          future_obs: torch.Tensor, state_obs: torch.Tensor,
                          z: torch.Tensor) -> dict[str, torch.Tensor]:
        """{"M": mean_k P_phi,k(phi(s0), a0, z)^T psi(s+), "Q": mean_k P_phi,k(.., pi, z)^T z}:
        M is the successor measure of psi projected as FB's F^T B."""
        return successor_diagnostics(self.model, start_obs, start_action, future_obs, state_obs,
                                     z)


@register("td_jepa_sym", TDJEPASymConfig, "TD-JEPA, symmetric: one encoder for state and task "
          "(Bagatella et al. 2025)")
class TDJEPASymAgent(TDJEPAAgent):
    """TD-JEPA with phi = psi (``symmetric=True``); the update is the same code."""

    cfg: TDJEPASymConfig
