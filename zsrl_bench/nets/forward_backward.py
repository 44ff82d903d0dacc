"""The FB-shaped networks: F(s, a, z), a state embedding (B(s), SF-LAP's phi(s)), the actor.

Shape letters: N = batch (B is the backward map), o = observation dim, a = action dim, d = z dim.

What each method takes from here:
- FB / VCFB / MCFB: :class:`ForwardNet` F(s, a, z), :class:`StateEmbedding` B(s), :class:`ActorNet`
  pi(s, z), in the :class:`Layout` named by the config's ``arch`` (default ``zero_shot_rl``, the
  code the BREEZE paper ran; ``controllable_agent`` as a switch).
- SF-LAP: psi(s, a, z) is a :class:`ForwardNet`, the actor an :class:`ActorNet` (zero-shot-rl
  layout); phi(s) a :class:`StateEmbedding` with 3 hidden layers and a LayerNorm-Tanh input block.
- HILP: psi and actor in the ``controllable_agent`` layout (HILP's code is a copy of it).
- BREEZE: its ``fb_enhancement=false`` ablation uses FB's F and B.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import nn

from zsrl_bench.nets.layers import (
    EnsembleMLP,
    clipped_gaussian_sample,
    mlp,
    orthogonal_init_,
    sqrt_d_normalize,
)


@dataclass(frozen=True)
class Layout:
    """Where a reference codebase puts normalisation, how deep its MLPs are, how it initialises.

    The widths (preprocessor dims, hidden sizes) are config fields; a layout fixes the rest of the
    F / B / actor networks (:class:`ForwardNet`, :class:`StateEmbedding`, :class:`ActorNet`).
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

    forward: obs [N, o], action [N, a], z [N, d] -> [n_heads, N, d].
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
        h_sa = self.obs_action_embed(torch.cat([obs, action], dim=-1))  # N x embed
        h_sz = self.obs_z_embed(torch.cat([obs, z], dim=-1))  # N x embed
        return self.heads(torch.cat([h_sa, h_sz], dim=-1))  # n_heads x N x d

    def many_actions(self, obs: torch.Tensor, action: torch.Tensor, state_obs: torch.Tensor,
                     state_z: torch.Tensor, tiling: Sequence[tuple[int, int]]) -> torch.Tensor:
        """F for many actions per state, embedding each (state, z) pair once.

        obs [M, o], action [M, a]: the M rows; state_obs [G, o], state_z [G, d]: the distinct
        (s, z) pairs, in blocks; ``tiling`` [(rows, times), ...]: block after block, ``rows``
        pairs whose embeddings are tiled ``times`` times (as ``Tensor.repeat``), giving the M
        rows' pairs in order. Returns [n_heads, M, d], equal to ``forward`` on those rows, with
        phi(s, z) computed G times instead of M (VCFB's and MCFB's sampled actions).
        """
        h_sa = self.obs_action_embed(torch.cat([obs, action], dim=-1))  # M x embed
        h_sz = self.obs_z_embed(torch.cat([state_obs, state_z], dim=-1))  # G x embed
        blocks, start = [], 0
        for rows, times in tiling:
            blocks.append(h_sz[start:start + rows].repeat(times, 1))
            start += rows
        return self.heads(torch.cat([h_sa, torch.cat(blocks)], dim=-1))  # n_heads x M x d


class StateEmbedding(nn.Module):
    """An MLP of the state [Linear(o, h)-act] x hidden_layers-Linear(h, d), optionally
    sqrt(d)-normalised: FB's B(s), SF-LAP's phi(s).

    With ``layernorm_tanh_first`` the first hidden layer is Linear-LayerNorm-Tanh (ReLU after the
    others). :meth:`from_layout` builds FB's B for a reference layout; SF-LAP's phi(s) is
    ``StateEmbedding(o, d, 256, 3, layernorm_tanh_first=True)``. forward: obs [N, o] -> [N, d].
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
                    normalize: bool = True) -> StateEmbedding:
        """FB's B in the layout ``arch`` (depth, input block and init from the layout)."""
        return cls(obs_dim, z_dim, hidden_dim, arch.backward_hidden_layers, normalize,
                   layernorm_tanh_first=arch.backward_layernorm_tanh,
                   orthogonal=arch.orthogonal_init)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        out = self.net(obs)
        return sqrt_d_normalize(out) if self.normalize else out


class ActorNet(nn.Module):
    """Deterministic TD3-style actor pi(s, z) with F's two-preprocessor design.

    Preprocessors phi(s) and phi(s, z) (as F's), concatenated, then a trunk of
    ``layout.actor_hidden_layers`` hidden layers of ``hidden_dim`` (the first Linear-LayerNorm-
    Tanh where the layout says so, ReLU otherwise), Linear(hidden, a) and tanh.
    forward: obs [N, o], z [N, d] -> mean action [N, a] in (-1, 1).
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
        h_s = self.obs_embed(obs)  # N x embed
        h_sz = self.obs_z_embed(torch.cat([obs, z], dim=-1))  # N x embed
        return torch.tanh(self.policy(torch.cat([h_s, h_sz], dim=-1)))  # N x a

    def sample(self, obs: torch.Tensor, z: torch.Tensor, std: float, clip: float,
               generator: torch.Generator | None = None) -> torch.Tensor:
        """Noisy action (see :func:`clipped_gaussian_sample`): [N, o], [N, d] -> [N, a]."""
        return clipped_gaussian_sample(self(obs, z), std, clip, generator)


def fb_shaped_presets(successor: str, embedding: str) -> dict[str, dict[str, Any]]:
    """The ``demo`` and ``tiny`` sizes of a method with FB-shaped nets: ``successor`` names its
    F-like net's fields (``f`` or ``psi``), ``embedding`` its state net's width field."""
    sizes = {"demo": ((256, 128), 256, 128, 256, None), "tiny": ((32, 16), 32, 32, 32, 8)}
    out: dict[str, dict[str, Any]] = {}
    for name, (pre, hidden, embed, batch, z_dim) in sizes.items():
        out[name] = {f"{successor}_preprocessor_dims": pre, f"{successor}_hidden_dim": hidden,
                     embedding: embed, "actor_preprocessor_dims": pre,
                     "actor_hidden_dim": hidden, "batch_size": batch}
        if z_dim is not None:
            out[name] = {"z_dim": z_dim, **out[name]}
    return out
