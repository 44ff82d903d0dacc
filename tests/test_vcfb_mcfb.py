"""VCFB and MCFB: penalty terms by hand, action samples, alpha, agent API."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from algorithms.conservative_fb import ConservativeFBConfig, lagrange_alpha_loss, logsumexp_penalty
from algorithms.mcfb import MCFBAgent, MCFBConfig
from algorithms.vcfb import VCFBAgent, VCFBConfig
from tests.agent_checks import (
    ACTION_DIM,
    OBS_DIM,
    check_update,
    make_batch,
    one_thread,  # noqa: F401 (fixture)
)
from zsrl_bench.agents import losses
from zsrl_bench.agents.registry import _REGISTRY

pytestmark = pytest.mark.usefixtures("one_thread")

METHODS = {"vcfb": (VCFBAgent, VCFBConfig), "mcfb": (MCFBAgent, MCFBConfig)}


def tiny_agent(name: str, seed: int = 0, **overrides):
    agent_cls, config_cls = METHODS[name]
    cfg = dataclasses.replace(config_cls(**config_cls.PRESETS["tiny"]), **overrides)
    return agent_cls(cfg, OBS_DIM, ACTION_DIM, "cpu", seed)


# ---------------------------------------------------------------- loss terms, by hand


def test_logsumexp_penalty_on_a_2x3_matrix_by_hand():
    # one head, S = 2 samples of N = 3 values
    sampled = torch.tensor([[[0.0, math.log(3.0), 1.0],
                             [0.0, 0.0, 1.0]]])  # 1 x 2 x 3
    data = torch.tensor([[1.0, 2.0, 3.0]])
    # logsumexp per column: log 2, log(3 + 1) = 2 log 2, 1 + log 2 -> mean (4 log 2 + 1) / 3
    expected = (4 * math.log(2.0) + 1) / 3 - 2.0
    assert logsumexp_penalty(sampled, data).item() == pytest.approx(expected)
    # a second head of zeros adds log 2 - 0
    two_heads = torch.cat([sampled, torch.zeros(1, 2, 3)])
    both = logsumexp_penalty(two_heads, torch.cat([data, torch.zeros(1, 3)]))
    assert both.item() == pytest.approx(expected + math.log(2.0))


def test_measure_penalty_includes_the_diagonal():
    g = torch.Generator().manual_seed(0)
    m_samples = torch.randn(2, 4, 3, 3, generator=g)  # k x S x N x N
    m_data = torch.randn(2, 3, 3, generator=g)
    expected = sum(
        sum(math.log(sum(math.exp(m_samples[k, s, i, j]) for s in range(4)))
            for i in range(3) for j in range(3)) / 9 - m_data[k].mean().item()
        for k in range(2))
    assert logsumexp_penalty(m_samples, m_data).item() == pytest.approx(expected,
                                                                                   rel=1e-5)


def test_alpha_loss_sign():
    # penalty above target: the loss falls as alpha rises (alpha is pushed up), and vice versa
    assert lagrange_alpha_loss(torch.tensor(2.0), torch.tensor(60.0), 50.0).item() \
        == pytest.approx(-10.0)
    assert lagrange_alpha_loss(torch.tensor(2.0), torch.tensor(40.0), 50.0).item() \
        == pytest.approx(10.0)


@pytest.mark.parametrize("target,direction", [(-1e3, 1.0), (1e3, -1.0)])
def test_lagrange_step_moves_alpha_towards_the_target(target, direction):
    agent = tiny_agent("vcfb", target_penalty=target)
    metrics = agent.update(make_batch())
    # Adam's first step moves log alpha by lr in the direction of the gradient's sign
    assert agent.log_alpha.item() == pytest.approx(direction * agent.cfg.lr_alpha, rel=1e-3)
    assert metrics["alpha"].item() == pytest.approx(math.exp(direction * agent.cfg.lr_alpha))


def test_fixed_alpha_without_lagrange():
    agent = tiny_agent("mcfb", lagrange=False, alpha=0.25)
    metrics = agent.update(make_batch())
    assert metrics["alpha"].item() == 0.25 and "alpha_loss" not in metrics
    assert agent.log_alpha.item() == 0.0


# ---------------------------------------------------------------- action samples


def test_action_samples_layout():
    agent = tiny_agent("vcfb", actor_noise_std=0.0)  # noise-free policy samples
    batch = make_batch()
    z = torch.randn(len(batch), agent.z_dim)
    forward = agent.model.forward_net
    with torch.no_grad():
        f = forward(batch.obs, batch.action, z)
        samples = agent.sampled_forward(batch, z, f)
        on_policy = forward(batch.obs, agent.model.actor(batch.obs, z), z)
        next_policy = forward(batch.next_obs, agent.model.actor(batch.next_obs, z), z)
    k, n, d = f.shape
    assert samples.shape == (k, 12, n, d)
    for s in range(6):  # uniform actions: 6 different draws
        assert not torch.allclose(samples[:, s], f)
    for s in (6, 7):
        assert torch.allclose(samples[:, s], on_policy, atol=1e-6)
    for s in (8, 9):  # pi(s', z) evaluated as F(s', a', z)
        assert torch.allclose(samples[:, s], next_policy, atol=1e-6)
    for s in (10, 11):
        assert torch.equal(samples[:, s], f)
    assert not torch.allclose(samples[:, 0], samples[:, 1])


def test_penalty_gradient_reaches_f_and_b_only():
    batch = make_batch()
    for name in METHODS:
        agent = tiny_agent(name)
        z = torch.randn(len(batch), agent.z_dim)
        f = agent.model.forward_net(batch.obs, batch.action, z)
        b = agent.model.backward_net(batch.next_obs)
        m_mat = losses.m_matrix(f, b)
        penalty, _ = agent.penalty(batch, z, agent.sampled_forward(batch, z, f), f, b, m_mat)
        penalty.backward()
        assert all(p.grad is not None for p in agent.model.forward_net.parameters())
        b_grads = [p.grad is not None for p in agent.model.backward_net.parameters()]
        assert all(b_grads) == (name == "mcfb") and any(b_grads) == (name == "mcfb")
        assert all(p.grad is None for p in agent.model.actor.parameters())


# ---------------------------------------------------------------- agent


def test_registered_with_reference_defaults():
    for name, (agent_cls, config_cls) in METHODS.items():
        spec = _REGISTRY[name]
        assert spec.agent_cls is agent_cls and spec.config_cls is config_cls
        cfg = config_cls()
        assert (cfg.lr_actor, cfg.lr_f, cfg.lr_b, cfg.lr_alpha) == (3e-5, 1e-4, 1e-4, 1e-4)
        assert (cfg.n_uniform_actions, cfg.n_policy_actions, cfg.target_penalty) == (6, 2, 50.0)
        assert cfg.lagrange and cfg.alpha_max == 1e6 and cfg.z_dim == 50
        for preset in config_cls.PRESETS.values():
            dataclasses.replace(cfg, **preset)
    assert issubclass(VCFBConfig, ConservativeFBConfig)


@pytest.mark.parametrize("name", sorted(METHODS))
def test_update_changes_parameters_and_metrics_are_finite(name):
    agent = tiny_agent(name)
    nets = [agent.model.forward_net, agent.model.backward_net, agent.model.actor,
            agent.target_forward, agent.target_backward]
    metrics = check_update(agent, make_batch(), nets,
                           {"fb_loss", "ortho_loss", "conservative_penalty", "alpha",
                            "alpha_loss", "actor_loss", "M_diag", "Q_mean"})
    assert agent.log_alpha.item() != 0.0
    assert metrics["alpha"].item() == pytest.approx(math.exp(agent.log_alpha.item()))


def test_diagnostics_shapes():
    agent = tiny_agent("mcfb")
    batch = make_batch()
    z = agent.infer_z_from_rewards(batch.next_obs, torch.rand(len(batch)))
    diag = agent.value_diagnostics(batch.obs[:4], batch.action[:4], batch.next_obs[:6],
                                   batch.obs[:10], z)
    assert diag["M"].shape == (24,) and diag["Q"].shape == (10,)
