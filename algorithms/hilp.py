"""HILP: Hilbert foundation policies (Park, Kreiman & Levine 2024), successor-feature variant.

phi: S -> R^d is trained so that -||phi(s) - phi(g)|| is the goal-conditioned value of reaching g
(temporal distance), by expectile regression with two phi nets and their targets, goals being
future states of the same episode (or random dataset states). The centred features
phi~ = phi_1 - running mean are the cumulant of successor features psi(s, a, z), trained with a
TD3 actor as in SF-LAP (shared base: ``algorithms/successor_features.py``). z for a task is
lstsq(phi~(s'), r), sqrt(d)-normalised.

Goals need the episode structure: the trainer passes its ``OfflineDataset`` through
:meth:`HILPAgent.prepare` before training. The per-domain settings (gamma_h, q_loss) come
from :meth:`HILPConfig.for_run`. Formulas and deviations: ``docs/methods/hilp.md``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from algorithms.successor_features import SFAgentBase, SFConfig, SFModel
from zsrl_bench.agents.future_states import EpisodeRows
from zsrl_bench.agents.protocol import MemoryCost, TransitionData, build_seeded
from zsrl_bench.agents.ranges import BELOW_ONE, DISCOUNT, PROBABILITY, RATE, Range
from zsrl_bench.agents.registry import register
from zsrl_bench.data.batch import Batch
from zsrl_bench.nets.layers import mlp, orthogonal_init_, polyak_update_


def hilp_value(phi_s: torch.Tensor, phi_g: torch.Tensor) -> torch.Tensor:
    """V(s, g) = -sqrt(max(||phi(s) - phi(g)||^2, 1e-6)): [..., d], [..., d] -> [...]."""
    return -(phi_s - phi_g).pow(2).sum(-1).clamp_min(1e-6).sqrt()


def hilp_value_loss(v: torch.Tensor, target_next_v: torch.Tensor, target_v: torch.Tensor,
                    reward: torch.Tensor, mask: torch.Tensor, gamma: float, expectile: float
                    ) -> tuple[torch.Tensor, torch.Tensor]:
    """HILP's expectile value loss, summed over the phi nets.

    v [k, N]: V_k(s, g) (online); target_next_v [k, N]: Vbar_k(s', g); target_v [k, N]:
    Vbar_k(s, g); reward, mask [N]. With q = r + gamma m min_k Vbar_k(s', g) and
    adv = q - mean_k Vbar_k(s, g), the weight is w = expectile if adv >= 0 else 1 - expectile and
    L = sum_k mean_i w_i (r_i + gamma m_i Vbar_k(s'_i, g_i) - V_k(s_i, g_i))^2.
    Returns (L, adv [N]).
    """
    q = reward + gamma * mask * target_next_v.min(0).values  # N
    adv = q - target_v.mean(0)  # N
    q_k = reward + gamma * mask * target_next_v  # k x N
    weight = torch.where(adv >= 0, expectile, 1.0 - expectile)  # N
    return (weight * (q_k - v).pow(2)).mean(-1).sum(), adv


@dataclass
class HILPConfig(SFConfig):
    """HILP hyperparameters. Defaults: the HILP ExORL code (SF agent, feature_learner=hilp).

    ``hilp_gamma`` and ``q_loss`` are per domain (:attr:`DOMAIN_DEFAULTS`, applied by the trainer
    for the run's domain before presets and ``agent.*`` overrides); the field defaults are the
    values of every domain but walker.
    """
    MEMORY: ClassVar[MemoryCost] = MemoryCost(0.7)

    psi_preprocessor_dims: tuple[int, ...] = (1024, 512)  # controllable_agent's preprocessors
    actor_preprocessor_dims: tuple[int, ...] = (1024, 512)
    arch: str = "controllable_agent"  # HILP's fb_modules.py is controllable_agent's layout
    lr_features: float = 5e-4  # Adam learning rate of both phi nets (5 x lr)
    batch_size: int = 1024  # transitions per update
    grad_clamp: float = 0.0  # HILP clamps no gradients
    q_loss: bool = True  # psi loss on Q only (quadruped, jaco); walker: False (every dim)
    phi_hidden_dim: int = 512  # hidden width of each phi net (Linear-LN-Tanh, Linear-ReLU)
    hilp_gamma: float = 0.98  # gamma_h of the goal-conditioned value (walker 0.96)
    expectile: float = 0.5  # expectile tau of the value regression (0.5: plain regression)
    phi_tau: float = 0.005  # Polyak rate of the two target phi nets
    goal_future: float = 0.99  # goal offset from s' ~ Geometric(1 - goal_future) - 1
    p_random_goal: float = 0.375  # prob. the goal is a uniformly random dataset state instead
    feature_type: str = "state"  # cumulant: "state" phi~(s') or "diff" phi~(s') - phi~(s)
    feature_mean_momentum: float = 0.995  # running mean <- m * mean + (1 - m) * mean_i phi_1(s_i)
    # target phi's Polyak step towards phi after its optimizer step (a switch); False: towards
    # the pre-step phi, as the HILP code (soft update inside the loss's forward pass)
    phi_target_after_step: bool = False
    # target phi's start as copies of phi (a switch); False: independently initialised, as the
    # HILP code (it re-applies weight_init to every Linear after copying)
    phi_target_copy_init: bool = False

    # seohongpark/HILP url_benchmark/train_offline.py: eval() calls _init_eval_meta, which
    # samples num_inference_steps transitions from the replay buffer, at every evaluation
    REDRAW_REWARD_SET: ClassVar[bool] = True
    RANGES: ClassVar[dict[str, Range]] = {
        "hilp_gamma": DISCOUNT, "phi_tau": RATE, "feature_mean_momentum": PROBABILITY,
        "p_random_goal": PROBABILITY, "goal_future": BELOW_ONE}
    DOMAIN_DEFAULTS: ClassVar[dict[str, dict[str, Any]]] = {
        "walker": {"hilp_gamma": 0.96, "q_loss": False},
        "quadruped": {"hilp_gamma": 0.98, "q_loss": True},
        "jaco": {"hilp_gamma": 0.98, "q_loss": True},
    }

    @classmethod
    def for_run(cls, domain: str, dataset: str, regime: str) -> dict[str, Any]:
        """Per-run defaults the trainer layers under presets and overrides: the domain's row."""
        return dict(cls.DOMAIN_DEFAULTS.get(domain, {}))


class HILPFeatures(nn.Module):
    """The two phi nets and the running mean of phi_1; forward gives the centred features.

    phi_k: Linear(o, h)-LayerNorm-Tanh-Linear(h, h)-ReLU-Linear(h, d), no normalisation.
    forward: obs [N, o] -> phi_1(s) - running mean [N, d].
    """

    def __init__(self, obs_dim: int, z_dim: int, hidden_dim: int) -> None:
        super().__init__()
        self.phi = nn.ModuleList(
            [mlp(obs_dim, [hidden_dim, hidden_dim], z_dim, layernorm_tanh_first=True)
             for _ in range(2)])
        orthogonal_init_(self)
        self.register_buffer("running_mean", torch.zeros(z_dim))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.phi[0](obs) - self.running_mean


class HILPModel(SFModel):
    """Inference-only HILP: :class:`HILPFeatures` (cumulant phi~), psi, actor."""

    features: HILPFeatures

    def __init__(self, cfg: HILPConfig, obs_dim: int, action_dim: int) -> None:
        super().__init__(cfg, obs_dim, action_dim)
        self.features = HILPFeatures(obs_dim, cfg.z_dim, cfg.phi_hidden_dim)


# records from before reward_set_redraw existed drew HILP's reward set once per run
@register("hilp", HILPConfig, "Hilbert foundation policies, SF variant (Park et al. 2024)",
          legacy_train={"reward_set_redraw": False})
class HILPAgent(SFAgentBase):
    """HILP training agent: the shared SF update with the temporal-distance feature loss."""

    state_attributes = (*SFAgentBase.state_attributes, "target_phi")

    model_cls = HILPModel
    cfg: HILPConfig
    model: HILPModel

    def __init__(self, cfg: HILPConfig, obs_dim: int, action_dim: int,
                 device: str | torch.device, seed: int) -> None:
        if cfg.feature_type not in ("state", "diff"):
            raise ValueError(f"feature_type={cfg.feature_type!r}: expected 'state' or 'diff'")
        if not 0.0 <= cfg.goal_future < 1.0:
            raise ValueError(f"goal_future={cfg.goal_future}: must be in [0, 1)")
        super().__init__(cfg, obs_dim, action_dim, device, seed)
        phi = self.model.features.phi
        if cfg.phi_target_copy_init:
            self.target_phi = copy.deepcopy(phi)
        else:  # initialised on the CPU from the CPU generator, as the other networks: the same
            # weights on every device, the CUDA generators untouched
            self.target_phi = build_seeded(seed + 3_000_017, lambda: orthogonal_init_(
                copy.deepcopy(phi).cpu())).to(self.device)
        self.target_phi.requires_grad_(False)
        self._episodes: EpisodeRows | None = None  # the dataset's rows, for goals

    def prepare(self, dataset: TransitionData) -> None:
        """Keep the dataset's rows for goal sampling (:class:`EpisodeRows`)."""
        self._episodes = EpisodeRows(dataset, self.device)

    def cumulant(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """phi~(s') ("state") or phi~(s') - phi~(s) ("diff"): [N, o], [N, o] -> [N, d]."""
        if self.cfg.feature_type == "diff":
            n = obs.shape[0]
            both = self.model.features(torch.cat([next_obs, obs]))  # 2N x d
            return both[:n] - both[n:]
        return self.model.features(next_obs)

    # Eager under compile_update: floor(log U / log gamma) of a compiled graph may round a
    # value at an integer the other way, moving a goal by one row; eager code draws the same
    # goals in both modes.
    @torch.compiler.disable
    def sample_goals(self, batch: Batch) -> torch.Tensor:
        """Goals [N, o]: s_{t+k}, k ~ Geometric(1 - goal_future) >= 1 (k = 1 is s'), clipped to
        the episode; with prob. p_random_goal the next state of a uniform dataset transition.

        Only next-state rows of the dataset's transitions are goals: the future row is rounded
        down to the nearest one (which is at least the batch's own s'), so a subsampled dataset
        never uses states outside its subsample. No Python loop, no host sync.
        """
        if self._episodes is None:
            raise RuntimeError("HILP samples goals from the dataset's episodes: call "
                               "agent.prepare(dataset) before update (the trainer does)")
        n, gen, dev = len(batch), self.generator, self.device
        episodes = self._episodes
        future = episodes.future_rows(batch.index, self.cfg.goal_future, gen)  # N
        random_rows = episodes.rows[torch.randint(len(episodes.rows), (n,), generator=gen,
                                                  device=dev)]  # N
        use_random = torch.rand(n, generator=gen, device=dev) < self.cfg.p_random_goal
        return episodes.observations[torch.where(use_random, random_rows, future)]

    def feature_loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """Expectile value loss of V_k(s, g) = -||phi_k(s) - phi_k(g)|| on future-state goals
        (loss and metrics; :meth:`feature_step` does the rest)."""
        loss, metrics, _ = self._value_loss(batch)
        return loss, metrics

    def _value_loss(self, batch: Batch
                    ) -> tuple[torch.Tensor, dict[str, torch.Tensor], torch.Tensor]:
        """(loss, metrics, batch mean of phi_1(s) [d] before the step, for the running mean)."""
        cfg, n = self.cfg, len(batch)
        goals = self.sample_goals(batch)  # N x o
        reached = ((batch.obs - goals).norm(dim=-1) < 1e-6).float()  # N
        reward, mask = reached - 1.0, 1.0 - reached
        with torch.no_grad():
            target_v_next, target_v = [], []
            for net in self.target_phi:
                out = net(torch.cat([batch.next_obs, batch.obs, goals]))  # 3N x d
                target_v_next.append(hilp_value(out[:n], out[2 * n:]))
                target_v.append(hilp_value(out[n:2 * n], out[2 * n:]))
        outs = [net(torch.cat([batch.obs, goals])) for net in self.model.features.phi]  # 2N x d
        v_all = torch.stack([hilp_value(out[:n], out[n:]) for out in outs])  # 2 x N
        loss, adv = hilp_value_loss(v_all, torch.stack(target_v_next), torch.stack(target_v),
                                    reward, mask, cfg.hilp_gamma, cfg.expectile)
        metrics = {"hilp_v_mean": v_all.detach().mean(), "hilp_adv_mean": adv.mean(),
                   "hilp_accept_prob": (adv >= 0).float().mean()}
        return loss, metrics, outs[0][:n].detach().mean(0)

    def feature_step(self, batch: Batch) -> dict[str, torch.Tensor]:
        """HILP's whole phi update, in the HILP code's order: the value loss; target phi's <-
        Polyak(phi_tau) towards phi before its step (after it with ``phi_target_after_step``);
        the optimizer step; the running mean <- momentum update with the pre-step batch mean of
        phi_1(s)."""
        cfg = self.cfg
        loss, metrics, phi1_mean = self._value_loss(batch)
        if not cfg.phi_target_after_step:
            polyak_update_(self.target_phi, self.model.features.phi, cfg.phi_tau)
        self._step_features(loss)
        if cfg.phi_target_after_step:
            polyak_update_(self.target_phi, self.model.features.phi, cfg.phi_tau)
        mean = self.model.features.running_mean
        m = cfg.feature_mean_momentum
        mean.mul_(m).add_(phi1_mean, alpha=1.0 - m)
        return {"feature_loss": loss, **metrics}
