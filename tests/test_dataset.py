"""Loading with the memory-mapped cache, the fixed subsample, batch sampling, the reward set."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import torch

from zsrl_bench.data import reward_set as reward_set_module
from zsrl_bench.data.dataset import (
    SUBSAMPLE_SEED,
    OfflineDataset,
    load_raw,
    subsample_indices,
)
from zsrl_bench.data.exorl import DatasetError, episode_files, read_episode, write_episode
from zsrl_bench.data.relabel import PhysicsRewarder, relabel
from zsrl_bench.data.reward_set import reward_set_rows, reward_sets
from zsrl_bench.envs import get_domain

WALKER = get_domain("walker").spec
ROWS = 2 * 1001  # the session walker dataset: 2 episodes of T = 1000
TRANSITIONS = 2 * 999


def cache_dirs(dataset: Path) -> list[Path]:
    return sorted(p for p in (dataset / ".cache").iterdir() if p.is_dir())


def assert_raw_equal(a, b) -> None:
    for name in ("observations", "actions", "physics", "episode_starts"):
        np.testing.assert_array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)))
    assert a.files == b.files


# ----------------------------------------------------------------------------------------------
# Cache.

def test_loads_are_memory_mapped_and_equal(walker_copy):
    first = load_raw(walker_copy, WALKER)  # builds the cache (streamed), then maps it
    assert isinstance(first.observations, np.memmap)
    assert not list(cache_dirs(walker_copy)[0].glob(".*.tmp"))  # no temp file left behind
    second = load_raw(walker_copy, WALKER)
    for name in ("observations", "actions", "physics", "episode_starts"):
        assert isinstance(getattr(second, name), np.memmap), name
    assert_raw_equal(first, second)
    assert second.observations.shape == (ROWS, 24) and second.physics.shape == (ROWS, 18)
    assert len(cache_dirs(walker_copy)) == 1
    # Equal to an uncached read of the files.
    assert_raw_equal(second, load_raw(walker_copy, WALKER, use_cache=False))


def test_cached_arrays_in_tensors_are_writable_without_touching_the_cache(walker_copy):
    load_raw(walker_copy, WALKER)
    raw = load_raw(walker_copy, WALKER)
    # Checked first: writing a tensor that shares a read-only mapping would crash the process.
    assert raw.observations.flags.writeable and raw.actions.flags.writeable
    dataset = OfflineDataset(raw)
    before = float(dataset.observations[5, 0])
    dataset.observations[5, 0] = 1234.0  # a private copy-on-write page, not the cache file
    again = load_raw(walker_copy, WALKER)
    assert isinstance(again.observations, np.memmap)
    assert float(again.observations[5, 0]) == before


def test_touching_an_episode_file_invalidates_the_cache(walker_copy):
    load_raw(walker_copy, WALKER)
    old_key = cache_dirs(walker_copy)
    path = episode_files(walker_copy)[0]
    stat = path.stat()
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))
    rebuilt = load_raw(walker_copy, WALKER)
    assert_raw_equal(rebuilt, load_raw(walker_copy, WALKER, use_cache=False))
    new_key = cache_dirs(walker_copy)
    assert len(new_key) == 1 and new_key != old_key  # the stale cache is gone
    assert isinstance(load_raw(walker_copy, WALKER).observations, np.memmap)


def test_rewriting_an_episode_file_shows_new_content(walker_copy):
    load_raw(walker_copy, WALKER)
    path = episode_files(walker_copy)[1]
    episode = read_episode(path)
    episode["observation"] = episode["observation"] + 100.0
    stat = path.stat()
    write_episode(path, episode)
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 10**9))  # coarse clocks: differ
    raw = load_raw(walker_copy, WALKER)
    np.testing.assert_array_equal(raw.observations[1001:], episode["observation"])
    cached = load_raw(walker_copy, WALKER)
    assert isinstance(cached.observations, np.memmap)
    np.testing.assert_array_equal(cached.observations[1001:], episode["observation"])


@pytest.mark.parametrize("key,value", [("observation", np.nan), ("action", np.inf),
                                       ("physics", -np.inf)])
def test_non_finite_values_fail_when_the_cache_is_built_naming_the_file(walker_copy, key, value):
    path = episode_files(walker_copy)[1]
    episode = read_episode(path)
    episode[key][7, 0] = value
    write_episode(path, episode)
    with pytest.raises(DatasetError, match=rf"{path.name}: {key} row 7 is not finite"):
        load_raw(walker_copy, WALKER)
    assert not (walker_copy / ".cache").exists() or not any(
        (d / "manifest.json").is_file() for d in cache_dirs(walker_copy))


def test_cache_without_manifest_is_rebuilt(walker_copy):
    expected = load_raw(walker_copy, WALKER, use_cache=False)
    load_raw(walker_copy, WALKER)
    [cache] = cache_dirs(walker_copy)
    (cache / "manifest.json").unlink()
    # A half-written cache: its arrays must not be trusted.
    np.save(cache / "observations.npy", np.zeros((3, 24), np.float32))
    rebuilt = load_raw(walker_copy, WALKER)
    assert_raw_equal(rebuilt, expected)  # not the half-written arrays
    assert (cache / "manifest.json").is_file()
    cached = load_raw(walker_copy, WALKER)
    assert isinstance(cached.observations, np.memmap)
    assert_raw_equal(cached, expected)


def test_cached_data_read_as_another_domain_fails(walker_copy):
    load_raw(walker_copy, WALKER)
    with pytest.raises(DatasetError, match=r"24 .*78"):
        load_raw(walker_copy, get_domain("quadruped").spec)


def test_max_episodes_keeps_the_first_sorted_episodes(collected):
    raw = load_raw(collected["walker"], WALKER, max_episodes=1, use_cache=False)
    assert raw.num_episodes == 1 and raw.files == episode_files(collected["walker"])[:1]
    assert raw.observations.shape == (1001, 24)


# ----------------------------------------------------------------------------------------------
# Subsample.

def test_subsample_indices_fixed_sorted_without_replacement():
    torch.manual_seed(1)
    np.random.seed(1)
    a = subsample_indices(100_000, 5_000)
    torch.manual_seed(999)
    np.random.seed(999)
    b = subsample_indices(100_000, 5_000)
    np.testing.assert_array_equal(a, b)
    assert len(a) == 5_000 and len(np.unique(a)) == 5_000
    assert np.all(np.diff(a) > 0) and a.min() >= 0 and a.max() < 100_000
    assert SUBSAMPLE_SEED == 42
    assert not np.array_equal(a, subsample_indices(100_000, 5_000, seed=43))
    assert len(subsample_indices(10, 10)) == 10


def test_subsample_is_uniform_over_the_dataset():
    picks = subsample_indices(100_000, 20_000)
    counts = np.histogram(picks, bins=10, range=(0, 100_000))[0]
    assert counts.min() > 1800 and counts.max() < 2200


def test_offline_dataset_subsample(collected):
    raw = load_raw(collected["walker"], WALKER, use_cache=False)
    full = OfflineDataset(raw)
    assert len(full) == TRANSITIONS
    small = OfflineDataset(raw, subsample=100)
    assert len(small) == 100
    np.testing.assert_array_equal(small.rows_np, full.rows_np[subsample_indices(TRANSITIONS, 100)])
    torch.manual_seed(5)
    again = OfflineDataset(raw, subsample=100)
    np.testing.assert_array_equal(again.rows_np, small.rows_np)


def test_too_large_subsample_names_both_sizes(collected):
    raw = load_raw(collected["walker"], WALKER, use_cache=False)
    with pytest.raises(DatasetError, match=rf"subsample=5000 .*{TRANSITIONS} transitions"):
        OfflineDataset(raw, subsample=5000)


# ----------------------------------------------------------------------------------------------
# Sampling.

def test_sample_shapes_and_reproducibility(collected):
    dataset = OfflineDataset(load_raw(collected["walker"], WALKER, use_cache=False))
    batch = dataset.sample(64, torch.Generator().manual_seed(3))
    assert batch.obs.shape == (64, 24) and batch.next_obs.shape == (64, 24)
    assert batch.action.shape == (64, 6) and batch.next_action.shape == (64, 6)
    assert batch.index.shape == (64,) and len(batch) == 64
    same = dataset.sample(64, torch.Generator().manual_seed(3))
    other = dataset.sample(64, torch.Generator().manual_seed(4))
    assert torch.equal(batch.index, same.index) and torch.equal(batch.obs, same.obs)
    assert not torch.equal(batch.index, other.index)
    # Consistent with the stored rows.
    assert torch.equal(batch.next_obs, dataset.observations[batch.index])
    assert torch.equal(batch.obs, dataset.observations[batch.index - 1])
    assert torch.equal(batch.next_action, dataset.actions[batch.index + 1])
    assert torch.isin(batch.index, dataset.rows).all()


def test_statistics_over_usable_transitions(collected):
    dataset = OfflineDataset(load_raw(collected["walker"], WALKER, use_cache=False))
    stats = dataset.statistics()
    raw = dataset.raw
    rows = raw.transition_rows()
    np.testing.assert_allclose(stats["obs_mean"].numpy(), raw.observations[rows - 1].mean(0),
                               rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(stats["action_std"].numpy(), raw.actions[rows].std(0, ddof=1),
                               rtol=1e-4, atol=1e-5)


# ----------------------------------------------------------------------------------------------
# Reward set.

def test_reward_set_rows_deterministic_and_inside_episodes(collected):
    dataset = OfflineDataset(load_raw(collected["walker"], WALKER, use_cache=False))
    rows = reward_set_rows(dataset, size=500)
    np.testing.assert_array_equal(rows, reward_set_rows(dataset, size=500))
    assert len(rows) == 500 and len(np.unique(rows)) == 500 and np.all(np.diff(rows) > 0)
    assert np.isin(rows, dataset.rows_np).all()  # transitions of one episode each
    starts = dataset.raw.episode_starts
    assert not np.isin(rows, starts).any()  # a next state is never an episode's first row
    assert not np.isin(rows, starts[1:] - 1).any()
    assert not np.array_equal(rows, reward_set_rows(dataset, size=500, seed=1))
    assert len(reward_set_rows(dataset)) == TRANSITIONS  # capped at the dataset's size


def test_reward_sets_from_files_equal_computed_from_physics(walker_copy, tmp_path, monkeypatch):
    tasks = list(WALKER.tasks)
    dataset = OfflineDataset(load_raw(walker_copy, WALKER, use_cache=False))
    computed = reward_sets(dataset, tmp_path / "no_rewards_here", "walker", tasks, size=300)
    relabel(walker_copy, "walker", tasks)

    class Forbidden:
        def __init__(self, *_):
            raise AssertionError("stored reward files should have been used")

    monkeypatch.setattr(reward_set_module, "PhysicsRewarder", Forbidden)
    stored = reward_sets(dataset, walker_copy, "walker", tasks, size=300)
    rows = reward_set_rows(dataset, size=300)
    direct = PhysicsRewarder("walker")(dataset.raw.physics[rows], tasks)
    for task in tasks:
        obs_c, r_c = computed[task]
        obs_s, r_s = stored[task]
        assert obs_c.shape == (300, 24) and r_c.shape == (300,)
        assert torch.equal(obs_c, obs_s)
        assert torch.equal(obs_s, dataset.observations[torch.as_tensor(rows)])
        np.testing.assert_allclose(r_s.numpy(), r_c.numpy(), atol=1e-7)
        np.testing.assert_allclose(r_c.numpy(), direct[task], atol=1e-7)
    # The stand reward of the next state is what the collector recorded for that transition.
    recorded = np.concatenate([read_episode(f)["reward"][:, 0] for f in dataset.raw.files])
    np.testing.assert_allclose(stored["stand"][1].numpy(), recorded[rows], atol=1e-6)


def test_row_counts_come_from_headers(walker_copy):
    from zsrl_bench.data.exorl import episode_rows

    for path in episode_files(walker_copy):
        assert episode_rows(path) == len(np.load(path)["observation"])


def test_a_failed_cache_build_leaves_no_temp_file(walker_copy, monkeypatch):
    import zsrl_bench.data.dataset as dataset_module

    def broken(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(dataset_module.np.lib.format, "open_memmap", broken)
    raw = load_raw(walker_copy, WALKER)  # falls back to reading into memory
    assert not isinstance(raw.observations, np.memmap)
    assert_raw_equal(raw, load_raw(walker_copy, WALKER, use_cache=False))
    leftovers = list((walker_copy / ".cache").rglob("*")) if (walker_copy / ".cache").exists() \
        else []
    assert not [p for p in leftovers if p.name.endswith(".tmp") or p.name == "manifest.json"]


def test_transition_index_is_cached_and_equal(walker_copy):
    from zsrl_bench.data.dataset import OfflineDataset

    cached = OfflineDataset(load_raw(walker_copy, WALKER))
    [cache] = cache_dirs(walker_copy)
    assert (cache / "transition_rows.npy").is_file() and (cache / "episode_end.npy").is_file()
    assert isinstance(cached.rows_np, np.memmap)  # shared by every worker, as the rows are
    memory = OfflineDataset(load_raw(walker_copy, WALKER, use_cache=False))
    assert not isinstance(memory.rows_np, np.memmap)
    np.testing.assert_array_equal(cached.rows_np, memory.rows_np)
    np.testing.assert_array_equal(cached.episode_end.numpy(), memory.episode_end.numpy())
    again = OfflineDataset(load_raw(walker_copy, WALKER), subsample=500)
    np.testing.assert_array_equal(again.rows_np,
                                  OfflineDataset(load_raw(walker_copy, WALKER, use_cache=False),
                                                 subsample=500).rows_np)


def _load_in_child(path: str) -> float:
    raw = load_raw(Path(path), get_domain("walker").spec)
    return float(np.asarray(raw.observations).sum())


def test_two_processes_building_one_cache_at_once_both_load(walker_copy):
    """Two workers starting on a fresh dataset build its cache at the same time: each writes its
    own temp files, so neither maps a file the other truncated."""
    import multiprocessing

    expected = float(np.asarray(load_raw(walker_copy, get_domain("walker").spec,
                                         use_cache=False).observations).sum())
    with multiprocessing.get_context("fork").Pool(2) as pool:
        sums = pool.map(_load_in_child, [str(walker_copy)] * 4)
    assert sums == [expected] * 4
    assert not list(cache_dirs(walker_copy)[0].glob(".*.tmp"))
