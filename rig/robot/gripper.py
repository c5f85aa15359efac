"""Robotiq 2F-85 commands and status, as the real gripper's registers offer them (facts §4).

- Position request on the real 0..255 scale: 0 = fully open (85 mm between the pads), 255 = fully closed
  (linear in the pad gap: ``gap = 85 mm x (1 - position / 255)``).
- Force 20..235 N: the limit of the ``fingers`` actuator, which pulls on a tendon between the two finger links
  at pad height, so a stalled finger presses on the object with exactly this normal force.
- Speed 20..150 mm/s (rate of change of the gap): the tendon damping is set to force / speed, so while the
  force limit is active (the fingers travelling towards a far target) the gap changes at the commanded speed,
  and the damping does no work once the fingers stall on an object.
- "Object detected": the fingers have stopped (gap speed ~0) short of the requested position, as the real
  gripper's gOBJ status reports it.

Everything lives in the MuJoCo model and data (no Python-side controller state is needed to step), so a
command needs no step hook and a reset scene is a reset gripper.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import mujoco
import numpy as np

from rig.errors import InputError
from rig.model.scene import GRIPPER_ACTUATOR, GRIPPER_XML, PAD_GEOMS, TCP_SITE, Scene
from rig.model.specs import GRIP_FORCE_RANGE_N as FORCE_RANGE_N
from rig.model.specs import GRIP_SPEED_RANGE_MM_S as SPEED_RANGE_MM_S
from rig.model.specs import REGISTER_RANGE as POSITION_RANGE

GRIPPER_BASE_BODY = "gripper_base"
STOPPED_SPEED_M_S = 0.002           # gap speed below this = fingers stopped
DETECT_MARGIN_M = 0.002             # stopped this far short of the requested gap = object detected
MIN_MOTION_TIME_S = 0.03            # the fingers need this long after a command before "stopped" counts


@dataclass(frozen=True)
class GripperGeometry:
    """The 2F-85's geometry as the compiled model has it (2f85.xml), read once, never typed twice.

    ``stroke_m``: pad gap fully open (the position actuator maps ctrl 0..255 linearly onto this gap down to 0);
    ``tcp_from_base_m``: the grasp frame's origin in front of the gripper's mounting face, along the approach;
    ``pad_half_thickness_m``: half the thickness of a pad box (pad centre to pad face).
    """

    stroke_m: float
    tcp_from_base_m: float
    pad_half_thickness_m: float

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> "GripperGeometry":
        act = model.actuator(GRIPPER_ACTUATOR)
        # force = gain * ctrl + kp_bias * length + ...: the target length falls by stroke over ctrl 0..255
        stroke = -float(act.gainprm[0]) * POSITION_RANGE[1] / -float(act.biasprm[1])
        tcp = model.site(TCP_SITE)
        base = model.body(GRIPPER_BASE_BODY).id
        if int(tcp.bodyid[0]) != base:
            raise ValueError(f"site {TCP_SITE!r} is not on body {GRIPPER_BASE_BODY!r}")
        return cls(stroke_m=round(stroke, 6),          # micrometres: the MJCF numbers are written to 1e-7
                   tcp_from_base_m=float(np.linalg.norm(tcp.pos)),
                   pad_half_thickness_m=float(model.geom(PAD_GEOMS[0]).size[1]))

    @classmethod
    @functools.lru_cache(maxsize=1)
    def nominal(cls) -> "GripperGeometry":
        """The geometry of ``2f85.xml`` on its own (for code that has no compiled rig at hand)."""
        return cls.from_model(mujoco.MjModel.from_xml_path(str(GRIPPER_XML)))

    def gap_for_position(self, position: float) -> float:
        """Pad gap (m) that a position request (0..255) asks for."""
        return self.stroke_m * (1.0 - float(position) / POSITION_RANGE[1])

    def position_for_gap(self, gap_m: float) -> float:
        """Position request (0..255) that asks for the pad gap ``gap_m`` (m), clipped to the scale."""
        return float(np.clip((1.0 - gap_m / self.stroke_m) * POSITION_RANGE[1], *POSITION_RANGE))


def _check(name: str, value, lo: float, hi: float, unit: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(f"gripper {name} = {value!r}: expected a number") from None
    if not math.isfinite(v) or not lo <= v <= hi:
        raise InputError(f"gripper {name} = {value!r}: outside {lo:g}..{hi:g} {unit}".rstrip())
    return v


class Gripper:
    """The scene's 2F-85. ``command`` only sets registers; ``close`` / ``open`` step the simulation."""

    def __init__(self, scene: Scene):
        self.scene = scene
        m = scene.model
        self._act = scene.gripper_actuator_id
        self._tendon = scene.gripper_tendon_id
        self._left, self._right = scene.pad_geom_ids
        self.geometry = GripperGeometry.from_model(m)
        self._dt = float(m.opt.timestep)
        self._cmd_time_s = -math.inf
        self._force = np.zeros(6)
        # read once: the stability test asks for the pad forces every 10 ms of sim time, and an option read
        # through the bindings costs more than the rest of the sum (the rig sets the cone before compiling)
        self._elliptic = m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
        self._geom_body = m.geom_bodyid.tolist()

    # ---------------------------------------------------------------- commands
    def command(self, position: float, force_n: float, speed_mm_s: float) -> None:
        """Request ``position`` (0..255) with grip force ``force_n`` (20..235 N) and speed ``speed_mm_s``
        (20..150 mm/s). Does not step the simulation."""
        pos = _check("position", position, *POSITION_RANGE, "")
        force = _check("force_n", force_n, *FORCE_RANGE_N, "N")
        speed = _check("speed_mm_s", speed_mm_s, *SPEED_RANGE_MM_S, "mm/s")
        m = self.scene.model
        m.actuator_forcerange[self._act] = (-force, force)
        m.tendon_damping[self._tendon] = force / (speed / 1000.0)
        self.scene.data.ctrl[self._act] = pos
        self._cmd_time_s = float(self.scene.data.time)

    def close(self, force_n: float, speed_mm_s: float, timeout_s: float = 1.5) -> None:
        """Close (position 255) and step until the fingers stop (on an object or fully closed) or timeout."""
        self.command(POSITION_RANGE[1], force_n, speed_mm_s)
        self._run_until_stopped(timeout_s)

    def open(self, speed_mm_s: float = 150.0, timeout_s: float = 1.5) -> None:
        """Open fully (position 0) and step until the fingers stop or timeout."""
        force = -float(self.scene.model.actuator_forcerange[self._act][0])
        force = float(np.clip(force, *FORCE_RANGE_N))
        self.command(POSITION_RANGE[0], force, speed_mm_s)
        self._run_until_stopped(timeout_s)

    def _run_until_stopped(self, timeout_s: float, chunk_steps: int = 5) -> None:
        """Step in 10 ms chunks until the fingers have been stopped for 3 chunks in a row."""
        n_max = int(round(max(0.0, timeout_s) / self._dt))
        n, still = 0, 0
        while n < n_max:
            k = min(chunk_steps, n_max - n)
            self.scene.step(k)
            n += k
            if self.is_stopped():
                still += 1
                if still >= 3:
                    return
            else:
                still = 0

    # ---------------------------------------------------------------- status
    def _gap_from_geoms(self) -> float:
        d, s = self.scene.data, self.scene
        axis = d.site_xmat[s.tcp_site_id].reshape(3, 3)[:, 2]          # tcp z = closing direction
        gap = float((d.geom_xpos[self._left] - d.geom_xpos[self._right]) @ axis)
        return gap - 2 * self.geometry.pad_half_thickness_m

    def width_m(self) -> float:
        """Gap between the inner faces of ``left_pad`` and ``right_pad``, m."""
        return self._gap_from_geoms()

    def speed_m_s(self) -> float:
        """Rate of change of the pad gap, m/s (negative while closing)."""
        return float(self.scene.data.ten_velocity[self._tendon])

    def position(self) -> float:
        """The current gap on the 0..255 position scale (the real gripper's gPO register)."""
        return self.geometry.position_for_gap(self.width_m())

    def requested_position(self) -> float:
        return float(self.scene.data.ctrl[self._act])

    def is_stopped(self) -> bool:
        """Fingers at rest (gap speed below 2 mm/s) at least 30 ms after the last command."""
        if self.scene.data.time - self._cmd_time_s < MIN_MOTION_TIME_S:
            return False
        return abs(self.speed_m_s()) < STOPPED_SPEED_M_S

    def object_detected(self) -> bool:
        """The fingers stopped before reaching the requested position (closing or opening)."""
        if not self.is_stopped():
            return False
        target = self.geometry.gap_for_position(self.requested_position())
        return abs(self.width_m() - target) > DETECT_MARGIN_M

    def pad_forces_n(self, body_id: int | None = None) -> tuple[float, float]:
        """Contact normal force (N) on ``left_pad`` and ``right_pad``, from ``mj_contactForce``; with
        ``body_id``, only contacts with geoms of that body. (With elliptic cones a contact's normal force is its
        first constraint force, read for all pad contacts at once; the same numbers, summed in the same order.)"""
        d = self.scene.data
        n = d.ncon
        if n == 0:
            return 0.0, 0.0
        # a handful of contacts: plain Python over one copy of the contact table beats numpy's per-call costs
        con = d.contact
        geoms = con.geom[:n].tolist()
        L, R = self._left, self._right
        bodies = self._geom_body
        pads, rows = [], []
        for i, (g1, g2) in enumerate(geoms):
            if g1 == L or g1 == R:
                pad, other = g1, g2
            elif g2 == L or g2 == R:
                pad, other = g2, g1
            else:
                continue
            if body_id is None or bodies[other] == body_id:
                pads.append(pad)
                rows.append(i)
        if not rows:
            return 0.0, 0.0
        if self._elliptic:
            adr = con.efc_address[:n].tolist()
            efc = d.efc_force
            fn = [float(efc[adr[i]]) if adr[i] >= 0 else 0.0 for i in rows]
        else:
            m, f = self.scene.model, self._force
            fn = []
            for i in rows:
                mujoco.mj_contactForce(m, d, i, f)
                fn.append(float(f[0]))
        left = right = 0.0
        for pad, force in zip(pads, fn):      # summed in contact order
            if pad == L:
                left += force
            else:
                right += force
        return left, right
