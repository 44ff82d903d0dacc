"""docs/api.md's examples run as printed: the reward module (one function per domain, scored on
its domain's states) and the Python API script (in a folder holding the run it loads)."""

from __future__ import annotations

import inspect
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.agent_checks import tiny_walker_run
from zsrl_bench.envs import make_env
from zsrl_bench.envs.custom_reward import load_reward

ROOT = Path(__file__).resolve().parents[1]
BLOCKS = re.findall(r"```python\n(.*?)```", (ROOT / "docs" / "api.md").read_text(), re.S)
DOMAIN_OF = {"walker": "walker", "quadruped": "quadruped", "jaco": "jaco",
             "maze": "point_mass_maze", "cheetah": "cheetah", "cartpole": "cartpole"}


@pytest.fixture(scope="module")
def rewards_module(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("api")
    assert BLOCKS[0].startswith("# my_rewards.py\n")
    (folder / "my_rewards.py").write_text(BLOCKS[0])
    return folder


def test_every_domain_has_an_example_that_scores_its_states(rewards_module: Path) -> None:
    source = (rewards_module / "my_rewards.py").read_text()
    names = re.findall(r"^def (\w+)\(", source, re.M)
    assert {DOMAIN_OF[n.split("_")[0]] for n in names} == set(DOMAIN_OF.values())
    for name in names:
        reward = load_reward(f"{rewards_module / 'my_rewards.py'}:{name}")
        env = make_env(DOMAIN_OF[name.split("_")[0]], _first_task(name), 0)
        obs = env.reset()
        for _ in range(5):
            action = np.zeros(env.spec.action_dim, np.float32)
            next_obs, _, _ = env.step(action)
            value = (reward.of_physics(env.physics) if reward.kind == "physics"
                     else reward.of_transition(obs, action, next_obs))
            assert np.isfinite(value), name
            obs = next_obs
    assert "cartpole_left" in names and len(inspect.signature(
        load_reward(f"{rewards_module / 'my_rewards.py'}:cartpole_left").fn).parameters) == 3


def _first_task(name: str) -> str:
    from zsrl_bench.envs import get_domain

    return get_domain(DOMAIN_OF[name.split("_")[0]]).spec.tasks[0]


def test_the_python_api_example_runs(rewards_module: Path) -> None:
    assert tiny_walker_run(rewards_module).is_dir()  # where the example loads it from
    done = subprocess.run([sys.executable, "-c", BLOCKS[1]], cwd=rewards_module, text=True,
                          capture_output=True, timeout=300,
                          env={"PYTHONPATH": f"{ROOT}:{rewards_module}", "PATH": "/usr/bin"})
    assert done.returncode == 0, done.stderr
    assert "z has norm" in done.stdout and "returns [" in done.stdout


def test_the_export_example_runs_as_printed(rewards_module: Path) -> None:
    """docs/api.md's `zsrl export` line, then its from_pretrained block, in that folder."""
    assert tiny_walker_run(rewards_module).is_dir()
    page = (ROOT / "docs" / "api.md").read_text()
    line = re.search(r"^zsrl export .*$", page, re.M)
    assert line, "docs/api.md lost its zsrl export line"
    env = {"PYTHONPATH": f"{ROOT}:{rewards_module}", "PATH": "/usr/bin"}
    exported = subprocess.run([sys.executable, "-m", "zsrl_bench.cli",
                               *line.group(0).split()[1:]], cwd=rewards_module, text=True,
                              capture_output=True, timeout=300, env=env)
    assert exported.returncode == 0, exported.stderr
    block = next(b for b in BLOCKS if "from_pretrained" in b)
    done = subprocess.run([sys.executable, "-c", block], cwd=rewards_module, text=True,
                          capture_output=True, timeout=300, env=env)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("fb ") and "action [" in done.stdout
