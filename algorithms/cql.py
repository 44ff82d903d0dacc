"""CQL (Kumar et al. 2020) on SAC, a single-task reference, as zero-shot-rl runs it.

zero-shot-rl's ``agents/cql/agent.py`` (on ``agents/sac/agent.py``) at ``agents/cql/config.yaml``,
update for update:

- actor: Linear(o, h)-ReLU, (Linear(h, h)-ReLU) x (layers - 1), Linear(h, 2a) -> (mu, log_std),
  log_std = lo + (hi - lo)(tanh(log_std) + 1) / 2, a = tanh(mu + std eps) (a squashed normal);
- critic: two Q networks Linear(o + a, h)-ReLU, ..., Linear(h, 1) and a Polyak target;
- critic loss: sum_k mean (Q_k(s, a) - y)^2 with y = r + gamma (min_k Q'_k(s', a') - alpha
  log pi(a'|s')), a' ~ pi(s'); plus cql_alpha x (sum_k mean_i logsumexp_j Q_k(s_i, a_ij)
  - mean_i (Q_1 + Q_2)(s_i, a_i)) over the j in: ``cql_samples`` uniform actions, as many policy
  actions at s, as many policy actions at s' (scored at s, as the reference scores them), and
  the dataset action (no importance weights);
- actor loss mean (alpha log pi(a~|s) - min_k Q_k(s, a~)), then the temperature on
  mean alpha (-log pi - target entropy) with target entropy -a; the target critic moves by
  ``tau`` every ``target_update_every`` updates (counted from 0).

The reference does not run as published: its SAC calls ``self.actor(obs, sample=True)`` for
``(action, log_prob)``, but its ``AbstractGaussianActor.forward`` takes no ``sample`` and returns
the distribution (TypeError at the first update). This file does what the call asks of the
pytorch_sac actor the SAC file credits: a = rsample() of the squashed normal, log pi = its
log-density summed over the action (evaluation: tanh(mu)). docs/methods/cql.md has the figures.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import nn

from algorithms.td3 import DoubleQ
from zsrl_bench.agents.protocol import MemoryCost, MethodConfig, build_seeded
from zsrl_bench.agents.ranges import ANY, COUNT, POSITIVE, Range
from zsrl_bench.agents.registry import register
from zsrl_bench.agents.single_task import SingleTaskAgent, TaskPolicies
from zsrl_bench.data.batch import Batch
from zsrl_bench.nets.layers import mlp, polyak_update_


@dataclass
class CQLConfig(MethodConfig):
    # peak RSS 666 MiB with one task; each further task adds its ~1.1 M parameters and their
    # Adam state (~13 MiB)
    MEMORY: ClassVar[MemoryCost] = MemoryCost(0.7)

    batch_size: int = 1024
    hidden_dim: int = 1024  # critic_/actor_hidden_dimension
    hidden_layers: int = 2  # critic_/actor_hidden_layers
    lr_actor: float = 1e-4
    lr_critic: float = 1e-4  # also the Lagrange multiplier's (as the reference)
    lr_alpha: float = 1e-4  # the temperature's
    # its `discount` as its launcher passes it: main_exorl.py's argparse default 0.98 replaces
    # the yaml's 0.99 (docs/methods/cql.md, "The launcher's effective values")
    gamma: float = 0.98
    tau: float = 0.005  # its `critic_tau`
    target_update_every: int = 2  # its `critic_target_update_frequency`
    actor_update_every: int = 1  # its `actor_update_frequency`
    log_std_min: float = -5.0  # its `actor_log_std_bounds`
    log_std_max: float = 2.0
    init_temperature: float = 0.1
    learnable_temperature: bool = True
    cql_samples: int = 3  # its `cql_n_samples`: actions of each kind per state
    cql_alpha: float = 0.01  # weight of the conservative penalty (without the Lagrange rule)
    # its `lagrange`: tune cql_alpha towards cql_target_penalty; on as its launcher passes it
    # (argparse --lagrange "True" replaces the yaml's False)
    cql_lagrange: bool = True
    cql_target_penalty: float = 50.0  # its `target_conservative_penalty`

    PRESETS: ClassVar[dict[str, dict[str, Any]]] = {
        "demo": {"hidden_dim": 256, "batch_size": 256, "lr_actor": 1e-3, "lr_critic": 1e-3,
                 "lr_alpha": 1e-3},
        "tiny": {"hidden_dim": 32, "batch_size": 64},
    }
    RANGES: ClassVar[dict[str, Range]] = {
        "target_update_every": COUNT, "actor_update_every": COUNT, "log_std_min": ANY,
        "log_std_max": ANY, "init_temperature": POSITIVE, "cql_samples": COUNT,
        "cql_alpha": Range(0), "cql_target_penalty": ANY}


class SquashedGaussianActor(nn.Module):
    """pi(.|s) = tanh(N(mu(s), std(s))): obs [..., o] -> evaluation action tanh(mu) [..., a]."""

    def __init__(self, obs_dim: int, action_dim: int, hidden_dim: int, hidden_layers: int,
                 log_std_bounds: tuple[float, float]):
        super().__init__()
        self.trunk = mlp(obs_dim, [hidden_dim] * hidden_layers, 2 * action_dim)
        self.log_std_min, self.log_std_max = log_std_bounds

    def distribution(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, std) [..., a] of the pre-tanh normal."""
        mu, log_std = self.trunk(obs).chunk(2, dim=-1)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (
            torch.tanh(log_std) + 1)
        return mu, log_std.exp()

    def sample(self, obs: torch.Tensor, generator: torch.Generator
               ) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised draw and its log-density: (action [..., a], log pi [..., 1])."""
        mu, std = self.distribution(obs)
        eps = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype)
        pre_tanh = mu + eps * std
        # log N(x; mu, std) - log |d tanh(x)/dx|, the second written stably as the reference's
        log_jacobian = 2.0 * (math.log(2.0) - pre_tanh - F.softplus(-2.0 * pre_tanh))
        log_prob = torch.distributions.Normal(mu, std).log_prob(pre_tanh) - log_jacobian
        return torch.tanh(pre_tanh), log_prob.sum(-1, keepdim=True)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.distribution(obs)[0])


@register("cql", CQLConfig, "Conservative Q-learning on SAC, a single-task reference "
                            "(zero-shot-rl's)")
class CQLAgent(SingleTaskAgent):
    def __init__(self, cfg: CQLConfig, obs_dim: int, action_dim: int,
                 device: str | torch.device, seed: int, tasks: Sequence[str] = ("task",)):
        super().__init__(cfg, obs_dim, action_dim, device, seed, tasks)
        width, depth, bounds = cfg.hidden_dim, cfg.hidden_layers, (cfg.log_std_min,
                                                                    cfg.log_std_max)

        def build() -> tuple[TaskPolicies, nn.ModuleList]:  # one seeded stream: actors, critics
            actors = TaskPolicies([SquashedGaussianActor(obs_dim, action_dim, width, depth,
                                                         bounds) for _ in tasks])
            return actors, nn.ModuleList(DoubleQ(obs_dim, action_dim, width, depth, False)
                                         for _ in tasks)

        policies, critics = build_seeded(seed, build)
        self.model = policies.to(self.device)
        self.critics = critics.to(self.device)
        self.critic_targets = copy.deepcopy(self.critics).requires_grad_(False)
        # per task: the SAC temperature and the Lagrange multiplier (as parameters of modules,
        # so that they travel in checkpoints)
        self.temperature = nn.ParameterDict({
            "log_alpha": nn.Parameter(torch.full((len(tasks),), math.log(cfg.init_temperature),
                                                 device=self.device)),
            "log_cql_alpha": nn.Parameter(torch.zeros(len(tasks), device=self.device))})
        self.actor_opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr_actor)
        self.critic_opt = torch.optim.Adam(self.critics.parameters(), lr=cfg.lr_critic)
        self.alpha_opt = torch.optim.Adam([self.temperature["log_alpha"]], lr=cfg.lr_alpha)
        self.cql_alpha_opt = torch.optim.Adam([self.temperature["log_cql_alpha"]],
                                              lr=cfg.lr_critic)
        self.updates = 0  # the reference's `step`: which updates move the actor and the target

    state_attributes = ("model", "critics", "critic_targets", "temperature", "actor_opt",
                        "critic_opt", "alpha_opt", "cql_alpha_opt")

    # Eager under compile_update: the counter is a Python int, which a compiled graph would
    # specialise on (a retrace every update); the two answers are what the graphs branch on.
    @torch.compiler.disable
    def _due(self) -> tuple[bool, bool]:
        """(this update moves the actor, this update moves the targets), from the counter."""
        return (self.updates % self.cfg.actor_update_every == 0,
                self.updates % self.cfg.target_update_every == 0)

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "updates": self.updates}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.updates = int(state["updates"])

    def _repeated_q(self, t: int, obs: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Q_k of task t at every (s_i, a_ji): obs [N, o], actions [n, N, a] -> [2, n, N]."""
        n = actions.shape[0]
        q = self.critics[t](obs.unsqueeze(0).expand(n, -1, -1).reshape(-1, obs.shape[-1]),
                            actions.reshape(-1, actions.shape[-1]))
        return q.reshape(2, n, -1)

    def _critic_terms(self, t: int, batch: Batch, reward: torch.Tensor
                      ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Task t's TD loss, conservative penalty (both with gradients) and mean Q."""
        cfg, actor, n = self.cfg, self.model.policies[t], self.cfg.cql_samples
        alpha = self.temperature["log_alpha"][t].exp().detach()
        with torch.no_grad():
            next_action, next_log_prob = actor.sample(batch.next_obs, self.generator)
            target_v = (self.critic_targets[t](batch.next_obs, next_action).min(0).values
                        - alpha * next_log_prob.squeeze(-1))
            target_q = reward + cfg.gamma * target_v
        q = self.critics[t](batch.obs, batch.action)  # [2, N]
        td_loss = ((q - target_q) ** 2).mean(1).sum()
        with torch.no_grad():
            shape = (n, len(batch), self.action_dim)
            random = torch.empty(shape, device=self.device).uniform_(-1, 1,
                                                                     generator=self.generator)
            at_obs, _ = actor.sample(batch.obs.unsqueeze(0).expand(n, -1, -1), self.generator)
            at_next, _ = actor.sample(batch.next_obs.unsqueeze(0).expand(n, -1, -1),
                                      self.generator)
        # the reference scores the policy's s' actions at s (its _repeated_critic_apply)
        candidates = torch.cat([self._repeated_q(t, batch.obs, random),
                                self._repeated_q(t, batch.obs, at_obs),
                                self._repeated_q(t, batch.obs, at_next), q.unsqueeze(1)], 1)
        penalty = torch.logsumexp(candidates, dim=1).mean(1).sum() - q.sum(0).mean()
        return td_loss, penalty, q.mean().detach()

    def _penalty_weights(self, penalties: torch.Tensor) -> torch.Tensor:
        """cql_alpha per task [T]; with ``cql_lagrange`` the multipliers first take one step
        on -0.5 alpha (penalty - target), as the reference's (before its critic step)."""
        cfg = self.cfg
        if not cfg.cql_lagrange:
            return torch.full_like(penalties, cfg.cql_alpha).detach()
        log_cql_alpha = self.temperature["log_cql_alpha"]
        multiplier_loss = (-0.5 * log_cql_alpha.exp().clamp(0.0, 1e6)
                           * (penalties - cfg.cql_target_penalty)).sum()
        self.cql_alpha_opt.zero_grad(set_to_none=True)
        multiplier_loss.backward(retain_graph=True, inputs=[log_cql_alpha])
        self.cql_alpha_opt.step()
        return log_cql_alpha.exp().clamp(0.0, 1e6).detach()

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        cfg, rewards = self.cfg, self.task_rewards(batch)  # rewards [N, T]
        terms = [self._critic_terms(t, batch, rewards[:, t]) for t in range(len(self.tasks))]
        td_losses, penalties, q_means = (torch.stack(column) for column in zip(*terms,
                                                                                strict=True))
        critic_losses = td_losses + self._penalty_weights(penalties) * penalties  # [T]
        self.critic_opt.zero_grad(set_to_none=True)
        critic_losses.sum().backward(inputs=list(self.critics.parameters()))
        self.critic_opt.step()
        metrics = {"critic_loss": critic_losses.mean().detach(),
                   "cql_penalty": penalties.mean().detach(), "q": q_means.mean()}
        moves_actor, moves_targets = self._due()
        if moves_actor:
            actor_metrics = self._update_actor(batch)  # a local: see FBAgent.update
            metrics.update(actor_metrics)
        if moves_targets:
            for critic, target in zip(self.critics, self.critic_targets, strict=True):
                polyak_update_(target, critic, cfg.tau)
        self.updates += 1
        return metrics

    def _update_actor(self, batch: Batch) -> dict[str, torch.Tensor]:
        log_alpha = self.temperature["log_alpha"]
        losses, log_probs = [], []
        for t, actor in enumerate(self.model.policies):
            action, log_prob = actor.sample(batch.obs, self.generator)
            q = self.critics[t](batch.obs, action).min(0).values
            losses.append((log_alpha[t].exp().detach() * log_prob.squeeze(-1) - q).mean())
            log_probs.append(log_prob.squeeze(-1))
        self.actor_opt.zero_grad(set_to_none=True)
        torch.stack(losses).sum().backward(inputs=list(self.model.parameters()))
        self.actor_opt.step()
        out = {"actor_loss": torch.stack(losses).mean().detach()}
        if self.cfg.learnable_temperature:
            target_entropy = -self.action_dim
            alpha_losses = [(log_alpha[t].exp() * (-lp - target_entropy).detach()).mean()
                            for t, lp in enumerate(log_probs)]
            self.alpha_opt.zero_grad(set_to_none=True)
            torch.stack(alpha_losses).sum().backward(inputs=[log_alpha])
            self.alpha_opt.step()
        out["alpha"] = log_alpha.exp().mean().detach()
        return out
