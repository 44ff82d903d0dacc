"""`zsrl eval` on hostile requests (issue 38, cases 1, 2, 5): a single-task run is evaluated on any
subset of the tasks it trained and refuses others by name; custom rewards, other task sets and
their videos never overwrite another output. Each refusal: exit 2, one line, files unchanged."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.agent_checks import tiny_walker_run
from zsrl_bench import cli

REWARD = '''
from zsrl_bench.envs.walker import task_rewards


def stand(physics):
    return task_rewards(physics)["stand"]
'''


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def td3_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny TD3 run that trained a learner for each of walker's four tasks."""
    root = tmp_path_factory.mktemp("td3")
    return tiny_walker_run(root, algorithm="td3", tasks=("stand", "walk", "run", "flip"))


def test_a_single_task_run_evaluates_any_subset_of_its_tasks(td3_run: Path, capsys) -> None:
    """Case 1: its checkpoint (four learners) loads for tasks=[walk]; the result is walk's
    learner (the same returns as walk in a full re-evaluation), in a file of its own."""
    assert cli.main(["eval", f"run_dir={td3_run}"]) == 0
    full = (td3_run / "reeval" / "step_4.csv").read_text()
    assert cli.main(["eval", f"run_dir={td3_run}", "tasks=[walk]"]) == 0
    out = capsys.readouterr().out
    assert "not a readable checkpoint" not in out and "walk" in out
    subset = (td3_run / "reeval" / "tasks-walk" / "step_4.csv").read_text().splitlines()[1:]
    assert subset and all(",walk," in line for line in subset)
    # the same episodes (walk's seeds in the run), to float rounding of another batch size
    walk = [line for line in full.splitlines() if ",walk," in line]
    assert [float(x.rsplit(",", 1)[1]) for x in subset] == pytest.approx(
        [float(x.rsplit(",", 1)[1]) for x in walk], rel=1e-4)
    assert (td3_run / "reeval" / "step_4.csv").read_text() == full  # not replaced
    assert (td3_run / "checkpoints" / "latest.pt").is_file()


@pytest.mark.parametrize(("args", "words"), [
    (["tasks=[balance]"], ["unknown task 'balance' for domain walker", "stand, walk, run, flip"]),
    (["tasks=[walk,jump]"], ["unknown task 'jump'"]),
    (["tasks=[walk,spin]"], ["tasks=['spin']", "trained a learner for stand, walk, run, flip"]),
    (["tasks=[field]"], ["tasks=['spin']"]),  # the field's set: spin was not trained
])
def test_a_single_task_run_refuses_tasks_it_never_trained(td3_run: Path, capsys, args,
                                                          words) -> None:
    """Case 2: no learner of another task is run under that task's name."""
    before = _snapshot(td3_run)
    assert cli.main(["eval", f"run_dir={td3_run}", *args]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and all(w in err[0] for w in words), err
    assert _snapshot(td3_run) == before


def test_a_single_task_run_refuses_a_custom_reward(td3_run: Path, tmp_path: Path,
                                                   capsys) -> None:
    (tmp_path / "mine.py").write_text(REWARD)
    before = _snapshot(td3_run)
    assert cli.main(["eval", f"run_dir={td3_run}", f"reward={tmp_path / 'mine.py'}:stand"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "single-task reference" in err[0]
    assert _snapshot(td3_run) == before


def test_same_named_reward_files_and_task_sets_write_apart(tmp_path: Path) -> None:
    """Case 5: two my_rewards.py in two folders, and a re-evaluation on other tasks, each get
    their own output; the run's own re-evaluation stays."""
    run = tiny_walker_run(tmp_path, eval_episodes=1)
    for name in ("a", "b"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "my_rewards.py").write_text(REWARD)
        assert cli.main(["eval", f"run_dir={run}",
                         f"reward={tmp_path / name / 'my_rewards.py'}:stand"]) == 0
    folders = sorted((run / "reeval").glob("reward_my_rewards-stand-*"))
    assert len(folders) == 2 and all((f / "step_4.csv").is_file() for f in folders)
    assert cli.main(["eval", f"run_dir={run}"]) == 0
    own = (run / "reeval" / "step_4.csv").read_text()
    assert cli.main(["eval", f"run_dir={run}", "tasks=[walk,run]"]) == 0
    assert (run / "reeval" / "tasks-walk+run" / "step_4.csv").is_file()
    assert (run / "reeval" / "step_4.csv").read_text() == own
