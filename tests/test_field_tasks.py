"""The field's tasks beside ExORL's (cheetah walk and walk_backward, walker spin) and the named
set `field`: rewards equal the reference definitions written out again on stored states
(relabelled too), and runs train and evaluate on them; the default sets stay ExORL's."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from dm_control.utils.rewards import tolerance

from zsrl_bench import cli
from zsrl_bench.data.collect import collect
from zsrl_bench.data.exorl import episode_files, read_episode
from zsrl_bench.data.relabel import relabel, reward_path
from zsrl_bench.envs import check_tasks, get_domain


@pytest.fixture(scope="module")
def data_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("data")
    for domain in ("walker", "cheetah"):
        path = collect(domain, "random", 1, root, seed=4, log=lambda _: None)
        relabel(path, domain, get_domain(domain).spec.more_tasks)
    return root


def reference_reward(domain: str, task: str, physics) -> float:
    """seohongpark/HILP's cheetah walk (_WALK_SPEED 2) and td_jepa_public's walker spin (the
    torso's angular momentum, bound and margin 10), term by term from their task code."""
    if domain == "cheetah":
        forward = -1.0 if task.endswith("_backward") else 1.0
        speed = physics.named.data.sensordata["torso_subtreelinvel"][0]
        return float(tolerance(forward * speed, bounds=(2, float("inf")), margin=2,
                               value_at_margin=0, sigmoid="linear"))
    momentum = physics.named.data.subtree_angmom["torso"][1]
    return float(tolerance(momentum, bounds=(10, float("inf")), margin=10, value_at_margin=0,
                           sigmoid="linear"))


@pytest.mark.parametrize(("domain", "task"), [("cheetah", "walk"), ("cheetah", "walk_backward"),
                                              ("walker", "spin")])
def test_relabelled_rewards_equal_the_reference_definitions(data_root: Path, domain: str,
                                                            task: str) -> None:
    path = data_root / "local" / domain / "random"
    file = episode_files(path)[0]
    states = read_episode(file)["physics"]
    stored = np.load(reward_path(path, task, file))
    physics = get_domain(domain).make_physics()
    rewarded = 0
    for row in range(0, len(states), 5):
        physics.set_state(states[row])
        physics.forward()
        expected = reference_reward(domain, task, physics)
        assert stored[row] == pytest.approx(expected, abs=1e-9), row
        rewarded += expected > 0
    assert rewarded > 0  # the random episode reaches states the task rewards


def test_the_default_sets_stay_exorls_and_field_names_the_peers() -> None:
    assert get_domain("cheetah").spec.tasks == ("run", "run_backward", "flip", "flip_backward")
    assert get_domain("walker").spec.tasks == ("stand", "walk", "run", "flip")
    assert check_tasks("cheetah", ["field"]) == ["walk", "walk_backward", "run", "run_backward"]
    assert check_tasks("walker", ["field"]) == ["stand", "walk", "run", "spin"]
    assert check_tasks("walker", ["spin", "field"]) == ["spin", "stand", "walk", "run"]


def test_an_unknown_task_or_set_is_one_line(capsys: pytest.CaptureFixture) -> None:
    assert cli.main(["train", "algorithm=fb", "domain=jaco", "tasks=[field]", "dry_run=true",
                     "-m"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown task 'field' for domain jaco; known: reach_top_left" in err[0]


@pytest.mark.parametrize(("domain", "tasks"), [("cheetah", "[walk,walk_backward]"),
                                               ("walker", "[spin]"), ("cheetah", "[field]")])
def test_runs_train_and_evaluate_on_the_fields_tasks(data_root: Path, tmp_path: Path,
                                                     domain: str, tasks: str) -> None:
    run = tmp_path / "run"
    assert cli.main(["train", "algorithm=fb", f"domain={domain}", "dataset=random",
                     "source=local", "preset=tiny", "steps=2", "eval_every=2", "log_every=2",
                     "eval_episodes=1", f"tasks={tasks}", "reward_set_size=200",
                     "progress=false", f"run_dir={run}", f"data_root={data_root}"]) == 0
    evaluated = [line.split(",")[1] for line in (run / "eval.csv").read_text().splitlines()[1:]]
    assert evaluated == check_tasks(domain, tasks.strip("[]").split(","))
