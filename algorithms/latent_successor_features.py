"""The successor-feature base of td_jepa_public (``metamotivo/agents/sf/``) that BYOL,
BYOL-gamma (``algorithms/byol.py``) and ICVF (``icvf.py``) share.

Features phi(s) [N, d] come from each method's own loss; successor features
psi_k(left(s), z, a) [k, N, d] accumulate phi(s') along pi_z, with a left encoder left(s) [N, L]
feeding psi and the TD3-style actor pi(left(s), z) (greedy for Q = mean_k psi_k^T z). Training
z: Gaussians on the sqrt(d) sphere, half replaced by sqrt(d) * normalize(phi(s'_perm) (C +
1e-6 I)^-1), C a running (0.995) average of phi^T phi / N; a task's z: least squares of its
rewards on phi(s').

One update (reference ``SFAgent.update``): the feature loss -> running feature statistics ->
z sampling -> the SF loss -> one step of every optimizer on both losses -> actor step ->
Polyak targets (psi and left encoder at ``sf_tau``, phi at ``features_tau``). A method
subclasses :class:`LatentSFModel` and :class:`LatentSFAgent` (``feature_loss``).

Shape letters: N = batch, k = ensemble, o = obs dim, a = action dim, L = left dim, d = z dim.
"""

from __future__ import annotations

import abc
import copy
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from algorithms.successor_features import lstsq_z
from zsrl_bench.agents import losses
from zsrl_bench.agents.actor import mean_q_actor_step
from zsrl_bench.agents.future_states import EpisodeRows
from zsrl_bench.agents.latent_family import latent_presets, launcher_values
from zsrl_bench.agents.protocol import Agent, MethodConfig, TransitionData, successor_diagnostics
from zsrl_bench.data.batch import Batch
from zsrl_bench.nets.latent import LatentActor, ParallelForward, encoder, init_
from zsrl_bench.nets.layers import polyak_update_, sqrt_d_normalize

STATS_MOMENTUM = 0.995  # the references' running feature statistics (sf/model.py)


@dataclass
class LatentSFConfig(MethodConfig):
    """``launch_sf_dmc.py``'s BASE_CFG over the SF agent's class defaults (``sf/agent.py``)."""

    # the reference samples its 10,000 reward-inference transitions anew at every evaluation
    # (metamotivo/evaluations/dmc.py)
    REDRAW_REWARD_SET: ClassVar[bool] = True

    batch_size: int = 1024
    z_dim: int = 50
    left_dim: int = 256  # L_dim
    left_hidden_dim: int = 256
    left_hidden_layers: int = 0  # Linear(o, L) then the sqrt(L) norm
    features_hidden_dim: int = 256
    features_hidden_layers: int = 2
    sf_hidden_dim: int = 1024
    sf_hidden_layers: int = 1
    ensemble: int = 2
    actor_hidden_dim: int = 1024
    actor_hidden_layers: int = 1
    lr_sf: float = 1e-4  # psi and the left encoder
    lr_features: float = 1e-4
    lr_actor: float = 1e-4
    gamma: float = 0.98
    sf_tau: float = 0.001  # Polyak rate of the target psi and left encoder
    features_tau: float = 0.001  # Polyak rate of the target features
    z_mix_ratio: float = 0.5  # train_goal_ratio
    actor_noise_std: float = 0.2
    actor_noise_clip: float = 0.3
    future: float = 0.99  # data.future: future states s_{t+k}, k ~ Geometric(1 - future)

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = latent_presets(
        left_dim="narrow", left_hidden_dim="narrow", features_hidden_dim="narrow",
        sf_hidden_dim="wide", actor_hidden_dim="wide")

    @classmethod
    def for_run(cls, domain: str, dataset: str, regime: str) -> dict[str, Any]:
        """The launcher's point-mass values (discount 0.99, lr_actor 1e-6); none elsewhere."""
        return launcher_values(domain)


class LatentSFModel(nn.Module):
    """Inference-only: ``features`` phi, ``left_encoder``, ``successor_net`` psi, ``actor`` and
    the running statistics ``features_mean`` [d], ``z_cov`` [d, d]."""

    def __init__(self, cfg: LatentSFConfig, obs_dim: int, action_dim: int,
                 left_dim: int | None = None) -> None:
        super().__init__()
        self.z_dim = cfg.z_dim
        left = cfg.left_dim if left_dim is None else left_dim
        self.left_encoder = encoder(obs_dim, left, cfg.left_hidden_dim, cfg.left_hidden_layers)
        self.features = encoder(obs_dim, cfg.z_dim, cfg.features_hidden_dim,
                                cfg.features_hidden_layers)
        self.successor_net = ParallelForward(left, cfg.z_dim, action_dim, cfg.z_dim,
                                             cfg.sf_hidden_dim, cfg.sf_hidden_layers,
                                             cfg.ensemble)
        self.actor = LatentActor(left, cfg.z_dim, action_dim, cfg.actor_hidden_dim,
                                 cfg.actor_hidden_layers)
        self.register_buffer("features_mean", torch.zeros(cfg.z_dim))
        self.register_buffer("z_cov", torch.eye(cfg.z_dim))

    def whiten(self, phi: torch.Tensor) -> torch.Tensor:
        """phi (C + 1e-6 I)^-1: [N, d] -> [N, d] (the z of a goal before projection)."""
        eye = torch.eye(self.z_dim, device=phi.device, dtype=phi.dtype)
        return phi @ torch.linalg.inv(self.z_cov + 1e-6 * eye)

    @torch.no_grad()
    def infer_z_from_rewards(self, next_obs: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
        """z = sqrt(d) * normalize(lstsq(phi(s'), r)): [n, o], [n] -> [d]."""
        return lstsq_z(self.features(next_obs), rewards)

    @torch.no_grad()
    def infer_z_from_goal(self, goal_obs: torch.Tensor) -> torch.Tensor:
        """z = sqrt(d) * normalize(phi(g) (C + 1e-6 I)^-1): [o] -> [d] (as a training goal)."""
        return sqrt_d_normalize(self.whiten(self.features(goal_obs.unsqueeze(0)))[0])

    @torch.no_grad()
    def act(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Mean action pi(left(s), z): [E, o], [E, d] -> [E, a]."""
        return self.actor(self.left_encoder(obs), z)

    @torch.no_grad()
    def m_values(self, obs: torch.Tensor, action: torch.Tensor, future_obs: torch.Tensor,
                 z: torch.Tensor) -> torch.Tensor:
        """mean_k psi_k(left(s), z, a)^T phi(s+): [n, o], [n, a], [m, o], [n, d] -> [n, m]."""
        psi = self.successor_net(self.left_encoder(obs), z, action).mean(0)  # n x d
        return psi @ self.features(future_obs).T

    @torch.no_grad()
    def q_values(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """mean_k psi_k(left(s), pi(left(s), z), z)^T z: [n, o], [n, d] -> [n]."""
        left = self.left_encoder(obs)
        return losses.q_from_f(self.successor_net(left, z, self.actor(left, z)), z).mean(0)


class LatentSFAgent(Agent):
    """The SF training loop; subclasses set ``model_cls`` and :meth:`feature_loss`.

    ``uses_future_states``: the feature loss reads future states of the batch's episodes (BYOL-
    gamma, ICVF), which :meth:`prepare` keeps and :meth:`future_obs` draws.
    """

    model_cls: ClassVar[type[LatentSFModel]]
    cfg: LatentSFConfig
    model: LatentSFModel
    uses_future_states: ClassVar[bool] = False
    state_attributes = ("model", "target_successor", "target_left", "target_features",
                        "sf_optimizer", "features_optimizer", "actor_optimizer")

    def __init__(self, cfg: LatentSFConfig, obs_dim: int, action_dim: int,
                 device: str | torch.device, seed: int) -> None:
        super().__init__(cfg, obs_dim, action_dim, device, seed)
        m = self.build_model(lambda: init_(self.model_cls(cfg, obs_dim, action_dim)))
        self.target_successor = copy.deepcopy(m.successor_net).requires_grad_(False)
        self.target_left = copy.deepcopy(m.left_encoder).requires_grad_(False)
        self.target_features = copy.deepcopy(m.features).requires_grad_(False)
        self.sf_optimizer = torch.optim.Adam(
            [*m.successor_net.parameters(), *m.left_encoder.parameters()], lr=cfg.lr_sf)
        self.features_optimizer = torch.optim.Adam(m.features.parameters(), lr=cfg.lr_features)
        self.actor_optimizer = torch.optim.Adam(m.actor.parameters(), lr=cfg.lr_actor)
        self._episodes: EpisodeRows | None = None

    # ------------------------------------------------------------ hooks

    def prepare(self, dataset: TransitionData) -> None:
        """Keep the dataset's episodes when the feature loss reads future states."""
        if self.uses_future_states:
            self._episodes = EpisodeRows(dataset, self.device)

    def future_obs(self, batch: Batch) -> torch.Tensor:
        """Future states [N, o] of the batch's episodes (the reference's
        ``future_observation``): s_{t+k}, k ~ Geometric(1 - future) >= 1."""
        if self._episodes is None:
            raise RuntimeError(f"{type(self).__name__} draws future states from the dataset's "
                               f"episodes: call agent.prepare(dataset) before update (the "
                               f"trainer does)")
        rows = self._episodes.future_rows(batch.index, self.cfg.future, self.generator)
        return self._episodes.observations[rows]

    @abc.abstractmethod
    def feature_loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The feature learner's loss (scalar, with gradient) and metrics; no optimizer step."""

    def representation_optimizers(self) -> list[torch.optim.Optimizer]:
        """The optimizers stepped on feature + SF loss (a subclass adds its own)."""
        return [self.sf_optimizer, self.features_optimizer]

    def update_targets(self) -> None:
        """Polyak targets: psi and left encoder at ``sf_tau``, phi at ``features_tau``."""
        m, cfg = self.model, self.cfg
        polyak_update_(self.target_successor, m.successor_net, cfg.sf_tau)
        polyak_update_(self.target_features, m.features, cfg.features_tau)
        polyak_update_(self.target_left, m.left_encoder, cfg.sf_tau)

    # ------------------------------------------------------------ update

    @torch.no_grad()
    def _update_statistics(self, obs: torch.Tensor) -> None:
        """features_mean, z_cov <- 0.995 * old + 0.005 * batch mean of phi(s), phi^T phi / N."""
        phi = self.model.features(obs)  # N x d
        keep = STATS_MOMENTUM
        self.model.features_mean.mul_(keep).add_(phi.mean(0), alpha=1.0 - keep)
        self.model.z_cov.mul_(keep).add_(phi.T @ phi / phi.shape[0], alpha=1.0 - keep)

    def _successor_loss(self, batch: Batch, z: torch.Tensor, next_phi: torch.Tensor
                        ) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """1/2 * k * MSE(psi_k(left(s), z, a), phi(s') + gamma * mean_k psibar_k(leftbar(s'),
        z, a')) with the MSE over ensemble, batch and features (reference ``sf_loss``)."""
        cfg, m = self.cfg, self.model
        psi = m.successor_net(m.left_encoder(batch.obs), z, batch.action)  # k x N x d
        with torch.no_grad():
            next_left = self.target_left(batch.next_obs)  # N x L
            next_action = m.actor.sample(next_left, z, cfg.actor_noise_std,
                                         cfg.actor_noise_clip, self.generator)
            next_psi = self.target_successor(next_left, z, next_action).mean(0)  # N x d
            target = next_phi + cfg.gamma * next_psi  # N x d
        loss = 0.5 * psi.shape[0] * (psi - target).pow(2).mean()
        return loss, {"sf_loss": loss, "features_norm": next_phi.norm(dim=-1).mean()}

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """Feature loss -> statistics -> z -> SF loss -> one step on both -> actor -> targets."""
        cfg, m = self.cfg, self.model
        feature_loss, metrics = self.feature_loss(batch)
        self._update_statistics(batch.obs)
        with torch.no_grad():
            next_phi = m.features(batch.next_obs)  # N x d (features not centred)
        z = losses.sample_z(len(batch), self.z_dim, self.generator, mix_obs=next_phi,
                            embed=m.whiten, mix_ratio=cfg.z_mix_ratio)  # N x d
        sf_loss, sf_metrics = self._successor_loss(batch, z, next_phi)
        metrics.update(sf_metrics)
        optimizers = self.representation_optimizers()
        for opt in optimizers:
            opt.zero_grad(set_to_none=True)
        (feature_loss + sf_loss).backward()
        for opt in optimizers:
            opt.step()
        with torch.no_grad():
            left = m.left_encoder(batch.obs)  # N x L, after the step
        metrics.update(mean_q_actor_step(m.actor, m.successor_net, self.actor_optimizer, left, z,
                                         cfg.actor_noise_std, cfg.actor_noise_clip,
                                         self.generator))
        self.update_targets()
        return {key: value.detach() for key, value in metrics.items()}

    @torch.no_grad()
    def value_diagnostics(self, start_obs: torch.Tensor, start_action: torch.Tensor,
                          future_obs: torch.Tensor, state_obs: torch.Tensor,
                          z: torch.Tensor) -> dict[str, torch.Tensor]:
        """{"M": mean_k psi_k(left(s0), z, a0)^T phi(s+), "Q": mean_k psi_k(.., pi, z)^T z}."""
        return successor_diagnostics(self.model, start_obs, start_action, future_obs, state_obs,
                                     z)
