"""The uniform floor: seeded actions in [-1, 1], resumable, and a run through the harness."""

from __future__ import annotations

from pathlib import Path

import torch

from zsrl_bench.agents import registry
from zsrl_bench.training.trainer import TrainConfig, Trainer


def agent(seed: int):
    spec = registry.get("uniform")
    return spec.agent_cls(spec.config_cls(), 24, 6, "cpu", seed)


def test_actions_are_uniform_seeded_and_resumable() -> None:
    obs, z = torch.zeros(4000, 24), torch.zeros(4000, 1)
    actions = agent(0).act(obs, z)
    assert actions.shape == (4000, 6) and actions.abs().max() <= 1
    assert abs(float(actions.mean())) < 0.03 and abs(float(actions.var()) - 1 / 3) < 0.02
    assert torch.equal(actions, agent(0).act(obs, z))
    assert not torch.equal(actions, agent(1).act(obs, z))
    first = agent(0)
    first.act(obs[:3], z[:3])
    resumed = agent(5)
    resumed.load_state_dict(first.state_dict())
    assert torch.equal(first.act(obs[:3], z[:3]), resumed.act(obs[:3], z[:3]))


def test_floor_is_registered_apart_from_the_learning_methods() -> None:
    assert registry.get("uniform").floor
    assert "uniform" in registry.names() and "uniform" not in registry.learning_names()


def test_floor_runs_through_the_trainer(tmp_path: Path, collected_root: Path) -> None:
    cfg = TrainConfig(algorithm="uniform", domain="walker", dataset="random", source="local",
                      steps=1, eval_every=1, eval_episodes=2, log_every=1, tasks=["stand"],
                      reward_set_size=100, progress=False, run_dir=str(tmp_path / "run"),
                      data_root=str(collected_root))
    assert Trainer(cfg).run()["status"] == "finished"
    assert len((tmp_path / "run" / "eval.csv").read_text().splitlines()) == 1 + 2
