"""BYOL and BYOL-gamma features under successor features, as td_jepa_public runs them
(``metamotivo/agents/byol/``, launched by ``scripts/train/proprio/launch_sf_dmc.py --sf_agent
byol`` and ``--sf_agent byol-gamma``).

Features phi(s) [N, d] are trained by latent self-prediction: an ensemble of predictors
Pred_k(phi(s), a) [k, N, d] regresses phibar(target) (the target features), the target being
s' (BYOL) or a future state s_{t+k}, k ~ Geometric(1 - future) (BYOL-gamma), plus the
orthonormality regulariser on phi(s). The predictor sees no z and no bootstrap. Everything else
is the shared SF base (``algorithms/latent_successor_features.py``). Formulas, values and the
reference check: ``docs/methods/byol.md``.

Shape letters: N = batch, k = ensemble, o = obs dim, a = action dim, d = z dim.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch

from algorithms.latent_successor_features import LatentSFAgent, LatentSFConfig, LatentSFModel
from zsrl_bench.agents import losses
from zsrl_bench.agents.latent_family import latent_presets
from zsrl_bench.agents.registry import register
from zsrl_bench.data.batch import Batch
from zsrl_bench.nets.latent import ParallelPredictor


@dataclass
class BYOLConfig(LatentSFConfig):
    """``launch_sf_dmc.py``'s ``BASE_AGENT_CFG["byol"]`` over the SF base config."""

    lr_predictor: float = 1e-4
    ortho_coef: float = 0.1
    predictor_hidden_dim: int = 1024
    predictor_hidden_layers: int = 1
    multi_step: bool = False  # predict a future state (BYOL-gamma) instead of s'

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = latent_presets(
        left_dim="narrow", left_hidden_dim="narrow", features_hidden_dim="narrow",
        sf_hidden_dim="wide", actor_hidden_dim="wide", predictor_hidden_dim="wide")


@dataclass
class BYOLGammaConfig(BYOLConfig):
    """``BASE_AGENT_CFG["byol-gamma"]``: future-state targets with ``data.future`` 0.98."""

    multi_step: bool = True
    future: float = 0.98


class BYOLModel(LatentSFModel):
    """The SF model with the latent predictor."""

    def __init__(self, cfg: BYOLConfig, obs_dim: int, action_dim: int) -> None:
        super().__init__(cfg, obs_dim, action_dim)
        self.predictor = ParallelPredictor(cfg.z_dim, action_dim, cfg.z_dim,
                                           cfg.predictor_hidden_dim,
                                           cfg.predictor_hidden_layers, cfg.ensemble)


@register("byol", BYOLConfig, "BYOL features under successor features "
          "(td_jepa_public's byol agent)")
class BYOLAgent(LatentSFAgent):
    """BYOL's feature loss on the SF base; the predictor has its own Adam."""

    model_cls = BYOLModel
    cfg: BYOLConfig
    model: BYOLModel
    state_attributes = (*LatentSFAgent.state_attributes, "predictor_optimizer")

    def __init__(self, cfg: BYOLConfig, obs_dim: int, action_dim: int,
                 device: str | torch.device, seed: int) -> None:
        super().__init__(cfg, obs_dim, action_dim, device, seed)
        self.predictor_optimizer = torch.optim.Adam(self.model.predictor.parameters(),
                                                    lr=cfg.lr_predictor)
        self.uses_future_states = cfg.multi_step

    def representation_optimizers(self) -> list[torch.optim.Optimizer]:
        return [self.predictor_optimizer, *super().representation_optimizers()]

    def feature_loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """mean_{k, i} ||Pred_k(phi(s_i), a_i) - phibar(target_i)||^2 + c * Orth(phi(s))."""
        m = self.model
        with torch.no_grad():
            target_obs = self.future_obs(batch) if self.cfg.multi_step else batch.next_obs
            target = self.target_features(target_obs)  # N x d
        phi = m.features(batch.obs)  # N x d
        sp = (m.predictor(phi, batch.action) - target).pow(2).sum(-1).mean()
        orth, _, _ = losses.latent_orthonormality_loss(phi)
        loss = sp + self.cfg.ortho_coef * orth
        return loss, {"sp_loss": sp, "orth_loss": orth, "feature_loss": loss}


@register("byol_gamma", BYOLGammaConfig, "BYOL-gamma: BYOL on future states under successor "
          "features (td_jepa_public's byol agent, multi_step)")
class BYOLGammaAgent(BYOLAgent):
    """BYOL with future-state targets (``multi_step=True``); the same code."""

    cfg: BYOLGammaConfig
