"""SF-LAP and the shared SF machinery: losses by hand, z inference, agent API."""

from __future__ import annotations

import dataclasses
import math

import pytest
import torch

from algorithms.sf_lap import SFLAPAgent, SFLAPConfig, SFLAPModel, laplacian_loss
from algorithms.successor_features import lstsq_z, min_head, successor_loss, whiten_features
from tests.agent_checks import (
    ACTION_DIM,
    OBS_DIM,
    check_update,
    make_batch,
    one_thread,  # noqa: F401 (fixture)
    roundtrip,
)
from zsrl_bench.agents.registry import _REGISTRY

pytestmark = pytest.mark.usefixtures("one_thread")


def tiny_agent(seed: int = 0, **overrides) -> SFLAPAgent:
    cfg = dataclasses.replace(SFLAPConfig(**SFLAPConfig.PRESETS["tiny"]), **overrides)
    return SFLAPAgent(cfg, OBS_DIM, ACTION_DIM, "cpu", seed)


# ---------------------------------------------------------------- loss terms, by hand


def test_laplacian_loss_on_2x2_by_hand():
    phi = torch.tensor([[1.0, 0.0], [1.0, 1.0]])
    next_phi = torch.tensor([[0.0, 0.0], [1.0, 0.0]])
    # squared differences [[1, 0], [0, 1]]: element mean 0.5, mean squared norm 1
    # C = phi phi^T = [[1, 1], [1, 2]]: off-diagonal C^2 mean 1, diagonal mean 1.5 -> 1 - 3 = -2
    total, temporal, ortho = laplacian_loss(phi, next_phi, per_dim=True)
    assert (temporal.item(), ortho.item(), total.item()) == pytest.approx((0.5, -2.0, -1.5))
    total, temporal, _ = laplacian_loss(phi, next_phi, per_dim=False)
    assert (temporal.item(), total.item()) == pytest.approx((1.0, -1.0))


def test_successor_loss_by_hand():
    psi = torch.tensor([[[1.0, 2.0]], [[0.0, 0.0]]])  # k=2, N=1, d=2
    target = torch.tensor([[1.0, 0.0]])
    z = torch.tensor([[1.0, 1.0]])
    # Q: psi^T z = (3, 0), target^T z = 1 -> 2^2 + 1^2
    assert successor_loss(psi, target, z, q_loss=True).item() == pytest.approx(5.0)
    # every dim: head 0 mean(0^2, 2^2) = 2, head 1 mean(1^2, 0^2) = 0.5
    assert successor_loss(psi, target, z, q_loss=False).item() == pytest.approx(2.5)


def test_min_head_picks_the_lowest_q_head_per_row():
    values = torch.tensor([[[1.0, 1.0], [2.0, 2.0]], [[3.0, 3.0], [4.0, 4.0]]])  # k=2, N=2
    scores = torch.tensor([[0.0, 5.0], [1.0, -1.0]])
    assert torch.equal(min_head(values, scores), torch.tensor([[1.0, 1.0], [4.0, 4.0]]))


def test_whitening_matches_pinv():
    phi = torch.randn(64, 8, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    expected = phi @ torch.linalg.pinv(phi.T @ phi / 64)
    assert torch.allclose(whiten_features(phi), expected, rtol=1e-12, atol=1e-12)  # the refs'
    ridge = whiten_features(phi, ridge=1e-6)  # the sync-free switch: close, not equal
    assert torch.allclose(ridge, expected, rtol=1e-4, atol=1e-5) and not torch.equal(ridge,
                                                                                      expected)


def test_lstsq_z_recovers_a_linear_reward():
    agent = tiny_agent()
    next_obs = torch.randn(200, OBS_DIM, generator=torch.Generator().manual_seed(1))
    w = torch.randn(agent.z_dim, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        rewards = agent.model.features(next_obs) @ w
    z = agent.infer_z_from_rewards(next_obs, rewards)
    assert torch.allclose(z, math.sqrt(agent.z_dim) * w / w.norm(), atol=1e-4)
    # rank-deficient features still give the minimum-norm solution
    features = torch.zeros(10, 3)
    features[:, 0] = torch.arange(10.0)
    assert torch.allclose(lstsq_z(features, 2 * torch.arange(10.0)),
                          torch.tensor([math.sqrt(3), 0.0, 0.0]), atol=1e-6)


# ---------------------------------------------------------------- agent


def test_registered_with_reference_defaults():
    spec = _REGISTRY["sf_lap"]
    assert spec.agent_cls is SFLAPAgent and spec.config_cls is SFLAPConfig
    cfg = SFLAPConfig()
    assert (cfg.z_dim, cfg.gamma, cfg.batch_size, cfg.tau, cfg.z_mix_ratio) == \
        (50, 0.98, 512, 0.01, 0.5)
    assert (cfg.lr_psi, cfg.lr_actor, cfg.lr_features) == (1e-4, 1e-4, 5e-4)
    assert (cfg.phi_hidden_dim, cfg.phi_hidden_layers, cfg.q_loss) == (256, 3, True)
    for preset in SFLAPConfig.PRESETS.values():
        dataclasses.replace(cfg, **preset)
    tiny = SFLAPConfig(**SFLAPConfig.PRESETS["tiny"])  # same layer types, cheaper to build
    phi = SFLAPModel(tiny, OBS_DIM, ACTION_DIM).features.net
    assert [type(layer).__name__ for layer in phi] == [
        "Linear", "LayerNorm", "Tanh", "Linear", "ReLU", "Linear", "ReLU", "Linear"]


@pytest.mark.parametrize("q_loss", [True, False])
def test_update_changes_parameters_and_metrics_are_finite(q_loss):
    agent = tiny_agent(q_loss=q_loss)
    nets = [agent.model.successor_net, agent.model.features, agent.model.actor,
            agent.target_successor]
    check_update(agent, make_batch(), nets,
                 {"sf_loss", "feature_loss", "lap_temporal_loss", "lap_ortho_loss",
                  "actor_loss", "Q_mean", "phi_norm"})


def test_model_alone_loads_from_agent_checkpoint():
    agent = tiny_agent(seed=2)
    model = SFLAPModel(agent.cfg, OBS_DIM, ACTION_DIM)
    model.load_state_dict(roundtrip(agent.state_dict())["model"])
    obs = make_batch().obs
    z = torch.randn(len(obs), agent.z_dim)
    assert torch.equal(model.act(obs, z), agent.act(obs, z))


def test_goal_inference_and_diagnostics():
    agent = tiny_agent(seed=3)
    batch = make_batch()
    with torch.no_grad():
        phi_g = agent.model.features(batch.next_obs[:1])[0]
        phi_s = agent.model.features(batch.obs)
    z_g = agent.infer_z_from_goal(batch.next_obs[0])
    assert torch.allclose(z_g, math.sqrt(agent.z_dim) * phi_g / phi_g.norm(), atol=1e-5)
    z_at = agent.infer_z_from_goal_at(batch.obs, batch.next_obs[:1])
    direction = phi_g - phi_s
    assert torch.allclose(z_at, math.sqrt(agent.z_dim) * direction /
                          direction.norm(dim=-1, keepdim=True), atol=1e-5)
    diag = agent.value_diagnostics(batch.obs[:4], batch.action[:4], batch.next_obs[:6],
                                   batch.obs[:10], z_g)
    assert diag["M"].shape == (24,) and diag["Q"].shape == (10,)
    # M[i*m + j] = psi_k*(s_i, a_i, z)^T phi(s+_j), k* the head with the lower psi^T z
    with torch.no_grad():
        psi = agent.model.successor_net(batch.obs[1:2], batch.action[1:2], z_g[None])[:, 0]
        best = psi[(psi @ z_g).argmin()]
        m_12 = best @ agent.model.features(batch.next_obs[2:3])[0]
    assert torch.allclose(diag["M"][6 + 2], m_12, atol=1e-5)
