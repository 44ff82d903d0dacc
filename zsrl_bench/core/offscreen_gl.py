"""Offscreen OpenGL for MuJoCo's renderer, chosen before MuJoCo is imported (torch-free).

dm_control reads ``MUJOCO_GL`` once, when it is first imported, so the CLI picks a backend here
before any simulator import; ``training/video.py`` checks the same table when it renders.
"""

from __future__ import annotations

import ctypes.util
import os

GL_LIBRARIES = {"egl": "EGL", "osmesa": "OSMesa"}  # MUJOCO_GL backend -> the library it loads


def offscreen_gl_default() -> None:
    """For rendering without a display: MUJOCO_GL=egl (or osmesa) when that library exists and
    nothing is set, before MuJoCo is imported (dm_control reads it once, at import)."""
    if os.environ.get("MUJOCO_GL") or os.environ.get("DISPLAY"):
        return
    for backend, library in GL_LIBRARIES.items():
        if ctypes.util.find_library(library):
            os.environ["MUJOCO_GL"] = backend
            return
