"""Rollouts you can watch: one evaluation episode per task, rendered offscreen to a GIF.

``zsrl eval ... video=true`` calls :func:`record_videos` after its evaluation: for each task,
episode 0 of that evaluation (the same seed, so the same episode the returns came from) is run
again in a plain environment and every ``stride``-th frame is rendered with MuJoCo's offscreen
renderer (``MUJOCO_GL=egl`` or ``osmesa``; the CLI sets ``egl`` when nothing is set and no
display exists). Files: ``<run_dir>/videos/step_<N>/<task>.gif`` (Pillow; no extra package).
Where no offscreen OpenGL works, :class:`NoOffscreenGL` says so in one line and what to install;
the evaluation itself is already written.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import torch
from PIL import Image

from zsrl_bench.agents.protocol import Agent
from zsrl_bench.core.atomic import atomic_open
from zsrl_bench.core.errors import UserError
from zsrl_bench.core.offscreen_gl import NoOffscreenGL, check_offscreen_gl, install_hint
from zsrl_bench.envs import get_domain, make_env
from zsrl_bench.training.evaluate import episode_seed

FRAME_SIZE = 128  # pixels, square
MAX_FRAMES = 150  # a few seconds at FPS
FPS = 25


INSTALL = install_hint("the evaluation above is written")


def render(physics: object, camera: int) -> np.ndarray:
    """One RGB frame [H, W, 3] uint8; a missing OpenGL is a one-line :class:`NoOffscreenGL`."""
    try:
        return np.asarray(physics.render(FRAME_SIZE, FRAME_SIZE, camera_id=camera))
    except Exception as err:  # noqa: BLE001 - any GL failure: one line with the fix
        detail = " ".join(str(err).split())[:120] or type(err).__name__
        raise NoOffscreenGL(f"video=true: no offscreen OpenGL ({detail}); {INSTALL}") from None


def write_gif(frames: list[np.ndarray], path: Path) -> Path:
    """Frames [H, W, 3] -> an animated GIF at ``FPS``, written atomically."""
    images = [Image.fromarray(frame) for frame in frames]
    with atomic_open(path, "wb") as handle:
        images[0].save(handle, format="GIF", save_all=True, append_images=images[1:],
                       duration=int(1000 / FPS), loop=0)
    return path


@torch.no_grad()
def record_videos(agent: Agent, domain: str, z_by_task: Mapping[str, torch.Tensor], seed: int,
                  step: int, device: torch.device | str, out_dir: Path,
                  goal_by_task: Mapping[str, torch.Tensor] | None = None,
                  reward_of: Mapping[str, str] | None = None, scale_actions: bool = True
                  ) -> dict[str, Path]:
    """Episode 0 of each task's evaluation at ``step``, rendered: {task: gif path}."""
    spec = get_domain(domain).spec
    if spec.goal_conditioned:
        raise UserError(f"video=true renders the DMC domains; {domain} is not one")
    check_offscreen_gl("video=true", INSTALL)
    stride = max(1, -(-spec.episode_length // MAX_FRAMES))  # ceil: at most MAX_FRAMES frames
    camera = get_domain(domain).spec.pixel_camera  # ExORL's pixel camera (its dmc.py)
    out = {}
    for t, (task, z) in enumerate(z_by_task.items()):
        env = make_env(domain, (reward_of or {}).get(task, task), episode_seed(seed, step, t, 0))
        env.scale_actions = scale_actions
        obs = env.reset()
        z_row = z.to(device).reshape(1, -1)
        goal = None
        if goal_by_task and agent.goal_z_per_step:
            goal = goal_by_task[task].to(device).reshape(1, -1)
        frames, done, i = [render(env.physics, camera)], False, 0
        while not done:
            obs_t = torch.as_tensor(obs, device=device).reshape(1, -1)
            z_now = z_row if goal is None else agent.infer_z_from_goal_at(obs_t, goal)
            obs, _, done = env.step(agent.act(obs_t, z_now)[0].cpu().numpy())
            i += 1
            if i % stride == 0:
                frames.append(render(env.physics, camera))
        out[task] = write_gif(frames, out_dir / f"{task}.gif")
    return out
