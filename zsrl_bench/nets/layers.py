"""Method-neutral network blocks: MLPs, batched ensembles, init, normalisation, parameter updates.

Shape letters: N = batch (B is the backward map), n = ensemble size, d = output (z) dim.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from torch import nn


def mlp(in_dim: int, hidden_dims: Sequence[int], out_dim: int, *,
        layernorm_tanh_first: bool = False, activation: type[nn.Module] = nn.ReLU,
        out_activation: bool = False) -> nn.Sequential:
    """A plain MLP: [N, in_dim] -> [N, out_dim].

    Layers: Linear(in, h0)-act, Linear(h0, h1)-act, ..., Linear(h_last, out)[-act].

    Args:
        layernorm_tanh_first: the first hidden layer is Linear-LayerNorm-Tanh instead of
            Linear-act (controllable_agent's input block, which keeps the first features bounded).
        activation: activation class used after every other hidden layer.
        out_activation: also apply ``activation`` after the output layer (feature extractors such
            as F's preprocessors end in a ReLU embedding).
    """
    if layernorm_tanh_first and not hidden_dims:
        raise ValueError("layernorm_tanh_first needs at least one hidden layer")
    layers: list[nn.Module] = []
    prev = in_dim
    for i, width in enumerate(hidden_dims):
        layers.append(nn.Linear(prev, width))
        if i == 0 and layernorm_tanh_first:
            layers += [nn.LayerNorm(width), nn.Tanh()]
        else:
            layers.append(activation())
        prev = width
    layers.append(nn.Linear(prev, out_dim))
    if out_activation:
        layers.append(activation())
    return nn.Sequential(*layers)


def orthogonal_init_(module: nn.Module, ensemble_gain: float = 1.0) -> nn.Module:
    """Orthogonal weights and zero biases for every linear layer in ``module`` (in place).

    Covers ``nn.Linear`` (gain 1) and :class:`EnsembleLinear` (each member gets its own
    orthogonal matrix, scaled by ``ensemble_gain``). LayerNorm keeps its default (weight 1,
    bias 0). Returns ``module`` for chaining.
    """
    with torch.no_grad():
        for m in module.modules():
            if isinstance(m, nn.Linear):
                nn.init.orthogonal_(m.weight)
                if m.bias is not None:
                    m.bias.zero_()
            elif isinstance(m, EnsembleLinear):
                for member_weight in m.weight:  # [in, out] view of each member
                    nn.init.orthogonal_(member_weight, gain=ensemble_gain)
                m.bias.zero_()
    return module


def sqrt_d_normalize(x: torch.Tensor, eps: float = 1e-12) -> torch.Tensor:
    """Rescale the last dim to norm sqrt(d): [..., d] -> [..., d].

    A zero vector stays zero (the norm is clamped at ``eps``, 1e-12 as ``F.normalize`` in the
    references), so no NaN appears.
    """
    d = x.shape[-1]
    return math.sqrt(d) * torch.nn.functional.normalize(x, dim=-1, eps=eps)


class EnsembleLinear(nn.Module):
    """n independent linear layers evaluated as one batched matmul.

    Weight [n, in, out], bias [n, 1, out]. Input [n, N, in] (one batch per member) or [N, in]
    (the same batch for every member) -> output [n, N, out].
    """

    def __init__(self, in_dim: int, out_dim: int, n: int) -> None:
        super().__init__()
        self.in_dim, self.out_dim, self.n = in_dim, out_dim, n
        self.weight = nn.Parameter(torch.empty(n, in_dim, out_dim))
        self.bias = nn.Parameter(torch.empty(n, 1, out_dim))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Same distribution as ``nn.Linear``'s default: U(-1/sqrt(in), 1/sqrt(in))."""
        bound = 1.0 / math.sqrt(self.in_dim)
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.n, -1, -1)  # shared input, no copy
        return torch.baddbmm(self.bias, x, self.weight)

    def extra_repr(self) -> str:
        return f"in_dim={self.in_dim}, out_dim={self.out_dim}, n={self.n}"


class EnsembleMLP(nn.Module):
    """n independent MLPs built from :class:`EnsembleLinear`.

    Input [N, in] (shared) or [n, N, in] -> output [n, N, out]. Layers: EnsembleLinear-act for each
    hidden width, then EnsembleLinear(h_last, out).
    """

    def __init__(self, in_dim: int, hidden_dims: Sequence[int], out_dim: int, n: int, *,
                 activation: type[nn.Module] = nn.ReLU) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        prev = in_dim
        for width in hidden_dims:
            layers += [EnsembleLinear(prev, width, n), activation()]
            prev = width
        layers.append(EnsembleLinear(prev, out_dim, n))
        self.net = nn.Sequential(*layers)
        self.n = n

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


ACTION_CLAMP_EPS = 1e-6  # the references' TruncatedNormal clamps to [-1 + eps, 1 - eps]


def clipped_gaussian_sample(mean: torch.Tensor, std: float, clip: float,
                            generator: torch.Generator | None = None) -> torch.Tensor:
    """TD3-style noisy action: clamp(mean + clamp(std * eps, -clip, clip), -1 + 1e-6, 1 - 1e-6),
    eps ~ N(0, I).

    mean [N, a] -> [N, a]. The outer clamp is straight-through (gradient of the identity), as the
    references' truncated normal (zero-shot-rl and controllable_agent ``utils.TruncatedNormal``)
    does, so saturated actions still pass gradients to the actor. ``generator=None`` draws from
    the global RNG of ``mean``'s device.
    """
    eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
    action = mean + (std * eps).clamp(-clip, clip)
    bound = 1.0 - ACTION_CLAMP_EPS
    return action + (action.clamp(-bound, bound) - action).detach()


@torch.no_grad()
def polyak_update_(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target <- (1 - tau) * target + tau * source for every parameter, in place.

    One fused ``_foreach`` call per operation instead of a Python loop over parameters. Buffers
    (if any) are copied.
    """
    target_params = list(target.parameters())
    source_params = list(source.parameters())
    if len(target_params) != len(source_params):
        raise ValueError("target and source have different parameter lists")
    torch._foreach_mul_(target_params, 1.0 - tau)
    torch._foreach_add_(target_params, source_params, alpha=tau)
    for t_buf, s_buf in zip(target.buffers(), source.buffers(), strict=True):
        t_buf.copy_(s_buf)


def clamp_grads_(params: list[nn.Parameter], value: float) -> None:
    """Element-wise gradient clamp to +-value (zero-shot-rl, BREEZE), fused; value <= 0 disables
    it. Parameters without a gradient are skipped."""
    grads = [p.grad for p in params if p.grad is not None]
    if value > 0 and grads:
        torch._foreach_clamp_min_(grads, -value)
        torch._foreach_clamp_max_(grads, value)
