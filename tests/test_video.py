"""Rollouts you can watch: `zsrl eval ... video=true` renders a short walker episode per task
(offscreen OpenGL; skipped, with the reason, only where none exists) and report.html embeds
it; without OpenGL the evaluation is still written and one line says what to install."""

from __future__ import annotations

import ctypes.util
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image, ImageSequence

from tests.agent_checks import tiny_walker_run

ROOT = Path(__file__).resolve().parents[1]
HAVE_GL = bool(ctypes.util.find_library("EGL") or ctypes.util.find_library("OSMesa"))


@pytest.fixture(scope="module")
def run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("video")
    tiny_walker_run(root, steps=2)
    return root


def zsrl_eval(run: Path, *options: str, gl: str | None) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY")}
    if gl is not None:
        env["MUJOCO_GL"] = gl
    run_dir = run / "results/runs/walker/local-random/full/fb/seed_0"
    return subprocess.run([sys.executable, "-m", "zsrl_bench.cli", "eval", f"run_dir={run_dir}",
                           "video=true", *options], capture_output=True, text=True, timeout=300,
                          env=env, cwd=ROOT)


@pytest.mark.skipif(not HAVE_GL, reason="no offscreen OpenGL (EGL or OSMesa) on this machine; "
                                        "README: install libegl1 or libosmesa6")
def test_a_walker_episode_is_rendered_and_the_report_embeds_it(run: Path) -> None:
    from analysis.report import build_report

    done = zsrl_eval(run, gl=None)  # the CLI picks an offscreen backend itself
    assert done.returncode == 0, done.stderr
    gif = run / "results/runs/walker/local-random/full/fb/seed_0/videos/step_2/stand.gif"
    assert gif.is_file(), done.stdout + done.stderr
    with Image.open(gif) as image:  # Pillow merges identical frames into longer ones
        shown = sum(frame.info["duration"] for frame in ImageSequence.Iterator(image))
        assert image.size == (128, 128) and shown >= 100 * 40  # 1000 steps, every 7th, 25 fps
    out = build_report(run / "results", "video", reps=100, progress=False)
    html = out["html"].read_text()
    assert "Rollouts" in html and "data:image/gif;base64," in html


MISSING = next((b for b, lib in (("osmesa", "OSMesa"), ("egl", "EGL"))
                if not ctypes.util.find_library(lib)), None)


@pytest.mark.skipif(MISSING is None, reason="both EGL and OSMesa are installed here")
def test_without_opengl_the_evaluation_is_written_and_one_line_says_why(run: Path) -> None:
    done = zsrl_eval(run, gl=MISSING)  # a backend whose library this machine lacks
    assert done.returncode == 0, done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith("zsrl eval: video=true: MUJOCO_GL=")
    assert "Traceback" not in done.stderr and "libegl1" in done.stderr
    run_dir = run / "results/runs/walker/local-random/full/fb/seed_0"
    assert (run_dir / "reeval" / "step_2.csv").is_file()  # the evaluation itself is written
    assert json.loads((run_dir / "meta.json").read_text())["status"] == "finished"
