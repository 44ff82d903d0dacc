"""Helpers for the agent tests: fake datasets and batches, checkpoint round trips, an update check
(the shared contract checks themselves are in tests/test_contract.py)."""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import torch

from zsrl_bench.agents.protocol import Agent
from zsrl_bench.data.batch import Batch

OBS_DIM, ACTION_DIM = 5, 2
EPISODE = 16  # episode length of the fake dataset behind :func:`fake_dataset`


@pytest.fixture
def one_thread():
    """Run a test on one intra-op thread, then restore the setting.

    Tiny nets gain nothing from threads, and on a busy machine OpenMP's spinning threads cost
    several times the work; one thread also fixes the float summation order of the results.
    Use with ``pytestmark = pytest.mark.usefixtures("one_thread")`` after importing it.
    """
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@dataclass
class FakeData:
    """A :class:`~zsrl_bench.agents.protocol.TransitionData` (what ``Agent.prepare`` reads):
    observations [R, o], actions [R, a], rows [T], episode_end [T], and statistics over the
    transitions shifted by ``stats_shift`` (another dataset's statistics on the same rows)."""

    observations: torch.Tensor
    actions: torch.Tensor
    rows: torch.Tensor
    episode_end: torch.Tensor
    stats_shift: float = 0.0

    def statistics(self) -> dict[str, torch.Tensor]:
        obs, act = self.observations[self.rows - 1], self.actions[self.rows]
        shift = self.stats_shift
        return {"obs_mean": obs.mean(0) + shift, "obs_std": obs.std(0) + 0.5 + shift,
                "action_mean": act.mean(0) + shift, "action_std": act.std(0) + shift}


def fake_dataset(n_rows: int = 64, seed: int = 0, stats_shift: float = 0.0) -> FakeData:
    """Episodes of EPISODE rows; rows are every row but each episode's first (a start state is no
    next state), as in an ``OfflineDataset``."""
    g = torch.Generator().manual_seed(seed)
    observations = torch.randn(n_rows, OBS_DIM, generator=g)
    actions = torch.rand(n_rows, ACTION_DIM, generator=g) * 2 - 1
    row = torch.arange(n_rows)
    rows = row[row % EPISODE != 0]
    return FakeData(observations, actions, rows, (rows // EPISODE) * EPISODE + EPISODE - 1,
                    stats_shift)


def make_batch(n: int = 32, seed: int = 0, dataset: FakeData | None = None) -> Batch:
    """n transitions of ``dataset`` (default :func:`fake_dataset`), s = row - 1, s' = row."""
    dataset = dataset or fake_dataset()
    g = torch.Generator().manual_seed(seed)
    row = dataset.rows[torch.randint(len(dataset.rows), (n,), generator=g)]
    return Batch(obs=dataset.observations[row - 1],
                 action=torch.rand(n, ACTION_DIM, generator=g) * 2 - 1,
                 next_obs=dataset.observations[row],
                 next_action=torch.rand(n, ACTION_DIM, generator=g) * 2 - 1,
                 index=row, reward=torch.rand(n, 1, generator=g))  # one task's rewards


def roundtrip(state: dict) -> dict:
    """A deep, serialised copy, as a checkpoint on disk would be."""
    buf = io.BytesIO()
    torch.save(state, buf)
    buf.seek(0)
    return torch.load(buf, weights_only=False)


def tensors_of(state: object) -> list[torch.Tensor]:
    """Every tensor in a (nested) state dict, in a fixed order."""
    if isinstance(state, torch.Tensor):
        return [state]
    if isinstance(state, dict):
        return [t for key in sorted(state, key=str) for t in tensors_of(state[key])]
    if isinstance(state, list | tuple):
        return [t for item in state for t in tensors_of(item)]
    return []


def check_update(agent: Agent, batch: Batch, nets: list[torch.nn.Module],
                 expected_metrics: set[str]) -> dict[str, torch.Tensor]:
    """One update changes every parameter of ``nets``; metrics are finite, detached, 0-dim."""
    before = [p.detach().clone() for net in nets for p in net.parameters()]
    metrics = agent.update(batch)
    after = [p.detach() for net in nets for p in net.parameters()]
    unchanged = [i for i, (a, b) in enumerate(zip(before, after, strict=True)) if torch.equal(a, b)]
    assert not unchanged, f"parameters {unchanged} did not change"
    assert expected_metrics <= set(metrics), expected_metrics - set(metrics)
    for name, value in metrics.items():
        assert isinstance(value, torch.Tensor) and value.dim() == 0, name
        assert not value.requires_grad and torch.isfinite(value), name
    return metrics


def interrupt_at_update(trainer, n: int, monkeypatch) -> None:
    """Run ``trainer`` until its agent's ``n``-th update raises KeyboardInterrupt (as a kill
    would: not an ordinary failure), then put the real update back."""
    import pytest

    original, calls = trainer.spec.agent_cls.update, []

    def stop(self, batch):
        calls.append(1)
        if len(calls) == n:
            raise KeyboardInterrupt
        return original(self, batch)

    monkeypatch.setattr(trainer.spec.agent_cls, "update", stop)
    with pytest.raises(KeyboardInterrupt):
        trainer.run()
    monkeypatch.setattr(trainer.spec.agent_cls, "update", original)


def tiny_walker_run(root: Path, steps: int = 4, eval_episodes: int = 1, algorithm: str = "fb",
                    tasks: tuple[str, ...] = ("stand",), **options: Any) -> Path:
    """Collect 2 random walker episodes under ``root/data`` and train a tiny run of
    ``algorithm`` (FB) on them into ``root/results`` (its default folder,
    runs/walker/local-random/full/<algorithm>/seed_0), with other ``TrainConfig`` ``options``;
    returns the run folder."""
    from zsrl_bench.data.collect import collect
    from zsrl_bench.training.trainer import TrainConfig, Trainer

    collect("walker", "random", 2, root / "data", seed=0, log=lambda _: None)
    options = {"log_every": 2, **options}
    cfg = TrainConfig(algorithm=algorithm, domain="walker", dataset="random", source="local",
                      seed=0, steps=steps, eval_every=steps, eval_episodes=eval_episodes,
                      tasks=list(tasks), preset="tiny", reward_set_size=300, progress=False,
                      results_root=str(root / "results"), data_root=str(root / "data"),
                      **options)
    Trainer(cfg).run()
    return root / f"results/runs/walker/local-random/full/{algorithm}/seed_0"
