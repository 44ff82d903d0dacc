"""FB: forward-backward representations (Touati & Ollivier 2021; Touati et al. 2023).

The whole method in one file: :class:`FBConfig` (zero-shot-rl's defaults, the code the BREEZE
paper ran), :class:`FBModel` (what an evaluated checkpoint needs: F, B, actor; z inference and
acting) and :class:`FBAgent` (targets, optimizers, the update). The loss terms are pure functions
in ``zsrl_bench.agents.losses``; the networks in ``zsrl_bench.nets``.

One update: z sampling -> F/B step on L_FB + L_ortho [+ L_Q] [+ a subclass's extra term] ->
actor step -> Polyak targets. VCFB and MCFB (``algorithms/conservative_fb.py``) add their penalty
through :meth:`FBAgent.extra_fb_loss`. Formulas and deviations: ``docs/methods/fb.md``.

Shape letters: N = batch, k = F heads, o = obs dim, a = action dim, d = z dim.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from zsrl_bench.agents import losses
from zsrl_bench.agents.actor import deterministic_actor_step, policy_q
from zsrl_bench.agents.launcher_defaults import maze_launcher_defaults
from zsrl_bench.agents.protocol import Agent, MemoryCost, MethodConfig, successor_diagnostics
from zsrl_bench.agents.registry import register
from zsrl_bench.data.batch import Batch
from zsrl_bench.nets.forward_backward import (
    ActorNet,
    ForwardNet,
    StateEmbedding,
    fb_shaped_presets,
    layout,
)
from zsrl_bench.nets.layers import clamp_grads_, polyak_update_, sqrt_d_normalize


@dataclass
class FBConfig(MethodConfig):
    """FB hyperparameters. Defaults: zero-shot-rl's ``agents/fb/config.yaml`` (the paper's runs)."""
    MEMORY: ClassVar[MemoryCost] = MemoryCost(0.8)  # peak RSS 766 MiB

    z_dim: int = 50  # dimension d of z and of the F / B outputs
    # widths of F's preprocessors phi(s,a) and phi(s,z); the last one is the embedding size
    f_preprocessor_dims: tuple[int, ...] = (1024, 1024, 512)
    f_hidden_dim: int = 1024  # hidden width of each F head
    f_heads: int = 2  # number of F heads; targets and actor use their minimum
    b_hidden_dim: int = 256  # hidden width of B
    b_normalize: bool = True  # rescale B(s) to norm sqrt(d)
    actor_preprocessor_dims: tuple[int, ...] = (1024, 1024, 512)  # actor's phi(s), phi(s,z)
    actor_hidden_dim: int = 1024  # hidden width of the actor's trunk
    # network layout (normalisation placement, depth of F heads / B / actor trunk, init):
    # "zero_shot_rl" (the code the paper ran) or "controllable_agent"
    # (zsrl_bench.nets.forward_backward.LAYOUTS)
    arch: str = "zero_shot_rl"
    lr_f: float = 1e-4  # Adam learning rate of F
    lr_b: float = 1e-4  # Adam learning rate of B
    lr_actor: float = 1e-4  # Adam learning rate of the actor
    gamma: float = 0.98  # discount of the successor measure
    tau: float = 0.01  # Polyak rate of the target F and B, applied after every update
    ortho_coef: float = 1.0  # weight of the orthonormality loss on B
    z_mix_ratio: float = 0.5  # prob. a sampled z is replaced by sqrt(d)*normalize(B(s_perm))
    use_next_obs_for_z_mix: bool = False  # embed next states s' (not s) for the z mix
    actor_noise_std: float = 0.2  # std of the Gaussian noise on the actor's mean
    actor_noise_clip: float = 0.3  # the noise is clamped to +-clip before the action clamp
    q_loss: bool = False  # add the Q-loss on F^T z with the implicit reward of z
    q_loss_coef: float = 0.01  # weight of the Q-loss
    grad_clamp: float = 1.0  # element-wise gradient clamp to +-value (0 disables)

    # small nets for demos and laptop runs ("demo"), smallest for smoke tests ("tiny")
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = fb_shaped_presets("f", "b_hidden_dim")

    @classmethod
    def for_run(cls, domain: str, dataset: str, regime: str) -> dict[str, Any]:
        """Per-run defaults: the maze's gamma 0.99 and z_dim 100, as zero-shot-rl's launcher
        (``main_exorl.py``'s point_mass_maze branch) passes them; nothing elsewhere."""
        return maze_launcher_defaults(domain)


class FBModel(nn.Module):
    """Inference-only FB: what an evaluated checkpoint needs (no optimizer, no targets)."""

    def __init__(self, cfg: FBConfig, obs_dim: int, action_dim: int) -> None:
        super().__init__()
        self.z_dim = cfg.z_dim
        arch = layout(cfg.arch)
        self.forward_net = ForwardNet(obs_dim, action_dim, cfg.z_dim, cfg.f_hidden_dim,
                                      cfg.f_preprocessor_dims, cfg.f_heads, arch=arch)
        self.backward_net = StateEmbedding.from_layout(obs_dim, cfg.z_dim, cfg.b_hidden_dim, arch,
                                                    cfg.b_normalize)
        self.actor = ActorNet(obs_dim, action_dim, cfg.z_dim, cfg.actor_hidden_dim,
                              cfg.actor_preprocessor_dims, arch=arch)

    @torch.no_grad()
    def infer_z_from_rewards(self, next_obs: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
        """z = sqrt(d) * normalize(mean_i r_i B(s'_i)): next_obs [n, o], rewards [n] -> [d]."""
        b = self.backward_net(next_obs)  # n x d
        return sqrt_d_normalize((rewards.unsqueeze(-1) * b).mean(0))

    @torch.no_grad()
    def infer_z_from_goal(self, goal_obs: torch.Tensor) -> torch.Tensor:
        """z = sqrt(d) * normalize(B(g)): goal_obs [o] -> [d]."""
        return sqrt_d_normalize(self.backward_net(goal_obs.unsqueeze(0))[0])

    @torch.no_grad()
    def act(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Mean (noise-free) action: obs [E, o], z [E, d] -> [E, a]."""
        return self.actor(obs, z)

    @torch.no_grad()
    def m_values(self, obs: torch.Tensor, action: torch.Tensor, future_obs: torch.Tensor,
                 z: torch.Tensor) -> torch.Tensor:
        """min_k F_k(s, a, z)^T B(s+): obs [n, o], action [n, a], future_obs [m, o], z [n, d]
        -> [n, m]."""
        f = self.forward_net(obs, action, z)  # k x n x d
        return losses.m_matrix(f, self.backward_net(future_obs)).min(0).values

    @torch.no_grad()
    def q_values(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """min_k F_k(s, pi(s, z), z)^T z with the mean action: obs [n, o], z [n, d] -> [n]."""
        return policy_q(self.forward_net, self.actor, obs, z)


@register("fb", FBConfig, "Forward-backward representations (Touati & Ollivier 2021)")
class FBAgent(Agent):
    """FB training agent: model, target F and B, Adam optimizers and a seeded generator.

    Every random draw inside :meth:`update` comes from ``self.generator`` (on ``device``) and the
    networks are initialised from ``seed`` without touching the global RNG, so two agents with the
    same seed stay bit-identical on CPU.

    Subclasses (VCFB, MCFB in ``algorithms/conservative_fb.py``) override :meth:`extra_fb_loss`;
    with the default (no extra term) this is plain FB.
    """

    def __init__(self, cfg: FBConfig, obs_dim: int, action_dim: int,
                 device: str | torch.device, seed: int) -> None:
        super().__init__(cfg, obs_dim, action_dim, device, seed)
        self.build_model(lambda: FBModel(cfg, obs_dim, action_dim))
        self.target_forward = copy.deepcopy(self.model.forward_net).requires_grad_(False)
        self.target_backward = copy.deepcopy(self.model.backward_net).requires_grad_(False)
        self.fb_optimizer = torch.optim.Adam(
            [{"params": self.model.forward_net.parameters(), "lr": cfg.lr_f},
             {"params": self.model.backward_net.parameters(), "lr": cfg.lr_b}], foreach=True)
        self.actor_optimizer = torch.optim.Adam(self.model.actor.parameters(), lr=cfg.lr_actor,
                                                foreach=True)

    def _sample_z(self, batch: Batch) -> torch.Tensor:
        """Training z's [N, d]: Gaussian on the sphere, mixed with B of permuted batch states."""
        mix_obs = batch.next_obs if self.cfg.use_next_obs_for_z_mix else batch.obs
        return losses.sample_z(len(batch), self.z_dim, self.generator, mix_obs=mix_obs,
                               embed=self.model.backward_net, mix_ratio=self.cfg.z_mix_ratio)

    def extra_fb_loss(self, batch: Batch, z: torch.Tensor, f: torch.Tensor, b: torch.Tensor,
                      m_mat: torch.Tensor) -> tuple[torch.Tensor | None, dict[str, torch.Tensor]]:
        """Hook: a term added to the F/B loss, and its metrics. FB adds nothing.

        batch: the update's batch; z [N, d]; f = F(s, a, z) [k, N, d]; b = B(s') [N, d];
        m_mat = F(s, a, z)^T B(s') [k, N, N]. f, b and m_mat carry gradients. Runs before the
        F/B optimizer step, so it may step its own parameters (VCFB/MCFB's alpha) first.
        """
        return None, {}

    def _update_fb(self, batch: Batch, z: torch.Tensor) -> dict[str, torch.Tensor]:
        """One F/B step on L_FB + ortho_coef * L_ortho [+ q_loss_coef * L_Q] [+ extra term]."""
        cfg, m = self.cfg, self.model
        with torch.no_grad():
            next_action = m.actor.sample(batch.next_obs, z, cfg.actor_noise_std,
                                         cfg.actor_noise_clip, self.generator)
            target_f = self.target_forward(batch.next_obs, next_action, z)  # k x N x d
            target_b = self.target_backward(batch.next_obs)  # N x d
            target_m = losses.m_matrix(target_f, target_b).min(0).values  # N x N

        f = m.forward_net(batch.obs, batch.action, z)  # k x N x d
        b = m.backward_net(batch.next_obs)  # N x d
        m_mat = losses.m_matrix(f, b)  # k x N x N
        loss_fb = losses.fb_loss(m_mat, target_m, cfg.gamma)
        loss_ortho = losses.orthonormality_loss(b)
        total = loss_fb + cfg.ortho_coef * loss_ortho
        q = losses.q_from_f(f, z)  # k x N
        metrics = {"fb_loss": loss_fb, "ortho_loss": loss_ortho}
        if cfg.q_loss:
            with torch.no_grad():
                next_q = losses.q_from_f(target_f, z).min(0).values  # N
                target_q = losses.implicit_reward(b.detach(), z) + cfg.gamma * next_q
            loss_q = losses.q_loss(q, target_q)
            total = total + cfg.q_loss_coef * loss_q
            metrics["q_loss"] = loss_q
        extra, extra_metrics = self.extra_fb_loss(batch, z, f, b, m_mat)
        if extra is not None:
            total = total + extra
        metrics.update(extra_metrics)

        self.fb_optimizer.zero_grad(set_to_none=True)
        total.backward()
        clamp_grads_(list(m.forward_net.parameters()) + list(m.backward_net.parameters()),
                     cfg.grad_clamp)
        self.fb_optimizer.step()

        m_det = m_mat.detach()
        metrics.update({
            "M_diag": losses.diag_mean(m_det).mean(),
            "M_offdiag": losses.offdiag_mean(m_det).mean(),
            "target_M": target_m.mean(),
            "B_norm": b.detach().norm(dim=-1).mean(),
            "Q_mean": q.detach().min(0).values.mean(),
        })
        return metrics

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """z sampling -> F/B step -> actor step -> Polyak targets. Metrics are 0-dim, detached."""
        cfg, m = self.cfg, self.model
        z = self._sample_z(batch)
        metrics = self._update_fb(batch, z)
        # each step's metrics go to a local first: a call left on the stack across the step's
        # graph breaks would make compile_update retrace every update (docs/benchmarks.md)
        actor_metrics = deterministic_actor_step(m.actor, m.forward_net, self.actor_optimizer,
                                                 batch.obs, z, cfg.actor_noise_std,
                                                 cfg.actor_noise_clip, self.generator,
                                                 cfg.grad_clamp)
        metrics.update(actor_metrics)
        polyak_update_(self.target_forward, self.model.forward_net, self.cfg.tau)
        polyak_update_(self.target_backward, self.model.backward_net, self.cfg.tau)
        return {key: value.detach() for key, value in metrics.items()}

    @torch.no_grad()
    def value_diagnostics(self, start_obs: torch.Tensor, start_action: torch.Tensor,
                          future_obs: torch.Tensor, state_obs: torch.Tensor,
                          z: torch.Tensor) -> dict[str, torch.Tensor]:
        """{"M": [n*m] min_k F_k(s0,a0,z)^T B(s+), "Q": [k] min_k F_k(s,pi(s,z),z)^T z}."""
        return successor_diagnostics(self.model, start_obs, start_action, future_obs, state_obs,
                                     z)

    state_attributes = ("model", "target_forward", "target_backward", "fb_optimizer",
                        "actor_optimizer")
