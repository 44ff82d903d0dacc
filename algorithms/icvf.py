"""ICVF features under successor features, as td_jepa_public runs them (``metamotivo/agents/
icvf/``, launched by ``scripts/train/proprio/launch_sf_dmc.py --sf_agent icvf``).

Intention-conditioned value functions (Ghosh et al. 2023): V(s, g, z) = <T(phi_L(s), psi(z)),
psi(g)>, phi_L the left encoder [N, d], psi the features [N, d], T_k an ensemble map (below).
Goals g and intentions z are future states of the batch's episodes (some replaced by random next
states, and g by z half of the time); rewards are 1[s' = goal] - 1. The value is fitted by
expectile regression towards r_g + gamma * m * Vbar(s', g, z), weighted by the sign of the
intention's advantage r_z + gamma * m * min_k Vbar(s', z, z) - mean_k V(s, z, z); m = -r_z for
both targets, as the reference. Then the shared SF base (``algorithms/latent_successor_
features.py``) learns successor features of psi. Formulas, values and the reference check:
``docs/methods/icvf.md``.

Shape letters: N = batch, k = ensemble, o = obs dim, a = action dim, h = T's width, d = z dim.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from algorithms.latent_successor_features import LatentSFAgent, LatentSFConfig, LatentSFModel
from zsrl_bench.agents.latent_family import latent_presets
from zsrl_bench.agents.registry import register
from zsrl_bench.data.batch import Batch
from zsrl_bench.nets.latent import EnsembleLayerNorm, SqrtDNorm
from zsrl_bench.nets.layers import EnsembleLinear, polyak_update_


@dataclass
class ICVFConfig(LatentSFConfig):
    """``launch_sf_dmc.py``'s ``BASE_AGENT_CFG["icvf"]`` over the SF base config and the ICVF
    agent's class defaults (``icvf/agent.py``, ``icvf/nn_models.py``)."""

    left_dim: int = 50  # L_dim: must equal z_dim (phi_L(s) and T share the width)
    t_hidden_dim: int = 1024
    t_hidden_layers: int = 1
    expectile: float = 0.9
    prob_random_goal: float = 0.375  # a goal (and, separately, an intention) -> a random s'
    prob_same_goal: float = 0.5  # the goal is the intention
    future: float = 0.99
    # the reference's T optimizer also holds the left encoder, which the SF optimizer holds
    # too: two Adam steps on its summed gradient per update (False: the SF optimizer's only)
    left_double_step: bool = True

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        name: {**preset, "left_dim": preset["z_dim"] if "z_dim" in preset else 50}
        for name, preset in latent_presets(
            left_hidden_dim="narrow", features_hidden_dim="narrow", sf_hidden_dim="wide",
            actor_hidden_dim="wide", t_hidden_dim="wide").items()}


class IntentionMap(nn.Module):
    """T_k(x, z) of ICVF (``ICVFForwardMap``): t = Norm(Linear(ReLU(Linear(e(z))))), e(z) =
    ReLU(Linear(Tanh(LN(Linear(z))))) (width h), out = ((x * t) A_k B_k) * t.

    forward: x [N, d], z [N, d] -> [k, N, d]; A, B [k, d, d] orthogonal per member.
    """

    def __init__(self, z_dim: int, hidden_dim: int, hidden_layers: int, n: int) -> None:
        super().__init__()
        self.n = n
        self.embed_z = nn.Sequential(EnsembleLinear(z_dim, hidden_dim, n),
                                     EnsembleLayerNorm(hidden_dim, n), nn.Tanh(),
                                     EnsembleLinear(hidden_dim, hidden_dim, n), nn.ReLU())
        layers: list[nn.Module] = []
        for _ in range(hidden_layers):
            layers += [EnsembleLinear(hidden_dim, hidden_dim, n), nn.ReLU()]
        layers += [EnsembleLinear(hidden_dim, z_dim, n), SqrtDNorm()]
        self.head = nn.Sequential(*layers)
        self.A = nn.Parameter(torch.empty(n, z_dim, z_dim))
        self.B = nn.Parameter(torch.empty(n, z_dim, z_dim))
        with torch.no_grad():
            for member in (*self.A, *self.B):
                nn.init.orthogonal_(member)

    def forward(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        t = self.head(self.embed_z(z))  # k x N x d
        return ((x * t) @ self.A @ self.B) * t  # k x N x d


class ICVFModel(LatentSFModel):
    """The SF model with the intention map T (psi = ``features``, phi_L = ``left_encoder``)."""

    def __init__(self, cfg: ICVFConfig, obs_dim: int, action_dim: int) -> None:
        if cfg.left_dim != cfg.z_dim:
            raise ValueError(f"icvf: left_dim={cfg.left_dim} must equal z_dim={cfg.z_dim} "
                             f"(phi_L(s) meets T's output); set both")
        super().__init__(cfg, obs_dim, action_dim)
        self.intention = IntentionMap(cfg.z_dim, cfg.t_hidden_dim, cfg.t_hidden_layers,
                                      cfg.ensemble)


def reached(next_obs: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
    """1[||s' - g|| < 1e-6] as [1, N, 1] (the reference's reward shape)."""
    return ((next_obs - goals).norm(dim=-1) < 1e-6).to(next_obs.dtype).view(1, -1, 1)


@register("icvf", ICVFConfig, "ICVF features under successor features "
          "(td_jepa_public's icvf agent)")
class ICVFAgent(LatentSFAgent):
    """ICVF's value loss on the SF base; T has its own Adam (and target)."""

    model_cls = ICVFModel
    cfg: ICVFConfig
    model: ICVFModel
    uses_future_states = True
    state_attributes = (*LatentSFAgent.state_attributes, "target_intention", "t_optimizer")

    def __init__(self, cfg: ICVFConfig, obs_dim: int, action_dim: int,
                 device: str | torch.device, seed: int) -> None:
        super().__init__(cfg, obs_dim, action_dim, device, seed)
        m = self.model
        self.target_intention = copy.deepcopy(m.intention).requires_grad_(False)
        t_params = [*m.intention.parameters()]
        if cfg.left_double_step:
            t_params += [*m.left_encoder.parameters()]
        self.t_optimizer = torch.optim.Adam(t_params, lr=cfg.lr_features)

    def representation_optimizers(self) -> list[torch.optim.Optimizer]:
        return [*super().representation_optimizers(), self.t_optimizer]

    def update_targets(self) -> None:
        super().update_targets()
        polyak_update_(self.target_intention, self.model.intention, self.cfg.features_tau)

    def value(self, obs: torch.Tensor, goals: torch.Tensor, intentions: torch.Tensor,
              target: bool = False) -> torch.Tensor:
        """V_k(s, g, z) = <T_k(phi_L(s), psi(z)), psi(g)>: [N, o] x 3 -> [k, N, 1]."""
        m = self.model
        left, t, psi = ((self.target_left, self.target_intention, self.target_features)
                        if target else (m.left_encoder, m.intention, m.features))
        return (t(left(obs), psi(intentions)) * psi(goals)).sum(-1, keepdim=True)

    def _random_next_states(self, next_obs: torch.Tensor, goals: torch.Tensor) -> torch.Tensor:
        """Each row of ``goals`` [N, o] replaced with prob. ``prob_random_goal`` by a permuted
        s' (the reference's ``_mix_goals``: randperm, then rand)."""
        n, gen = next_obs.shape[0], self.generator
        perm = torch.randperm(n, generator=gen, device=next_obs.device)
        mask = torch.rand(n, 1, generator=gen, device=next_obs.device) < self.cfg.prob_random_goal
        return torch.where(mask, next_obs[perm], goals)

    @torch.no_grad()
    def sample_goals(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """(goals g, intentions z) [N, o] each, in the reference's draw order."""
        cfg, gen, n = self.cfg, self.generator, len(batch)
        future = self.future_obs(batch)  # N x o
        intentions = future[torch.randperm(n, generator=gen, device=future.device)]
        if cfg.prob_random_goal > 0:
            future = self._random_next_states(batch.next_obs, future)
            intentions = self._random_next_states(batch.next_obs, intentions)
        if cfg.prob_same_goal > 0:
            same = torch.rand(n, 1, generator=gen, device=future.device) < cfg.prob_same_goal
            future = torch.where(same, intentions, future)
        return future, intentions

    def feature_loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """mean of w * (r_g + gamma m Vbar(s', g, z) - V(s, g, z))^2, w = expectile if adv >= 0
        else 1 - expectile (reference ``feature_loss``)."""
        cfg = self.cfg
        goals, intentions = self.sample_goals(batch)
        reward_g = reached(batch.next_obs, goals) - 1.0  # 1 x N x 1
        reward_z = reached(batch.next_obs, intentions) - 1.0
        mask = -reward_z  # the reference masks both targets with the intention's success
        with torch.no_grad():
            q_gz = reward_g + cfg.gamma * mask * self.value(batch.next_obs, goals, intentions,
                                                            target=True)  # k x N x 1
            next_v_zz = self.value(batch.next_obs, intentions, intentions,
                                   target=True).min(0, keepdim=True).values  # 1 x N x 1
            q_zz = reward_z + cfg.gamma * mask * next_v_zz
            adv = q_zz - self.value(batch.obs, intentions, intentions).mean(0)  # 1 x N x 1
        v_gz = self.value(batch.obs, goals, intentions)  # k x N x 1
        weight = torch.where(adv >= 0, cfg.expectile, 1.0 - cfg.expectile)
        loss = (weight * (q_gz - v_gz).pow(2)).mean()
        return loss, {"value_loss": loss, "v_mean": v_gz.detach().mean(),
                      "adv_mean": adv.mean(), "accept_prob": (adv >= 0).float().mean()}
