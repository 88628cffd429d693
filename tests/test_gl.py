"""Headless GL backend selection (models.gl): explicit choice wins, then EGL, then OSMesa."""

from __future__ import annotations

import pytest

from models import gl


@pytest.fixture
def headless(monkeypatch):
    for var in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setattr(gl.sys, "platform", "linux")
    return monkeypatch


def test_explicit_choice_is_never_changed(headless):
    headless.setenv("MUJOCO_GL", "osmesa")
    headless.setattr(gl, "_loadable", lambda name: True)
    assert gl.select_backend() == "osmesa"
    assert gl.os.environ["MUJOCO_GL"] == "osmesa"


def test_display_keeps_mujoco_default(headless):
    headless.setenv("DISPLAY", ":0")
    assert gl.select_backend() is None
    assert "MUJOCO_GL" not in gl.os.environ


@pytest.mark.parametrize("available, expected", [({"egl", "osmesa"}, "egl"),
                                                 ({"osmesa"}, "osmesa")])
def test_headless_prefers_egl_then_osmesa(headless, available, expected):
    headless.setattr(gl, "_loadable", lambda name: name in available)
    assert gl.select_backend() == expected
    assert gl.os.environ["MUJOCO_GL"] == expected
    assert gl.os.environ["PYOPENGL_PLATFORM"] == expected
    assert gl.require_offscreen() == expected


def test_no_backend_names_the_packages(headless):
    headless.setattr(gl, "_loadable", lambda name: False)
    assert gl.select_backend() is None
    with pytest.raises(gl.GLUnavailableError, match="libegl1.*libosmesa6"):
        gl.require_offscreen()


def test_glfw_without_display_is_a_clear_error(headless):
    headless.setenv("MUJOCO_GL", "glfw")
    gl.select_backend()
    with pytest.raises(gl.GLUnavailableError, match="needs a display"):
        gl.require_offscreen()


def test_this_machine_renders_headless():
    # the real libraries: CI installs libegl1/libosmesa6, so one of them must load here
    assert gl._loadable("egl") or gl._loadable("osmesa")


def test_env_renders_without_configuration():
    # a fresh process with neither MUJOCO_GL nor a display: the package picks the backend
    import os
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items()
           if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")}
    code = ("import os, gymnasium as gym, cannula_env\n"
            "e = gym.make('cannula_env/CannulaReach-v0', dynamics='solver', "
            "render_mode='rgb_array')\n"
            "e.reset(seed=0); f = e.render(); e.close()\n"
            "assert f.shape == (480, 480, 3) and f.std() > 0, f.shape\n"
            "print(os.environ['MUJOCO_GL'])\n")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] in ("egl", "osmesa")
