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
from rig.model.scene import FINGER_BODIES, GRIPPER_ACTUATOR, GRIPPER_XML, PAD_BODIES, TCP_SITE, Scene
from rig.model.specs import GRIP_FORCE_RANGE_N as FORCE_RANGE_N
from rig.model.specs import GRIP_SPEED_RANGE_MM_S as SPEED_RANGE_MM_S
from rig.model.specs import REGISTER_RANGE as POSITION_RANGE

GRIPPER_BASE_BODY = "gripper_base"
STOPPED_SPEED_M_S = 0.002           # gap speed below this = fingers stopped
DETECT_MARGIN_M = 0.002             # stopped this far short of the requested gap = object detected
MIN_MOTION_TIME_S = 0.03            # the fingers need this long after a command before "stopped" counts
CONTACT_LEAD_S = 0.01               # the close's finer step starts this long before the fingers could first touch
FINGER_POINT_SPEED_RATIO = 0.75     # no point of a closing finger moves faster than this x the gap speed (the
                                    # pads close at half of it each, on a circular path ~40 deg from the closing
                                    # line at worst: 0.5 / cos 40 deg = 0.65)


ROBOT_CONTYPE = 2                   # the robot's collision geoms (contype 2, conaffinity 1: they touch the world)


@dataclass(frozen=True)
class ObjectContacts:
    """The normal forces (N) between one body (the object) and the robot, summed by where they act:
    ``pads`` (left, right), ``fingers`` (every link of the left and of the right finger, pads included) and
    ``others``: {robot body id: force} for every robot body other than the two pads."""

    pads: tuple[float, float]
    fingers: tuple[float, float]
    others: dict


@dataclass(frozen=True)
class GripperGeometry:
    """The 2F-85's geometry as the compiled model has it (2f85.xml), read once, never typed twice.

    ``stroke_m``: pad gap fully open (the position actuator maps ctrl 0..255 linearly onto this gap down to 0);
    ``tcp_from_base_m``: the grasp frame's origin in front of the gripper's mounting face, along the approach;
    ``pad_half_thickness_m``: half the thickness of a pad (pad centre to pad face);
    ``drive_offset_m``: the drive tendon's length less the pad gap in a parallel grip (the tendon's sites ride
    on the drivers at the linkage's points C, each that far behind its pad face, doubled).
    """

    stroke_m: float
    tcp_from_base_m: float
    pad_half_thickness_m: float
    drive_offset_m: float = 0.0
    #: the parallel grip's kinematics, from fully open to closed: pad gap (m, falling) and the pads' centre
    #: ahead of the tcp along the approach (m): the fingertips advance on their circular path as they close
    parallel_gap_m: tuple = ()
    parallel_pad_lead_m: tuple = ()

    @classmethod
    def from_model(cls, model: mujoco.MjModel) -> GripperGeometry:
        act = model.actuator(GRIPPER_ACTUATOR)
        # force = gain * ctrl + kp_bias * length + ...: the target length falls by stroke over ctrl 0..255
        stroke = -float(act.gainprm[0]) * POSITION_RANGE[1] / -float(act.biasprm[1])
        tcp = model.site(TCP_SITE)
        base = model.body(GRIPPER_BASE_BODY).id
        if int(tcp.bodyid[0]) != base:
            raise ValueError(f"site {TCP_SITE!r} is not on body {GRIPPER_BASE_BODY!r}")
        pad = model.body(PAD_BODIES[0]).id
        tile = next(g for g in range(model.ngeom) if model.geom_bodyid[g] == pad and model.geom_contype[g])
        open_length = -float(act.biasprm[0]) / float(act.biasprm[1])      # l_target at ctrl 0
        gaps, leads = _parallel_table(model)
        return cls(stroke_m=round(stroke, 6),          # micrometres: the MJCF numbers are written to 1e-7
                   tcp_from_base_m=float(np.linalg.norm(tcp.pos)),
                   pad_half_thickness_m=float(model.geom_size[tile][1]),
                   drive_offset_m=round(open_length - stroke, 7),
                   parallel_gap_m=gaps, parallel_pad_lead_m=leads)

    @classmethod
    @functools.lru_cache(maxsize=1)
    def nominal(cls) -> GripperGeometry:
        """The geometry of ``2f85.xml`` on its own (for code that has no compiled rig at hand)."""
        return cls.from_model(mujoco.MjModel.from_xml_path(str(GRIPPER_XML)))

    def pad_lead_m(self, gap_m: float) -> float:
        """How far the pads' centres stand ahead of the tcp along the approach in a parallel grip with the
        pads ``gap_m`` apart (m): 2.8 mm fully open, 16 mm closed."""
        g = np.asarray(self.parallel_gap_m)[::-1]
        return float(np.interp(gap_m, g, np.asarray(self.parallel_pad_lead_m)[::-1]))

    def gap_for_position(self, position: float) -> float:
        """Pad gap (m) that a position request (0..255) asks for."""
        return self.stroke_m * (1.0 - float(position) / POSITION_RANGE[1])

    def position_for_gap(self, gap_m: float) -> float:
        """Position request (0..255) that asks for the pad gap ``gap_m`` (m), clipped to the scale."""
        return float(np.clip((1.0 - gap_m / self.stroke_m) * POSITION_RANGE[1], *POSITION_RANGE))


LINKAGE_JOINTS = ("driver", "coupler", "spring_link", "follower")


def set_parallel_pose(model: mujoco.MjModel, data: mujoco.MjData, driver_rad: float) -> None:
    """Put both fingers in the parallel grip at driver angle ``driver_rad`` (0 = open): each loop a
    parallelogram, the coupler on its stop, the spring link turned with the driver, the follower turned back
    (qpos only; call ``mj_kinematics`` or ``mj_forward`` after)."""
    for side in ("left", "right"):
        for link, q in zip(LINKAGE_JOINTS, (driver_rad, 0.0, driver_rad, -driver_rad)):
            data.qpos[model.jnt_qposadr[model.joint(f"{side}_{link}_joint").id]] = q


def _parallel_table(model: mujoco.MjModel, n: int = 81) -> tuple[tuple, tuple]:
    """(pad gaps, pad leads) of the parallel grip at ``n`` driver angles from open to closed
    (:func:`set_parallel_pose`), from the model's kinematics on a scratch ``MjData``."""
    d = mujoco.MjData(model)
    hi = float(model.jnt_range[model.joint("left_driver_joint").id][1])
    base, tcp = model.body(GRIPPER_BASE_BODY).id, model.site(TCP_SITE).id
    left, right = model.site("left_pad_face").id, model.site("right_pad_face").id
    gaps, leads = [], []
    for theta in np.linspace(0.0, hi, n):
        set_parallel_pose(model, d, theta)
        mujoco.mj_kinematics(model, d)
        R = d.xmat[base].reshape(3, 3)
        y = R[:, 1]                                  # gripper y = closing direction (left finger on +y)
        z = R[:, 2]                                  # gripper z = approach
        gaps.append(round(float((d.site_xpos[left] - d.site_xpos[right]) @ y), 7))
        centre = 0.5 * (d.site_xpos[left] + d.site_xpos[right])
        leads.append(round(float((centre - d.site_xpos[tcp]) @ z), 7))
    return tuple(gaps), tuple(leads)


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
        self._left, self._right = scene.pad_body_ids
        self._left_face = m.site("left_pad_face").id
        self._right_face = m.site("right_pad_face").id
        self.geometry = GripperGeometry.from_model(m)
        self._cmd_time_s = -math.inf
        self._force = np.zeros(6)
        # read once: the stability test asks for the pad forces every 10 ms of sim time, and an option read
        # through the bindings costs more than the rest of the sum (the rig sets the cone before compiling)
        self._elliptic = m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
        self._geom_body = m.geom_bodyid.tolist()
        # for each robot body: 0 = left finger, 1 = right finger, 2 = any other robot body (arm, housing, camera)
        side = {m.body(name).id: k for k, names in enumerate(FINGER_BODIES) for name in names}
        self._robot_side = {int(b): side.get(int(b), 2) for b, ct in zip(m.geom_bodyid, m.geom_contype)
                            if ct == ROBOT_CONTYPE}
        self._finger_geoms = [g for g in range(m.ngeom) if m.geom_contype[g] == ROBOT_CONTYPE
                              and self._robot_side.get(int(m.geom_bodyid[g]), 2) < 2]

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

    def close(self, force_n: float, speed_mm_s: float, timeout_s: float = 1.5, contact_timestep_s: float | None = None,
              body_id: int | None = None) -> None:
        """Close (position 255) and step until the fingers stop (on an object or fully closed) or timeout.

        ``contact_timestep_s`` with ``body_id``: the fingers travel at the model's step while they are clearly
        short of body ``body_id`` and step at ``contact_timestep_s`` from :data:`CONTACT_LEAD_S` before they can
        first reach it (the strike on the object and the linkage settling after it need the finer step)."""
        self.command(POSITION_RANGE[1], force_n, speed_mm_s)
        t0 = float(self.scene.data.time)
        if contact_timestep_s is not None and body_id is not None:
            self._travel_while_clear(body_id, speed_mm_s / 1000.0, t0 + timeout_s)
            with self.scene.timestep(contact_timestep_s):
                self._run_until_stopped(t0 + timeout_s - float(self.scene.data.time))
        else:
            self._run_until_stopped(timeout_s)

    def clearance_m(self, body_id: int, distmax_m: float = 0.1) -> float:
        """The smallest distance (m) between the fingers' collision geoms and the geoms of body ``body_id``
        (``mj_geomDistance``, at most ``distmax_m``)."""
        m, d = self.scene.model, self.scene.data
        theirs = [g for g in range(m.ngeom) if m.geom_bodyid[g] == body_id and m.geom_contype[g]]
        best = distmax_m
        for g in self._finger_geoms:
            for h in theirs:
                best = min(best, float(mujoco.mj_geomDistance(m, d, g, h, best, None)))
        return best

    def _travel_while_clear(self, body_id: int, speed_m_s: float, t_end_s: float) -> None:
        """Step at the model's step until the fingers may be within :data:`CONTACT_LEAD_S` of reaching body
        ``body_id``: no finger point moves faster than :data:`FINGER_POINT_SPEED_RATIO` x the gap speed, so a
        clearance ``c`` cannot close in less than ``c / (ratio x speed)``."""
        sc = self.scene
        dt = float(sc.model.opt.timestep)
        chunk = max(1, int(round(0.01 / dt)))       # 10 ms chunks: the step hooks (recorder) run often
        for _ in range(8):                           # a few re-measurements at most
            safe_s = self.clearance_m(body_id) / (FINGER_POINT_SPEED_RATIO * speed_m_s) - CONTACT_LEAD_S
            n = int(min(safe_s, t_end_s - float(sc.data.time)) / dt)
            if n < 1:
                return
            while n > 0:
                k = min(chunk, n)
                sc.step(k)
                n -= k

    def open(self, speed_mm_s: float = 150.0, timeout_s: float = 1.5) -> None:
        """Open fully (position 0) and step until the fingers stop or timeout."""
        force = -float(self.scene.model.actuator_forcerange[self._act][0])
        force = float(np.clip(force, *FORCE_RANGE_N))
        self.command(POSITION_RANGE[0], force, speed_mm_s)
        self._run_until_stopped(timeout_s)

    def _run_until_stopped(self, timeout_s: float, chunk_s: float = 0.01) -> None:
        """Step in 10 ms chunks (at the model's current step) until the fingers have been stopped for 3 chunks
        in a row."""
        dt = float(self.scene.model.opt.timestep)
        chunk_steps = max(1, int(round(chunk_s / dt)))
        n_max = int(round(max(0.0, timeout_s) / dt))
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
    def width_m(self) -> float:
        """Gap between the centres of the inner faces of ``left_pad`` and ``right_pad`` along the closing
        direction, m (in an encompassing grip the pads are turned and this is the gap at their centres)."""
        d, s = self.scene.data, self.scene
        axis = d.site_xmat[s.tcp_site_id].reshape(3, 3)[:, 2]          # tcp z = closing direction
        return float((d.site_xpos[self._left_face] - d.site_xpos[self._right_face]) @ axis)

    def drive_gap_m(self) -> float:
        """The pad gap the drive is at: the gap a parallel grip would have at the drivers' angle, m (the real
        gripper's position reading comes from its motor, not its pads)."""
        return float(self.scene.data.ten_length[self._tendon]) - self.geometry.drive_offset_m

    def speed_m_s(self) -> float:
        """Rate of change of the pad gap, m/s (negative while closing)."""
        return float(self.scene.data.ten_velocity[self._tendon])

    def position(self) -> float:
        """The drive's position on the 0..255 scale (the real gripper's gPO register)."""
        return self.geometry.position_for_gap(self.drive_gap_m())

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
        return abs(self.drive_gap_m() - target) > DETECT_MARGIN_M

    def _normal_forces(self, rows: list[int]) -> list[float]:
        """The normal force (N) of each contact row of ``data.contact``."""
        d = self.scene.data
        if self._elliptic:
            adr = d.contact.efc_address[:d.ncon].tolist()
            efc = d.efc_force
            return [float(efc[adr[i]]) if adr[i] >= 0 else 0.0 for i in rows]
        m, f, out = self.scene.model, self._force, []
        for i in rows:
            mujoco.mj_contactForce(m, d, i, f)
            out.append(float(f[0]))
        return out

    def object_contacts(self, body_id: int) -> ObjectContacts:
        """The normal forces between body ``body_id`` and the robot, by finger and by link
        (:class:`ObjectContacts`), from one pass over the contact table."""
        d = self.scene.data
        n = d.ncon
        pads, fingers = [0.0, 0.0], [0.0, 0.0]
        others: dict[int, float] = {}
        if n == 0:
            return ObjectContacts((0.0, 0.0), (0.0, 0.0), others)
        bodies, robot = self._geom_body, self._robot_side
        L, R = self._left, self._right
        rows, links = [], []
        for i, (g1, g2) in enumerate(d.contact.geom[:n].tolist()):
            b1, b2 = bodies[g1], bodies[g2]
            if b1 == body_id and b2 in robot:
                rows.append(i)
                links.append(b2)
            elif b2 == body_id and b1 in robot:
                rows.append(i)
                links.append(b1)
        for b, f in zip(links, self._normal_forces(rows)):
            k = robot[b]
            if k < 2:
                fingers[k] += f
            if b == L:
                pads[0] += f
            elif b == R:
                pads[1] += f
            else:
                others[b] = others.get(b, 0.0) + f
        return ObjectContacts((pads[0], pads[1]), (fingers[0], fingers[1]), others)

    def pad_forces_n(self, body_id: int | None = None) -> tuple[float, float]:
        """Contact normal force (N) on ``left_pad`` and ``right_pad`` (all their tiles), from
        ``mj_contactForce``; with ``body_id``, only contacts with geoms of that body. (With elliptic cones a
        contact's normal force is its first constraint force, read for all pad contacts at once; the same
        numbers, summed in the same order.)"""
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
            b1, b2 = bodies[g1], bodies[g2]
            if b1 == L or b1 == R:
                pad, other = b1, g2
            elif b2 == L or b2 == R:
                pad, other = b2, g1
            else:
                continue
            if body_id is None or bodies[other] == body_id:
                pads.append(pad)
                rows.append(i)
        if not rows:
            return 0.0, 0.0
        fn = self._normal_forces(rows)
        left = right = 0.0
        for pad, force in zip(pads, fn):      # summed in contact order
            if pad == L:
                left += force
            else:
                right += force
        return left, right
