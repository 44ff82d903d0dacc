"""Your own reward: `zsrl eval ... reward=<module>:<function>` infers z from it and evaluates
with it; a shipped task's reward written as such a function gives that task's numbers."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from tests.agent_checks import tiny_walker_run
from zsrl_bench import cli

STAND = '''
from zsrl_bench.envs.walker import task_rewards


def stand(physics):
    return task_rewards(physics)["stand"]


def height(obs, action, next_obs):  # a transition reward: walker's torso height (obs 14)
    return float(next_obs[14])


def not_a_number(physics):
    return float("nan")


def two_args(physics, extra):
    return 0.0
'''


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("custom")
    (root / "run").symlink_to(tiny_walker_run(root, eval_episodes=2))
    (root / "my_rewards.py").write_text(STAND)
    return root


def _returns(path: Path) -> list[tuple[str, float]]:
    with path.open() as f:
        return [(row["task"], float(row["return"])) for row in csv.DictReader(f)]


def test_a_shipped_reward_as_a_function_gives_the_task_numbers(run: Path) -> None:
    run_dir = run / "run"
    assert cli.main(["eval", f"run_dir={run_dir}", "tasks=[stand]"]) == 0
    assert cli.main(["eval", f"run_dir={run_dir}", f"reward={run / 'my_rewards.py'}:stand"]) == 0
    shipped = _returns(run_dir / "reeval" / "step_4.csv")
    [folder] = (run_dir / "reeval").glob("reward_my_rewards-stand-*")  # + the file's digest
    custom = _returns(folder / "step_4.csv")
    assert [t for t, _ in custom] == ["my_rewards-stand"] * 2
    assert [r for _, r in custom] == pytest.approx([r for _, r in shipped], abs=1e-6)
    assert shipped != [(t, 0.0) for t, _ in shipped]
    # the run's own records are untouched
    assert (run_dir / "eval.csv").read_text().count("\n") == 1 + 2


def test_a_transition_reward_runs(run: Path) -> None:
    code = cli.main(["eval", f"run_dir={run / 'run'}",
                     f"reward={run / 'my_rewards.py'}:height"])
    assert code == 0
    [folder] = (run / "run" / "reeval").glob("reward_my_rewards-height-*")
    rows = _returns(folder / "step_4.csv")
    assert len(rows) == 2 and all(r != 0.0 for _, r in rows)


@pytest.mark.parametrize("spec,message", [
    ("no_such_module_here:f", "module 'no_such_module_here' does not import"),
    ("{rewards}:missing", "has no function 'missing'"),
    ("{rewards}:two_args", "'two_args' takes 2 arguments"),
    ("{rewards}:not_a_number", "returned nan: rewards must be finite"),
    ("{rewards}", "give <module>:<function>"),
])
def test_a_bad_reward_is_one_line_naming_it(run: Path, spec: str, message: str,
                                            capsys: pytest.CaptureFixture) -> None:
    spec = spec.format(rewards=run / "my_rewards.py")
    capsys.readouterr()
    assert cli.main(["eval", f"run_dir={run / 'run'}", f"reward={spec}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0] and f"reward={spec}" in err[0], err
