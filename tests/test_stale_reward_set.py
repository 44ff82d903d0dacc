"""``replicate_stale_reward_set`` re-simulates the reward-inference samples as zero-shot-rl's and
BREEZE's ``process_timesteps`` does on its fresh dm_control environment: for each sample in the
draw's order, ``physics.set_state(state)`` and ``env.step(action)`` (which resets instead of
stepping on the first call and after each episode end), observation and rewards read from the
physics after the call. The reference procedure below is that loop, written on this project's
dm_control environments."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from zsrl_bench.data.dataset import OfflineDataset
from zsrl_bench.data.reward_set import reward_set_rows, reward_sets
from zsrl_bench.data.sources import load_dataset_raw
from zsrl_bench.envs import get_domain, make_env
from zsrl_bench.envs.batch import EnvBatch
from zsrl_bench.training.replication import stale_reset_seed


def _reference_procedure(domain: str, states: np.ndarray, actions: np.ndarray, seed: int,
                         scale_actions: bool) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """process_timesteps' loop: a fresh environment made with ``seed``; per sample set_state,
    env.step (dm_env semantics, hidden resets included), obs and every task's reward."""
    spec = get_domain(domain).spec
    env = make_env(domain, spec.tasks[0], seed)
    env.scale_actions = scale_actions
    obs, inputs = [], []
    for state, action in zip(states, actions, strict=True):
        env.physics.set_state(state)
        o, _, _ = env.step(action)
        obs.append(o)
        inputs.append(get_domain(domain).reward_inputs(env.physics))
    rewards = get_domain(domain).rewards_from_inputs(np.stack(inputs))
    return np.stack(obs).astype(np.float32), {t: np.asarray(rewards[t]) for t in spec.tasks}


def _draw(dataset_root: Path, domain: str, n: int, seed: int = 11
          ) -> tuple[np.ndarray, np.ndarray]:
    """(states [n, p], actions [n, a]): transitions drawn with replacement, in draw order (as
    zero-shot-rl's torch.randint draws them), so ``n`` may exceed the episodes' length."""
    raw = load_dataset_raw("local", domain, "random", dataset_root, get_domain(domain).spec)
    dataset = OfflineDataset(raw, torch.device("cpu"))
    rows = dataset.rows_np[np.random.default_rng(seed).integers(0, len(dataset), n)]
    return np.asarray(raw.physics[rows - 1]), np.asarray(raw.actions[rows])


@pytest.mark.parametrize(("domain", "n", "scale", "resets"), [
    ("walker", 1_100, True, [0, 1_001]),       # 1,000 steps per episode
    ("quadruped", 400, False, [0]),            # as the paper's code runs quadruped: unscaled
    ("jaco", 260, True, [0, 251]),             # composer: 250 steps of 0.04 s
])
def test_stale_resimulation_equals_the_reference_procedure(collected_root: Path, domain: str,
                                                           n: int, scale: bool,
                                                           resets: list[int]) -> None:
    states, actions = _draw(collected_root, domain, n)
    seed = stale_reset_seed(domain, 3)
    expected_obs, expected = _reference_procedure(domain, states, actions, seed, scale)
    batch = EnvBatch(domain, [get_domain(domain).spec.tasks[0]], scale_actions=scale)
    obs, rewards = batch.resimulate(states, actions, stale=True, reset_seed=seed)
    np.testing.assert_allclose(obs, expected_obs, atol=1e-5, rtol=0)
    for task, values in expected.items():
        np.testing.assert_allclose(rewards[task], values, atol=1e-7, rtol=0)
    # the hidden resets: those samples are the seed's initial states, not the stored steps
    fresh = make_env(domain, get_domain(domain).spec.tasks[0], seed)
    np.testing.assert_allclose(obs[0], fresh.reset(), atol=1e-5)
    for index in resets:
        gap = np.abs(obs[index] - obs[index - 1]).max() if index else 1.0
        assert gap > 1e-3, (domain, index)
    # negative control: the exact re-simulation (mj_forward, no resets) is far from it
    exact, exact_rewards = batch.resimulate(states, actions)
    assert float(np.abs(exact - expected_obs).max()) > 0.1
    stale_gap = max(float(np.abs(exact_rewards[t] - expected[t]).max()) for t in expected)
    assert stale_gap > 1e-3, stale_gap


def test_the_draw_order_matters_and_the_switch_keeps_it(collected_root: Path) -> None:
    """The same samples in another order re-simulate differently (each step starts from the one
    before); reward_sets(stale=True) uses the draw's order and the reset seed it is given."""
    domain, tasks = "walker", ["stand", "run"]
    raw = load_dataset_raw("local", domain, "random", collected_root, get_domain(domain).spec)
    dataset = OfflineDataset(raw, torch.device("cpu"))
    rows = reward_set_rows(dataset, 300, seed=4, draw_order=True)
    assert set(rows) == set(reward_set_rows(dataset, 300, seed=4))
    assert (np.diff(rows) < 0).any()  # not sorted
    states, actions = np.asarray(raw.physics[rows - 1]), np.asarray(raw.actions[rows])
    batch = EnvBatch(domain, [tasks[0]])
    obs, rewards = batch.resimulate(states, actions, stale=True, reset_seed=7)
    shuffled, _ = batch.resimulate(states[::-1], actions[::-1], stale=True, reset_seed=7)
    assert float(np.abs(shuffled[::-1][1:-1] - obs[1:-1]).max()) > 0.1
    path = collected_root / "local" / domain / "random"
    sets = reward_sets(dataset, path, domain, tasks, 300, seed=4, stale=True, reset_seed=7)
    np.testing.assert_array_equal(sets["stand"][0].numpy(), obs)
    for task in tasks:
        np.testing.assert_allclose(sets[task][1].numpy(), rewards[task], rtol=1e-6)


def test_reset_seed_is_the_run_seed_except_on_jaco() -> None:
    """cdmc.make(task_kwargs={"random": seed}) for the suite domains; jaco's dmc.make(name=...)
    keeps its default seed 1 (zero-shot-rl and BREEZE rewards/__init__.py)."""
    assert stale_reset_seed("walker", 4) == 4 and stale_reset_seed("quadruped", 0) == 0
    assert stale_reset_seed("jaco", 4) == 1
