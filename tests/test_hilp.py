"""HILP: value loss by hand, goal sampling, centred features, per-domain defaults, agent API."""

from __future__ import annotations

import copy
import dataclasses
import math

import pytest
import torch

from algorithms.hilp import HILPAgent, HILPConfig, HILPModel, hilp_value, hilp_value_loss
from tests.agent_checks import (
    ACTION_DIM,
    EPISODE,
    OBS_DIM,
    FakeData,
    check_update,
    fake_dataset,
    make_batch,
    one_thread,  # noqa: F401 (fixture)
    roundtrip,
)
from zsrl_bench.agents.registry import _REGISTRY
from zsrl_bench.data.batch import Batch
from zsrl_bench.training.trainer import TrainConfig, algorithm_config

pytestmark = pytest.mark.usefixtures("one_thread")


def tiny_agent(seed: int = 0, dataset: FakeData | None = None, **overrides) -> HILPAgent:
    cfg = dataclasses.replace(HILPConfig(**HILPConfig.PRESETS["tiny"]), **overrides)
    agent = HILPAgent(cfg, OBS_DIM, ACTION_DIM, "cpu", seed)
    agent.prepare(dataset or fake_dataset())
    return agent


# ---------------------------------------------------------------- loss terms, by hand


def test_value_by_hand():
    assert hilp_value(torch.tensor([3.0, 0.0]), torch.tensor([0.0, 4.0])).item() == -5.0
    # s = g: the squared distance is clamped at 1e-6
    assert hilp_value(torch.ones(2), torch.ones(2)).item() == pytest.approx(-1e-3)


def test_expectile_value_loss_by_hand():
    v = torch.tensor([[-1.0, -2.0], [-1.5, -2.5]])  # k=2 nets, N=2
    target_next_v = torch.tensor([[-1.0, -3.0], [-2.0, -1.0]])
    target_v = torch.tensor([[-1.0, -2.0], [-2.0, -2.0]])
    reward, mask = torch.tensor([-1.0, 0.0]), torch.tensor([1.0, 0.0])
    loss, adv = hilp_value_loss(v, target_next_v, target_v, reward, mask, gamma=0.5,
                                expectile=0.7)
    # row 0: q = -1 + .5 * min(-1, -2) = -2; adv = -2 - mean(-1, -2) = -.5 < 0 -> weight .3
    #   targets per net -1.5, -2; errors (-1.5 + 1)^2 = .25, (-2 + 1.5)^2 = .25
    # row 1 (goal reached, mask 0): q = 0; adv = 0 - (-2) = 2 >= 0 -> weight .7
    #   errors (0 + 2)^2 = 4, (0 + 2.5)^2 = 6.25
    # net 0: (.3 * .25 + .7 * 4) / 2 = 1.4375; net 1: (.3 * .25 + .7 * 6.25) / 2 = 2.225
    assert torch.allclose(adv, torch.tensor([-0.5, 2.0]))
    assert loss.item() == pytest.approx(1.4375 + 2.225)


# ---------------------------------------------------------------- goals


def goal_rows(agent: HILPAgent, batch: Batch) -> torch.Tensor:
    """Rows of the sampled goals (the fake dataset's observations are distinct)."""
    goals = agent.sample_goals(batch)
    match = (goals[:, None] == agent._episodes.observations[None]).all(-1)  # N x R
    assert torch.equal(match.sum(-1), torch.ones(len(batch), dtype=torch.long))
    return match.float().argmax(-1)


def test_future_goals_stay_in_the_episode_at_or_after_next_state():
    data = fake_dataset(n_rows=4 * EPISODE)
    agent = tiny_agent(dataset=data, p_random_goal=0.0, goal_future=0.8)
    batch = make_batch(256, dataset=data)
    rows = goal_rows(agent, batch)
    end = (batch.index // EPISODE) * EPISODE + EPISODE - 1
    assert bool(((rows >= batch.index) & (rows <= end)).all())
    assert (rows > batch.index).any() and (rows == batch.index).any()
    # offsets are Geometric(0.2) - 1 (mean 4) before clipping to the episode
    unclipped = batch.index + 6 < end
    assert 2.5 < (rows - batch.index)[unclipped].float().mean().item() < 5.5
    # goal_future = 0: k = 1 always, the goal is s'
    exact = tiny_agent(dataset=data, p_random_goal=0.0, goal_future=0.0)
    assert torch.equal(goal_rows(exact, batch), batch.index)


def test_random_goals_and_subsampled_rows():
    data = fake_dataset(n_rows=4 * EPISODE)
    batch = make_batch(2000, dataset=data)
    agent = tiny_agent(dataset=data, p_random_goal=0.375, goal_future=0.0)
    rows = goal_rows(agent, batch)
    assert 0.3 < (rows != batch.index).float().mean().item() < 0.4  # ~ 0.375 * 62/63
    # a subsample: goals are only rows of its own transitions, rounded down, never before s'
    sub = dataclasses.replace(data, rows=data.rows[::3], episode_end=data.episode_end[::3])
    sub_batch = make_batch(256, dataset=sub)
    sub_agent = tiny_agent(dataset=sub, p_random_goal=0.0, goal_future=0.9)
    sub_rows = goal_rows(sub_agent, sub_batch)
    assert torch.isin(sub_rows, sub.rows).all() and bool((sub_rows >= sub_batch.index).all())


def test_update_without_dataset_raises():
    cfg = HILPConfig(**HILPConfig.PRESETS["tiny"])
    agent = HILPAgent(cfg, OBS_DIM, ACTION_DIM, "cpu", 0)
    with pytest.raises(RuntimeError, match="agent.prepare"):
        agent.update(make_batch())


# ---------------------------------------------------------------- features and z


def test_running_mean_and_centred_cumulant():
    agent = tiny_agent()
    batch = make_batch()
    with torch.no_grad():
        phi1_obs = agent.model.features.phi[0](batch.obs)
    agent.update(batch)
    mean = agent.model.features.running_mean
    assert torch.allclose(mean, 0.005 * phi1_obs.mean(0), atol=1e-6)
    with torch.no_grad():
        centred = agent.model.features.phi[0](batch.next_obs) - mean
        assert torch.allclose(agent.cumulant(batch.obs, batch.next_obs), centred)
        diff = tiny_agent(feature_type="diff")
        diff.model.load_state_dict(agent.model.state_dict())
        expected = agent.model.features.phi[0](batch.next_obs) - \
            agent.model.features.phi[0](batch.obs)
        assert torch.allclose(diff.cumulant(batch.obs, batch.next_obs), expected, atol=1e-6)


def test_lstsq_z_recovers_a_linear_reward_on_centred_features():
    agent = tiny_agent()
    agent.model.features.running_mean.fill_(0.3)
    next_obs = torch.randn(200, OBS_DIM, generator=torch.Generator().manual_seed(1))
    w = torch.randn(agent.z_dim, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        rewards = (agent.model.features.phi[0](next_obs) - 0.3) @ w
    z = agent.infer_z_from_rewards(next_obs, rewards)
    assert torch.allclose(z, math.sqrt(agent.z_dim) * w / w.norm(), atol=1e-4)


def test_goal_z_at_state_is_the_feature_difference():
    agent = tiny_agent()
    batch = make_batch()
    z = agent.infer_z_from_goal_at(batch.obs, batch.next_obs[:1])
    with torch.no_grad():
        direction = agent.model.features.phi[0](batch.next_obs[:1]) - \
            agent.model.features.phi[0](batch.obs)  # the running mean cancels
    assert torch.allclose(z, math.sqrt(agent.z_dim) * direction /
                          direction.norm(dim=-1, keepdim=True), atol=1e-5)
    assert agent.infer_z_from_goal(batch.obs[0]).shape == (agent.z_dim,)


# ---------------------------------------------------------------- config and agent


def test_registered_with_reference_and_per_domain_defaults():
    spec = _REGISTRY["hilp"]
    assert spec.agent_cls is HILPAgent and spec.config_cls is HILPConfig
    cfg = HILPConfig()
    assert (cfg.batch_size, cfg.lr_features, cfg.lr_psi, cfg.lr_actor) == (1024, 5e-4, 1e-4, 1e-4)
    assert (cfg.expectile, cfg.phi_tau, cfg.goal_future, cfg.p_random_goal) == \
        (0.5, 0.005, 0.99, 0.375)
    assert (cfg.feature_type, cfg.phi_hidden_dim, cfg.z_dim) == ("state", 512, 50)
    for preset in HILPConfig.PRESETS.values():
        dataclasses.replace(cfg, **preset)

    def resolved(domain: str, **agent) -> HILPConfig:
        return algorithm_config(TrainConfig(algorithm="hilp", domain=domain, preset="tiny",
                                            agent=agent))

    walker, quadruped, jaco = (resolved(d) for d in ("walker", "quadruped", "jaco"))
    assert (walker.hilp_gamma, walker.q_loss) == (0.96, False)
    assert (quadruped.hilp_gamma, quadruped.q_loss) == (0.98, True)
    assert (jaco.hilp_gamma, jaco.q_loss) == (0.98, True)
    assert walker.z_dim == 8  # the preset still applies on top
    assert resolved("walker", hilp_gamma=0.9).hilp_gamma == 0.9  # overrides win


@pytest.mark.parametrize("q_loss,feature_type", [(True, "state"), (False, "diff")])
def test_update_changes_parameters_and_metrics_are_finite(q_loss, feature_type):
    agent = tiny_agent(q_loss=q_loss, feature_type=feature_type)
    nets = [agent.model.successor_net, agent.model.features, agent.model.actor,
            agent.target_successor]
    phi_before = copy.deepcopy(agent.model.features.phi).state_dict()
    target_before = copy.deepcopy(agent.target_phi).state_dict()
    check_update(agent, make_batch(), nets,
                 {"sf_loss", "feature_loss", "hilp_v_mean", "hilp_adv_mean", "actor_loss",
                  "Q_mean"})
    # target phi's moved towards the pre-step phi's (the HILP code's order): zero-initialised
    # biases and LayerNorm parameters equal on both sides stay as they were
    tau = agent.cfg.phi_tau
    for key, value in agent.target_phi.state_dict().items():
        expected = (1 - tau) * target_before[key] + tau * phi_before[key]
        assert torch.allclose(value, expected, atol=1e-7), key


def test_model_alone_loads_from_agent_checkpoint():
    agent = tiny_agent(seed=2)
    agent.update(make_batch())  # a nonzero running mean must travel with the model
    model = HILPModel(agent.cfg, OBS_DIM, ACTION_DIM)
    model.load_state_dict(roundtrip(agent.state_dict())["model"])
    obs = make_batch().obs
    assert torch.equal(model.features(obs), agent.model.features(obs))
    rewards = torch.rand(len(obs), generator=torch.Generator().manual_seed(0))
    z = agent.infer_z_from_rewards(obs, rewards)
    assert torch.equal(model.infer_z_from_rewards(obs, rewards), z)
    zs = z.expand(len(obs), -1)
    assert torch.equal(model.act(obs, zs), agent.act(obs, zs))
    diag = agent.value_diagnostics(obs[:4], make_batch().action[:4], obs[:6], obs[:10], z)
    assert diag["M"].shape == (24,) and diag["Q"].shape == (10,)


def same_state(a: torch.nn.Module, b: torch.nn.Module) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a.state_dict().values(),
                                                 b.state_dict().values(), strict=True))


def test_phi_target_switches_change_only_the_target_phis():
    code, copied = tiny_agent(seed=4), tiny_agent(seed=4, phi_target_copy_init=True)
    assert same_state(code.model, copied.model)  # same online networks either way
    assert same_state(copied.target_phi, copied.model.features.phi)
    assert not same_state(code.target_phi, code.model.features.phi)  # independent, as the code
    before, after = tiny_agent(seed=4), tiny_agent(seed=4, phi_target_after_step=True)
    before.update(make_batch())
    after.update(make_batch())
    # this update's targets were read before either Polyak step: online nets agree exactly
    assert same_state(before.model, after.model)
    assert not same_state(before.target_phi, after.target_phi)
