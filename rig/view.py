"""``collect.py view``: the grasp-evaluation environment in dm_control's interactive viewer.

``dm_control.viewer.launch`` opens a window on an environment with a dm_control ``Physics``; the grasp
environment (:class:`rig.env.GraspEnv`) has one (``env.physics``, the rig's live ``MjData``). Its ``step``
executes a whole grasp in one call (approach, close, lift, shake: about 8 s of sim time), which a viewer would
show as one jump, so :class:`ViewerEnvironment` records the motion while the grasp runs and then plays it back
frame by frame at the viewer's pace, on the same ``Physics``: the window shows the placement, the scan and the
grasp as the rig performs them. The grasp is chosen by a policy on the scan (default: the rig's own
:func:`rig.env.sampler_policy`); the viewer's Backspace starts the next attempt.

The viewer needs a window: :func:`display_problem` says why there is none before anything of dm_control or
GLFW is imported, so the command refuses cleanly (one ``error:`` line, exit 2) on a headless machine.
"""

from __future__ import annotations

import os
import sys

import dm_env
import numpy as np
from dm_env import specs

from rig.config import load_config
from rig.env import GraspEnv, sampler_policy
from rig.errors import InputError
from rig.model.objects import resolve_objects


def display_problem(environ=None) -> str | None:
    """Why the viewer cannot open a window here (None: it can). Reads only the environment."""
    env = os.environ if environ is None else environ
    if sys.platform not in ("darwin", "win32") and not (env.get("DISPLAY") or env.get("WAYLAND_DISPLAY")):
        return "no display (DISPLAY and WAYLAND_DISPLAY are unset): the viewer opens a window"
    gl = env.get("MUJOCO_GL", "")
    if gl and gl.lower() != "glfw":
        return f"MUJOCO_GL={gl} renders off-screen: the viewer needs a window (unset MUJOCO_GL or set it to glfw)"
    return None


class ViewerEnvironment(dm_env.Environment):
    """A :class:`rig.env.GraspEnv` for the interactive viewer: each step shows the next recorded frame.

    ``reset()`` is the environment's (the next attempt's scan). The first ``step`` asks ``policy`` for a grasp
    on the scan, executes it (recording ``qpos`` at every step hook: at most 10 ms of sim time apart) and then
    every step sets the next recorded frame on the physics (``mj_forward``), its time continuing from the scan's,
    until the last frame: a ``termination`` with the grasp's reward. Actions are ignored (the action spec is
    empty), so the viewer's default action does.
    """

    def __init__(self, env, policy=None):
        self.env = env
        self.policy = policy if policy is not None else sampler_policy(env)
        self._time_step: dm_env.TimeStep | None = None
        self._result: dm_env.TimeStep | None = None
        self._frames: list[tuple[float, np.ndarray]] | None = None
        self._next = 0
        self._t0 = 0.0

    @property
    def physics(self):
        return self.env.physics

    def observation_spec(self):
        return self.env.observation_spec()

    def action_spec(self):
        return specs.BoundedArray((0,), np.float64, minimum=[], maximum=[], name="none")

    def reward_spec(self):
        return self.env.reward_spec()

    def reset(self) -> dm_env.TimeStep:
        self._time_step = self.env.reset()
        self._frames, self._result, self._next = None, None, 0
        return self._time_step

    def _execute(self) -> tuple[list[tuple[float, np.ndarray]], dm_env.TimeStep]:
        """Run the policy's grasp on the environment: (the frames (time s, qpos) of every step, its time step)."""
        scene = self.env.runner.scene
        grasp = self.policy(self._time_step)
        self._t0 = float(scene.data.time)
        frames: list[tuple[float, np.ndarray]] = []

        def record(sc) -> None:
            frames.append((float(sc.data.time), sc.data.qpos.copy()))

        scene.step_hooks.append(record)
        try:
            result = self.env.step(grasp)
        finally:
            scene.step_hooks.remove(record)
        if not frames or scene.data.time > frames[-1][0]:
            frames.append((float(scene.data.time), scene.data.qpos.copy()))
        return frames, result

    def step(self, action) -> dm_env.TimeStep:
        import mujoco

        if self._time_step is None:
            return self.reset()
        if self._frames is None or self._result is None:
            self._frames, self._result = self._execute()
        scene = self.env.runner.scene
        t, qpos = self._frames[self._next]
        scene.data.qpos[:] = qpos
        scene.data.qvel[:] = 0.0
        scene.data.time = self._t0 + t
        mujoco.mj_forward(scene.model, scene.data)
        self._next += 1
        if self._next < len(self._frames):
            return dm_env.transition(reward=0.0, observation=self._time_step.observation)
        self._time_step = None
        return dm_env.termination(reward=self._result.reward, observation=self._result.observation)

    @property
    def last_record(self) -> dict | None:
        return self.env.last_record

    def close(self) -> None:
        self.env.close()


def _check_window() -> None:
    """InputError when GLFW cannot reach the display (a DISPLAY naming no X server, a refused connection)."""
    import warnings

    import glfw
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ok = glfw.init()
    if not ok:
        where = os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY") or "the display"
        raise InputError(f"view: cannot open a window on {where} (GLFW does not initialise)")


def run_view(object_spec: str, seed: int = 0, config_path: str | None = None) -> None:
    """``collect.py view``: checks the display first, then the inputs, then opens the viewer (returns when its
    window is closed)."""
    problem = display_problem()
    if problem:
        raise InputError(f"view: {problem}")
    os.environ.setdefault("MUJOCO_GL", "glfw")       # before anything imports the rig's camera or dm_control
    cfg = load_config(config_path)
    names = resolve_objects(object_spec)
    if len(names) != 1:
        raise InputError(f"--object {object_spec!r}: names {len(names)} objects, expected one")
    _check_window()

    from dm_control import viewer  # late: it needs a display (checked just above) and seconds of import time


    def environment_loader() -> ViewerEnvironment:
        return ViewerEnvironment(GraspEnv(names[0], cfg, seed=seed))

    try:
        viewer.launch(environment_loader, title=f"Supermarket-6DoF rig: {names[0]} (seed {seed})")
    except RuntimeError as e:                       # e.g. "Failed to create window"
        raise InputError(f"view: the viewer cannot open its window ({e})") from None
