"""Offscreen OpenGL for MuJoCo's renderer, chosen before MuJoCo is imported (torch-free).

dm_control reads ``MUJOCO_GL`` once, when it is first imported, so the CLI picks a backend here
before any simulator import; ``training/video.py`` checks the same table when it renders.
"""

from __future__ import annotations

import ctypes.util
import os

from zsrl_bench.core.errors import UserError

GL_LIBRARIES = {"egl": "EGL", "osmesa": "OSMesa"}  # MUJOCO_GL backend -> the library it loads
# the values dm_control's _render/constants.py accepts (it raises a long traceback otherwise)
MUJOCO_GL_VALUES = ("glfw", "egl", "osmesa", "on", "enable", "enabled", "true", "1", "off",
                    "disable", "disabled", "false", "0")


def check_mujoco_gl() -> None:
    """A ``MUJOCO_GL`` that dm_control would reject at import is one line naming what works."""
    value = os.environ.get("MUJOCO_GL")
    if value is not None and value not in ("", *MUJOCO_GL_VALUES):
        raise UserError(f"MUJOCO_GL={value}: dm_control knows glfw (a display), egl or osmesa "
                        f"(offscreen) and off; set one of those or unset it")


def offscreen_gl_default() -> None:
    """For rendering without a display: MUJOCO_GL=egl (or osmesa) when that library exists and
    nothing is set, before MuJoCo is imported (dm_control reads it once, at import)."""
    if os.environ.get("MUJOCO_GL") or os.environ.get("DISPLAY"):
        return
    for backend, library in GL_LIBRARIES.items():
        if ctypes.util.find_library(library):
            os.environ["MUJOCO_GL"] = backend
            return


class NoOffscreenGL(UserError):
    """No offscreen OpenGL context could be made; the message says what to install."""


def install_hint(then: str) -> str:
    """What to install and set, then what happened meanwhile (``then``)."""
    return ("install EGL (Debian: libegl1) or OSMesa (libosmesa6) and run with MUJOCO_GL=egl "
            f"or MUJOCO_GL=osmesa; {then}")


def check_offscreen_gl(what: str, hint: str) -> None:
    """Refuse in one line (``what``: the option that asked, ``hint``: :func:`install_hint`),
    before any GL context exists (a half-made one fails again at exit), when the chosen
    backend's library is missing or nothing offscreen is chosen."""
    backend = os.environ.get("MUJOCO_GL", "").lower()
    if backend in GL_LIBRARIES and not ctypes.util.find_library(GL_LIBRARIES[backend]):
        raise NoOffscreenGL(f"{what}: MUJOCO_GL={backend} but lib{GL_LIBRARIES[backend]} is "
                            f"not installed; {hint}")
    if backend not in GL_LIBRARIES and not os.environ.get("DISPLAY"):
        raise NoOffscreenGL(f"{what}: no display and no offscreen backend chosen "
                            f"(MUJOCO_GL={backend or 'unset'}); {hint}")
