"""The single-task references (one learner per task on its relabelled rewards): the rewards a run
trains on, which learner acts, resume, a fixed point they must reach, and their place in the
run records."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.agent_checks import (  # noqa: F401 (one_thread: a fixture)
    OBS_DIM,
    interrupt_at_update,
    make_batch,
    one_thread,
)
from zsrl_bench.agents import registry
from zsrl_bench.data.collect import collect
from zsrl_bench.data.relabel import PhysicsRewarder
from zsrl_bench.training.trainer import TrainConfig, Trainer

SINGLE_TASK = [n for n in registry.names() if "task" in registry.get(n).agent_cls.contexts]
pytestmark = pytest.mark.usefixtures("one_thread")


@pytest.fixture(scope="module")
def walker_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("data")
    collect("walker", "random", 2, root, seed=0, log=lambda _: None)
    return root


def config(name: str, root: Path, run: Path, **values) -> TrainConfig:
    base = dict(algorithm=name, domain="walker", dataset="random", source="local", seed=1,
                steps=6, eval_every=3, eval_episodes=1, log_every=3, checkpoint_every=3,
                tasks=["walk", "stand"], preset="tiny", progress=False, run_dir=str(run),
                data_root=str(root))
    return TrainConfig(**{**base, **values})


def test_the_shipped_references_are_single_task() -> None:
    assert {"cql", "td3", "td3_bc"} <= set(SINGLE_TASK)


@pytest.mark.parametrize("name", SINGLE_TASK)
def test_batches_carry_the_relabelled_rewards_of_the_run_tasks(name: str, walker_root: Path,
                                                               tmp_path: Path) -> None:
    trainer = Trainer(config(name, walker_root, tmp_path / "run"))
    trainer.setup()
    assert trainer.contexts.reward_sets == {}  # nothing inferred: z names the task
    physics = trainer.dataset.raw.physics
    expected = PhysicsRewarder("walker")(physics, ["walk", "stand"])
    rewards = trainer.dataset.rewards.numpy()
    np.testing.assert_allclose(rewards[:, 0], expected["walk"], rtol=1e-6)
    np.testing.assert_allclose(rewards[:, 1], expected["stand"], rtol=1e-6)
    batch = trainer.dataset.sample(16, torch.Generator().manual_seed(0))
    assert torch.equal(batch.reward, trainer.dataset.rewards[batch.index])  # r(s'), per task
    z = trainer.infer_z()
    assert torch.equal(z["stand"], torch.tensor([0.0, 1.0]))


@pytest.mark.parametrize("name", SINGLE_TASK)
def test_each_environment_acts_with_its_own_task_learner(name: str) -> None:
    spec = registry.get(name)
    cfg = dataclasses.replace(spec.config_cls(), **spec.config_cls.PRESETS["tiny"])
    agent = spec.agent_cls(cfg, OBS_DIM, 2, "cpu", 0, tasks=["a", "b", "c"])
    obs = torch.randn(6, OBS_DIM)
    z = torch.stack([agent.z_for_task(t) for t in "abcabc"])
    acted = agent.act(obs, z)
    for i, t in enumerate("abcabc"):
        alone = agent.model.policies["abc".index(t)](obs[i:i + 1])
        torch.testing.assert_close(acted[i], alone[0].detach())  # batch size changes bits
    with pytest.raises(ValueError, match="task 'd' was not trained"):
        agent.z_for_task("d")


@pytest.mark.parametrize("name", SINGLE_TASK)
def test_a_constant_reward_gives_its_discounted_value(name: str) -> None:
    """r = 1 everywhere, gamma = 0.5: every learner's Q moves to 1 / (1 - gamma) = 2 (CQL
    with its entropy bonus and conservative penalty off, which move the fixed point)."""
    spec = registry.get(name)
    plain_td = {"cql": {"init_temperature": 1e-8, "learnable_temperature": False,
                        "cql_alpha": 0.0, "cql_lagrange": False}}.get(name, {})
    cfg = dataclasses.replace(spec.config_cls(), **spec.config_cls.PRESETS["tiny"], gamma=0.5,
                              lr_critic=3e-3, tau=0.1, **plain_td)
    agent = spec.agent_cls(cfg, OBS_DIM, 2, "cpu", 0, tasks=["a", "b"])
    batch = dataclasses.replace(make_batch(64), reward=torch.ones(64, 2))
    for _ in range(400):
        metrics = agent.update(batch)
    assert abs(float(metrics["q"]) - 2.0) < 0.15, float(metrics["q"])


@pytest.mark.parametrize("name", SINGLE_TASK)
def test_resume_after_interruption_matches_uninterrupted(name: str, walker_root: Path,
                                                         tmp_path: Path,
                                                         monkeypatch: pytest.MonkeyPatch) -> None:
    full = tmp_path / "full"
    Trainer(config(name, walker_root, full)).run()
    cut = tmp_path / "cut"
    interrupt_at_update(Trainer(config(name, walker_root, cut)), 5, monkeypatch)
    Trainer(config(name, walker_root, cut)).run()
    assert json.loads((cut / "meta.json").read_text())["resumed_at"] == 3
    for file in ("train.csv", "eval.csv"):
        a = [r.split(",")[:-1] for r in (full / file).read_text().splitlines()]  # no timings
        b = [r.split(",")[:-1] for r in (cut / file).read_text().splitlines()]
        assert a == b if file == "train.csv" else (full / file).read_text() == (
            cut / file).read_text()


def test_td3_bc_adds_behaviour_cloning_and_orthogonal_init() -> None:
    from algorithms.td3_bc import TD3BCAgent, TD3BCConfig

    agent = TD3BCAgent(dataclasses.replace(TD3BCConfig(), hidden_dim=16), OBS_DIM, 2, "cpu", 0)
    weight = agent.model.policies[0].trunk[3].weight.detach()  # the 16 x 16 hidden layer
    torch.testing.assert_close(weight @ weight.T, torch.eye(16), atol=1e-5, rtol=0)
    assert not agent.critics[0].q1[0].bias.detach().any()
    batch = make_batch(8)
    q, mean = torch.tensor([1.0, -3.0, 2.0, 2.0, 0.0, 0.0, 0.0, 0.0]), torch.zeros(8, 2)
    expected = -(2.5 / 1.0) * q.mean() + (batch.action ** 2).mean()  # |q| averages to 1
    assert torch.isclose(agent.actor_objective(q, mean, batch), expected)


def test_cql_penalises_actions_outside_the_data() -> None:
    """The conservative penalty pushes Q down at actions the batch does not hold: on one fixed
    batch, Q(dataset actions) - Q(uniform actions) grows with cql_alpha from about 0."""
    from algorithms.cql import CQLAgent, CQLConfig

    batch, others = make_batch(64), torch.rand(64, 2, generator=torch.Generator().manual_seed(1))

    def gap(cql_alpha: float) -> float:
        cfg = dataclasses.replace(CQLConfig(), **CQLConfig.PRESETS["tiny"], cql_alpha=cql_alpha,
                                  lr_critic=1e-3, cql_lagrange=False)  # fixed alpha
        agent = CQLAgent(cfg, OBS_DIM, 2, "cpu", 0)
        for _ in range(150):
            agent.update(batch)
        with torch.no_grad():
            q = agent.critics[0]
            return float(q(batch.obs, batch.action).mean() - q(batch.obs, others * 2 - 1).mean())

    plain, conservative = gap(0.0), gap(5.0)
    assert abs(plain) < 0.05 and conservative > 0.15, (plain, conservative)
