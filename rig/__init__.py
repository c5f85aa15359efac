"""The simulated Supermarket-6DoF collection rig: UR5 + Robotiq 2F-85 + wrist D435 in MuJoCo."""

import os as _os

# Headless by default: render through EGL unless the user chose a GL backend or has a display.
if "MUJOCO_GL" not in _os.environ and not (_os.environ.get("DISPLAY") or _os.environ.get("WAYLAND_DISPLAY")):
    _os.environ["MUJOCO_GL"] = "egl"
if _os.environ.get("MUJOCO_GL") == "egl":
    _os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

__version__ = "0.1.0"
