"""The successor-feature base that SF-LAP (``algorithms/sf_lap.py``) and HILP (``hilp.py``) share.

A successor-feature (SF) method learns state features phi(s) in R^d by its own objective, and
successor features psi(s, a, z) = E[sum_t gamma^t phi(s_{t+1}) | s, a, pi_z] with a TD3-style
actor pi(s, z) greedy for Q = psi^T z. A reward r(s') ~ phi(s')^T w gives the task z = w, found by
least squares on labelled samples. What differs between methods is phi and its loss, so a method
subclasses :class:`SFModel` (setting ``features``) and :class:`SFAgentBase` (``feature_loss``).

- :class:`SFConfig`: the fields every SF method has (psi, actor, rates, z sampling).
- :class:`SFModel`: inference-only module: ``features`` (the cumulant phi), psi, actor; z from
  rewards by least squares, z from a goal, actions, diagnostics.
- :class:`SFAgentBase`: targets, optimizers, a seeded generator and ``update``:
  z sampling -> psi step -> feature step -> actor step -> Polyak psi target.

Shape letters: N = batch, k = psi heads, o = obs dim, a = action dim, d = z dim.
Formulas: ``docs/methods/sf_lap.md`` and ``docs/methods/hilp.md``.
"""

from __future__ import annotations

import abc
import copy
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
from torch import nn

from zsrl_bench.agents import losses
from zsrl_bench.agents.actor import deterministic_actor_step, policy_q
from zsrl_bench.agents.protocol import Agent, MethodConfig, successor_diagnostics
from zsrl_bench.data.batch import Batch
from zsrl_bench.nets.forward_backward import ActorNet, ForwardNet, fb_shaped_presets, layout
from zsrl_bench.nets.layers import clamp_grads_, polyak_update_, sqrt_d_normalize

# ---------------------------------------------------------------- pure functions


def whiten_features(phi: torch.Tensor, ridge: float = 0.0) -> torch.Tensor:
    """phi Cov^-1 with Cov = phi^T phi / N: phi [N, d] -> [N, d] (the SF z mix's embedding).

    ``ridge=0``: phi pinv(Cov), as both references (zero-shot-rl ``agents/sf/agent.py``, HILP
    ``agent/sf.py``). ``ridge > 0`` solves (Cov + eps I) x = phi^T with
    eps = ridge * trace(Cov) / d via ``linalg.solve_ex`` instead: no SVD error check, so no host
    sync on CUDA; for a well-conditioned Cov it differs from pinv by ~ridge relative (1e-6 gives
    ~1e-5 in the mixed z).
    """
    n, d = phi.shape
    cov = phi.T @ phi / n  # d x d
    if ridge <= 0.0:
        return phi @ torch.linalg.pinv(cov)
    eps = ridge * torch.diagonal(cov).mean()
    eye = torch.eye(d, device=phi.device, dtype=phi.dtype)
    return torch.linalg.solve_ex(cov + eps * eye, phi.T)[0].T


def lstsq_z(features: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
    """z = sqrt(d) * normalize(argmin_w ||features w - r||^2): [n, d], [n] -> [d].

    Solved in float64 on the CPU with the SVD-based ``gelsd`` driver, so a rank-deficient
    feature matrix still gives the minimum-norm solution, on any device.
    """
    solution = torch.linalg.lstsq(features.detach().double().cpu(),
                                  rewards.detach().double().cpu().unsqueeze(-1),
                                  driver="gelsd").solution[:, 0]  # d
    return sqrt_d_normalize(solution).to(features.device, features.dtype)


def min_head(values: torch.Tensor, scores: torch.Tensor) -> torch.Tensor:
    """Per row, the head with the smallest score: values [k, N, d], scores [k, N] -> [N, d]."""
    index = scores.argmin(0)  # N
    return values.gather(0, index.view(1, -1, 1).expand(1, -1, values.shape[-1]))[0]


def successor_loss(psi: torch.Tensor, target: torch.Tensor, z: torch.Tensor,
                   q_loss: bool) -> torch.Tensor:
    """SF TD loss summed over heads: psi [k, N, d], target [N, d], z [N, d] -> scalar.

    q_loss: sum_k mean_i (psi_k,i^T z_i - target_i^T z_i)^2 (the TD error of Q = psi^T z only);
    otherwise sum_k mean_{i, c} (psi_k,ic - target_ic)^2 (every feature dimension).
    """
    if q_loss:
        q = losses.q_from_f(psi, z)  # k x N
        target_q = (target * z).sum(-1)  # N
        return (q - target_q).pow(2).mean(-1).sum()
    return (psi - target).pow(2).mean(dim=(-2, -1)).sum()


# ---------------------------------------------------------------- config, model, agent


@dataclass
class SFConfig(MethodConfig):
    """Fields shared by SF methods. Defaults: zero-shot-rl's SF settings (SF-LAP)."""

    z_dim: int = 50  # dimension d of z, phi and psi
    # widths of psi's preprocessors phi(s,a) and phi(s,z); the last one is the embedding size
    psi_preprocessor_dims: tuple[int, ...] = (1024, 1024, 512)
    psi_hidden_dim: int = 1024  # hidden width of each psi head
    psi_heads: int = 2  # number of psi heads; targets and actor use the minimum-Q head
    actor_preprocessor_dims: tuple[int, ...] = (1024, 1024, 512)  # actor's phi(s), phi(s,z)
    actor_hidden_dim: int = 1024  # hidden width of the actor's trunk
    # layout of psi and actor (normalisation placement, depth of heads / actor trunk, init):
    # "zero_shot_rl" or "controllable_agent" (zsrl_bench.nets.forward_backward.LAYOUTS; HILP's
    # code uses the latter)
    arch: str = "zero_shot_rl"
    lr_psi: float = 1e-4  # Adam learning rate of psi
    lr_actor: float = 1e-4  # Adam learning rate of the actor
    lr_features: float = 5e-4  # Adam learning rate of the feature net(s) phi
    gamma: float = 0.98  # discount of the successor features
    tau: float = 0.01  # Polyak rate of the target psi, applied after every update
    # prob. a sampled z is replaced by sqrt(d)*normalize(phi(s'_perm) Cov^-1) (Cov of the batch)
    z_mix_ratio: float = 0.5
    actor_noise_std: float = 0.2  # std of the Gaussian noise on the actor's mean
    actor_noise_clip: float = 0.3  # the noise is clamped to +-clip before the action clamp
    q_loss: bool = True  # psi loss on Q = psi^T z only (True) or on every feature dim (False)
    grad_clamp: float = 1.0  # element-wise gradient clamp to +-value (0 disables)
    # z mix whitening: 0 multiplies by pinv(Cov) as the references; > 0 solves with this relative
    # ridge instead (no host sync on CUDA, ~1e-5 different in the mixed z)
    whiten_ridge: float = 0.0

    # small nets for demos and laptop runs ("demo"), smallest for smoke tests ("tiny")
    PRESETS: ClassVar[dict[str, dict[str, Any]]] = fb_shaped_presets("psi", "phi_hidden_dim")


class SFModel(nn.Module):
    """Inference-only SF model: ``features`` phi, ``successor_net`` psi, ``actor`` pi.

    Subclasses set ``self.features`` (obs [N, o] -> cumulant features [N, d]) after calling
    ``super().__init__``.
    """

    features: nn.Module

    def __init__(self, cfg: SFConfig, obs_dim: int, action_dim: int) -> None:
        super().__init__()
        self.z_dim = cfg.z_dim
        arch = layout(cfg.arch)
        self.successor_net = ForwardNet(obs_dim, action_dim, cfg.z_dim, cfg.psi_hidden_dim,
                                        cfg.psi_preprocessor_dims, cfg.psi_heads, arch=arch)
        self.actor = ActorNet(obs_dim, action_dim, cfg.z_dim, cfg.actor_hidden_dim,
                              cfg.actor_preprocessor_dims, arch=arch)

    @torch.no_grad()
    def infer_z_from_rewards(self, next_obs: torch.Tensor, rewards: torch.Tensor) -> torch.Tensor:
        """z = sqrt(d) * normalize(lstsq(phi(s'), r)): next_obs [n, o], rewards [n] -> [d]."""
        return lstsq_z(self.features(next_obs), rewards)

    @torch.no_grad()
    def infer_z_from_goal(self, goal_obs: torch.Tensor) -> torch.Tensor:
        """z = sqrt(d) * normalize(phi(g)): goal_obs [o] -> [d] (state-independent goal z)."""
        return sqrt_d_normalize(self.features(goal_obs.unsqueeze(0))[0])

    @torch.no_grad()
    def infer_z_from_goal_at(self, obs: torch.Tensor, goal_obs: torch.Tensor) -> torch.Tensor:
        """Per-step goal z = sqrt(d) * normalize(phi(g) - phi(s)): obs [E, o], goal [E|1, o]
        -> [E, d] (HILP's definition; recompute at every step)."""
        return sqrt_d_normalize(self.features(goal_obs) - self.features(obs))

    @torch.no_grad()
    def act(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """Mean (noise-free) action: obs [E, o], z [E, d] -> [E, a]."""
        return self.actor(obs, z)

    @torch.no_grad()
    def m_values(self, obs: torch.Tensor, action: torch.Tensor, future_obs: torch.Tensor,
                 z: torch.Tensor) -> torch.Tensor:
        """psi_k*(s, a, z)^T phi(s+), k* the min-Q head: obs [n, o], action [n, a],
        future_obs [m, o], z [n, d] -> [n, m]."""
        psi = self.successor_net(obs, action, z)  # k x n x d
        psi_min = min_head(psi, losses.q_from_f(psi, z))  # n x d
        return psi_min @ self.features(future_obs).T

    @torch.no_grad()
    def q_values(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """min_k psi_k(s, pi(s, z), z)^T z with the mean action: obs [n, o], z [n, d] -> [n]."""
        return policy_q(self.successor_net, self.actor, obs, z)


class SFAgentBase(Agent):
    """SF training agent: model, target psi, Adam optimizers and a seeded generator.

    Subclasses set ``model_cls`` and implement :meth:`feature_loss` (a pure loss); they may
    override :meth:`cumulant`, :meth:`feature_step` (the whole feature update, when it does more
    than one optimizer step on that loss) and the state hooks. As for FB, networks are
    initialised from ``seed`` without touching the global RNG and every draw in :meth:`update`
    comes from ``self.generator``, so equal seeds give bit-identical agents on CPU.
    """

    model_cls: ClassVar[type[SFModel]]
    cfg: SFConfig

    def __init__(self, cfg: SFConfig, obs_dim: int, action_dim: int,
                 device: str | torch.device, seed: int) -> None:
        super().__init__(cfg, obs_dim, action_dim, device, seed)
        self.build_model(lambda: self.model_cls(cfg, obs_dim, action_dim))
        self.target_successor = copy.deepcopy(self.model.successor_net).requires_grad_(False)
        self.psi_optimizer = torch.optim.Adam(self.model.successor_net.parameters(),
                                              lr=cfg.lr_psi, foreach=True)
        self.actor_optimizer = torch.optim.Adam(self.model.actor.parameters(), lr=cfg.lr_actor,
                                                foreach=True)
        self.feature_optimizer = torch.optim.Adam(self.model.features.parameters(),
                                                  lr=cfg.lr_features, foreach=True)

    # ------------------------------------------------------------ hooks

    def cumulant(self, obs: torch.Tensor, next_obs: torch.Tensor) -> torch.Tensor:
        """The features psi accumulates, per transition: [N, o], [N, o] -> [N, d]: phi(s')."""
        return self.model.features(next_obs)

    @abc.abstractmethod
    def feature_loss(self, batch: Batch) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        """The feature net's loss (scalar, with gradient) and its metrics; no side effects."""

    def feature_step(self, batch: Batch) -> dict[str, torch.Tensor]:
        """One update of the features: a (gradient-clamped) optimizer step on
        :meth:`feature_loss`; returns ``feature_loss`` and the loss's metrics."""
        loss, metrics = self.feature_loss(batch)
        self._step_features(loss)
        return {"feature_loss": loss, **metrics}

    def _step_features(self, loss: torch.Tensor) -> None:
        self.feature_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        clamp_grads_(list(self.model.features.parameters()), self.cfg.grad_clamp)
        self.feature_optimizer.step()

    # ------------------------------------------------------------ update

    def _sample_z(self, cumulant: torch.Tensor) -> torch.Tensor:
        """Training z's [N, d]: Gaussian on the sphere, rows mixed with whitened cumulants of
        permuted transitions (cumulant [N, d], computed without gradient)."""
        ridge = self.cfg.whiten_ridge
        return losses.sample_z(cumulant.shape[0], self.z_dim, self.generator,
                               mix_obs=cumulant, embed=lambda phi: whiten_features(phi, ridge),
                               mix_ratio=self.cfg.z_mix_ratio)

    def _update_successor(self, batch: Batch, z: torch.Tensor,
                          cumulant: torch.Tensor) -> dict[str, torch.Tensor]:
        """One psi step: target = cumulant + gamma * psibar_k*(s', a', z), k* the min-Q head."""
        cfg, m = self.cfg, self.model
        with torch.no_grad():
            next_action = m.actor.sample(batch.next_obs, z, cfg.actor_noise_std,
                                         cfg.actor_noise_clip, self.generator)
            next_psi = self.target_successor(batch.next_obs, next_action, z)  # k x N x d
            next_psi_min = min_head(next_psi, losses.q_from_f(next_psi, z))  # N x d
            target = cumulant + cfg.gamma * next_psi_min  # N x d
        psi = m.successor_net(batch.obs, batch.action, z)  # k x N x d
        loss = successor_loss(psi, target, z, cfg.q_loss)
        self.psi_optimizer.zero_grad(set_to_none=True)
        loss.backward()
        params = list(m.successor_net.parameters())
        clamp_grads_(params, cfg.grad_clamp)
        self.psi_optimizer.step()
        return {"sf_loss": loss,
                "Q_mean": losses.q_from_f(psi.detach(), z).min(0).values.mean(),
                "target_Q": (target * z).sum(-1).mean(),
                "phi_norm": cumulant.norm(dim=-1).mean()}

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        """z sampling -> psi step -> feature step -> actor step -> Polyak psi. 0-dim metrics.

        The cumulant (and the z mix) use the features before this update's feature step, as
        both references compute the SF target before stepping phi.
        """
        with torch.no_grad():
            cumulant = self.cumulant(batch.obs, batch.next_obs)  # N x d
        z = self._sample_z(cumulant)
        metrics = self._update_successor(batch, z, cumulant)
        feature_metrics = self.feature_step(batch)  # locals: see FBAgent.update
        metrics.update(feature_metrics)
        m = self.model
        actor_metrics = deterministic_actor_step(m.actor, m.successor_net, self.actor_optimizer,
                                                 batch.obs, z, self.cfg.actor_noise_std,
                                                 self.cfg.actor_noise_clip, self.generator,
                                                 self.cfg.grad_clamp)
        metrics.update(actor_metrics)
        polyak_update_(self.target_successor, self.model.successor_net, self.cfg.tau)
        return {key: value.detach() for key, value in metrics.items()}

    # ------------------------------------------------------------ inference

    goal_z_per_step = True  # phi(g) - phi(s): the evaluator recomputes it at every step

    @torch.no_grad()
    def infer_z_from_goal_at(self, obs: torch.Tensor, goal_obs: torch.Tensor) -> torch.Tensor:
        """Per-step goal z [E, d] = sqrt(d) * normalize(phi(g) - phi(s))."""
        return self.model.infer_z_from_goal_at(obs, goal_obs)

    @torch.no_grad()
    def value_diagnostics(self, start_obs: torch.Tensor, start_action: torch.Tensor,
                          future_obs: torch.Tensor, state_obs: torch.Tensor,
                          z: torch.Tensor) -> dict[str, torch.Tensor]:
        """{"M": [n*m] psi_k*(s0,a0,z)^T phi(s+), "Q": [k] min_k psi_k(s,pi(s,z),z)^T z}.

        M is the SF analogue of F^T B: the expected discounted sum of phi(s_t)^T phi(s+) along
        pi_z from (s0, a0). With orthonormal features (SF-LAP) it approximates the successor
        measure density projected on span(phi); otherwise it is a similarity score only.
        """
        return successor_diagnostics(self.model, start_obs, start_action, future_obs, state_obs,
                                     z)

    # ------------------------------------------------------------ checkpoints

    state_attributes = ("model", "target_successor", "psi_optimizer", "actor_optimizer",
                        "feature_optimizer")
