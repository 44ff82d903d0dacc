"""Network building blocks shared by the FB family, SF-LAP, HILP and BREEZE.

Shape letters: B = batch, o = observation dim, a = action dim, d = z dim, n = ensemble size.

What each method takes from here:
- FB / VCFB / MCFB: :class:`ForwardNet` F(s, a, z), :class:`BackwardNet` B(s), :class:`ActorNet`
  pi(s, z), in the :class:`Layout` named by the config's ``arch`` (default ``zero_shot_rl``, the
  code the BREEZE paper ran; ``controllable_agent`` as a switch).
- SF-LAP: psi(s, a, z) is a :class:`ForwardNet`, the actor an :class:`ActorNet` (zero-shot-rl
  layout); phi(s) a :class:`BackwardNet` with 3 hidden layers and a LayerNorm-Tanh input block.
- HILP: psi and actor in the ``controllable_agent`` layout (HILP's code is a copy of it); phi(s)
  an :func:`mlp` with ``layernorm_tanh_first=True``.
- BREEZE: V(s, z) is an :func:`mlp`; its ``fb_enhancement=false`` ablation uses FB's F and B.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import nn


def mlp(in_dim: int, hidden_dims: Sequence[int], out_dim: int, *,
        layernorm_tanh_first: bool = False, activation: type[nn.Module] = nn.ReLU,
        out_activation: bool = False) -> nn.Sequential:
    """A plain MLP: [B, in_dim] -> [B, out_dim].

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


def orthogonal_init_(module: nn.Module) -> nn.Module:
    """Orthogonal weights and zero biases for every linear layer in ``module`` (in place).

    Covers ``nn.Linear`` and :class:`EnsembleLinear` (each member gets its own orthogonal matrix).
    LayerNorm keeps its default (weight 1, bias 0). Returns ``module`` for chaining.
    """
    with torch.no_grad():
        for m in module.modules():
            if isinstance(m, nn.Linear):
                nn.init.orthogonal_(m.weight)
                if m.bias is not None:
                    m.bias.zero_()
            elif isinstance(m, EnsembleLinear):
                for member_weight in m.weight:  # [in, out] view of each member
                    nn.init.orthogonal_(member_weight)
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

    Weight [n, in, out], bias [n, 1, out]. Input [n, B, in] (one batch per member) or [B, in]
    (the same batch for every member) -> output [n, B, out].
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

    Input [B, in] (shared) or [n, B, in] -> output [n, B, out]. Layers: EnsembleLinear-act for each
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


@dataclass(frozen=True)
class Layout:
    """Where a reference codebase puts normalisation, how deep its MLPs are, how it initialises.

    The widths (preprocessor dims, hidden sizes) are config fields; a layout fixes the rest of the
    F / B / actor networks (:class:`ForwardNet`, :class:`BackwardNet`, :class:`ActorNet`).
    """

    preprocessor_layernorm_tanh: bool  # first preprocessor layer Linear-LayerNorm-Tanh
    forward_head_hidden_layers: int  # hidden layers of each F head
    backward_hidden_layers: int  # hidden layers of B
    backward_layernorm_tanh: bool  # first B layer Linear-LayerNorm-Tanh
    actor_hidden_layers: int  # hidden layers of the actor trunk after the preprocessors
    actor_layernorm_tanh: bool  # first actor-trunk layer Linear-LayerNorm-Tanh
    orthogonal_init: bool  # orthogonal weights, zero biases (else PyTorch's default init)


LAYOUTS: dict[str, Layout] = {
    # enjeeneer/zero-shot-rl, agents/fb/models.py + agents/base.py (AbstractMLP, AbstractActor)
    # at agents/fb/config.yaml: what the BREEZE paper ran for FB, VCFB, MCFB and SF-LAP
    "zero_shot_rl": Layout(preprocessor_layernorm_tanh=False, forward_head_hidden_layers=2,
                           backward_hidden_layers=3, backward_layernorm_tanh=False,
                           actor_hidden_layers=2, actor_layernorm_tanh=True,
                           orthogonal_init=False),
    # facebookresearch/controllable_agent, url_benchmark/agent/fb_modules.py (preprocess=True,
    # add_trunk=False), also seohongpark/HILP's hilp_zsrl copy of it
    "controllable_agent": Layout(preprocessor_layernorm_tanh=True, forward_head_hidden_layers=1,
                                 backward_hidden_layers=2, backward_layernorm_tanh=True,
                                 actor_hidden_layers=1, actor_layernorm_tanh=False,
                                 orthogonal_init=True),
}


def layout(name: str) -> Layout:
    """The :class:`Layout` called ``name``; unknown names list the known ones."""
    if name not in LAYOUTS:
        raise ValueError(f"arch={name!r} is not a known layout: expected one of "
                         f"{', '.join(LAYOUTS)}")
    return LAYOUTS[name]


def _init_(module: nn.Module, orthogonal: bool) -> None:
    if orthogonal:
        orthogonal_init_(module)


class ForwardNet(nn.Module):
    """F(s, a, z) with ``n_heads`` heads (also the shape of SF-LAP's psi and HILP's SFs).

    Two preprocessors embed phi(s, a) and phi(s, z) (MLPs whose last width is the embedding size,
    ReLU at the end; the first layer Linear-LayerNorm-Tanh where the layout says so); their
    concatenation feeds the heads, one :class:`EnsembleMLP`
    [Linear(2*embed, hidden)-ReLU] x ``layout.forward_head_hidden_layers``-Linear(hidden, d).

    forward: obs [B, o], action [B, a], z [B, d] -> [n_heads, B, d].
    """

    def __init__(self, obs_dim: int, action_dim: int, z_dim: int, hidden_dim: int = 1024,
                 preprocessor_dims: Sequence[int] = (1024, 1024, 512), n_heads: int = 2, *,
                 arch: Layout = LAYOUTS["zero_shot_rl"]) -> None:
        super().__init__()
        *pre_hidden, embed_dim = preprocessor_dims
        ln_tanh = arch.preprocessor_layernorm_tanh
        self.obs_action_embed = mlp(obs_dim + action_dim, pre_hidden, embed_dim,
                                    layernorm_tanh_first=ln_tanh, out_activation=True)
        self.obs_z_embed = mlp(obs_dim + z_dim, pre_hidden, embed_dim,
                               layernorm_tanh_first=ln_tanh, out_activation=True)
        self.heads = EnsembleMLP(2 * embed_dim, [hidden_dim] * arch.forward_head_hidden_layers,
                                 z_dim, n_heads)
        self.n_heads = n_heads
        _init_(self, arch.orthogonal_init)

    def forward(self, obs: torch.Tensor, action: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        h_sa = self.obs_action_embed(torch.cat([obs, action], dim=-1))  # B x embed
        h_sz = self.obs_z_embed(torch.cat([obs, z], dim=-1))  # B x embed
        return self.heads(torch.cat([h_sa, h_sz], dim=-1))  # n_heads x B x d


class BackwardNet(nn.Module):
    """B(s): an MLP [Linear(o, h)-act] x hidden_layers-Linear(h, d), optionally sqrt(d)-normalised.

    With ``layernorm_tanh_first`` the first hidden layer is Linear-LayerNorm-Tanh (ReLU after the
    others). :meth:`from_layout` builds FB's B for a reference layout; SF-LAP's phi(s) is
    ``BackwardNet(o, d, 256, 3, layernorm_tanh_first=True)``. forward: obs [B, o] -> [B, d].
    """

    def __init__(self, obs_dim: int, z_dim: int, hidden_dim: int = 256, hidden_layers: int = 3,
                 normalize: bool = True, *, layernorm_tanh_first: bool = False,
                 orthogonal: bool = False) -> None:
        super().__init__()
        self.net = mlp(obs_dim, [hidden_dim] * hidden_layers, z_dim,
                       layernorm_tanh_first=layernorm_tanh_first)
        self.normalize = normalize
        _init_(self, orthogonal)

    @classmethod
    def from_layout(cls, obs_dim: int, z_dim: int, hidden_dim: int, arch: Layout,
                    normalize: bool = True) -> BackwardNet:
        """FB's B in the layout ``arch`` (depth, input block and init from the layout)."""
        return cls(obs_dim, z_dim, hidden_dim, arch.backward_hidden_layers, normalize,
                   layernorm_tanh_first=arch.backward_layernorm_tanh,
                   orthogonal=arch.orthogonal_init)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out = self.net(obs)
        return sqrt_d_normalize(out) if self.normalize else out


ACTION_CLAMP_EPS = 1e-6  # the references' TruncatedNormal clamps to [-1 + eps, 1 - eps]


def clipped_gaussian_sample(mean: torch.Tensor, std: float, clip: float,
                            generator: torch.Generator | None = None) -> torch.Tensor:
    """TD3-style noisy action: clamp(mean + clamp(std * eps, -clip, clip), -1 + 1e-6, 1 - 1e-6),
    eps ~ N(0, I).

    mean [B, a] -> [B, a]. The outer clamp is straight-through (gradient of the identity), as the
    references' truncated normal (zero-shot-rl and controllable_agent ``utils.TruncatedNormal``)
    does, so saturated actions still pass gradients to the actor. ``generator=None`` draws from
    the global RNG of ``mean``'s device.
    """
    eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
    action = mean + (std * eps).clamp(-clip, clip)
    bound = 1.0 - ACTION_CLAMP_EPS
    return action + (action.clamp(-bound, bound) - action).detach()


class ActorNet(nn.Module):
    """Deterministic TD3-style actor pi(s, z) with F's two-preprocessor design.

    Preprocessors phi(s) and phi(s, z) (as F's), concatenated, then a trunk of
    ``layout.actor_hidden_layers`` hidden layers of ``hidden_dim`` (the first Linear-LayerNorm-
    Tanh where the layout says so, ReLU otherwise), Linear(hidden, a) and tanh.
    forward: obs [B, o], z [B, d] -> mean action [B, a] in (-1, 1).
    """

    def __init__(self, obs_dim: int, action_dim: int, z_dim: int, hidden_dim: int = 1024,
                 preprocessor_dims: Sequence[int] = (1024, 1024, 512), *,
                 arch: Layout = LAYOUTS["zero_shot_rl"]) -> None:
        super().__init__()
        *pre_hidden, embed_dim = preprocessor_dims
        ln_tanh = arch.preprocessor_layernorm_tanh
        self.obs_embed = mlp(obs_dim, pre_hidden, embed_dim,
                             layernorm_tanh_first=ln_tanh, out_activation=True)
        self.obs_z_embed = mlp(obs_dim + z_dim, pre_hidden, embed_dim,
                               layernorm_tanh_first=ln_tanh, out_activation=True)
        self.policy = mlp(2 * embed_dim, [hidden_dim] * arch.actor_hidden_layers, action_dim,
                          layernorm_tanh_first=arch.actor_layernorm_tanh)
        _init_(self, arch.orthogonal_init)

    def forward(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        h_s = self.obs_embed(obs)  # B x embed
        h_sz = self.obs_z_embed(torch.cat([obs, z], dim=-1))  # B x embed
        return torch.tanh(self.policy(torch.cat([h_s, h_sz], dim=-1)))  # B x a

    def sample(self, obs: torch.Tensor, z: torch.Tensor, std: float, clip: float,
               generator: torch.Generator | None = None) -> torch.Tensor:
        """Noisy action (see :func:`clipped_gaussian_sample`): [B, o], [B, d] -> [B, a]."""
        return clipped_gaussian_sample(self(obs, z), std, clip, generator)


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
