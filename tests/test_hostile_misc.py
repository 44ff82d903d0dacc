"""Hostile inputs (issue 38, cases 8, 9 and 11): each refused before any work in one line naming
the value and what to do (exit 2), with the files that existed unchanged."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from analysis.report import build_report
from tests.agent_checks import tiny_walker_run
from tests.synthetic_runs import write_run
from zsrl_bench.cli import main
from zsrl_bench.core.errors import UserError
from zsrl_bench.training.config import available_cores

TR = ["algorithm=uniform", "domain=walker", "dataset=random", "source=local", "steps=2",
      "eval_every=2", "eval_episodes=1", "preset=tiny", "reward_set_size=100"]


def _one_line(capsys, args: list[str], expect: str, code: int = 2) -> str:
    capsys.readouterr()
    assert main(args) == code, args
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and expect in err, err
    return err


@pytest.fixture(scope="module")
def fb_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tiny_walker_run(tmp_path_factory.mktemp("fb"))


def test_more_threads_than_cores_are_refused(capsys, tmp_path: Path) -> None:
    """Case 8: threads=1000 on 2 cores made 20 updates take 30 times as long."""
    too_many = available_cores() + 1
    for key in ("threads", "eval_workers"):
        _one_line(capsys, ["train", *TR, f"{key}={too_many}", f"run_dir={tmp_path / 'r'}"],
                  f"{key}={too_many}: this machine gives this process")
    assert not (tmp_path / "r").exists()
    _one_line(capsys, ["eval", f"run_dir={tmp_path}", f"eval_workers={too_many}"],
              f"eval_workers={too_many}")


def test_an_unusable_mujoco_gl_is_one_line() -> None:
    """Case 9: dm_control's import raised a 30-line traceback."""
    env = {**os.environ, "MUJOCO_GL": "invalid"}
    done = subprocess.run([sys.executable, "-m", "zsrl_bench.cli", "train", *TR, "--cfg", "job"],
                          capture_output=True, text=True, env=env, timeout=120)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert "MUJOCO_GL=invalid" in lines[0] and "egl or osmesa" in lines[0]


def test_a_garbage_diagnostics_file_is_named(tmp_path: Path) -> None:
    run = write_run(tmp_path, "fb", "walker", "rnd", 0, [10, 20])
    bad = sorted((run / "diagnostics").glob("step_*.npz"))[-1]
    bad.write_bytes(b"not a zip file")
    with pytest.raises(UserError, match=f"{bad}: not a diagnostics file") as caught:
        build_report(tmp_path, "g", reps=10, progress=False)
    assert "\n" not in str(caught.value)


def test_a_reward_module_that_exits_at_import_is_one_line(capsys, fb_run: Path,
                                                          tmp_path: Path) -> None:
    (tmp_path / "exits.py").write_text("raise SystemExit(3)\n\ndef f(physics):\n    return 0\n")
    _one_line(capsys, ["eval", f"run_dir={fb_run}", f"reward={tmp_path / 'exits.py'}:f"],
              "does not import (SystemExit: 3)")


def test_zero_shot_policy_names_the_widths_it_expects(fb_run: Path) -> None:
    from zsrl_bench.training.policy import ZeroShotPolicy

    policy = ZeroShotPolicy.load(fb_run)
    z = torch.zeros(policy.z_dim)
    with pytest.raises(ValueError, match=rf"obs \(1, 5\): expected \[{policy.obs_dim}\]"):
        policy.act(np.zeros(5), z)
    with pytest.raises(ValueError, match=rf"z \(3,\): expected \[{policy.z_dim}\]"):
        policy.act(np.zeros(policy.obs_dim), torch.zeros(3))
    with pytest.raises(ValueError, match=rf"expected \[n, {policy.obs_dim}\]"):
        policy.infer_z(observations=np.zeros((4, 5)), rewards=np.zeros(4))
    assert policy.act(np.zeros(policy.obs_dim), z).shape == (6,)


def test_a_self_looping_episode_link_is_bad_input(capsys, tmp_path: Path,
                                                  collected_root: Path) -> None:
    root = tmp_path / "data"
    buffer = root / "local" / "walker" / "random" / "buffer"
    buffer.mkdir(parents=True)
    for episode in (collected_root / "local" / "walker" / "random" / "buffer").glob("*.npz"):
        (buffer / episode.name).symlink_to(episode)
    (buffer / "loop.npz").symlink_to(buffer / "loop.npz")
    _one_line(capsys, ["train", *TR, f"data_root={root}", f"run_dir={tmp_path / 'r'}"],
              f"{buffer / 'loop.npz'}: unreadable episode file")


def test_an_interrupted_eval_does_not_advise_resuming(capsys, fb_run: Path,
                                                      monkeypatch) -> None:
    import zsrl_bench.training.reevaluate as trainer_module

    def stop(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(trainer_module, "evaluate", stop)
    err = _one_line(capsys, ["eval", f"run_dir={fb_run}"], "interrupted", code=130)
    assert "resume" not in err and "rerun the same command" in err


def test_agent_given_a_method_name_says_what_agent_takes(capsys) -> None:
    _one_line(capsys, ["train", "algorithm=uniform", "agent=fb", "--cfg", "job"],
              "agent=fb: agent takes the method's fields, agent.<field>=<value>")
