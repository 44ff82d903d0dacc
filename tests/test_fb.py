"""FB: loss terms on hand-computed values, z sampling, determinism, checkpoints, agent API."""

from __future__ import annotations

import dataclasses
import io
import math

import pytest
import torch

from algorithms.fb import FBAgent, FBConfig, FBModel
from zsrl_bench.agents import losses
from zsrl_bench.agents.actor import deterministic_actor_step
from zsrl_bench.agents.registry import _REGISTRY
from zsrl_bench.data.batch import Batch

OBS_DIM, ACTION_DIM = 5, 2


def tiny_config(**overrides) -> FBConfig:
    return dataclasses.replace(FBConfig(**FBConfig.PRESETS["tiny"]), **overrides)


def make_batch(n: int = 32, seed: int = 0) -> Batch:
    g = torch.Generator().manual_seed(seed)
    return Batch(obs=torch.randn(n, OBS_DIM, generator=g),
                 action=torch.rand(n, ACTION_DIM, generator=g) * 2 - 1,
                 next_obs=torch.randn(n, OBS_DIM, generator=g),
                 next_action=torch.rand(n, ACTION_DIM, generator=g) * 2 - 1,
                 index=torch.arange(n))


def params_of(agent: FBAgent) -> list[torch.Tensor]:
    nets = [agent.model, agent.target_forward, agent.target_backward]
    return [p.detach().clone() for net in nets for p in net.parameters()]


def roundtrip(state: dict) -> dict:
    """A deep, serialised copy, as a checkpoint on disk would be."""
    buf = io.BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    return torch.load(buf, weights_only=False)


def close_rows(x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """[n, d], [m, d] -> [n, m] bool: rows equal up to float error."""
    return (x[:, None] - y[None]).abs().amax(-1) < 1e-5


# ---------------------------------------------------------------- loss terms, by hand


def test_diag_and_offdiag_mean():
    x = torch.tensor([[1.0, 2.0], [3.0, 4.0]])
    assert losses.diag_mean(x).item() == pytest.approx(2.5)  # (1 + 4) / 2
    assert losses.offdiag_mean(x).item() == pytest.approx(2.5)  # (2 + 3) / 2


def test_fb_loss_by_hand():
    m = torch.tensor([[[1.0, 2.0], [3.0, 4.0]],
                      [[0.0, 0.0], [0.0, 0.0]]])  # k=2 heads, N=2
    target = torch.tensor([[0.0, 1.0], [1.0, 0.0]])
    # head 0: off-diag (2 - .5)^2 = 2.25, (3 - .5)^2 = 6.25 -> mean 4.25, half 2.125; diag 2.5
    #   -> 2.125 - 2.5 = -0.375
    # head 1: off-diag (0 - .5)^2 = .25 twice -> half of mean .125; diag 0 -> 0.125
    loss = losses.fb_loss(m, target, gamma=0.5)
    assert loss.item() == pytest.approx(-0.25)


def test_orthonormality_loss_by_hand():
    # B = [[1, 0], [1, 1]]: C = [[1, 1], [1, 2]]; off-diag C^2 mean 1; diag mean 1.5 -> 1 - 3
    assert losses.orthonormality_loss(torch.tensor([[1.0, 0.0], [1.0, 1.0]])).item() == \
        pytest.approx(-2.0)
    # B rows (1,0), (0,1), (1,1): C = [[1,0,1],[0,1,1],[1,1,2]]; off-diag squares 0,1,0,1,1,1
    # -> mean 4/6; diag mean 4/3 -> 2/3 - 8/3 = -2
    b3 = torch.tensor([[1.0, 0.0], [0.0, 1.0], [1.0, 1.0]])
    assert losses.orthonormality_loss(b3).item() == pytest.approx(-2.0)
    # orthonormal rows scaled so that C = I: off-diag 0, diag 1 -> -2
    assert losses.orthonormality_loss(torch.eye(3)).item() == pytest.approx(-2.0)


def test_m_matrix_and_q_by_hand():
    f = torch.tensor([[[1.0, 0.0], [0.0, 2.0]]])  # k=1, N=2, d=2
    b = torch.tensor([[1.0, 1.0], [3.0, -1.0], [0.0, 1.0]])  # M=3
    expected = torch.tensor([[[1.0, 3.0, 0.0], [2.0, -2.0, 2.0]]])
    assert torch.equal(losses.m_matrix(f, b), expected)
    z = torch.tensor([[2.0, 5.0], [1.0, 1.0]])
    assert torch.equal(losses.q_from_f(f, z), torch.tensor([[2.0, 2.0]]))


def test_implicit_reward_and_q_loss_by_hand():
    b = torch.tensor([[1.0, 0.0], [0.0, 2.0]])
    # Cov = B^T B / 2 = diag(0.5, 2); Cov^-1 z = (2, 0.5) for z = (1, 1)
    # r_0 = (1, 0) . (2, 0.5) = 2;  r_1 = (0, 2) . (2, 0.5) = 1
    r = losses.implicit_reward(b, torch.ones(2, 2))
    assert torch.allclose(r, torch.tensor([2.0, 1.0]))
    q = torch.tensor([[1.0, 2.0], [3.0, 4.0]])
    # head 0: ((0)^2 + 1^2)/2 = .5; head 1: (2^2 + 3^2)/2 = 6.5; half the sum = 3.5
    assert losses.q_loss(q, torch.ones(2)).item() == pytest.approx(3.5)


def test_sample_z_norm_mixing_and_determinism():
    obs = torch.randn(64, OBS_DIM)
    embed = torch.nn.Linear(OBS_DIM, 6)
    z = losses.sample_z(64, 6, torch.Generator().manual_seed(0))
    assert torch.allclose(z.norm(dim=-1), torch.full((64,), math.sqrt(6)), atol=1e-5)
    # mix_ratio 1: every row is the normalised embedding of a distinct batch state
    mixed = losses.sample_z(64, 6, torch.Generator().manual_seed(0), mix_obs=obs, embed=embed,
                            mix_ratio=1.0)
    with torch.no_grad():
        all_embedded = losses.sqrt_d_normalize(embed(obs))
    match = close_rows(mixed, all_embedded)  # 64 x 64
    assert torch.equal(match.sum(0), torch.ones(64, dtype=torch.long))
    assert not mixed.requires_grad
    half = [losses.sample_z(64, 6, torch.Generator().manual_seed(1), mix_obs=obs,
                            embed=embed, mix_ratio=0.5) for _ in range(2)]
    assert torch.equal(half[0], half[1])
    from_embed = close_rows(half[0], all_embedded).any(1).float().mean()
    assert 0.2 < from_embed.item() < 0.8


# ---------------------------------------------------------------- agent


def test_registered():
    spec = _REGISTRY["fb"]
    assert spec.agent_cls is FBAgent and spec.config_cls is FBConfig


def test_paper_defaults_and_presets():
    cfg = FBConfig()
    assert (cfg.z_dim, cfg.gamma, cfg.batch_size, cfg.tau) == (50, 0.98, 512, 0.01)
    assert cfg.f_preprocessor_dims == (1024, 1024, 512) and cfg.b_hidden_dim == 256
    for preset in FBConfig.PRESETS.values():
        dataclasses.replace(cfg, **preset)  # every preset key is a field


@pytest.mark.parametrize("q_loss,arch", [(False, "zero_shot_rl"), (True, "controllable_agent")])
def test_update_changes_parameters_and_metrics_are_finite_tensors(q_loss, arch):
    cfg = tiny_config(q_loss=q_loss, arch=arch)
    agent = FBAgent(cfg, OBS_DIM, ACTION_DIM, "cpu", seed=0)
    second_layer = agent.model.forward_net.obs_action_embed[1]
    assert isinstance(second_layer, torch.nn.LayerNorm) == (arch == "controllable_agent")
    before = params_of(agent)
    metrics = agent.update(make_batch())
    after = params_of(agent)
    assert all(not torch.equal(a, b) for a, b in zip(before, after, strict=True))
    expected = {"fb_loss", "ortho_loss", "actor_loss", "M_diag", "M_offdiag", "B_norm", "Q_mean"}
    assert expected <= set(metrics)
    assert ("q_loss" in metrics) == q_loss
    for name, value in metrics.items():
        assert isinstance(value, torch.Tensor) and value.dim() == 0, name
        assert not value.requires_grad and torch.isfinite(value), name


def test_model_alone_loads_from_agent_checkpoint():
    cfg = tiny_config()
    agent = FBAgent(cfg, OBS_DIM, ACTION_DIM, "cpu", seed=2)
    model = FBModel(cfg, OBS_DIM, ACTION_DIM)
    model.load_state_dict(roundtrip(agent.state_dict())["model"])
    obs = make_batch().obs
    z = torch.randn(len(obs), cfg.z_dim)
    assert torch.equal(model.act(obs, z), agent.act(obs, z))


def test_inference_and_diagnostics_shapes():
    cfg = tiny_config()
    agent = FBAgent(cfg, OBS_DIM, ACTION_DIM, "cpu", seed=3)
    batch = make_batch()
    z_r = agent.infer_z_from_rewards(batch.next_obs, torch.rand(len(batch)))
    z_g = agent.infer_z_from_goal(batch.obs[3])
    for z in (z_r, z_g):
        assert z.shape == (cfg.z_dim,)
        assert z.norm().item() == pytest.approx(math.sqrt(cfg.z_dim), rel=1e-5)
    # z from a single rewarded state is that state's B direction
    one_hot = torch.zeros(len(batch))
    one_hot[5] = 1.0
    z_one = agent.infer_z_from_rewards(batch.next_obs, one_hot)
    assert torch.allclose(z_one, agent.infer_z_from_goal(batch.next_obs[5]), atol=1e-5)
    actions = agent.act(batch.obs, z_r.expand(len(batch), -1))
    assert actions.shape == (len(batch), ACTION_DIM) and actions.abs().max() <= 1
    diag = agent.value_diagnostics(batch.obs[:4], batch.action[:4], batch.next_obs[:6],
                                   batch.obs[:10], z_r)
    assert diag["M"].shape == (24,) and diag["Q"].shape == (10,)
    # M[i*m + j] = min_k F_k(s_i, a_i, z)^T B(s+_j)
    f = agent.model.forward_net(batch.obs[1:2], batch.action[1:2], z_r[None])  # k x 1 x d
    m_12 = (f[:, 0] @ agent.model.backward_net(batch.next_obs[2:3])[0]).min()
    assert torch.allclose(diag["M"][6 + 2], m_12, atol=1e-5)


def test_grad_clamp_bounds_every_gradient():
    cfg = tiny_config(grad_clamp=1e-4)
    agent = FBAgent(cfg, OBS_DIM, ACTION_DIM, "cpu", seed=4)
    agent.update(make_batch())
    fb_params = list(agent.model.forward_net.parameters()) + \
        list(agent.model.backward_net.parameters())
    for p in fb_params + list(agent.model.actor.parameters()):
        assert p.grad is not None and p.grad.abs().max() <= 1e-4
    # the actor step computes no weight gradients for F
    agent.fb_optimizer.zero_grad(set_to_none=True)
    m = agent.model
    deterministic_actor_step(m.actor, m.forward_net, agent.actor_optimizer, make_batch().obs,
                             torch.randn(32, cfg.z_dim), 0.2, 0.3, agent.generator, 1e-4)
    assert all(p.grad is None for p in agent.model.forward_net.parameters())
