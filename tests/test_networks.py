"""Shared network layers: shapes, init, normalisation, ensembles, Polyak updates, noisy actions."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from zsrl_bench.nets.forward_backward import ActorNet, ForwardNet, StateEmbedding
from zsrl_bench.nets.layers import (
    EnsembleLinear,
    EnsembleMLP,
    clipped_gaussian_sample,
    mlp,
    orthogonal_init_,
    polyak_update_,
    sqrt_d_normalize,
)


def test_mlp_layout_plain_and_layernorm_tanh_first():
    plain = mlp(3, [8, 8], 2)
    assert [type(m) for m in plain] == [nn.Linear, nn.ReLU, nn.Linear, nn.ReLU, nn.Linear]
    ln = mlp(3, [8, 8], 2, layernorm_tanh_first=True, out_activation=True)
    assert [type(m) for m in ln] == [nn.Linear, nn.LayerNorm, nn.Tanh, nn.Linear, nn.ReLU,
                                     nn.Linear, nn.ReLU]
    assert ln(torch.zeros(5, 3)).shape == (5, 2)
    assert isinstance(mlp(3, [], 2)[0], nn.Linear)
    with pytest.raises(ValueError):
        mlp(3, [], 2, layernorm_tanh_first=True)


def test_orthogonal_init_gives_orthonormal_weights_and_zero_bias():
    net = orthogonal_init_(nn.Sequential(nn.Linear(4, 6), EnsembleLinear(6, 3, n=2)))
    w = net[0].weight  # [6, 4]: columns orthonormal
    assert torch.allclose(w.T @ w, torch.eye(4), atol=1e-5)
    assert torch.count_nonzero(net[0].bias) == 0
    for member in net[1].weight:  # [6, 3] each
        assert torch.allclose(member.T @ member, torch.eye(3), atol=1e-5)
    assert torch.count_nonzero(net[1].bias) == 0


def test_sqrt_d_normalize_norm_is_sqrt_d_and_zero_is_safe():
    x = torch.tensor([[3.0, 4.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    out = sqrt_d_normalize(x)
    # row 0: (3, 4, 0, 0) / 5 * sqrt(4) = (1.2, 1.6, 0, 0)
    assert torch.allclose(out[0], torch.tensor([1.2, 1.6, 0.0, 0.0]))
    assert torch.equal(out[1], torch.zeros(4))
    many = sqrt_d_normalize(torch.randn(10, 50, generator=torch.Generator().manual_seed(0)))
    assert torch.allclose(many.norm(dim=-1), torch.full((10,), math.sqrt(50)), atol=1e-5)


def test_ensemble_linear_equals_loop_of_linears():
    torch.manual_seed(0)
    layer = EnsembleLinear(4, 3, n=5)
    x = torch.randn(5, 7, 4)
    out = layer(x)
    assert out.shape == (5, 7, 3)
    for i in range(5):
        ref = nn.Linear(4, 3)
        with torch.no_grad():
            ref.weight.copy_(layer.weight[i].T)
            ref.bias.copy_(layer.bias[i, 0])
        assert torch.allclose(out[i], ref(x[i]), atol=1e-6)
    shared = torch.randn(7, 4)  # a [B, in] input goes to every member
    assert torch.allclose(layer(shared), layer(shared.expand(5, 7, 4)))


def test_ensemble_mlp_equals_separate_mlps():
    torch.manual_seed(1)
    ens = EnsembleMLP(4, [6], 2, n=3)
    x = torch.randn(9, 4)
    out = ens(x)
    assert out.shape == (3, 9, 2)
    first, last = ens.net[0], ens.net[2]
    for i in range(3):
        hidden = torch.relu(x @ first.weight[i] + first.bias[i])
        assert torch.allclose(out[i], hidden @ last.weight[i] + last.bias[i], atol=1e-6)


def test_polyak_update_values():
    target, source = nn.Linear(2, 1), nn.Linear(2, 1)
    with torch.no_grad():
        target.weight.fill_(2.0)
        target.bias.fill_(-4.0)
        source.weight.fill_(12.0)
        source.bias.fill_(4.0)
    polyak_update_(target, source, tau=0.25)
    # 0.75 * 2 + 0.25 * 12 = 4.5;  0.75 * -4 + 0.25 * 4 = -2
    assert torch.allclose(target.weight, torch.full((1, 2), 4.5))
    assert torch.allclose(target.bias, torch.tensor([-2.0]))
    assert torch.equal(source.weight, torch.full((1, 2), 12.0))  # source untouched


def test_forward_backward_actor_shapes():
    torch.manual_seed(0)
    f = ForwardNet(5, 2, 4, hidden_dim=16, preprocessor_dims=(16, 8), n_heads=3)
    b = StateEmbedding(5, 4, hidden_dim=16)
    actor = ActorNet(5, 2, 4, hidden_dim=16, preprocessor_dims=(16, 8))
    obs, action, z = torch.randn(7, 5), torch.rand(7, 2) * 2 - 1, torch.randn(7, 4)
    assert f(obs, action, z).shape == (3, 7, 4)
    assert torch.allclose(b(obs).norm(dim=-1), torch.full((7,), 2.0), atol=1e-5)
    assert StateEmbedding(5, 4, 16, normalize=False)(obs).shape == (7, 4)
    mean = actor(obs, z)
    assert mean.shape == (7, 2) and mean.abs().max() < 1


def test_clipped_gaussian_sample_bounds_and_generator():
    mean = torch.tensor([[0.95, -0.95, 0.0]]).expand(1000, 3)
    a1 = clipped_gaussian_sample(mean, std=1.0, clip=0.3,
                                 generator=torch.Generator().manual_seed(3))
    a2 = clipped_gaussian_sample(mean, std=1.0, clip=0.3,
                                 generator=torch.Generator().manual_seed(3))
    assert torch.equal(a1, a2)
    assert a1.abs().max() <= 1.0
    assert (a1 - mean).abs().max() <= 0.3 + 1e-6
    torch.manual_seed(5)
    g1 = clipped_gaussian_sample(mean, 0.2, 0.3)
    torch.manual_seed(5)
    assert torch.equal(g1, clipped_gaussian_sample(mean, 0.2, 0.3))  # global RNG path


def test_clipped_gaussian_sample_gradient_passes_through_clamp():
    mean = torch.full((100, 1), 0.9, requires_grad=True)
    action = clipped_gaussian_sample(mean, std=1.0, clip=0.3,
                                     generator=torch.Generator().manual_seed(0))
    # some samples were clamped at the references' bound 1 - 1e-6 (TruncatedNormal's eps)
    assert (action == 1.0 - 1e-6).any() and action.max() == 1.0 - 1e-6
    action.sum().backward()
    assert torch.equal(mean.grad, torch.ones(100, 1))  # straight-through: d action / d mean = 1
