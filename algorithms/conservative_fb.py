"""The conservative FB family (Jeen, Bewley & Cullen 2023): VCFB and MCFB's shared base.

:class:`ConservativeFBAgent` is FB (``algorithms/fb.py``) plus alpha * penalty, where the penalty
is computed from F at S = n_uniform + 3 * n_policy action samples per state and alpha is tuned by
dual ascent towards a target. VCFB (``algorithms/vcfb.py``, on Q = F^T z) and MCFB
(``algorithms/mcfb.py``, on M = F^T B(s')) fill in :meth:`ConservativeFBAgent.penalty`.
Defaults: zero-shot-rl's ``agents/cfb/config.yaml``. Formulas: ``docs/methods/{vcfb,mcfb}.md``.

Shape letters: N = batch, k = F heads, S = action samples per state, d = z dim.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass
from typing import Any

import torch

from algorithms.fb import FBAgent, FBConfig
from zsrl_bench.data.batch import Batch


def logsumexp_penalty(sampled: torch.Tensor, data: torch.Tensor) -> torch.Tensor:
    """Conservative (CQL-style) penalty of VCFB and MCFB, summed over heads.

    sampled [k, S, ...]: values at S action samples per entry; data [k, ...]: values at the
    dataset action. Returns sum_k [ mean(logsumexp_S sampled_k) - mean(data_k) ] (scalar), the
    means running over every remaining entry. VCFB passes Q's ([k, S, N] and [k, N]); MCFB
    passes M's ([k, S, N, N] and [k, N, N], diagonal included).
    """
    k = sampled.shape[0]
    soft_max = torch.logsumexp(sampled, dim=1)  # k x ...
    return (soft_max.reshape(k, -1).mean(-1) - data.reshape(k, -1).mean(-1)).sum()


def lagrange_alpha_loss(alpha: torch.Tensor, penalty: torch.Tensor, target: float) -> torch.Tensor:
    """Dual loss of the penalty weight: -0.5 * alpha * (penalty - target) (scalar).

    Minimising it in log alpha raises alpha while the (detached) penalty exceeds ``target`` and
    lowers it otherwise.
    """
    return -0.5 * alpha * (penalty - target)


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


class ConservativeFBAgent(FBAgent):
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
        obs = torch.cat([batch.obs.repeat(u, 1), policy_obs])  # (u+2p)N x o
        # phi(s, z) does not depend on the action: s and s' are embedded once each, s's
        # embedding tiled for the uniform and pi(s) rows, s''s for the pi(s') rows
        sampled = self.model.forward_net.many_actions(
            obs, torch.cat([uniform, policy]), torch.cat([batch.obs, batch.next_obs]),
            z.repeat(2, 1), [(n, u + p), (n, p)])  # k x (u+2p)N x d
        sampled = sampled.view(f.shape[0], u + 2 * p, n, -1)  # k x (u+2p) x N x d
        dataset = f.unsqueeze(1).expand(-1, p, -1, -1)  # k x p x N x d
        return torch.cat([sampled, dataset], dim=1)  # k x S x N x d

    @abc.abstractmethod
    def penalty(self, batch: Batch, z: torch.Tensor, f_samples: torch.Tensor, f: torch.Tensor,
                b: torch.Tensor, m_mat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The conservative penalty (scalar, with gradient) and the mean sampled value (metric).

        f_samples [k, S, N, d]; f [k, N, d]; b = B(s') [N, d]; m_mat [k, N, N]. VCFB and MCFB
        define it; this base registers no method.
        """

    def _alpha(self) -> torch.Tensor:
        return self.log_alpha.exp().clamp(0.0, self.cfg.alpha_max)

    # Eager under compile_update: a compiled graph's outputs share one autograd node, so a
    # backward through alpha_loss computed inside the graph would free what the F/B backward
    # needs; here alpha_loss starts from the detached penalty and log_alpha alone.
    @torch.compiler.disable
    def _alpha_step(self, penalty: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """One Adam step on log alpha for a detached ``penalty``: (new alpha, alpha loss)."""
        alpha_loss = lagrange_alpha_loss(self._alpha(), penalty, self.cfg.target_penalty)
        self.alpha_optimizer.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.alpha_optimizer.step()
        return self._alpha().detach(), alpha_loss.detach()

    def extra_fb_loss(self, batch: Batch, z: torch.Tensor, f: torch.Tensor, b: torch.Tensor,
                      m_mat: torch.Tensor) -> tuple[torch.Tensor | None, dict[str, torch.Tensor]]:
        """alpha * penalty; with ``lagrange`` one Adam step on log alpha first (as zero-shot-rl)."""
        penalty, sampled_mean = self.penalty(batch, z, self.sampled_forward(batch, z, f), f, b,
                                             m_mat)
        metrics = {"conservative_penalty": penalty, "penalty_sampled_mean": sampled_mean}
        if self.cfg.lagrange:
            alpha, metrics["alpha_loss"] = self._alpha_step(penalty.detach())
        else:
            alpha = torch.tensor(self.cfg.alpha, device=self.device)
        metrics["alpha"] = alpha
        return alpha * penalty, metrics

    state_attributes = (*FBAgent.state_attributes, "alpha_optimizer")

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "log_alpha": self.log_alpha.detach().clone()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
