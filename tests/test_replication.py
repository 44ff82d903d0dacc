"""The replication switches change what they claim and nothing else; the reward-inference set is
drawn from the run's seed unless a fixed draw is asked for; old run records read as they ran."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from zsrl_bench.core.config import ConfigError
from zsrl_bench.data.dataset import OfflineDataset
from zsrl_bench.data.reward_set import reward_sets
from zsrl_bench.data.sources import load_dataset_raw
from zsrl_bench.envs import get_domain, make_env
from zsrl_bench.envs.batch import EnvBatch
from zsrl_bench.records.runs import reward_set_rule
from zsrl_bench.training.config import TrainConfig, check_train_config
from zsrl_bench.training.replication import reward_tasks
from zsrl_bench.training.trainer import Trainer, config_difference, expected_config_yaml

TOP, BOTTOM = "reach_top_right", "reach_bottom_right"


def _dataset(root: Path, domain: str) -> OfflineDataset:
    raw = load_dataset_raw("local", domain, "random", root, get_domain(domain).spec)
    return OfflineDataset(raw, torch.device("cpu"))


def _roll(batch: EnvBatch, steps: int, seed: int = 5) -> tuple[np.ndarray, np.ndarray]:
    """(obs [steps, E, o], rewards [steps, E]) on fixed random actions."""
    rng = np.random.default_rng(seed)
    batch.reset([seed] * len(batch))
    dim = batch.domain.spec.action_dim
    obs, rewards = [], []
    for _ in range(steps):
        actions = rng.uniform(-1, 1, (1, dim)).repeat(len(batch), 0).astype(np.float32)
        o, r, _ = batch.step(actions, np.arange(len(batch)))
        obs.append(o)
        rewards.append(r)
    return np.stack(obs), np.stack(rewards)


def test_top_right_switch_scores_the_bottom_right_target_and_changes_nothing_else() -> None:
    left = "reach_top_left"
    assert reward_tasks("jaco", [TOP, left], True) == {TOP: BOTTOM, left: left}
    assert reward_tasks("jaco", [TOP], False) == {TOP: TOP}
    plain_obs, plain = _roll(EnvBatch("jaco", [TOP]), 60)
    switched_obs, switched = _roll(EnvBatch("jaco", [TOP], reward_tasks=[BOTTOM]), 60)
    bottom_obs, bottom = _roll(EnvBatch("jaco", [BOTTOM]), 60)
    np.testing.assert_array_equal(switched, bottom)  # scored with bottom-right's target
    np.testing.assert_array_equal(switched_obs, plain_obs)  # the same episode otherwise
    np.testing.assert_array_equal(bottom_obs, plain_obs)
    assert not np.array_equal(plain, switched)


def test_top_right_switch_labels_the_reward_set_with_bottom_right_rewards(
        collected_root: Path) -> None:
    dataset = _dataset(collected_root, "jaco")
    path = collected_root / "local" / "jaco" / "random"
    tasks = [TOP, "reach_top_left", BOTTOM]
    plain = reward_sets(dataset, path, "jaco", tasks, 200, seed=1)
    switched = reward_sets(dataset, path, "jaco", tasks, 200, seed=1,
                           reward_of=reward_tasks("jaco", tasks, True))
    assert torch.equal(switched[TOP][1], plain[BOTTOM][1])
    assert not torch.equal(switched[TOP][1], plain[TOP][1])
    for task in tasks:  # the same samples; the other tasks' labels untouched
        assert torch.equal(switched[task][0], plain[task][0])
    for task in ("reach_top_left", BOTTOM):
        assert torch.equal(switched[task][1], plain[task][1])


@pytest.mark.parametrize("lean", [True, False])
def test_unscaled_actions_reach_the_physics_as_given(lean: bool) -> None:
    action = np.linspace(-1.0, 1.0, 12, dtype=np.float32)[None]
    scaled = EnvBatch("quadruped", ["walk"], lean=lean)
    unscaled = EnvBatch("quadruped", ["walk"], lean=lean, scale_actions=False)
    for batch in (scaled, unscaled):
        batch.reset([2])
        batch.step(action, np.array([0]))
    ctrl = np.array(unscaled.envs[0].physics.data.ctrl)
    np.testing.assert_array_equal(ctrl, action[0].astype(np.float64))
    expected = scaled.envs[0].scale_action(action[0])
    np.testing.assert_array_equal(np.array(scaled.envs[0].physics.data.ctrl), expected)
    assert not np.allclose(ctrl, expected)  # quadruped's ranges are not [-1, 1]


def test_unscaled_lean_path_equals_dm_control_stepping_raw_actions() -> None:
    batch = EnvBatch("quadruped", ["run"], scale_actions=False)
    reference = make_env("quadruped", "run", 7)
    reference.scale_actions = False
    obs = batch.reset([7])
    np.testing.assert_array_equal(obs[0], reference.reset())
    rng = np.random.default_rng(1)
    for _ in range(50):
        action = rng.uniform(-1, 1, (1, 12)).astype(np.float32)
        obs, rewards, _ = batch.step(action, np.array([0]))
        ref_obs, ref_reward, _ = reference.step(action[0])
        np.testing.assert_allclose(obs[0], ref_obs, atol=1e-6)
        assert abs(rewards[0] - ref_reward) <= 1e-6


def test_resimulated_samples_reproduce_the_stored_transitions_when_scaled(
        collected_episodes: dict) -> None:
    """From physics[t] with action[t+1], one scaled control step gives the stored next row:
    the re-simulation itself is exact, so the switch changes the actions' scale alone."""
    for domain in ("walker", "quadruped"):
        episode = collected_episodes[domain][0]
        batch = EnvBatch(domain, [get_domain(domain).spec.tasks[0]])
        rows = np.arange(1, 40)
        obs, rewards = batch.resimulate(episode["physics"][rows - 1], episode["action"][rows])
        np.testing.assert_allclose(obs, episode["observation"][rows], atol=1e-4)
        stored = get_domain(domain).rewards_from_inputs(
            np.stack([_inputs(batch, s) for s in episode["physics"][rows]]))
        for task in get_domain(domain).spec.tasks:
            np.testing.assert_allclose(rewards[task], stored[task], atol=1e-4)


def _inputs(batch: EnvBatch, state: np.ndarray) -> np.ndarray:
    physics = batch.envs[0].physics
    physics.set_state(state)
    physics.forward()
    return get_domain(batch.domain.spec.name).reward_inputs(physics)


def test_unscaled_reward_set_is_re_simulated(collected_root: Path) -> None:
    """Quadruped: the re-simulated samples (unscaled actions) differ from the stored ones and
    equal an unscaled re-simulation; walker (ranges [-1, 1]) matches the stored data."""
    for domain, differs in (("quadruped", True), ("walker", False)):
        dataset = _dataset(collected_root, domain)
        path = collected_root / "local" / domain / "random"
        tasks = list(get_domain(domain).spec.tasks)
        stored = reward_sets(dataset, path, domain, tasks, 100, seed=3)
        resim = reward_sets(dataset, path, domain, tasks, 100, seed=3, resimulate=True,
                            scale_actions=False)
        rows = np.sort(dataset.rows_np[np.random.default_rng(3).choice(len(dataset), 100,
                                                                       replace=False)])
        batch = EnvBatch(domain, [tasks[0]], scale_actions=False)
        obs, rewards = batch.resimulate(dataset.raw.physics[rows - 1], dataset.raw.actions[rows])
        np.testing.assert_array_equal(resim[tasks[0]][0].numpy(), obs)
        for task in tasks:
            np.testing.assert_allclose(resim[task][1].numpy(), rewards[task], rtol=1e-6)
        gap = float((resim[tasks[0]][0] - stored[tasks[0]][0]).abs().max())
        assert (gap > 1e-2) if differs else (gap < 1e-4), (domain, gap)


def _config(root: Path, run: Path, **values) -> TrainConfig:
    base = dict(algorithm="fb", domain="walker", dataset="random", source="local", seed=3,
                steps=2, eval_every=2, eval_episodes=1, tasks=["stand"], preset="tiny",
                reward_set_size=300, progress=False, run_dir=str(run), data_root=str(root))
    return TrainConfig(**{**base, **values})


def test_reward_set_is_drawn_from_the_run_seed_unless_fixed(collected_root: Path,
                                                           tmp_path: Path) -> None:
    def observations(**values) -> torch.Tensor:
        trainer = Trainer(_config(collected_root, tmp_path / "run", **values))
        trainer.setup()
        return trainer.contexts.reward_sets["stand"][0]

    assert not torch.equal(observations(seed=1), observations(seed=2))
    assert torch.equal(observations(seed=1, reward_set_seed=0),
                       observations(seed=2, reward_set_seed=0))
    assert torch.equal(observations(seed=4), observations(seed=1, reward_set_seed=4))


def test_switches_are_refused_where_they_do_not_apply(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="replicate_jaco_top_right=true applies to domain jaco"):
        check_train_config(TrainConfig(domain="walker", replicate_jaco_top_right=True))
    with pytest.raises(ConfigError, match="replicate_unscaled_actions=true applies to domain "
                                          "walker or quadruped, not jaco"):
        check_train_config(TrainConfig(domain="jaco", replicate_unscaled_actions=True))
    with pytest.raises(ConfigError, match="reward_set_seed=-1"):
        check_train_config(TrainConfig(reward_set_seed=-1))
    with pytest.raises(ConfigError, match="variant='a/b'"):
        check_train_config(TrainConfig(variant="a/b"))
    check_train_config(TrainConfig(domain="quadruped", replicate_unscaled_actions=True))


def test_old_records_read_as_they_ran(tmp_path: Path) -> None:
    """A config.yaml from before these options: no replication switch, the fixed draw."""
    cfg = TrainConfig(algorithm="uniform", domain="walker", steps=5)
    text = expected_config_yaml(cfg)
    old = "\n".join(line for line in text.splitlines()
                    if not line.strip().startswith(("reward_set_seed", "replicate_", "variant")))
    path = tmp_path / "config.yaml"
    path.write_text(old + "\n")
    assert config_difference(path, text) == ["train.reward_set_seed"]
    fixed = expected_config_yaml(TrainConfig(algorithm="uniform", domain="walker", steps=5,
                                             reward_set_seed=0))
    assert config_difference(path, fixed) == []
    assert reward_set_rule({}) == "fixed seed 0" and reward_set_rule({"reward_set_seed": None}) \
        == "run seed"


def test_hilp_redraws_its_reward_set_at_every_evaluation(collected_root: Path,
                                                         tmp_path: Path) -> None:
    """seohongpark/HILP samples its inference transitions inside eval(): here each step has its
    own draw (the same one when that step is evaluated again); reward_set_redraw=false keeps one
    draw per run, and FB's reference draws once per run."""
    def draws(**values) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        trainer = Trainer(_config(collected_root, tmp_path / "run", **values))
        trainer.setup()
        first = trainer.contexts.reward_sets_at(10)["stand"][0].clone()
        second = trainer.contexts.reward_sets_at(20)["stand"][0].clone()
        return first, second, trainer.contexts.reward_sets_at(10)["stand"][0]

    first, second, again = draws(algorithm="hilp")
    assert not torch.equal(first, second) and torch.equal(first, again)
    for values in ({"algorithm": "hilp", "reward_set_redraw": False}, {"algorithm": "fb"}):
        first, second, _ = draws(**values)
        assert torch.equal(first, second), values
    first, second, _ = draws(algorithm="fb", reward_set_redraw=True)
    assert not torch.equal(first, second)
    assert reward_set_rule({"reward_set_seed": None}, redrawn=True) == "run seed, per evaluation"
    trainer = Trainer(_config(collected_root, tmp_path / "hilp", algorithm="hilp"))
    trainer.run()
    assert json.loads((tmp_path / "hilp" / "meta.json").read_text())["reward_set_redraw"]
