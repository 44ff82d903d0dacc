"""Franka Kitchen: loaders of both HDF5 layouts, goals, env conventions, a short train + eval."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import h5py
import numpy as np
import pytest
import torch

from zsrl_bench import cli
from zsrl_bench.agents.protocol import Agent
from zsrl_bench.data.batch import Batch
from zsrl_bench.data.collect import collect
from zsrl_bench.data.exorl import DatasetError, episode_files, read_episode
from zsrl_bench.data.kitchen_files import load_d4rl, load_minari
from zsrl_bench.data.relabel import PhysicsRewarder
from zsrl_bench.data.sources import dataset_location, load_dataset_raw
from zsrl_bench.envs import get_domain, kitchen, make_env
from zsrl_bench.training.evaluate import evaluate
from zsrl_bench.training.trainer import TrainConfig, Trainer

SPEC = kitchen.SPEC
OURS_FROM_59 = list(range(0, 9)) + list(range(18, 39))  # robot qpos + object qpos
TASKS = ("microwave", "kettle", "bottom burner", "light switch")


@pytest.fixture(autouse=True)
def no_user_datasets(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Keep the user's ~/.minari, ~/.d4rl and dataset variables out of every lookup."""
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.delenv("MINARI_DATASETS_PATH", raising=False)
    monkeypatch.delenv("D4RL_DATASET_DIR", raising=False)


@pytest.fixture
def one_torch_thread():
    """Tiny nets on a shared 2-core machine: one thread avoids oversubscription stalls."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def minari_observations(episode: int, rows: int) -> np.ndarray:
    """[rows, 59] values that name their place: episode*1000 + row + dim/100."""
    return (episode * 1000 + np.arange(rows)[:, None] + np.arange(59)[None, :] / 100.0)


def write_minari(root: Path, name: str, lengths: dict[int, int], action_scale: float = 1.0,
                 rng: np.random.Generator | None = None) -> Path:
    """A Minari v2 kitchen file at <root>/minari/D4RL/kitchen/<name>-v2/data/main_data.hdf5
    with episode ids -> T; observations from :func:`minari_observations` unless ``rng``."""
    path = root / "minari" / "D4RL" / "kitchen" / f"{name}-v2" / "data" / "main_data.hdf5"
    path.parent.mkdir(parents=True, exist_ok=True)
    with h5py.File(path, "w") as handle:
        for episode, steps in lengths.items():
            group = handle.create_group(f"episode_{episode}")
            group.attrs["id"] = episode
            obs = (minari_observations(episode, steps + 1) if rng is None
                   else rng.normal(0.0, 0.3, (steps + 1, 59)))
            group.create_dataset("observations/observation", data=obs)
            for task in TASKS:
                width = len(kitchen.ELEMENT_INDICES[task])
                group.create_dataset(f"observations/achieved_goal/{task}",
                                     data=np.zeros((steps + 1, width)))
                group.create_dataset(f"observations/desired_goal/{task}",
                                     data=np.zeros((steps + 1, width)))
            actions = np.linspace(-action_scale, action_scale, steps * 9).reshape(steps, 9)
            group.create_dataset("actions", data=actions)
            group.create_dataset("rewards", data=np.zeros(steps))
            group.create_dataset("terminations", data=np.zeros(steps, bool))
            group.create_dataset("truncations", data=np.eye(1, steps, steps - 1, dtype=bool)[0])
    return path


def write_d4rl(root: Path, name: str, samples: int, terminals: list[int], timeouts: list[int],
               with_infos: bool = False) -> Path:
    """A flat D4RL v0 kitchen file <root>/d4rl/kitchen-<name>-v0.hdf5; sample i's observation
    is i + dim/100 and its action is i/1000 in every dim (one over 1, to be clipped)."""
    path = root / "d4rl" / f"kitchen-{name}-v0.hdf5"
    path.parent.mkdir(parents=True, exist_ok=True)
    obs = np.arange(samples)[:, None] + np.arange(60)[None, :] / 100.0
    actions = np.tile(np.arange(samples)[:, None] / 1000.0, (1, 9))
    actions[1, 0] = 1.7
    flags = {key: np.zeros(samples, bool) for key in ("terminals", "timeouts")}
    flags["terminals"][terminals] = True
    flags["timeouts"][timeouts] = True
    with h5py.File(path, "w") as handle:
        handle["observations"] = obs
        handle["actions"] = actions
        handle["rewards"] = np.zeros(samples)
        for key, values in flags.items():
            handle[key] = values
        if with_infos:
            handle["infos/qpos"] = -obs[:, :30]
            handle["infos/qvel"] = np.full((samples, 29), 7.0)
    return path


def assert_no_transition_crosses_episodes(raw) -> None:
    rows = raw.transition_rows()
    episode_of = np.searchsorted(raw.episode_starts, np.arange(raw.episode_starts[-1]),
                                 side="right") - 1
    assert (episode_of[rows - 1] == episode_of[rows]).all()
    assert (episode_of[rows + 1] == episode_of[rows]).all()  # the next action too


def test_kitchen_minari_loader_rows_slicing_and_actions(tmp_path: Path) -> None:
    # ids out of lexical order (2 < 10), one too short to hold a usable transition
    write_minari(tmp_path, "mixed", {10: 4, 2: 5, 3: 1}, action_scale=1.5)
    raw = load_minari("mixed", tmp_path, SPEC)
    assert raw.episode_starts.tolist() == [0, 6, 11]  # episode 2 (T=5) first, episode 3 skipped
    assert raw.observations.shape == (11, 30) and raw.observations.dtype == np.float32
    np.testing.assert_allclose(raw.observations[:6], minari_observations(2, 6)[:, OURS_FROM_59],
                               rtol=1e-6)
    np.testing.assert_allclose(raw.observations[6:], minari_observations(10, 5)[:, OURS_FROM_59],
                               rtol=1e-6)
    # physics = [qpos 30, qvel 29] = [dims 0-8, 18-38 | 9-17, 39-58] of the observation
    expected_physics = minari_observations(2, 6)[:, OURS_FROM_59 + list(range(9, 18))
                                                 + list(range(39, 59))]
    np.testing.assert_allclose(raw.physics[:6], expected_physics)
    assert raw.physics.shape == (11, 59)
    assert (raw.actions[[0, 6]] == 0).all()  # the dummy row of each episode
    assert raw.actions.min() == -1.0 and raw.actions.max() == 1.0  # clipped from +-1.5
    np.testing.assert_allclose(raw.actions[1:6], np.clip(
        np.linspace(-1.5, 1.5, 45).reshape(5, 9), -1, 1), rtol=1e-6)
    assert raw.num_episodes == 2 and len(raw.transition_rows()) == 4 + 3
    assert_no_transition_crosses_episodes(raw)
    assert load_minari("mixed", tmp_path, SPEC, max_episodes=1).episode_starts.tolist() == [0, 6]


def test_kitchen_d4rl_loader_boundaries_from_terminals_and_timeouts(tmp_path: Path) -> None:
    # episodes: samples 0-3 (terminal at 3), 4-8 (timeout at 8), 9-11 (file end, no flag)
    write_d4rl(tmp_path, "partial", 12, terminals=[3], timeouts=[8])
    raw = load_d4rl("partial", tmp_path, SPEC)
    assert raw.episode_starts.tolist() == [0, 4, 9, 12]
    obs = np.arange(12)[:, None] + np.arange(30)[None, :] / 100.0
    np.testing.assert_allclose(raw.observations, obs, rtol=1e-6)  # the goal half is dropped
    # row j > 0 of an episode holds the action of sample j-1; the last sample's action is dropped
    first = raw.actions[:4, 1]
    np.testing.assert_allclose(first, [0.0, 0.0, 0.001, 0.002], atol=1e-7)
    assert raw.actions[1, 0] == 0.0 and raw.actions[2, 0] == 1.0  # 1.7 clipped to 1
    np.testing.assert_allclose(raw.actions[5:9, 1], [0.004, 0.005, 0.006, 0.007], atol=1e-7)
    assert (raw.actions[[0, 4, 9]] == 0).all()
    # no velocities in D4RL v0: qpos from the observation, qvel 0
    np.testing.assert_allclose(raw.physics[:, :30], obs)
    assert (raw.physics[:, 30:] == 0).all()
    assert_no_transition_crosses_episodes(raw)
    assert len(raw.transition_rows()) == 2 + 3 + 1


def test_kitchen_d4rl_loader_uses_stored_physics(tmp_path: Path) -> None:
    write_d4rl(tmp_path, "complete", 6, terminals=[2, 5], timeouts=[], with_infos=True)
    raw = load_d4rl("complete", tmp_path, SPEC, max_episodes=1)
    assert raw.episode_starts.tolist() == [0, 3]
    np.testing.assert_allclose(raw.physics[:, :30], -raw.observations, rtol=1e-6)
    assert (raw.physics[:, 30:] == 7.0).all()


def test_kitchen_missing_files_say_where_and_how(tmp_path: Path) -> None:
    with pytest.raises(DatasetError) as minari_err:
        load_dataset_raw("minari", "kitchen", "mixed", tmp_path, SPEC)
    message = str(minari_err.value)
    assert "\n" not in message
    assert str(tmp_path / "minari" / "D4RL/kitchen/mixed-v2/data/main_data.hdf5") in message
    assert "minari download D4RL/kitchen/mixed-v2" in message
    with pytest.raises(DatasetError, match=r"kitchen-partial-v0\.hdf5"):
        load_dataset_raw("d4rl", "kitchen", "partial", tmp_path, SPEC)
    with pytest.raises(DatasetError, match="unknown kitchen dataset"):
        load_dataset_raw("minari", "kitchen", "medium", tmp_path, SPEC)
    with pytest.raises(DatasetError, match="kitchen datasets only"):
        load_dataset_raw("minari", "walker", "mixed", tmp_path, get_domain("walker").spec)


def test_kitchen_sources_find_files_in_order(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    assert dataset_location("local", "kitchen", "random", tmp_path) == (
        tmp_path / "local" / "kitchen" / "random")
    elsewhere = tmp_path / "elsewhere"
    found = write_minari(elsewhere, "partial", {0: 3}).relative_to(elsewhere / "minari")
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(elsewhere / "minari"))
    assert dataset_location("minari", "kitchen", "partial", tmp_path) == (
        elsewhere / "minari" / found)
    ours = write_minari(tmp_path, "partial", {0: 3})  # <data_root>/minari wins
    assert dataset_location("minari", "kitchen", "partial", tmp_path) == ours


def test_kitchen_goal_observation_by_hand() -> None:
    reference = np.arange(30, dtype=np.float32) + 100.0
    goal = kitchen.goal_observation("mixed", reference)
    expected = np.zeros(30, np.float32)
    expected[:9] = [100, 101, 102, 103, 104, 105, 106, 107, 108]  # robot part of the reference
    expected[11:13] = [-0.88, -0.01]  # bottom burner
    expected[17:19] = [-0.69, -0.05]  # light switch
    expected[22] = -0.75  # microwave
    expected[23:30] = [-0.23, 0.75, 1.62, 0.99, 0.0, 0.0, -0.06]  # kettle
    np.testing.assert_array_equal(goal, expected)
    partial = kitchen.goal_observation("partial", reference)
    assert partial[19] == np.float32(0.37) and partial[11] == 0.0  # slide cabinet, no burner
    assert goal.dtype == np.float32 and goal.shape == (SPEC.obs_dim,)
    # a goal completes its set (4) and the 3 subtasks the other set shares with it
    rewards = kitchen.rewards_from_inputs(np.stack([goal, partial]))
    assert rewards["mixed"].tolist() == [4, 3] and rewards["partial"].tolist() == [3, 4]
    with pytest.raises(ValueError, match="unknown kitchen task"):
        kitchen.goal_observation("complete", reference)


def test_kitchen_constants_match_gymnasium_robotics() -> None:
    from gymnasium_robotics.envs.franka_kitchen import kitchen_env

    assert set(kitchen.ELEMENT_INDICES) == set(kitchen_env.OBS_ELEMENT_INDICES)
    for element, indices in kitchen_env.OBS_ELEMENT_INDICES.items():
        assert list(kitchen.ELEMENT_INDICES[element]) == indices.tolist()
        np.testing.assert_array_equal(kitchen.ELEMENT_GOALS[element],
                                      kitchen_env.OBS_ELEMENT_GOALS[element])
    assert kitchen.SUCCESS_THRESHOLD == kitchen_env.BONUS_THRESH


def test_kitchen_env_conventions_and_rewards() -> None:
    env = make_env("kitchen", "mixed", seed=0)
    obs = env.reset()
    state = env.physics_state()
    assert obs.shape == (30,) and obs.dtype == np.float32 and state.shape == (59,)
    np.testing.assert_allclose(obs, state[:30], atol=0.05)  # qpos plus the env's small noise
    # put the microwave and light switch at their goals: reward 2 once, then 0
    for element in ("microwave", "light switch"):
        state[list(kitchen.ELEMENT_INDICES[element])] = kitchen.ELEMENT_GOALS[element]
    env.physics.set_state(state)
    env.physics.forward()
    rewards, done, steps = [], False, 0
    while not done:
        _, reward, done = env.step(np.zeros(9))
        rewards.append(reward)
        steps += 1
    assert steps == SPEC.episode_length and rewards[0] == 2.0 and sum(rewards) == 2.0
    # relabeling from stored physics gives the state reward of each task set
    labels = PhysicsRewarder("kitchen")(np.stack([state, env.physics_state()]), ["mixed",
                                                                                   "partial"])
    assert labels["mixed"].tolist() == [2.0, 2.0] and labels["partial"].tolist() == [2.0, 2.0]


def test_kitchen_collect_random_writes_exorl_episodes(tmp_path: Path) -> None:
    path = collect("kitchen", "random", 1, tmp_path, seed=0)
    (episode_file,) = episode_files(path)
    episode = read_episode(episode_file)
    assert episode["observation"].shape == (281, 30) and episode["physics"].shape == (281, 59)
    assert episode["action"].shape == (281, 9) and np.abs(episode["action"]).max() <= 1.0
    assert load_dataset_raw("local", "kitchen", "random", tmp_path, SPEC).num_episodes == 1


class GoalStub(Agent):
    """An agent with per-step goal z: records what it was asked."""

    goal_z_per_step = True

    def __init__(self) -> None:
        self.calls: list[torch.Tensor] = []

    def infer_z_from_goal_at(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        self.calls.append(goal.clone())
        return torch.zeros(obs.shape[0], 2)

    def act(self, obs: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        return torch.zeros(obs.shape[0], 9)

    def update(self, batch: Batch) -> dict[str, torch.Tensor]:
        return {}


def test_kitchen_per_step_goal_z_for_agents_that_declare_it() -> None:
    agent = GoalStub()
    goal = torch.as_tensor(kitchen.goal_observation("mixed", np.zeros(30)))
    (result,) = evaluate(agent, "kitchen", {"mixed": torch.zeros(2)}, 1, seed=0, step=0,
                         goal_by_task={"mixed": goal})
    assert len(agent.calls) == SPEC.episode_length and result.returns == [0.0]
    assert torch.equal(agent.calls[0], goal.unsqueeze(0))


def test_kitchen_fb_trains_on_minari_layout_and_evaluates_mixed(tmp_path: Path,
                                                             one_torch_thread: None) -> None:
    data_root = tmp_path / "data"
    write_minari(data_root, "mixed", {i: 40 for i in range(3)}, rng=np.random.default_rng(0))
    run = tmp_path / "run"
    code = cli.main(["train", "algorithm=fb", "domain=kitchen", "dataset=mixed", "source=minari",
                     "preset=tiny", "steps=60", "eval_every=60", "eval_episodes=1",
                     "log_every=20", "progress=false", f"run_dir={run}",
                     f"data_root={data_root}"])
    assert code == 0
    meta = json.loads((run / "meta.json").read_text())
    assert meta["status"] == "finished" and meta["step"] == 60 and meta["source"] == "minari"
    assert meta["dataset_size"]["episodes"] == 3 and meta["dataset_size"]["obs_dim"] == 30
    assert meta["dataset_path"].endswith("D4RL/kitchen/mixed-v2/data/main_data.hdf5")
    assert "gymnasium-robotics" in meta["packages"]
    with (run / "eval.csv").open() as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["step"], r["task"], r["episode"]) for r in rows] == [("60", "mixed", "0")]
    assert 0.0 <= float(rows[0]["return"]) <= 4.0
    final = json.loads((run / "final.json").read_text())
    assert final["last"]["normalized_score"] == pytest.approx(25 * final["last"]["domain_score"])
    assert list(final["last"]["tasks"]) == ["mixed"]


def test_kitchen_trainer_uses_goals_not_reward_sets(tmp_path: Path) -> None:
    write_minari(tmp_path, "partial", {0: 20, 1: 20}, rng=np.random.default_rng(1))
    trainer = Trainer(TrainConfig(algorithm="fb", domain="kitchen", dataset="partial",
                                  source="minari", preset="tiny", data_root=str(tmp_path),
                                  run_dir=str(tmp_path / "run"), progress=False))
    trainer.setup()
    assert trainer.tasks == ["partial"] and trainer.contexts.reward_sets == {}
    reference = trainer.dataset.raw.observations[0]
    np.testing.assert_array_equal(trainer.contexts.goals["partial"].numpy(),
                                  kitchen.goal_observation("partial", reference))
    z = trainer.infer_z()["partial"]
    expected = trainer.agent.infer_z_from_goal(trainer.contexts.goals["partial"])
    assert torch.allclose(z, expected) and z.norm() == pytest.approx(8 ** 0.5, rel=1e-5)
