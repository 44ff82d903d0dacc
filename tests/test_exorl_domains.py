"""ExORL's other domains (point_mass_maze, cheetah, cartpole): collected episodes relabel to the
rewards of the task definitions, the control trap of the maze and cartpole, the official
download layout, and a train + evaluate run per domain."""

from __future__ import annotations

import functools
import io
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch
from dm_control import suite
from dm_control.utils.rewards import tolerance

from tests.test_download import Server
from zsrl_bench import cli
from zsrl_bench.data.collect import collect
from zsrl_bench.data.dataset import OfflineDataset, load_raw
from zsrl_bench.data.exorl import episode_files, episode_name, read_episode, write_episode
from zsrl_bench.data.relabel import relabel, reward_path
from zsrl_bench.data.reward_set import reward_set_rows, reward_sets
from zsrl_bench.envs import get_domain
from zsrl_bench.envs.batch import EnvBatch
from zsrl_bench.envs.point_mass_maze import TARGETS
from zsrl_bench.training.trainer import TrainConfig, Trainer

NEW_DOMAINS = ("point_mass_maze", "cheetah", "cartpole")


@pytest.fixture(scope="module")
def collected(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One random episode (1000 steps) of each new domain, relabelled for every task."""
    root = tmp_path_factory.mktemp("data")
    for domain in NEW_DOMAINS:
        path = collect(domain, "random", 1, root, seed=2, log=lambda _: None)
        relabel(path, domain, get_domain(domain).spec.tasks)
    return root


@functools.cache
def _suite_env(domain: str, task: str):
    env = suite.load(domain, task, task_kwargs={"random": 0})
    env.reset()
    return env


def _suite_reward(domain: str, task: str, state: np.ndarray) -> float:
    """dm_control's own task (cartpole's four, cheetah run) on a restored state, control zero."""
    env = _suite_env(domain, task)
    with env.physics.reset_context():
        env.physics.set_state(state)
    env.physics.data.ctrl[:] = 0
    return float(env.task.get_reward(env.physics))


def _exorl_custom_reward(domain: str, task: str, physics) -> float:
    """ExORL's custom task rewards written out once more, term by term, for one state."""
    if domain == "cheetah":
        forward = -1.0 if task.endswith("_backward") else 1.0
        if task.startswith("flip"):
            value = physics.named.data.subtree_angmom["torso"][1]
            return float(tolerance(forward * value, bounds=(5, float("inf")), margin=5,
                                   value_at_margin=0, sigmoid="linear"))
        value = physics.named.data.sensordata["torso_subtreelinvel"][0]
        return float(tolerance(forward * value, bounds=(10, float("inf")), margin=10,
                               value_at_margin=0, sigmoid="linear"))
    control = tolerance(physics.control(), margin=1, value_at_margin=0, sigmoid="quadratic")
    distance = np.linalg.norm(np.array(TARGETS[task]) - physics.named.data.geom_xpos["pointmass"])
    near = tolerance(distance, bounds=(0, 0.015), margin=0.015)
    return float(near * (control.mean() + 4) / 5)


@pytest.mark.parametrize("domain", NEW_DOMAINS)
def test_relabelled_rewards_equal_the_task_definitions(collected: Path, domain: str) -> None:
    path = collected / "local" / domain / "random"
    file = episode_files(path)[0]
    states = read_episode(file)["physics"]
    rows = np.linspace(0, len(states) - 1, 40).astype(int)
    physics = get_domain(domain).make_physics()
    for task in get_domain(domain).spec.tasks:
        stored = np.load(reward_path(path, task, file))
        assert stored.shape == (len(states),)
        for r in rows:
            if domain == "cartpole" or (domain, task) == ("cheetah", "run"):
                expected = _suite_reward(domain, task, states[r])
            else:
                physics.set_state(states[r])
                physics.forward()
                expected = _exorl_custom_reward(domain, task, physics)
            assert stored[r] == pytest.approx(expected, abs=1e-6), (task, r)


def test_maze_relabelling_ignores_the_stored_control_unless_resimulated(collected: Path,
                                                                        tmp_path: Path) -> None:
    """ExORL's relabelling (the default) scores a state with the fresh physics's zero control,
    so the small-control factor is 1; the re-simulated switch (zero-shot-rl's inference) gives
    the stored action to the actuators, and near the target the two labels differ."""
    domain, task = "point_mass_maze", "reach_top_left"
    path = tmp_path / "maze"
    rng = np.random.default_rng(0)
    rows = 201
    states = np.zeros((rows, 4))
    states[:, :2] = np.array(TARGETS[task][:2]) + rng.normal(0, 0.003, (rows, 2))
    actions = rng.uniform(-1, 1, (rows, 2)).astype(np.float32)
    actions[0] = 0
    batch = EnvBatch(domain, [task])
    next_obs, _ = batch.resimulate(states[:-1], actions[1:])
    observations = np.concatenate([states[:1], next_obs]).astype(np.float32)
    physics = np.concatenate([states[:1], [_state_after(batch, s, a) for s, a in
                                           zip(states[:-1], actions[1:], strict=True)]])
    write_episode(path / "buffer" / episode_name(0, rows - 1),
                  {"observation": observations, "action": actions,
                   "reward": np.zeros((rows, 1), np.float32),
                   "discount": np.ones((rows, 1), np.float32), "physics": physics})
    dataset = OfflineDataset(load_raw(path, get_domain(domain).spec), "cpu")
    default = reward_sets(dataset, path, domain, [task], 100, seed=1)[task][1].numpy()
    resimulated = reward_sets(dataset, path, domain, [task], 100, seed=1,
                              resimulate=True)[task][1].numpy()
    picked = reward_set_rows(dataset, 100, 1)
    position = np.concatenate([physics[picked, :2], np.full((len(picked), 1), 0.01)], 1)
    distance = np.linalg.norm(np.array(TARGETS[task]) - position, axis=1)
    near = tolerance(distance, bounds=(0, 0.015), margin=0.015)
    np.testing.assert_allclose(default, near, rtol=1e-5)  # small_control = 1: zero control
    control = tolerance(actions[picked], margin=1, value_at_margin=0,
                        sigmoid="quadratic").mean(1)
    np.testing.assert_allclose(resimulated, near * (control + 4) / 5, rtol=1e-4, atol=1e-6)
    assert float(np.abs(default - resimulated).max()) > 0.05


def _state_after(batch: EnvBatch, state: np.ndarray, action: np.ndarray) -> np.ndarray:
    physics = batch.envs[0].physics
    physics.set_state(state)
    physics.forward()
    batch._step_chunk(batch._controls(action[None]), np.array([0]))
    return physics.get_state().copy()


@pytest.mark.parametrize("domain", NEW_DOMAINS)
def test_each_new_domain_trains_and_evaluates(collected: Path, tmp_path: Path,
                                              domain: str) -> None:
    task = get_domain(domain).spec.tasks[0]
    cfg = TrainConfig(algorithm="fb", domain=domain, dataset="random", source="local", seed=0,
                      steps=4, eval_every=4, eval_episodes=1, log_every=2, tasks=[task],
                      preset="tiny", reward_set_size=200, progress=False,
                      run_dir=str(tmp_path / "run"), data_root=str(collected))
    meta = Trainer(cfg).run()
    assert meta["status"] == "finished"
    rows = (tmp_path / "run" / "eval.csv").read_text().splitlines()
    assert len(rows) == 2 and rows[1].split(",")[1] == task


def test_the_switch_is_refused_where_nothing_is_simulated(tmp_path: Path, capsys) -> None:
    code = cli.main(["train", "domain=kitchen", "dataset=mixed", "source=minari",
                     "replicate_resimulated_rewards=true", f"run_dir={tmp_path / 'r'}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "replicate_resimulated_rewards=true applies" in err[0]


def test_an_official_maze_zip_downloads_and_loads(tmp_path: Path, capsys) -> None:
    spec = get_domain("point_mass_maze").spec
    rng = np.random.default_rng(0)
    folder = tmp_path / "zip"
    for i, length in enumerate((30, 40)):
        rows = length + 1
        write_episode(folder / "buffer" / episode_name(i, length), {
            "observation": rng.normal(size=(rows, spec.obs_dim)).astype(np.float32),
            "action": rng.uniform(-1, 1, (rows, spec.action_dim)).astype(np.float32),
            "reward": np.zeros((rows, 1), np.float32), "discount": np.ones((rows, 1), np.float32),
            "physics": rng.normal(size=(rows, spec.physics_dim))})
    archive = io.BytesIO()
    with zipfile.ZipFile(archive, "w") as out:
        for path in sorted((folder / "buffer").iterdir()):
            out.write(path, f"buffer/{path.name}")
    server = Server()
    server.files["/point_mass_maze/rnd.zip"] = archive.getvalue()
    try:
        code = cli.main(["download", "exorl", "domain=point_mass_maze", "dataset=rnd",
                         f"data_root={tmp_path / 'data'}", f"base_url={server.url}"])
    finally:
        server.close()
    assert code == 0, capsys.readouterr().err
    raw = load_raw(tmp_path / "data" / "exorl" / "point_mass_maze" / "rnd", spec)
    assert raw.num_episodes == 2 and raw.observations.shape[1] == spec.obs_dim


def test_the_exploration_collectors_run_on_the_maze(tmp_path: Path) -> None:
    spec = get_domain("point_mass_maze").spec
    for policy in ("rnd", "diayn", "aps", "proto"):
        path = collect("point_mass_maze", policy, 1, tmp_path, seed=1, preset="tiny",
                       log=lambda _: None)
        episode = read_episode(episode_files(path)[0])
        assert episode["observation"].shape == (spec.episode_length + 1, spec.obs_dim), policy
        assert np.abs(episode["action"]).max() <= 1.0


def test_maze_z_from_the_goal_state_is_an_option(collected: Path, tmp_path: Path,
                                                 capsys) -> None:
    cfg = TrainConfig(algorithm="fb", domain="point_mass_maze", dataset="random", source="local",
                      seed=0, steps=2, eval_every=2, eval_episodes=1, log_every=2,
                      tasks=["reach_top_right"], preset="tiny", reward_set_size=200,
                      progress=False, run_dir=str(tmp_path / "run"), data_root=str(collected),
                      z_from_goal=True)
    trainer = Trainer(cfg)
    trainer.setup()
    assert trainer.contexts.reward_sets == {}
    goal = trainer.contexts.goals["reach_top_right"]
    assert goal.tolist() == pytest.approx([0.15, 0.15, 0.0, 0.0])
    z = trainer.infer_z()["reach_top_right"]
    assert torch.equal(z, trainer.agent.infer_z_from_goal(goal))
    assert Trainer(cfg).run()["status"] == "finished"
    capsys.readouterr()
    code = cli.main(["train", "domain=walker", "z_from_goal=true", f"run_dir={tmp_path / 'w'}"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "z_from_goal=true applies to domain point_mass_maze" \
        in err[0]
