"""The forward-backward agent machinery shared by FB, VCFB and MCFB.

- :class:`FBConfig`, :class:`FBModel`, :class:`FBAgentBase`: FB's config, inference model and
  training agent. A subclass changes the F/B loss through one hook,
  :meth:`FBAgentBase.extra_fb_loss` (a term added to L_FB + L_ortho), and adds its own state
  through ``state_dict`` overrides.
- :class:`ConservativeFBConfig`, :class:`ConservativeFBAgent`: the conservative FB family (Jeen et
  al. 2023): the 12 action samples per state, the Lagrange-tuned weight alpha, and the penalty
  hook that VCFB (on Q) and MCFB (on M) fill in.

The registered methods live in ``algorithms/fb.py``, ``algorithms/vcfb.py``, ``algorithms/mcfb.py``.
Formulas: ``docs/methods/{fb,vcfb,mcfb}.md``. Shape letters: N = batch, k = F heads, S = action
samples per state, o = obs dim, a = action dim, d = z dim.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from zsrl_bench import fb_losses
from zsrl_bench.agent import Agent
from zsrl_bench.batch import Batch
from zsrl_bench.networks import (
    ActorNet,
    BackwardNet,
    ForwardNet,
    layout,
    polyak_update_,
    sqrt_d_normalize,
)


def clamp_grads_(params: list[nn.Parameter], value: float) -> None:
    """Element-wise gradient clamp to +-value (zero-shot-rl), fused; value <= 0 disables it."""
    grads = [p.grad for p in params if p.grad is not None]
    if value > 0 and grads:
        torch._foreach_clamp_min_(grads, -value)
        torch._foreach_clamp_max_(grads, value)


@dataclass
class FBConfig:
    """FB hyperparameters. Defaults are the paper settings (zero-shot-rl / BREEZE baselines)."""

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
    # "zero_shot_rl" (the code the paper ran) or "controllable_agent" (networks.LAYOUTS)
    arch: str = "zero_shot_rl"
    lr_f: float = 1e-4  # Adam learning rate of F
    lr_b: float = 1e-4  # Adam learning rate of B
    lr_actor: float = 1e-4  # Adam learning rate of the actor
    gamma: float = 0.98  # discount of the successor measure
    batch_size: int = 512  # transitions per update (read by the trainer)
    tau: float = 0.01  # Polyak rate of the target F and B, applied after every update
    ortho_coef: float = 1.0  # weight of the orthonormality loss on B
    z_mix_ratio: float = 0.5  # prob. a sampled z is replaced by sqrt(d)*normalize(B(s_perm))
    use_next_obs_for_z_mix: bool = False  # embed next states s' (not s) for the z mix
    actor_noise_std: float = 0.2  # std of the Gaussian noise on the actor's mean
    actor_noise_clip: float = 0.3  # the noise is clamped to +-clip before the action clamp
    q_loss: bool = False  # add the Q-loss on F^T z with the implicit reward of z
    q_loss_coef: float = 0.01  # weight of the Q-loss
    grad_clamp: float = 1.0  # element-wise gradient clamp to +-value (0 disables)

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        # small nets for demos and laptop runs; same losses and rates
        "demo": {
            "f_preprocessor_dims": (256, 128),
            "f_hidden_dim": 256,
            "b_hidden_dim": 128,
            "actor_preprocessor_dims": (256, 128),
            "actor_hidden_dim": 256,
            "batch_size": 256,
        },
        # smallest nets, for smoke tests of the trainer and CLI on CPU
        "tiny": {
            "z_dim": 8,
            "f_preprocessor_dims": (32, 16),
            "f_hidden_dim": 32,
            "b_hidden_dim": 32,
            "actor_preprocessor_dims": (32, 16),
            "actor_hidden_dim": 32,
            "batch_size": 32,
        },
    }


class FBModel(nn.Module):
    """Inference-only FB: what an evaluated checkpoint needs (no optimizer, no targets)."""

    def __init__(self, cfg: FBConfig, obs_dim: int, action_dim: int) -> None:
        super().__init__()
        self.z_dim = cfg.z_dim
        arch = layout(cfg.arch)
        self.forward_net = ForwardNet(obs_dim, action_dim, cfg.z_dim, cfg.f_hidden_dim,
                                      cfg.f_preprocessor_dims, cfg.f_heads, arch=arch)
        self.backward_net = BackwardNet.from_layout(obs_dim, cfg.z_dim, cfg.b_hidden_dim, arch,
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
        return fb_losses.m_matrix(f, self.backward_net(future_obs)).min(0).values

    @torch.no_grad()
    def q_values(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """min_k F_k(s, pi(s, z), z)^T z with the mean action: obs [n, o], z [n, d] -> [n]."""
        f = self.forward_net(obs, self.actor(obs, z), z)  # k x n x d
        return fb_losses.q_from_f(f, z).min(0).values


class FBAgentBase(Agent):
    """FB training agent: model, target F and B, Adam optimizers and a seeded generator.

    Every random draw inside :meth:`update` comes from ``self.generator`` (on ``device``) and the
    networks are initialised from ``seed`` without touching the global RNG, so two agents with the
    same seed stay bit-identical on CPU.

    Subclasses (VCFB, MCFB) override :meth:`extra_fb_loss`; with the default (no extra term) this
    is plain FB.
    """

    def __init__(self, cfg: FBConfig, obs_dim: int, action_dim: int,
                 device: str | torch.device, seed: int) -> None:
        self.cfg = cfg
        self.device = torch.device(device)
        self.z_dim = cfg.z_dim
        self.action_dim = action_dim
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            model = FBModel(cfg, obs_dim, action_dim)
        self.model = model.to(self.device)
        self.target_forward = copy.deepcopy(self.model.forward_net).requires_grad_(False)
        self.target_backward = copy.deepcopy(self.model.backward_net).requires_grad_(False)
        self.fb_optimizer = torch.optim.Adam(
            [{"params": self.model.forward_net.parameters(), "lr": cfg.lr_f},
             {"params": self.model.backward_net.parameters(), "lr": cfg.lr_b}], foreach=True)
        self.actor_optimizer = torch.optim.Adam(self.model.actor.parameters(), lr=cfg.lr_actor,
                                                foreach=True)
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)

    def _clamp_grads(self, params: list[nn.Parameter]) -> None:
        """Element-wise gradient clamp to +-cfg.grad_clamp (zero-shot-rl), fused."""
        clamp_grads_(params, self.cfg.grad_clamp)

    def _sample_z(self, batch: Batch) -> torch.Tensor:
        """Training z's [N, d]: Gaussian on the sphere, mixed with B of permuted batch states."""
        mix_obs = batch.next_obs if self.cfg.use_next_obs_for_z_mix else batch.obs
        return fb_losses.sample_z(len(batch), self.z_dim, self.generator, mix_obs=mix_obs,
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
            target_m = fb_losses.m_matrix(target_f, target_b).min(0).values  # N x N

        f = m.forward_net(batch.obs, batch.action, z)  # k x N x d
        b = m.backward_net(batch.next_obs)  # N x d
        m_mat = fb_losses.m_matrix(f, b)  # k x N x N
        loss_fb = fb_losses.fb_loss(m_mat, target_m, cfg.gamma)
        loss_ortho = fb_losses.orthonormality_loss(b)
        total = loss_fb + cfg.ortho_coef * loss_ortho
        q = fb_losses.q_from_f(f, z)  # k x N
        metrics = {"fb_loss": loss_fb, "ortho_loss": loss_ortho}
        if cfg.q_loss:
            with torch.no_grad():
                next_q = fb_losses.q_from_f(target_f, z).min(0).values  # N
                target_q = fb_losses.implicit_reward(b.detach(), z) + cfg.gamma * next_q
            loss_q = fb_losses.q_loss(q, target_q)
            total = total + cfg.q_loss_coef * loss_q
            metrics["q_loss"] = loss_q
        extra, extra_metrics = self.extra_fb_loss(batch, z, f, b, m_mat)
        if extra is not None:
            total = total + extra
        metrics.update(extra_metrics)

        self.fb_optimizer.zero_grad(set_to_none=True)
        total.backward()
        self._clamp_grads(list(m.forward_net.parameters()) + list(m.backward_net.parameters()))
        self.fb_optimizer.step()

        m_det = m_mat.detach()
        metrics.update({
            "M_diag": fb_losses.diag_mean(m_det).mean(),
            "M_offdiag": fb_losses.offdiag_mean(m_det).mean(),
            "target_M": target_m.mean(),
            "B_norm": b.detach().norm(dim=-1).mean(),
            "Q_mean": q.detach().min(0).values.mean(),
        })
        return metrics

    def _update_actor(self, obs: torch.Tensor, z: torch.Tensor) -> dict[str, torch.Tensor]:
        """One actor step on -mean_i min_k F_k(s, a~pi(s, z), z)^T z (noisy action, as the refs)."""
        cfg, actor = self.cfg, self.model.actor
        action = actor.sample(obs, z, cfg.actor_noise_std, cfg.actor_noise_clip, self.generator)
        f = self.model.forward_net(obs, action, z)  # k x N x d
        loss = -fb_losses.q_from_f(f, z).min(0).values.mean()
        self.actor_optimizer.zero_grad(set_to_none=True)
        params = list(actor.parameters())
        loss.backward(inputs=params)  # no weight gradients for F: only the actor steps here
        self._clamp_grads(params)
        self.actor_optimizer.step()
        return {"actor_loss": loss}

    def update(self, batch: Batch, step: int) -> dict[str, torch.Tensor]:
        """z sampling -> F/B step -> actor step -> Polyak targets. Metrics are 0-dim, detached."""
        z = self._sample_z(batch)
        metrics = self._update_fb(batch, z)
        metrics.update(self._update_actor(batch.obs, z))
        polyak_update_(self.target_forward, self.model.forward_net, self.cfg.tau)
        polyak_update_(self.target_backward, self.model.backward_net, self.cfg.tau)
        return {key: value.detach() for key, value in metrics.items()}

    @torch.no_grad()
    def value_diagnostics(self, start_obs: torch.Tensor, start_action: torch.Tensor,
                          future_obs: torch.Tensor, state_obs: torch.Tensor,
                          z: torch.Tensor) -> dict[str, torch.Tensor]:
        """{"M": [n*m] min_k F_k(s0,a0,z)^T B(s+), "Q": [k] min_k F_k(s,pi(s,z),z)^T z}.

        start_obs [n, o], start_action [n, a], future_obs [m, o], state_obs [k, o], z [d].
        """
        z_start = z.unsqueeze(0).expand(start_obs.shape[0], -1)  # n x d
        z_state = z.unsqueeze(0).expand(state_obs.shape[0], -1)  # k x d
        return {"M": self.model.m_values(start_obs, start_action, future_obs, z_start).reshape(-1),
                "Q": self.model.q_values(state_obs, z_state)}

    state_attributes = ("model", "target_forward", "target_backward", "fb_optimizer",
                        "actor_optimizer")


# ---------------------------------------------------------------- conservative FB (VCFB, MCFB)


@dataclass
class ConservativeFBConfig(FBConfig):
    """FB's fields plus the conservative penalty's. Defaults: zero-shot-rl's CFB settings."""

    lr_actor: float = 3e-5  # Adam learning rate of the actor (CFB: 3e-5, not FB's 1e-4)
    n_uniform_actions: int = 6  # actions per state drawn from U(-1, 1)^a at s
    # samples per state from pi(s, z) at s, from pi(s', z) evaluated at s', and repeats of the
    # dataset action (each of the three gets this many; 2 gives the references' 12 in total)
    n_policy_actions: int = 2
    lagrange: bool = True  # tune alpha by dual ascent towards target_penalty; else fixed alpha
    alpha: float = 0.01  # the fixed penalty weight when lagrange is False
    target_penalty: float = 50.0  # tau: the penalty level the Lagrange multiplier aims for
    lr_alpha: float = 1e-4  # Adam learning rate of log alpha (starts at 0, i.e. alpha = 1)
    alpha_max: float = 1e6  # alpha = clamp(exp(log alpha), 0, alpha_max)


class ConservativeFBAgent(FBAgentBase):
    """FB plus alpha * penalty on F evaluated at S = n_uniform + 3 * n_policy actions per state.

    Subclasses implement :meth:`penalty` from the sampled F's (VCFB: on Q = F^T z; MCFB: on
    M = F^T B(s')). Everything else (samples, alpha, its optimizer and checkpoint) is here.
    """

    cfg: ConservativeFBConfig

    def __init__(self, cfg: ConservativeFBConfig, obs_dim: int, action_dim: int,
                 device: str | torch.device, seed: int) -> None:
        super().__init__(cfg, obs_dim, action_dim, device, seed)
        self.log_alpha = torch.zeros((), device=self.device, requires_grad=True)
        self.alpha_optimizer = torch.optim.Adam([self.log_alpha], lr=cfg.lr_alpha)

    def sampled_forward(self, batch: Batch, z: torch.Tensor, f: torch.Tensor) -> torch.Tensor:
        """F at every action sample: [k, S, N, d], with gradients into F.

        Sample order along S: n_uniform uniform actions at s, n_policy pi(s, z) at s, n_policy
        pi(s', z) at s' (F(s', a', z)), then the dataset action's ``f`` [k, N, d] n_policy times.
        The sampled actions carry no gradient. All new samples go through F's layers at once:
        phi(s, a) and the heads on [(n_uniform + 2 n_policy) * N] rows, phi(s, z) (which does not
        depend on the action) once for s and once for s', repeated; the result equals
        ``forward_net(s, a, z)`` row by row.
        """
        cfg = self.cfg
        n, u, p = len(batch), cfg.n_uniform_actions, cfg.n_policy_actions
        with torch.no_grad():
            uniform = torch.rand(u * n, self.action_dim, generator=self.generator,
                                 device=self.device) * 2 - 1  # uN x a
            policy_obs = torch.cat([batch.obs.repeat(p, 1), batch.next_obs.repeat(p, 1)])  # 2pN x o
            policy = self.model.actor.sample(policy_obs, z.repeat(2 * p, 1), cfg.actor_noise_std,
                                             cfg.actor_noise_clip, self.generator)  # 2pN x a
        net = self.model.forward_net
        obs = torch.cat([batch.obs.repeat(u, 1), policy_obs])  # (u+2p)N x o
        h_sa = net.obs_action_embed(torch.cat([obs, torch.cat([uniform, policy])], dim=-1))
        # phi(s, z) does not depend on the action: embed s and s' once, repeat the embeddings
        h_sz = net.obs_z_embed(torch.cat([torch.cat([batch.obs, batch.next_obs]), z.repeat(2, 1)],
                                         dim=-1))  # 2N x embed
        h_sz = torch.cat([h_sz[:n].repeat(u + p, 1), h_sz[n:].repeat(p, 1)])  # (u+2p)N x embed
        sampled = net.heads(torch.cat([h_sa, h_sz], dim=-1))  # k x (u+2p)N x d
        sampled = sampled.view(f.shape[0], u + 2 * p, n, -1)  # k x (u+2p) x N x d
        dataset = f.unsqueeze(1).expand(-1, p, -1, -1)  # k x p x N x d
        return torch.cat([sampled, dataset], dim=1)  # k x S x N x d

    def penalty(self, batch: Batch, z: torch.Tensor, f_samples: torch.Tensor, f: torch.Tensor,
                b: torch.Tensor, m_mat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The conservative penalty (scalar, with gradient) and the mean sampled value (metric).

        f_samples [k, S, N, d]; f [k, N, d]; b = B(s') [N, d]; m_mat [k, N, N].
        """
        raise NotImplementedError

    def _alpha(self) -> torch.Tensor:
        return self.log_alpha.exp().clamp(0.0, self.cfg.alpha_max)

    def extra_fb_loss(self, batch: Batch, z: torch.Tensor, f: torch.Tensor, b: torch.Tensor,
                      m_mat: torch.Tensor) -> tuple[torch.Tensor | None, dict[str, torch.Tensor]]:
        """alpha * penalty; with ``lagrange`` one Adam step on log alpha first (as zero-shot-rl)."""
        penalty, sampled_mean = self.penalty(batch, z, self.sampled_forward(batch, z, f), f, b,
                                             m_mat)
        metrics = {"conservative_penalty": penalty, "penalty_sampled_mean": sampled_mean}
        if self.cfg.lagrange:
            alpha_loss = fb_losses.lagrange_alpha_loss(self._alpha(), penalty.detach(),
                                                       self.cfg.target_penalty)
            self.alpha_optimizer.zero_grad(set_to_none=True)
            alpha_loss.backward()
            self.alpha_optimizer.step()
            alpha = self._alpha().detach()
            metrics["alpha_loss"] = alpha_loss
        else:
            alpha = torch.tensor(self.cfg.alpha, device=self.device)
        metrics["alpha"] = alpha
        return alpha * penalty, metrics

    state_attributes = (*FBAgentBase.state_attributes, "alpha_optimizer")

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "log_alpha": self.log_alpha.detach().clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
