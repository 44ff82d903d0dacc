"""`zsrl replay`: episodes re-simulated from their first stored state and their actions under
the installed MuJoCo, written as a new source that trains, with a drift report and pixels."""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.test_video import HAVE_GL
from zsrl_bench import cli
from zsrl_bench.data.collect import collect
from zsrl_bench.data.exorl import episode_files, read_episode, write_episode


@pytest.fixture
def data_root(tmp_path: Path) -> Path:
    """Two collected walker episodes and one whose stored trajectory drifts from row 100 on
    (its stored observations and physics, as an older simulator would have written them)."""
    root = tmp_path / "data"
    path = collect("walker", "random", 3, root, seed=5, log=lambda _: None)
    drifting = episode_files(path)[2]
    episode = read_episode(drifting)
    episode["observation"][100:] += 0.01 * np.arange(1, len(episode["observation"]) - 99)[:, None]
    episode["physics"][100:, 0] += 0.05
    write_episode(drifting, episode)
    return root


def replay(root: Path, *extra: str) -> int:
    return cli.main(["replay", "source=local", "domain=walker", "dataset=random",
                     f"data_root={root}", *extra])


def report(root: Path) -> list[dict[str, str]]:
    with (root / "local_replayed" / "walker" / "random" / "replay_report.csv").open() as f:
        return list(csv.DictReader(f))


def test_replay_writes_a_new_source_with_its_drift(data_root: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture) -> None:
    assert replay(data_root) == 0
    assert "train on it with source=local_replayed" in capsys.readouterr().out
    rows = report(data_root)
    assert [r["first_drift_row"] for r in rows[:2]] == ["", ""]  # same MuJoCo: no drift
    assert max(float(r["max_obs_drift"]) for r in rows[:2]) < 1e-5
    assert rows[2]["first_drift_row"] == "100" and float(rows[2]["max_obs_drift"]) > 1.0
    replayed = episode_files(data_root / "local_replayed" / "walker" / "random")
    episode = np.load(replayed[2])
    original = read_episode(episode_files(data_root / "local" / "walker" / "random")[2])
    assert "pixels" not in episode.files
    np.testing.assert_array_equal(episode["action"], original["action"])
    assert np.abs(episode["observation"][100:] - original["observation"][100:]).max() > 1.0
    run = tmp_path / "run"
    assert cli.main(["train", "algorithm=fb", "domain=walker", "dataset=random",
                     "source=local_replayed", "preset=tiny", "steps=2", "eval_every=2",
                     "eval_episodes=1", "tasks=[stand]", "reward_set_size=200",
                     "progress=false", f"data_root={data_root}", f"run_dir={run}"]) == 0


def test_a_rerun_resumes_and_workers_give_the_same_files(data_root: Path, tmp_path: Path) -> None:
    assert replay(data_root) == 0
    out = data_root / "local_replayed" / "walker" / "random"
    first = {p.name: p.read_bytes() for p in episode_files(out)}
    episode_files(out)[1].unlink()  # as if stopped before that episode
    before = episode_files(out)[0].stat().st_mtime_ns
    assert replay(data_root) == 0
    assert episode_files(out)[0].stat().st_mtime_ns == before  # skipped: already there
    assert {p.name: p.read_bytes() for p in episode_files(out)} == first
    other = tmp_path / "other"
    shutil.copytree(data_root / "local", other / "local")
    assert replay(other, "workers=2") == 0
    assert {p.name: p.read_bytes() for p in episode_files(
        other / "local_replayed" / "walker" / "random")} == first
    assert [r["max_obs_drift"] for r in report(other)] == [r["max_obs_drift"]
                                                           for r in report(data_root)]


def test_bad_input_is_one_line(data_root: Path, capsys: pytest.CaptureFixture) -> None:
    assert replay(data_root) == 0
    assert replay(data_root, "pixels=true") == 2  # the folder holds a replay without pixels
    assert "replayed with pixels=false" in capsys.readouterr().err
    assert cli.main(["replay", "source=minari", "domain=kitchen", f"data_root={data_root}"]) == 2
    assert "replay reads the ExORL layout" in capsys.readouterr().err


@pytest.mark.skipif(not HAVE_GL, reason="no offscreen OpenGL (EGL or OSMesa) on this machine")
def test_pixels_are_rendered_for_every_row(data_root: Path) -> None:
    """As a user runs it: the CLI picks an offscreen backend before MuJoCo loads."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    done = subprocess.run([sys.executable, "-m", "zsrl_bench.cli", "replay", "source=local",
                           "domain=walker", "dataset=random", "pixels=true",
                           f"data_root={data_root}"], capture_output=True, text=True, env=env,
                          cwd=Path(__file__).resolve().parents[1], timeout=600)
    assert done.returncode == 0, done.stderr
    files = episode_files(data_root / "local_replayed" / "walker" / "random")
    original = read_episode(episode_files(data_root / "local" / "walker" / "random")[0])
    pixels = np.load(files[0])["pixels"]
    assert pixels.shape == (len(original["action"]), 64, 64, 3) and pixels.dtype == np.uint8
    assert pixels.std() > 0 and not np.array_equal(pixels[0], pixels[-1])  # frames, moving


def test_a_resumed_replay_under_another_mujoco_or_domain_is_one_line(
        data_root: Path, capsys: pytest.CaptureFixture) -> None:
    import json

    assert replay(data_root) == 0
    meta = data_root / "local_replayed" / "walker" / "random" / "meta.json"
    meta.write_text(json.dumps({**json.loads(meta.read_text()), "mujoco": "2.1.0"}))
    assert replay(data_root) == 2
    assert "replayed under MuJoCo 2.1.0" in capsys.readouterr().err
    shutil.copytree(data_root / "local" / "walker", data_root / "local" / "cheetah")
    assert cli.main(["replay", "source=local", "domain=cheetah", "dataset=random",
                     f"data_root={data_root}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]  # after the progress line
    assert "observation of shape (1001, 24), domain cheetah has 17" in err
    assert "right domain's data" in err
