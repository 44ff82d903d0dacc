"""Collection (resume, determinism) and relabeling (exactness, reward files, workers)."""

from __future__ import annotations

import numpy as np
import pytest

from zsrl_bench.data.collect import collect
from zsrl_bench.data.exorl import episode_files, episode_index, read_episode
from zsrl_bench.data.relabel import PhysicsRewarder, load_rewards, relabel, reward_path
from zsrl_bench.envs import get_domain


@pytest.mark.parametrize("domain", ["walker", "quadruped", "jaco"])
def test_relabel_reproduces_recorded_rewards(collected_episodes, domain):
    spec = get_domain(domain).spec
    rewarder = PhysicsRewarder(domain)
    for episode in collected_episodes[domain]:
        recorded = episode["reward"][:, 0]
        rewards = rewarder(episode["physics"], spec.tasks)
        # Collection records the reward of the domain's first task.
        first = rewards[spec.tasks[0]]
        assert first.shape == (spec.episode_length + 1,) and first.dtype == np.float32
        assert np.max(np.abs(first[1:] - recorded[1:])) < 1e-6
        assert np.ptp(recorded[1:]) > 0  # a real signal, not a constant
        for task in spec.tasks:
            assert np.all((rewards[task] >= 0) & (rewards[task] <= 1)), task


def test_relabel_writes_reward_files_with_row_zero(walker_copy, collected_episodes):
    tasks = ["stand", "flip"]
    means = relabel(walker_copy, "walker", tasks)
    files = episode_files(walker_copy)
    rewarder = PhysicsRewarder("walker")
    all_rewards = []
    for path, episode in zip(files, collected_episodes["walker"], strict=True):
        expected = rewarder(episode["physics"], tasks)
        for task in tasks:
            stored = np.load(reward_path(walker_copy, task, path))
            assert stored.shape == (1001,) and stored.dtype == np.float32
            np.testing.assert_array_equal(stored, expected[task])
        # ExORL fills row 0 with r(physics[0]), not the recorded 0.
        assert np.load(reward_path(walker_copy, "stand", path))[0] > 0
        all_rewards.append(expected["flip"])
    assert means["flip"] == pytest.approx(float(np.concatenate(all_rewards).mean()), rel=1e-5)
    stand = load_rewards(walker_copy, files, "stand")
    assert stand.shape == (2 * 1001,)  # the session dataset: 2 episodes
    assert load_rewards(walker_copy, files, "walk") is None  # not relabeled


def test_relabel_with_two_workers_equals_one(collected, tmp_path, copy_dataset):
    one = copy_dataset(collected["walker"], tmp_path / "one")
    two = copy_dataset(collected["walker"], tmp_path / "two")
    tasks = list(get_domain("walker").spec.tasks)
    means_one = relabel(one, "walker", tasks, workers=1)
    means_two = relabel(two, "walker", tasks, workers=2)
    assert means_one == means_two
    for task in tasks:
        for f1, f2 in zip(episode_files(one), episode_files(two), strict=True):
            np.testing.assert_array_equal(np.load(reward_path(one, task, f1)),
                                          np.load(reward_path(two, task, f2)))


def test_collect_resume_continues_and_matches_a_fresh_collect(collected, tmp_path, collect_seed):
    root = tmp_path / "resume"
    dataset = collect("walker", "random", 1, root, seed=collect_seed)
    [first] = episode_files(dataset)
    first_bytes, first_mtime = first.read_bytes(), first.stat().st_mtime_ns
    assert collect("walker", "random", 2, root, seed=collect_seed) == dataset
    files = episode_files(dataset)
    assert len(files) == 2 and files[0] == first
    assert first.read_bytes() == first_bytes and first.stat().st_mtime_ns == first_mtime
    assert [episode_index(f) for f in files] == [0, 1]
    # The session's dataset was collected in one go with the same seed: identical episodes.
    fresh = episode_files(collected["walker"])
    assert len(fresh) == 2
    for resumed_file, fresh_file in zip(files, fresh, strict=True):
        resumed, reference = read_episode(resumed_file), read_episode(fresh_file)
        for key, value in reference.items():
            np.testing.assert_array_equal(resumed[key], value, err_msg=key)
    # Rerunning a complete dataset collects nothing.
    collect("walker", "random", 2, root, seed=collect_seed)
    assert episode_files(dataset) == files


def test_collect_seed_changes_the_data(collected, tmp_path, collect_seed):
    other = collect("walker", "random", 1, tmp_path, seed=collect_seed + 1)
    reference = read_episode(episode_files(collected["walker"])[0])
    episode = read_episode(episode_files(other)[0])
    assert not np.array_equal(episode["physics"][0], reference["physics"][0])  # initial state
    assert not np.array_equal(episode["action"][1], reference["action"][1])
    # Episodes of one collection differ from each other too.
    second = read_episode(episode_files(collected["walker"])[1])
    assert not np.array_equal(second["action"][1], reference["action"][1])


def test_collect_progress_reports_each_episode(tmp_path):
    calls = []
    collect("jaco", "random", 1, tmp_path, seed=0, dataset="probe",
            progress=lambda *args: calls.append(args))
    assert len(calls) == 1
    done, total, steps_per_second, episode_return = calls[0]
    assert (done, total) == (1, 1) and steps_per_second > 0
    path = episode_files(tmp_path / "local" / "jaco" / "probe")[0]
    assert episode_return == pytest.approx(float(read_episode(path)["reward"].sum()), rel=1e-5)


def test_sorted_file_names_are_the_collection_order(tmp_path, monkeypatch):
    """Readers take episodes in sorted file-name order (as ExORL's loaders); with 12 episodes in
    one second, ExORL-style names would sort ..._10_ before ..._2_, so a dataset's rows would
    depend on the machine's speed. Every stamp here is one clock second (a frozen clock)."""
    import datetime

    from zsrl_bench.data import exorl

    frozen = datetime.datetime(2026, 1, 1, 12, 0, 0)

    class FrozenClock(datetime.datetime):
        @classmethod
        def now(cls, tz=None):
            return frozen

    monkeypatch.setattr(exorl.datetime, "datetime", FrozenClock)
    collect("point_mass_maze", "random", 7, tmp_path, seed=0, dataset="order")
    collect("point_mass_maze", "random", 12, tmp_path, seed=0, dataset="order")  # grown later
    files = episode_files(tmp_path / "local" / "point_mass_maze" / "order")
    assert [episode_index(p) for p in files] == list(range(12))


@pytest.mark.parametrize("domain", ["walker", "quadruped", "jaco"])
def test_vectorised_relabel_equals_per_state_task_rewards(collected_episodes, domain):
    spec = get_domain(domain).spec
    states = collected_episodes[domain][0]["physics"][::5]
    physics = get_domain(domain).make_physics()
    per_state = []
    for state in states:
        physics.set_state(state)
        physics.forward()
        per_state.append(get_domain(domain).task_rewards(physics))
    batched = PhysicsRewarder(domain)(states, spec.tasks)
    for task in spec.tasks:
        expected = np.array([r[task] for r in per_state])
        assert batched[task].shape == (len(states),)
        np.testing.assert_allclose(batched[task], expected, rtol=0, atol=1e-7, err_msg=task)
    assert PhysicsRewarder(domain)(states[:0], spec.tasks)[spec.tasks[0]].shape == (0,)
