"""BREEZE: behavior-regularized zero-shot RL with expressivity enhancement (Zheng et al. 2025).

FB representations learned in-sample: an expectile value V(s, z) replaces the policy's bootstrap
in a regularised F loss (F-reg), the policy is a task-conditioned diffusion model trained by
advantage-weighted regression, the next actions of the FB target mix dataset actions with the best
of K_train policy samples, and F and B are attention networks. This file: the model, the losses
and the update; the other pieces sit beside it, one job each: the options (``config.py``), the
policies and the Gaussian ablation (``policies.py``, ``diffusion.py``), acting by rejection
sampling and ``compile_act`` (``sampling.py``), the checkpointed dropout stream
(``dropout_stream.py``), attention F and transformer B (``attention_nets.py``), the per-domain
tables (``hparams.py``); the shared pieces come from ``zsrl_bench.agents.losses`` and
``zsrl_bench.nets``. Formulas and paper-vs-code choices:
``docs/methods/breeze.md``.

Every network sees standardised inputs: s_n = (s - mu_s)/(sigma_s + 1e-5), a_n likewise; actions
leave :meth:`BreezeModel.act` de-normalised and clipped to [-1, 1].

Shape letters: N = batch, k = F heads, K = candidates per state, o = obs dim, a = action dim,
d = z dim.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import torch
from torch import nn
from torch.optim.lr_scheduler import CosineAnnealingWarmRestarts
from torch.profiler import record_function

from algorithms.breeze.attention_nets import AttentionForwardNet, TransformerBackwardNet
from algorithms.breeze.config import STD_EPS, BreezeConfig
from algorithms.breeze.dropout_stream import DropoutStream
from algorithms.breeze.policies import build_policy
from algorithms.breeze.sampling import compiled_select, rejection_sample
from zsrl_bench.agents import losses
from zsrl_bench.agents.protocol import (
    Agent,
    TransitionData,
    matching_rng_state,
    restore_generator,
)
from zsrl_bench.agents.registry import register
from zsrl_bench.data.batch import Batch
from zsrl_bench.nets.forward_backward import LAYOUTS, ForwardNet, StateEmbedding
from zsrl_bench.nets.layers import (
    clamp_grads_,
    mlp,
    orthogonal_init_,
    polyak_update_,
    sqrt_d_normalize,
)

# ---------------------------------------------------------------- pure loss pieces


def expectile_loss(diff: torch.Tensor, expectile: float) -> torch.Tensor:
    """IQL's L2^tau: mean |tau - 1(u < 0)| u^2 of u = target - V: [N] -> scalar."""
    weight = torch.where(diff < 0, 1.0 - expectile, expectile)
    return (weight * diff.pow(2)).mean()


def freg_target(backward: torch.Tensor, z: torch.Tensor, next_v: torch.Tensor,
                gamma: float) -> torch.Tensor:
    """F-reg target B(s')^T Cov^-1 z + gamma V(s', z): B [N, d], z [N, d], V [N] -> [N]."""
    return losses.implicit_reward(backward, z) + gamma * next_v


def advantage_weights(q: torch.Tensor, v: torch.Tensor, alpha: float,
                      clip: float) -> torch.Tensor:
    """min(exp(alpha (Q - V)), clip): [N], [N] -> [N] (no gradient)."""
    return torch.exp(alpha * (q - v)).clamp(max=clip).detach()


# ---------------------------------------------------------------- networks


def build_forward(cfg: BreezeConfig, obs_dim: int, action_dim: int) -> nn.Module:
    """F(s, a, z) -> [k, N, d]: attention F, or FB's MLP F for ``fb_enhancement=False``."""
    if cfg.fb_enhancement:
        return AttentionForwardNet(obs_dim, action_dim, cfg.z_dim, cfg.f_preprocessor_dims,
                                   cfg.f_blocks, cfg.f_ff_dim, cfg.f_head_hidden_dim, cfg.f_heads,
                                   cfg.f_dropout)
    return ForwardNet(obs_dim, action_dim, cfg.z_dim, cfg.mlp_f_hidden_dim,
                      cfg.f_preprocessor_dims, cfg.f_heads, arch=LAYOUTS["zero_shot_rl"])


def build_backward(cfg: BreezeConfig, obs_dim: int) -> nn.Module:
    """B(s) -> [N, d], sqrt(d)-normalised: transformer B, or FB's MLP B."""
    if cfg.fb_enhancement:
        return TransformerBackwardNet(obs_dim, cfg.z_dim, cfg.b_d_model, cfg.b_heads,
                                      cfg.b_encoder_layers, cfg.b_decoder_layers, cfg.b_ff_dim,
                                      cfg.b_dropout)
    return StateEmbedding.from_layout(obs_dim, cfg.z_dim, cfg.mlp_b_hidden_dim,
                                   LAYOUTS["zero_shot_rl"])


class BreezeModel(nn.Module):
    """Inference-only BREEZE: F, B, the acting (EMA) policy and the standardisation statistics.

    Networks take standardised states and actions; :meth:`act` and the inference methods take raw
    ones. Built in eval mode (no dropout): the agent switches to training mode inside ``update``.
    """

    def __init__(self, cfg: BreezeConfig, obs_dim: int, action_dim: int) -> None:
        super().__init__()
        self.z_dim, self.k_eval, self.max_sample_rows = cfg.z_dim, cfg.k_eval, cfg.max_sample_rows
        self.clip_samples = cfg.clip_samples
        self.compile_act = cfg.compile_act
        self._compiled: dict[str, Callable[..., torch.Tensor]] = {}  # compile_act's graphs
        self.forward_net = build_forward(cfg, obs_dim, action_dim)
        self.backward_net = build_backward(cfg, obs_dim)
        self.policy = build_policy(cfg, obs_dim, action_dim)  # the EMA target policy
        # (x - shift) / scale with shift = mu, scale = sigma + 1e-5 (identity until stats are set)
        self.register_buffer("obs_shift", torch.zeros(obs_dim))
        self.register_buffer("obs_scale", torch.ones(obs_dim))
        self.register_buffer("action_shift", torch.zeros(action_dim))
        self.register_buffer("action_scale", torch.ones(action_dim))
        self.eval()

    def normalize_obs(self, obs: torch.Tensor) -> torch.Tensor:
        return (obs - self.obs_shift) / self.obs_scale

    def normalize_action(self, action: torch.Tensor) -> torch.Tensor:
        return (action - self.action_shift) / self.action_scale

    def denormalize_action(self, action: torch.Tensor) -> torch.Tensor:
        """Standardised [N, a] -> environment actions [N, a] clipped to [-1, 1]."""
        return (action * self.action_scale + self.action_shift).clamp(-1.0, 1.0)

    def action_bounds(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The action box [-1, 1]^a in standardised units: (low [a], high [a])."""
        return ((-1.0 - self.action_shift) / self.action_scale,
                (1.0 - self.action_shift) / self.action_scale)

    def sample_policy(self, obs: torch.Tensor, z: torch.Tensor,
                      generator: torch.Generator | None = None) -> torch.Tensor:
        """One EMA-policy sample per row (standardised): [N, o], [N, d] -> [N, a]."""
        bounds = self.action_bounds() if self.clip_samples else None
        return self.policy.sample(obs, z, generator, bounds)

    def q_value(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """min_k F_k(s, a, z)^T z on standardised inputs: [N, o], [N, a], [N, d] -> [N]."""
        return losses.q_from_f(self.forward_net(obs, action, z), z).min(0).values

    @torch.no_grad()
    def select_action(self, obs: torch.Tensor, z: torch.Tensor, k: int,
                      generator: torch.Generator | None = None) -> torch.Tensor:
        """Rejection sampling with the EMA policy: standardised obs [N, o], z [N, d] -> [N, a].

        One batched call of N*k rows; larger requests go in chunks of states of at most
        ``max_sample_rows`` rows. Each chunk's draws come first (``policy.sampling_noise``, from
        ``generator``), then :meth:`select_from_noise`, or its compiled graph with
        ``compile_act``.
        """
        chunk = max(1, self.max_sample_rows // k)
        select = self._compiled_select(obs.device) if self.compile_act else self.select_from_noise
        parts = []
        for i in range(0, obs.shape[0], chunk):
            rows = obs[i:i + chunk]
            noise = self.policy.sampling_noise(rows.shape[0] * k, generator, obs.device, obs.dtype)
            parts.append(select(rows, z[i:i + chunk], noise, k, chunk))
        return parts[0] if len(parts) == 1 else torch.cat(parts)

    def select_from_noise(self, obs: torch.Tensor, z: torch.Tensor, noise: torch.Tensor,
                          k: int, chunk: int | None = None) -> torch.Tensor:
        """The best of k EMA-policy candidates made from given draws (no randomness, eval mode):
        standardised obs [N, o], z [N, d], noise [T, N*k, a] -> [N, a]. ``chunk`` (the most
        states per call) only matters to the compiled version's padding."""
        bounds = self.action_bounds() if self.clip_samples else None
        return rejection_sample(
            lambda o, zz: self.policy.sample_from_noise(o, zz, noise, bounds), self.q_value,
            obs, z, k)

    def _compiled_select(self, device: torch.device) -> Callable[..., torch.Tensor]:
        """:meth:`select_from_noise` as one compiled graph, built on first use per device type
        (``sampling.compiled_select``: static shapes by padding)."""
        if device.type not in self._compiled:
            self._compiled[device.type] = compiled_select(self.select_from_noise, device)
        return self._compiled[device.type]

    @torch.no_grad()
    def act(self, obs: torch.Tensor, z: torch.Tensor,
            generator: torch.Generator | None = None) -> torch.Tensor:
        """Best of ``k_eval`` EMA-policy samples by min_k F_k^T z: obs [E, o], z [E, d] -> [E, a]
        in [-1, 1]."""
        action = self.select_action(self.normalize_obs(obs), z, self.k_eval, generator)
        return self.denormalize_action(action)

    @torch.no_grad()
    def infer_z_from_rewards(self, next_obs: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
        """z = sqrt(d) * normalize(mean_i r_i B(s'_i)): next_obs [n, o], rewards [n] -> [d]."""
        b = self.backward_net(self.normalize_obs(next_obs))  # n x d
        return sqrt_d_normalize((rewards.unsqueeze(-1) * b).mean(0))

    @torch.no_grad()
    def infer_z_from_goal(self, goal_obs: torch.Tensor) -> torch.Tensor:
        """z = sqrt(d) * normalize(B(g)): goal_obs [o] -> [d]."""
        return sqrt_d_normalize(self.backward_net(self.normalize_obs(goal_obs).unsqueeze(0))[0])

    @torch.no_grad()
    def m_values(self, obs: torch.Tensor, action: torch.Tensor, future_obs: torch.Tensor,
                 z: torch.Tensor) -> torch.Tensor:
        """min_k F_k(s, a, z)^T B(s+) on raw inputs: [n, o], [n, a], [m, o], z [n, d] -> [n, m]."""
        f = self.forward_net(self.normalize_obs(obs), self.normalize_action(action), z)
        b = self.backward_net(self.normalize_obs(future_obs))
        return losses.m_matrix(f, b).min(0).values


@register("breeze", BreezeConfig, "BREEZE: behavior-regularized zero-shot RL (Zheng et al. 2025)")
class BreezeAgent(Agent):
    """BREEZE training agent: model, online policy, V, target F and B, AdamW optimizers.

    Randomness: every draw of ``update`` (z, mixes, diffusion noise and steps, candidates) comes
    from ``self.generator`` and every draw of ``act`` / diagnostics from ``self.act_generator``
    (so evaluation does not shift training's stream). Dropout draws from the global RNG: ``update``
    swaps in its own saved global-RNG state and swaps the caller's back afterwards, so the global
    RNG is untouched and the dropout stream is checkpointed. Networks are initialised from
    ``seed`` inside ``fork_rng``. Same seed -> bit-identical runs on CPU, across save/load too.
    """

    def __init__(self, cfg: BreezeConfig, obs_dim: int, action_dim: int,
                 device: str | torch.device, seed: int) -> None:
        super().__init__(cfg, obs_dim, action_dim, device, seed)  # cfg, device, generator
        cuda = [self.device] if self.device.type == "cuda" else []
        with torch.random.fork_rng(devices=cuda):  # only this agent's generators are seeded
            torch.default_generator.manual_seed(seed)  # networks are built on the CPU
            model = BreezeModel(cfg, obs_dim, action_dim)
            value_net = orthogonal_init_(mlp(obs_dim + cfg.z_dim, list(cfg.v_hidden_dims), 1,
                                             layernorm_tanh_first=True))
            self._dropout = DropoutStream.seeded(self.device, seed + 2_000_003)
        self.model = model.to(self.device)
        self.value_net = value_net.to(self.device).eval()
        self.online_policy = copy.deepcopy(self.model.policy)  # trained; model.policy is its EMA
        self.model.policy.requires_grad_(False)
        self.target_forward = copy.deepcopy(self.model.forward_net).requires_grad_(False)
        self.target_backward = copy.deepcopy(self.model.backward_net).requires_grad_(False)
        self._build_optimizers()
        self.act_generator = torch.Generator(device=self.device).manual_seed(seed + 1_000_003)
        if cfg.compile:
            self._compile()

    def _build_optimizers(self) -> None:
        cfg, m = self.cfg, self.model
        fast = {"fused": True}  # fused AdamW exists on CPU and CUDA for float32 (torch >= 2.4)
        self.fb_optimizer = torch.optim.AdamW(
            [{"params": m.forward_net.parameters(), "lr": cfg.lr_f},
             {"params": m.backward_net.parameters(), "lr": cfg.lr_b}],
            weight_decay=cfg.fb_weight_decay, betas=tuple(cfg.fb_betas), **fast)
        self.fb_scheduler = (CosineAnnealingWarmRestarts(
            self.fb_optimizer, T_0=cfg.lr_restart_period, T_mult=cfg.lr_restart_mult,
            eta_min=cfg.lr_min) if cfg.lr_schedule else None)
        self.value_optimizer = torch.optim.AdamW(
            self.value_net.parameters(), lr=cfg.lr_value, weight_decay=cfg.value_weight_decay,
            betas=tuple(cfg.value_betas), **fast)
        self.policy_optimizer = torch.optim.AdamW(
            self.online_policy.parameters(), lr=cfg.lr_actor, weight_decay=cfg.actor_weight_decay,
            betas=tuple(cfg.actor_betas), **fast)

    def _compile(self) -> None:
        """torch.compile the hot modules in place (state-dict keys unchanged)."""
        for net in (self.model.forward_net, self.model.backward_net, self.target_forward,
                    self.target_backward, self.value_net):
            net.compile()
        self.model.policy.compile_networks()
        self.online_policy.compile_networks()

    # ------------------------------------------------------------ RNG and train/eval modes

    def _trained(self) -> list[nn.Module]:
        return [self.model.forward_net, self.model.backward_net, self.value_net,
                self.online_policy]

    def _frozen(self) -> list[nn.Module]:
        return [self.target_forward, self.target_backward, self.model.policy]

    @contextmanager
    def _training_mode(self) -> Iterator[None]:
        """Trained nets in train mode; targets and EMA policy too only with ``no_grad_dropout``."""
        for net in self._trained():
            net.train()
        for net in self._frozen():
            net.train(self.cfg.no_grad_dropout)
        try:
            yield
        finally:
            for net in self._trained() + self._frozen():
                net.eval()

    @contextmanager
    def _no_dropout(self, *nets: nn.Module) -> Iterator[None]:
        """Eval mode for a no-grad pass of trained nets (unless ``no_grad_dropout``)."""
        if self.cfg.no_grad_dropout:
            yield
            return
        for net in nets:
            net.eval()
        try:
            yield
        finally:
            for net in nets:
                net.train()

    # ------------------------------------------------------------ update

    def _sample_z(self, obs: torch.Tensor) -> torch.Tensor:
        """Training z's [N, d]: Gaussian on the sphere, mixed with B of permuted batch states."""
        with self._no_dropout(self.model.backward_net):
            return losses.sample_z(obs.shape[0], self.z_dim, self.generator, mix_obs=obs,
                                   embed=self.model.backward_net,
                                   mix_ratio=self.cfg.z_mix_ratio)

    @torch.no_grad()
    def _next_action(self, next_obs: torch.Tensor, next_action: torch.Tensor,
                     z: torch.Tensor) -> torch.Tensor:
        """a' for the FB target: dataset a' with prob. rho_a, else the best of K_train samples."""
        cfg, m = self.cfg, self.model
        if cfg.rho_a >= 1.0:
            return next_action
        with self._no_dropout(m.forward_net):
            best = rejection_sample(lambda o, zz: m.sample_policy(o, zz, self.generator),
                                    m.q_value, next_obs, z, cfg.k_train)  # N x a
        if cfg.rho_a <= 0.0:
            return best
        use_data = torch.rand(next_obs.shape[0], 1, generator=self.generator,
                              device=next_obs.device) < cfg.rho_a
        return torch.where(use_data, next_action, best)

    def _update_value(self, obs: torch.Tensor, z: torch.Tensor,
                      q: torch.Tensor) -> dict[str, torch.Tensor]:
        """One V step on the expectile loss of q - V(s, z); q = min_k F_k(s, a, z)^T z, detached."""
        v = self.value_net(torch.cat([obs, z], dim=-1)).squeeze(-1)  # N
        loss = expectile_loss(q - v, self.cfg.expectile)
        self.value_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.value_optimizer.step()
        return {"v_loss": loss, "V_mean": v.detach().mean()}

    @torch.no_grad()
    def _next_value(self, next_obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """V(s', z) for F-reg's target: [N, o], [N, d] -> [N]."""
        return self.value_net(torch.cat([next_obs, z], dim=-1)).squeeze(-1)

    def _update_fb(self, next_obs: torch.Tensor, next_action: torch.Tensor, z: torch.Tensor,
                   f: torch.Tensor, q: torch.Tensor,
                   next_v: torch.Tensor) -> dict[str, torch.Tensor]:
        """One F/B step on L_FB + ortho_coef L_ortho + omega_q L_F-reg.

        f = F(s, a, z) [k, N, d] and q = F^T z [k, N] come from the forward pass that also gave V
        its target; next_action is the chosen a' [N, a]; next_v = V(s', z) [N] (no gradient).
        """
        cfg, m = self.cfg, self.model
        with torch.no_grad():
            target_f = self.target_forward(next_obs, next_action, z)  # k x N x d
            target_b = self.target_backward(next_obs)  # N x d
            target_m = losses.m_matrix(target_f, target_b).min(0).values  # N x N
        b = m.backward_net(next_obs)  # N x d
        m_mat = losses.m_matrix(f, b)  # k x N x N
        loss_fb = losses.fb_loss(m_mat, target_m, cfg.gamma)
        loss_ortho = losses.orthonormality_loss(b)
        target_q = freg_target(b.detach() if cfg.freg_detach_b else b, z, next_v, cfg.gamma)
        loss_freg = losses.q_loss(q, target_q)
        total = loss_fb + cfg.ortho_coef * loss_ortho + cfg.omega_q * loss_freg

        self.fb_optimizer.zero_grad(set_to_none=True)
        total.backward()
        clamp_grads_(list(m.forward_net.parameters()) + list(m.backward_net.parameters()),
                     cfg.grad_clamp)
        self._step_fb_optimizer()

        m_det = m_mat.detach()
        return {
            "fb_loss": loss_fb, "ortho_loss": loss_ortho, "freg_loss": loss_freg,
            "M_diag": losses.diag_mean(m_det).mean(),
            "M_offdiag": losses.offdiag_mean(m_det).mean(),
            "target_M": target_m.mean(),
            "B_norm": b.detach().norm(dim=-1).mean(),
            "Q_mean": q.detach().min(0).values.mean(),
        }

    def _update_policy(self, obs: torch.Tensor, action: torch.Tensor,
                       z: torch.Tensor) -> dict[str, torch.Tensor]:
        """One policy step on mean_b w_b * loss_b, w = min(exp(alpha (min_k F_k^T z - V)), clip)."""
        cfg, m = self.cfg, self.model
        with torch.no_grad(), self._no_dropout(m.forward_net):
            q = m.q_value(obs, action, z)  # N, with the F just updated
            v = self.value_net(torch.cat([obs, z], dim=-1)).squeeze(-1)  # N
            weights = advantage_weights(q, v, cfg.alpha, cfg.weight_clip)
        loss = self.online_policy.loss(action, obs, z, weights, self.generator)
        params = list(self.online_policy.parameters())
        self.policy_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        clamp_grads_(params, cfg.grad_clamp)
        self.policy_optimizer.step()
        return {"actor_loss": loss, "adv_mean": (q - v).mean(), "weight_mean": weights.mean(),
                "weight_clip_frac": (weights >= cfg.weight_clip).float().mean()}

    def _update(self, batch: Batch) -> dict[str, torch.Tensor]:
        cfg, m = self.cfg, self.model
        obs, next_obs = m.normalize_obs(batch.obs), m.normalize_obs(batch.next_obs)
        action = m.normalize_action(batch.action)
        with record_function("breeze/sample_z"):
            z = self._sample_z(obs)  # N x d
        with record_function("breeze/sampling"):
            next_action = self._next_action(next_obs, m.normalize_action(batch.next_action), z)
        with record_function("breeze/representation"):
            f = m.forward_net(obs, action, z)  # k x N x d
            q = losses.q_from_f(f, z)  # k x N
        with record_function("breeze/value"):
            # the official code reads V(s', z) before V's step; freg_updated_v reads it after
            next_v = None if cfg.freg_updated_v else self._next_value(next_obs, z)
            metrics = self._update_value(obs, z, q.detach().min(0).values)
            if next_v is None:
                next_v = self._next_value(next_obs, z)
        with record_function("breeze/representation"):
            fb_metrics = self._update_fb(next_obs, next_action, z, f, q, next_v)  # locals:
            metrics.update(fb_metrics)  # see FBAgent.update
        with record_function("breeze/policy"):
            policy_metrics = self._update_policy(obs, action, z)
            metrics.update(policy_metrics)
        with record_function("breeze/targets"):
            polyak_update_(self.target_forward, m.forward_net, cfg.target_tau)
            polyak_update_(self.target_backward, m.backward_net, cfg.target_tau)
            polyak_update_(m.policy, self.online_policy, cfg.policy_ema)
        metrics["lr_fb"] = self._lr_fb()
        return metrics

    # Eager under compile_update: the schedule changes F/B's learning rate at every update, and
    # a compiled Adam step (and the lr metric) would be retraced for each new float value.
    @torch.compiler.disable
    def _step_fb_optimizer(self) -> None:
        """F/B's Adam step, then its learning-rate schedule's (when ``lr_schedule``)."""
        self.fb_optimizer.step()
        if self.fb_scheduler is not None:
            self.fb_scheduler.step()

    @torch.compiler.disable
    def _lr_fb(self) -> torch.Tensor:
        """F/B's current learning rate as a 0-dim CPU tensor (a metric)."""
        return torch.tensor(self.fb_optimizer.param_groups[0]["lr"])

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """z -> next-action sampling -> V step -> F/B step -> policy step -> targets/EMA.

        Metrics are detached 0-dim tensors; no host syncs.
        """
        with self._dropout.swapped_in(), self._training_mode():
            metrics = self._update(batch)
        return {key: value.detach() for key, value in metrics.items()}

    # ------------------------------------------------------------ inference

    def prepare(self, dataset: TransitionData) -> None:
        """The dataset's statistics, to standardise with (``standardize``; the official code's
        ``normalize_data``): computed here, since no other method needs them."""
        if self.cfg.standardize:
            self.set_dataset_stats(**dataset.statistics())

    def set_dataset_stats(self, obs_mean: torch.Tensor, obs_std: torch.Tensor,
                          action_mean: torch.Tensor, action_std: torch.Tensor) -> None:
        """Standardise with (x - mu) / (sigma + 1e-5); kept in the model's state dict."""
        if not self.cfg.standardize:
            return
        m = self.model
        with torch.no_grad():
            m.obs_shift.copy_(obs_mean)
            m.obs_scale.copy_(obs_std + STD_EPS)
            m.action_shift.copy_(action_mean)
            m.action_scale.copy_(action_std + STD_EPS)

    @torch.no_grad()
    def act(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return self.model.act(obs, z, self.act_generator)

    @torch.no_grad()
    def value_diagnostics(self, start_obs: torch.Tensor, start_action: torch.Tensor,
                          future_obs: torch.Tensor, state_obs: torch.Tensor,
                          z: torch.Tensor) -> dict[str, torch.Tensor]:
        """{"M": [n*m] min_k F_k(s0,a0,z)^T B(s+), "Q": [k] min_k F_k(s, a*, z)^T z}.

        a* is the action :meth:`act` would take (best of k_eval EMA samples; ``diag_k`` candidates
        when set). start_obs [n, o],
        start_action [n, a], future_obs [m, o], state_obs [k, o], z [d].
        """
        m = self.model
        z_start = z.unsqueeze(0).expand(start_obs.shape[0], -1)  # n x d
        z_state = z.unsqueeze(0).expand(state_obs.shape[0], -1)  # k x d
        obs = m.normalize_obs(state_obs)
        action = m.select_action(obs, z_state, self.cfg.diag_k or self.cfg.k_eval,
                                 self.act_generator)
        return {"M": m.m_values(start_obs, start_action, future_obs, z_start).reshape(-1),
                "Q": m.q_value(obs, action, z_state)}

    # ------------------------------------------------------------ checkpoints

    acting_generators = ("act_generator",)  # act() samples candidate actions
    state_attributes = ("model", "online_policy", "value_net", "target_forward",
                        "target_backward", "fb_optimizer", "value_optimizer", "policy_optimizer")

    def state_dict(self) -> dict[str, Any]:
        """The base's attributes and generator, plus the scheduler, the act generator and the
        dropout (global-RNG) stream."""
        scheduler = None if self.fb_scheduler is None else self.fb_scheduler.state_dict()
        return {**super().state_dict(), "fb_scheduler": scheduler,
                "act_generator": self.act_generator.get_state(),
                "dropout_rng": self._dropout.state.clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        if self.fb_scheduler is not None:
            self.fb_scheduler.load_state_dict(state["fb_scheduler"])
        restore_generator(self.act_generator, state["act_generator"])
        dropout = matching_rng_state(state["dropout_rng"], self._dropout.state)
        if dropout is not None:
            self._dropout.state = dropout
