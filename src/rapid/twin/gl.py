"""Off-screen OpenGL for MuJoCo on a machine without a display.

MuJoCo picks its GL backend from `MUJOCO_GL` when `mujoco` is first imported. `ensure_gl_backend()`
sets it to `egl` when unset (falling back to `osmesa` when no EGL library is found) before that
import, and, if `mujoco` was already imported with a windowed backend, switches the renderer's
context class to a headless one. Call it before creating a `mujoco.Renderer`.
"""

from __future__ import annotations

import ctypes.util
import importlib
import os
import sys

__all__ = ["ensure_gl_backend", "HEADLESS_BACKENDS"]

HEADLESS_BACKENDS = ("egl", "osmesa")


def _preferred() -> str:
    if ctypes.util.find_library("EGL"):
        return "egl"
    return "osmesa"


def ensure_gl_backend() -> str:
    """Make MuJoCo render off-screen; returns the backend in use (`egl` or `osmesa`)."""
    if "mujoco" not in sys.modules:
        os.environ.setdefault("MUJOCO_GL", _preferred())
    import mujoco  # noqa: F401  (reads MUJOCO_GL)
    from mujoco.rendering.classic import gl_context

    current = getattr(gl_context, "_MUJOCO_GL", "")
    if current in HEADLESS_BACKENDS and getattr(gl_context, "GLContext", None) is not None:
        return current
    order = (_preferred(), *(b for b in HEADLESS_BACKENDS if b != _preferred()))
    errors = []
    for name in order:
        try:
            module = importlib.import_module(f"mujoco.{name}")
            gl_context.GLContext = module.GLContext
            gl_context._MUJOCO_GL = name
            return name
        except Exception as exc:  # noqa: BLE001 - try the next backend, report all at the end
            errors.append(f"{name}: {exc}")
    from rapid.errors import ConfigError

    raise ConfigError(
        "no off-screen OpenGL backend works (" + "; ".join(errors) + "); install Mesa's EGL "
        "(libegl1, libegl-mesa0) or OSMesa (libosmesa6), or set MUJOCO_GL"
    )
