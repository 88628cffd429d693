"""MuJoCo's OpenGL backend for off-screen rendering, chosen without configuration.

MuJoCo picks its GL backend from ``MUJOCO_GL`` (``glfw``, ``egl``, ``osmesa``); its default,
GLFW, needs a display and aborts the process on a headless machine. :func:`select_backend` runs
when :mod:`models` is imported, before MuJoCo's GL is first used, and follows dm_control's rule:

* a ``MUJOCO_GL`` the user set always wins;
* with a display (``DISPLAY`` or ``WAYLAND_DISPLAY``), or off Linux, MuJoCo's default stays;
* headless: EGL if ``libEGL`` loads (Mesa's llvmpipe renders on the CPU), else OSMesa if
  ``libOSMesa`` loads; ``PYOPENGL_PLATFORM`` follows unless the user set it.

When neither library is there, nothing is set and :func:`require_offscreen` (called before the
first frame) raises :class:`GLUnavailableError` naming the Debian packages to install.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

__all__ = ["GLUnavailableError", "select_backend", "require_offscreen", "backend", "has_display"]

#: Debian packages that provide each headless backend.
PACKAGES = {"egl": "libegl1 libgl1", "osmesa": "libosmesa6"}

_LIBRARIES = {"egl": ("libEGL.so.1", "EGL"),
              "osmesa": ("libOSMesa.so.8", "libOSMesa.so.6", "OSMesa")}

_choice: str | None = None  # what select_backend decided: a backend, "user", "display" or "none"


class GLUnavailableError(RuntimeError):
    """No OpenGL backend can render on this machine."""


def has_display() -> bool:
    """Whether a window system is reachable (always True off Linux)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _loadable(name: str) -> bool:
    for lib in _LIBRARIES[name]:
        path = lib if lib.startswith("lib") else ctypes.util.find_library(lib)
        if not path:
            continue
        try:
            ctypes.CDLL(path)
            return True
        except OSError:
            continue
    return False


def select_backend() -> str | None:
    """Set ``MUJOCO_GL`` for a headless machine where the user did not; returns the backend.

    Returns the value in force afterwards (None: MuJoCo's own default, a display is there or no
    headless library was found). Idempotent; an explicit ``MUJOCO_GL`` is never changed.
    """
    global _choice
    user = os.environ.get("MUJOCO_GL")
    if user:
        _choice = "user"
        return user
    if has_display():
        _choice = "display"
        return None
    for name in ("egl", "osmesa"):
        if _loadable(name):
            os.environ["MUJOCO_GL"] = name
            os.environ.setdefault("PYOPENGL_PLATFORM", name)
            _choice = name
            return name
    _choice = "none"
    return None


def backend() -> str | None:
    """The backend MuJoCo will use: ``MUJOCO_GL``, or None for its default (GLFW)."""
    return os.environ.get("MUJOCO_GL") or None


def require_offscreen() -> str:
    """Check, before the first frame, that off-screen rendering can work here.

    Raises :class:`GLUnavailableError` with the fix when it cannot: headless without EGL or
    OSMesa, or ``MUJOCO_GL=glfw`` without a display. Returns the backend in use.
    """
    if _choice is None:
        select_backend()
    gl = backend()
    if gl in (None, "glfw") and not has_display():
        why = ("MUJOCO_GL=glfw needs a display" if gl == "glfw" else
               "there is no display (DISPLAY is unset) and neither libEGL nor libOSMesa loads")
        raise GLUnavailableError(
            f"cannot render: {why}. Install a headless OpenGL backend, e.g. "
            f"`apt-get install {PACKAGES['egl']}` (EGL) or `apt-get install "
            f"{PACKAGES['osmesa']}` (OSMesa), or set MUJOCO_GL=egl / osmesa explicitly.")
    return gl or "glfw"
