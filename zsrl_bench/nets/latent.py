"""Meta Motivo's network layout, as marbaga/td_jepa_public runs it (``metamotivo/nn_models.py``).

TD-JEPA, RLDP, BYOL, BYOL-gamma and ICVF (``algorithms/td_jepa.py``, ``rldp.py``,
``latent_successor_features.py``, ``byol.py``, ``icvf.py``) build every network from here:

- :func:`encoder`: a state (or latent) encoder, Meta Motivo's ``BackwardMap``:
  Linear-LayerNorm-Tanh, (hidden_layers - 1) x [Linear-ReLU], Linear, optional sqrt(d) norm;
  ``hidden_layers=0`` is one Linear (the "left" encoders and TD-JEPA's phi).
- :class:`ParallelForward`: ``ForwardMap``, a batched ensemble P_k(x, z, a): the embeddings of
  [x; z] and [x; a] are ensembled too (unlike ``nets.forward_backward.ForwardNet``, whose
  preprocessors the heads share).
- :class:`ParallelPredictor`: ``VForwardMap``, P_k(x, c) from the embeddings of [x; c] and x
  (the latent next-state predictors of BYOL and RLDP: x a latent, c an action).
- :class:`LatentActor`: the actor on an encoded state, embeddings of [x; z] and x.
- :func:`init_`: ``weight_init``: orthogonal Linear weights (gain 1), orthogonal ensemble weights
  per member with gain sqrt(2), zero biases, unit LayerNorms.

Shape letters: N = batch, k = ensemble members, i = input width, d = output width.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from zsrl_bench.nets.layers import (
    EnsembleLinear,
    clipped_gaussian_sample,
    orthogonal_init_,
    sqrt_d_normalize,
)


class SqrtDNorm(nn.Module):
    """x -> sqrt(d) * x / ||x|| over the last dim (Meta Motivo's ``Norm``): [..., d] -> [..., d]."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return sqrt_d_normalize(x)


class EnsembleLayerNorm(nn.Module):
    """k LayerNorms over the last dim with their own affine weights [k, 1, h]: [k, N, h] -> same."""

    def __init__(self, width: int, n: int, eps: float = 1e-5) -> None:
        super().__init__()
        self.width, self.eps = width, eps
        self.weight = nn.Parameter(torch.ones(n, 1, width))
        self.bias = nn.Parameter(torch.zeros(n, 1, width))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        normed = nn.functional.layer_norm(x, (self.width,), None, None, self.eps)
        return normed * self.weight + self.bias


def encoder(in_dim: int, out_dim: int, hidden_dim: int = 256, hidden_layers: int = 2,
            normalize: bool = True) -> nn.Sequential:
    """Meta Motivo's ``BackwardMap``: [N, in_dim] -> [N, out_dim].

    hidden_layers >= 1: Linear(in, h)-LayerNorm-Tanh, (hidden_layers - 1) x [Linear(h, h)-ReLU],
    Linear(h, out); hidden_layers = 0: Linear(in, out). Then sqrt(d) normalisation if asked.
    """
    if hidden_layers == 0:
        layers: list[nn.Module] = [nn.Linear(in_dim, out_dim)]
    else:
        layers = [nn.Linear(in_dim, hidden_dim), nn.LayerNorm(hidden_dim), nn.Tanh()]
        for _ in range(hidden_layers - 1):
            layers += [nn.Linear(hidden_dim, hidden_dim), nn.ReLU()]
        layers.append(nn.Linear(hidden_dim, out_dim))
    if normalize:
        layers.append(SqrtDNorm())
    return nn.Sequential(*layers)


def _embedding(in_dim: int, hidden_dim: int, n: int | None) -> nn.Sequential:
    """Meta Motivo's ``simple_embedding`` (2 layers): Linear(in, h)-LayerNorm-Tanh-
    Linear(h, h/2)-ReLU; an ensemble of ``n`` when n is given ([k, N, in] -> [k, N, h/2])."""
    if n is None:
        return nn.Sequential(nn.Linear(in_dim, hidden_dim), nn.LayerNorm(hidden_dim), nn.Tanh(),
                             nn.Linear(hidden_dim, hidden_dim // 2), nn.ReLU())
    return nn.Sequential(EnsembleLinear(in_dim, hidden_dim, n), EnsembleLayerNorm(hidden_dim, n),
                         nn.Tanh(), EnsembleLinear(hidden_dim, hidden_dim // 2, n), nn.ReLU())


def _ensemble_head(hidden_dim: int, hidden_layers: int, out_dim: int, n: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for _ in range(hidden_layers):
        layers += [EnsembleLinear(hidden_dim, hidden_dim, n), nn.ReLU()]
    layers.append(EnsembleLinear(hidden_dim, out_dim, n))
    return nn.Sequential(*layers)


def _expand(n: int, *tensors: torch.Tensor) -> list[torch.Tensor]:
    """Each [N, i] tensor as [n, N, i] (a view); [n, N, i] ones unchanged."""
    return [t if t.dim() == 3 else t.unsqueeze(0).expand(n, -1, -1) for t in tensors]


class ParallelForward(nn.Module):
    """Meta Motivo's ``ForwardMap``, an ensemble of k maps P_k(x, z, a).

    Per member: e_z = emb([x; z]), e_a = emb([x; a]) (each Linear-LayerNorm-Tanh-Linear-ReLU to
    h/2), then [Linear(h, h)-ReLU] x hidden_layers, Linear(h, out) on [e_a; e_z].
    forward: x [N, i] (or [k, N, i]), z [N, dz], action [N, a] -> [k, N, out].
    """

    def __init__(self, in_dim: int, z_dim: int, action_dim: int, out_dim: int,
                 hidden_dim: int = 1024, hidden_layers: int = 1, n: int = 2) -> None:
        super().__init__()
        self.n = n
        self.embed_z = _embedding(in_dim + z_dim, hidden_dim, n)
        self.embed_sa = _embedding(in_dim + action_dim, hidden_dim, n)
        self.head = _ensemble_head(hidden_dim, hidden_layers, out_dim, n)

    def forward(self, x: torch.Tensor, z: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        x, z, action = _expand(self.n, x, z, action)
        e_z = self.embed_z(torch.cat([x, z], dim=-1))  # k x N x h/2
        e_a = self.embed_sa(torch.cat([x, action], dim=-1))  # k x N x h/2
        return self.head(torch.cat([e_a, e_z], dim=-1))  # k x N x out


class ParallelPredictor(nn.Module):
    """Meta Motivo's ``VForwardMap``, an ensemble of k maps P_k(x, c).

    Per member: e_c = emb([x; c]), e_x = emb(x), then the head of :class:`ParallelForward` on
    [e_x; e_c]. forward: x [N, i] or [k, N, i] (a rolled latent), c [N, c] -> [k, N, out].
    """

    def __init__(self, in_dim: int, cond_dim: int, out_dim: int, hidden_dim: int = 1024,
                 hidden_layers: int = 1, n: int = 2) -> None:
        super().__init__()
        self.n = n
        self.embed_z = _embedding(in_dim + cond_dim, hidden_dim, n)
        self.embed_s = _embedding(in_dim, hidden_dim, n)
        self.head = _ensemble_head(hidden_dim, hidden_layers, out_dim, n)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        x, cond = _expand(self.n, x, cond)
        e_c = self.embed_z(torch.cat([x, cond], dim=-1))  # k x N x h/2
        e_x = self.embed_s(x)  # k x N x h/2
        return self.head(torch.cat([e_x, e_c], dim=-1))  # k x N x out


class LatentActor(nn.Module):
    """Meta Motivo's ``Actor`` on an encoded state x: mean tanh(Linear(ReLU(Linear([e_x; e_z])))),
    e_z = emb([x; z]), e_x = emb(x); TD3-style noise for training samples.

    forward: x [N, i], z [N, d] -> mean action [N, a] in (-1, 1).
    """

    def __init__(self, in_dim: int, z_dim: int, action_dim: int, hidden_dim: int = 1024,
                 hidden_layers: int = 1) -> None:
        super().__init__()
        self.embed_z = _embedding(in_dim + z_dim, hidden_dim, None)
        self.embed_s = _embedding(in_dim, hidden_dim, None)
        layers: list[nn.Module] = []
        for _ in range(hidden_layers):
            layers += [nn.Linear(hidden_dim, hidden_dim), nn.ReLU()]
        layers.append(nn.Linear(hidden_dim, action_dim))
        self.policy = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        e_z = self.embed_z(torch.cat([x, z], dim=-1))  # N x h/2
        e_x = self.embed_s(x)  # N x h/2
        return torch.tanh(self.policy(torch.cat([e_x, e_z], dim=-1)))  # N x a

    def sample(self, x: torch.Tensor, z: torch.Tensor, std: float, clip: float,
               generator: torch.Generator | None = None) -> torch.Tensor:
        """Noisy action mean + clamp(std * eps, +-clip), straight-through clamped to the box."""
        return clipped_gaussian_sample(self(x, z), std, clip, generator)


def init_(module: nn.Module) -> nn.Module:
    """Meta Motivo's ``weight_init`` on a freshly built module, in place; returns ``module``.

    nn.Linear: orthogonal (gain 1), bias 0; :class:`EnsembleLinear`: each member's [in, out]
    matrix orthogonal with gain sqrt(2) (``calculate_gain("relu")``), bias 0; LayerNorms keep
    their construction values (weight 1, bias 0), as its reset gives. Other parameters (ICVF's
    A and B) keep their own init.
    """
    return orthogonal_init_(module, ensemble_gain=math.sqrt(2.0))
