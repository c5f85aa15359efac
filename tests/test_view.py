"""`collect.py view`: refused cleanly without a display (one error line, exit 2, nothing of the viewer imported);
with one, dm_control's viewer is launched with a loader of the grasp-evaluation environment."""

from __future__ import annotations

import sys
import types

import pytest
from conftest import collect

import rig.env
import rig.view


def test_display_problem_reads_the_environment_only():
    assert "no display" in rig.view.display_problem({})
    assert rig.view.display_problem({"DISPLAY": ":0"}) is None
    assert rig.view.display_problem({"WAYLAND_DISPLAY": "wayland-0"}) is None
    assert rig.view.display_problem({"DISPLAY": ":0", "MUJOCO_GL": "glfw"}) is None
    assert "MUJOCO_GL=egl" in rig.view.display_problem({"DISPLAY": ":0", "MUJOCO_GL": "egl"})
    assert "MUJOCO_GL=osmesa" in rig.view.display_problem({"DISPLAY": ":0", "MUJOCO_GL": "osmesa"})


@pytest.mark.parametrize("env, message", [
    ({}, "error: view: no display (DISPLAY and WAYLAND_DISPLAY are unset)"),
    ({"DISPLAY": ":0", "MUJOCO_GL": "egl"}, "error: view: MUJOCO_GL=egl renders off-screen"),
])
def test_view_refuses_without_a_window(monkeypatch, env, message):
    for k in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL"):
        monkeypatch.delenv(k, raising=False)
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    monkeypatch.delitem(sys.modules, "dm_control.viewer", raising=False)
    r = collect("view", "--object", "salt")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.strip().splitlines() == [message + r.stderr.strip().split(message, 1)[1]]
    assert "dm_control.viewer" not in sys.modules and "GLFWError" not in r.stderr


def test_view_refuses_bad_input_before_opening_anything(monkeypatch):
    monkeypatch.setattr(rig.view, "display_problem", lambda environ=None: None)
    monkeypatch.setenv("MUJOCO_GL", "egl")          # what the headless tests use; the check is bypassed above
    r = collect("view", "--object", "no_such_object")
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1].startswith("error: unknown object")
    r = collect("view", "--object", "salt", "--seed", "-1")
    assert r.returncode == 2


def test_view_launches_dm_controls_viewer_with_an_environment_loader(monkeypatch):
    launched = {}

    def launch(environment_loader, policy=None, title="Explorer", width=1024, height=768):
        launched.update(loader=environment_loader, title=title)

    class StubGraspEnv:                             # the real one is exercised in tests/test_env.py
        def __init__(self, name, config, seed=0):
            self.name, self.seed, self.physics = name, seed, "physics"

    fake = types.ModuleType("dm_control.viewer")
    fake.launch = launch
    import dm_control
    monkeypatch.setattr(dm_control, "viewer", fake, raising=False)
    monkeypatch.setitem(sys.modules, "dm_control.viewer", fake)
    monkeypatch.setattr(rig.view, "display_problem", lambda environ=None: None)
    monkeypatch.setattr(rig.view, "_check_window", lambda: None)
    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.setattr(rig.view, "GraspEnv", StubGraspEnv)
    r = collect("view", "--object", "7", "--seed", "5")
    assert r.returncode == 0, r.stderr
    assert launched["title"] == "Supermarket-6DoF rig: diced_tomatoes_can (seed 5)"
    env = launched["loader"]()
    assert isinstance(env, rig.view.ViewerEnvironment) and env.env.seed == 5 and env.physics == "physics"
