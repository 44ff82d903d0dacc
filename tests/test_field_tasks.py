"""The field's tasks beside ExORL's (cheetah walk and walk_backward, walker spin, the point-mass
tasks of td_jepa_public) and the named set `field`: rewards equal the reference definitions
written out again on stored states (relabelled too, with each reference's control convention),
and runs train and evaluate on them; the default sets stay ExORL's."""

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
    for domain in ("walker", "cheetah", "point_mass_maze"):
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


def pointmass_reward(task: str, physics) -> float:
    """td_jepa_public's PointMassMaze.get_reward, branch by branch (physics.control(): the
    relabelled row's action, its relabelling convention)."""
    (x, y), (vx, vy) = physics.position(), physics.velocity()

    def band(v, low, high, margin=0.01):
        return float(tolerance(v, bounds=(low, high), margin=margin, value_at_margin=0,
                               sigmoid="linear"))

    if task == "fast_slow":
        up, right = int(0.2 < y < 0.28), int(0.2 < x < 0.28)
        left, down = int(-0.28 < x < -0.2), int(-0.28 < y < -0.2)
        total = (band(vx, -0.05, -0.04) * up + band(vy, 0.09, 0.1) * right
                 + band(vy, -0.1, -0.09) * left + band(vx, 0.04, 0.05) * down)
        return 0.0 if up + right + left + down > 1 else total
    if task == "square":
        up, right, left, down = int(y > 0.2), int(x > 0.2), int(x < -0.2), int(y < -0.2)
        total = (abs(np.clip(vx, 0, 0.1) * 10 * up) + abs(np.clip(vy, -0.1, 0) * 10 * right)
                 + abs(np.clip(vy, 0, 0.1) * 10 * left) + abs(np.clip(vx, -0.1, 0) * 10 * down))
        return 0.0 if up + right + left + down > 1 else float(total)
    if task == "loop":
        if x <= 0 and y >= 0:
            vx_r, vy_r, a, c = band(vx, 0.06, 0.1), band(vy, 0.06, 0.1), 1, 0.24
        elif x > 0 and y >= 0:
            vx_r, vy_r, a, c = band(vx, 0.06, 0.1), band(vy, -0.1, -0.06), -1, 0.24
        elif x <= 0:
            vx_r, vy_r, a, c = band(vx, -0.1, -0.06), band(vy, 0.06, 0.1), -1, -0.24
        else:
            vx_r, vy_r, a, c = band(vx, -0.1, -0.06), band(vy, -0.1, -0.06), 1, -0.24
        return (band(abs(a * x - y + c) / np.sqrt(2), 0, 0.02, 0.02) + vx_r + vy_r) / 3
    corner = {"top_left": (-0.15, 0.15), "top_right": (0.15, 0.15),
              "bottom_left": (-0.15, -0.15), "bottom_right": (0.15, -0.15)}
    target = corner["bottom_left" if task == "reach_bottom_left_long" else
                    task.removeprefix("field_reach_")]
    control = float(tolerance(physics.control(), margin=1, value_at_margin=0,
                              sigmoid="quadratic").mean())
    distance = np.linalg.norm(np.array(target) - physics.named.data.geom_xpos["pointmass"][:2])
    reward = float(tolerance(distance, bounds=(0, 0.015), margin=6 * 0.015)) * (control + 4) / 5
    if task == "reach_bottom_left_long" and reward < 0.01:
        up, right, left, down = int(y > 0.15), int(x > 0.15), int(x < -0.15), int(y < -0.15)
        total = (np.clip(vx, -0.1, 0.1) * up * (5 if vx >= 0 else 100)
                 - np.clip(vy, -0.1, 0.1) * right * (5 if vy <= 0 else 100)
                 + np.clip(vy, -0.1, 0.1) * left * (5 if vy >= 0 else 100)
                 - np.clip(vx, -0.1, 0.1) * down * (5 if vx <= 0 else 100))
        reward = 0.0 if up + right + left + down > 1 else float(total)
    return reward


MAZE_FIELD = get_domain("point_mass_maze").spec.more_tasks


@pytest.mark.parametrize("task", MAZE_FIELD)
def test_maze_field_rewards_equal_td_jepas_on_stored_rows(data_root: Path, task: str) -> None:
    """The stored rows of a random episode, each with its own action as the control for the
    tasks that read it (td_jepa_public's relabelling), control 0 otherwise."""
    path = data_root / "local" / "point_mass_maze" / "random"
    file = episode_files(path)[0]
    episode = read_episode(file)
    stored = np.load(reward_path(path, task, file))
    physics = get_domain("point_mass_maze").make_physics()
    reads_control = task in get_domain("point_mass_maze").action_control_tasks
    assert reads_control == (task.startswith("field_reach") or task.endswith("_long"))
    for row in range(0, len(episode["physics"]), 7):
        physics.set_state(episode["physics"][row])
        physics.data.ctrl[:] = episode["action"][row] if reads_control else 0.0
        physics.forward()
        assert stored[row] == pytest.approx(pointmass_reward(task, physics), abs=1e-6), row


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


@pytest.mark.parametrize(("domain", "tasks"), [
    ("cheetah", "[walk,walk_backward]"), ("walker", "[spin]"), ("cheetah", "[field]"),
    ("point_mass_maze", "[loop,square,fast_slow,reach_bottom_left_long]")])
def test_runs_train_and_evaluate_on_the_fields_tasks(data_root: Path, tmp_path: Path,
                                                     domain: str, tasks: str) -> None:
    run = tmp_path / "run"
    assert cli.main(["train", "algorithm=fb", f"domain={domain}", "dataset=random",
                     "source=local", "preset=tiny", "steps=2", "eval_every=2", "log_every=2",
                     "eval_episodes=1", f"tasks={tasks}", "reward_set_size=200",
                     "progress=false", f"run_dir={run}", f"data_root={data_root}"]) == 0
    evaluated = [line.split(",")[1] for line in (run / "eval.csv").read_text().splitlines()[1:]]
    assert evaluated == check_tasks(domain, tasks.strip("[]").split(","))
