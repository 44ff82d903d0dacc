"""The ExORL episode layout: hand-written files load into the right transitions."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch

from zsrl_bench.data.dataset import OfflineDataset, load_raw
from zsrl_bench.data.exorl import (
    KEYS,
    episode_files,
    episode_index,
    episode_name,
    read_episode,
    write_episode,
)
from zsrl_bench.envs import get_domain

WALKER = get_domain("walker").spec
# (stamp, episode index, T): the stamps give the chronological (sorted) order; files are written
# in another order, and index 10 sorts before index 2 as a string but not by stamp.
EPISODES = [("20220101T000000", 10, 5), ("20220101T000005", 2, 7), ("20220102T120000", 3, 4)]


def obs_value(episode: int, t: int) -> float:
    return t + episode * 1000.0


def act_value(episode: int, t: int) -> float:
    return -(t + episode * 1000.0)


def hand_episode(episode: int, length: int) -> dict[str, np.ndarray]:
    """T+1 rows with recognisable values: observation[t] = t + 1000 e (+ column / 4)."""
    rows = length + 1
    t = np.arange(rows, dtype=np.float64)[:, None]
    obs = t + episode * 1000.0 + np.arange(WALKER.obs_dim) / 4.0
    action = -(t + episode * 1000.0) - np.arange(WALKER.action_dim) / 4.0
    action[0] = 0.0  # ExORL's dummy first action
    physics = t + episode * 1000.0 + np.arange(WALKER.physics_dim) / 8.0
    return {
        "observation": obs.astype(np.float32),
        "action": action.astype(np.float32),
        "reward": np.concatenate([[[0.0]], np.full((length, 1), 0.5)]).astype(np.float32),
        "discount": np.ones((rows, 1), np.float32),
        "physics": physics.astype(np.float64),
        # A skill agent's meta key, with its own row count: must be ignored.
        "skill": np.full((rows + 3, 16), 7.0, np.float32),
    }


@pytest.fixture
def hand_dataset(tmp_path: Path) -> Path:
    dataset = tmp_path / "walker" / "aps"
    (dataset / "buffer").mkdir(parents=True)
    for e in reversed(range(len(EPISODES))):
        stamp, idx, length = EPISODES[e]
        np.savez_compressed(dataset / "buffer" / f"{stamp}_{idx}_{length}.npz",
                            **hand_episode(e, length))
    return dataset


def test_hand_written_files_sort_chronologically(hand_dataset):
    files = episode_files(hand_dataset)
    assert [f.name for f in files] == [f"{s}_{i}_{n}.npz" for s, i, n in EPISODES]
    assert [episode_index(f) for f in files] == [10, 2, 3]


def test_raw_rows_stack_episodes_in_sorted_order(hand_dataset):
    raw = load_raw(hand_dataset, WALKER, use_cache=False)
    lengths = [n for _, _, n in EPISODES]
    assert raw.num_episodes == 3
    assert raw.episode_starts.tolist() == [0, 6, 14, 19]
    assert raw.observations.shape == (sum(lengths) + 3, 24)
    assert raw.observations.dtype == np.float32 and raw.physics.dtype == np.float64
    for e, length in enumerate(lengths):
        start = raw.episode_starts[e]
        for t in range(length + 1):
            assert raw.observations[start + t, 0] == obs_value(e, t)
            assert raw.observations[start + t, 5] == obs_value(e, t) + 1.25
            assert raw.physics[start + t, 8] == obs_value(e, t) + 1.0
        assert np.all(raw.actions[start] == 0.0)


def test_batch_at_gives_exorl_transitions(hand_dataset):
    dataset = OfflineDataset(load_raw(hand_dataset, WALKER, use_cache=False))
    lengths = [n for _, _, n in EPISODES]
    # Transitions t = 1..T-1 of each episode (the last has no next action): 4 + 6 + 3.
    assert len(dataset) == sum(n - 1 for n in lengths) == 13
    batch = dataset.batch_at(torch.arange(len(dataset)))
    expected = [(e, t) for e, n in enumerate(lengths) for t in range(1, n)]
    for i, (e, t) in enumerate(expected):
        assert batch.obs[i, 0].item() == obs_value(e, t - 1)
        assert batch.action[i, 0].item() == act_value(e, t)
        assert batch.next_obs[i, 0].item() == obs_value(e, t)
        assert batch.next_action[i, 0].item() == act_value(e, t + 1)
        assert batch.obs[i, 3].item() == obs_value(e, t - 1) + 0.75
        assert batch.action[i, 2].item() == act_value(e, t) - 0.5
    assert batch.obs.shape == (13, 24) and batch.next_action.shape == (13, 6)
    assert batch.obs.dtype == torch.float32 and batch.action.dtype == torch.float32


def test_first_row_never_next_state_and_last_transition_dropped(hand_dataset):
    dataset = OfflineDataset(load_raw(hand_dataset, WALKER, use_cache=False))
    batch = dataset.batch_at(torch.arange(len(dataset)))
    t_next = (batch.next_obs[:, 0] % 1000).long()
    episode = (batch.next_obs[:, 0] // 1000).long()
    lengths = torch.tensor([n for _, _, n in EPISODES])
    assert torch.all(t_next >= 1)  # row 0 of an episode (after reset) is never a next state
    assert torch.all(t_next <= lengths[episode] - 1)  # the last transition (t = T) is dropped
    # The zero dummy action of row 0 never appears as an action or next action.
    assert torch.all(batch.action[:, 0] != 0) and torch.all(batch.next_action[:, 0] != 0)
    starts = torch.as_tensor(dataset.raw.episode_starts)
    assert not torch.isin(dataset.rows, starts).any()
    # episode_end is the last stored row of each transition's episode
    assert torch.equal(dataset.episode_end, starts[episode + 1] - 1)


def test_extra_keys_are_ignored(hand_dataset):
    path = episode_files(hand_dataset)[0]
    episode = read_episode(path)
    assert sorted(episode) == sorted(KEYS)
    assert "skill" in np.load(path).files


def test_write_read_episode_round_trip(tmp_path):
    episode = {k: v for k, v in hand_episode(1, 6).items() if k != "skill"}
    path = tmp_path / "buffer" / episode_name(4, 6)
    write_episode(path, episode)
    assert re.fullmatch(r"\d{8}T\d{6}_4_6\.npz", path.name)
    with np.load(path) as npz:  # a plain np.load reads it: it is an ordinary .npz
        assert sorted(npz.files) == sorted(KEYS)
        for key in KEYS:
            np.testing.assert_array_equal(npz[key], episode[key])
            assert npz[key].dtype == episode[key].dtype
    assert list(tmp_path.joinpath("buffer").iterdir()) == [path]  # no temp file left


@pytest.mark.parametrize("domain", ["walker", "quadruped", "jaco"])
def test_collected_files_have_exorl_layout(collected, collected_episodes, domain):
    spec = get_domain(domain).spec
    files = episode_files(collected[domain])
    for path, episode in zip(files, collected_episodes[domain], strict=True):
        assert re.fullmatch(rf"\d{{8}}T\d{{6}}_\d+_{spec.episode_length}\.npz", path.name)
        rows = spec.episode_length + 1
        assert episode["observation"].shape == (rows, spec.obs_dim)
        assert episode["action"].shape == (rows, spec.action_dim)
        assert episode["reward"].shape == (rows, 1) and episode["discount"].shape == (rows, 1)
        assert episode["physics"].shape == (rows, spec.physics_dim)
        for key in ("observation", "action", "reward", "discount"):
            assert episode[key].dtype == np.float32, key
        assert episode["physics"].dtype == np.float64
        assert np.all(episode["action"][0] == 0) and episode["reward"][0, 0] == 0
        assert np.all(episode["discount"] == 1)
        assert np.all(np.abs(episode["action"][1:]) <= 1) and np.any(episode["action"][1:] != 0)
    assert sorted(episode_index(f) for f in files) == list(range(len(files)))
