"""UR5 motions: forward and inverse kinematics, joint moves, straight tcp lines and wrist rotations.

The arm is position-controlled like the real UR5: stiff joint servos (ur5.xml) follow a reference that this
module streams once per physics step, with a velocity feed-forward that cancels the servo damping lag
(``ctrl = q_ref + (kv + damping) / kp * qd_ref``). References are smooth (quintic time scaling) and within the
joint speed limit of 180 deg/s (facts §3) and an acceleration limit.

Kinematics run on a private arm-only model (``ur5.xml`` plus the rig's ``tcp`` and camera frames fixed to
``wrist_3_link``), so they never touch the simulation state. :meth:`Arm.ik` uses mink (differential IK with
joint limits, iterated to convergence); straight lines use damped least squares steps on the same model at
knots 20 ms apart, splined in joint space.

Units: rad, rad/s, m, m/s, s. Poses are 4x4 ``world_T_frame`` in base_link.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, overload

import mink
import mujoco
import numpy as np
from scipy.interpolate import CubicSpline
from scipy.spatial.transform import Rotation

from rig.errors import AttemptError, InputError
from rig.frames import T_inv, make_T, mat_to_quat_wxyz, world_T_optical_from_camera
from rig.model import specs
from rig.model.scene import ARM_JOINTS, CAMERA, TCP_SITE, UR5_XML, Scene

MAX_JOINT_SPEED_RAD_S = specs.UR5_MAX_JOINT_SPEED_RAD_S      # UR5 CB3 joint speed limit (facts §3)
DEFAULT_JOINT_SPEED_RAD_S = specs.URSCRIPT_MOVEJ_SPEED_RAD_S  # URScript movej defaults (facts §3)
DEFAULT_JOINT_ACCEL_RAD_S2 = specs.URSCRIPT_MOVEJ_ACCEL_RAD_S2
DEFAULT_LINEAR_ACCEL_M_S2 = specs.URSCRIPT_MOVEL_ACCEL_M_S2   # URScript movel default acceleration
DEFAULT_ANGULAR_SPEED_RAD_S = 1.0             # tool rotation speed during straight lines
DEFAULT_ANGULAR_ACCEL_RAD_S2 = 2.0
IK_POSITION_TOL_M = 1e-3                      # ik() answers only within 1 mm ...
IK_ROTATION_TOL_RAD = math.radians(1.0)       # ... and 1 deg
IK_STALL_CHECK_FROM = 10                      # ik(): a fallback seed is given up after 10 iterations if its
IK_STALL_WINDOW = 5                           # error (m + 0.1 m/rad x rad) fell by less than 10% in the last 5;
IK_STALL_RATIO = 0.9                          # one that converges does so in 4-30, geometrically once near
MAX_LINE_STRETCH = 3.0                        # straight lines: at most 3x (+0.5 s) their Cartesian duration
KNOT_STEPS = 10                               # straight lines: one IK knot per 10 physics steps (20 ms)

# quintic time scaling s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5: peak s' = 15/8, peak |s''| = 10 / sqrt(3)
_QUINTIC_PEAK_VEL = 15.0 / 8.0
_QUINTIC_PEAK_ACC = 10.0 / math.sqrt(3.0)


class MotionError(AttemptError, RuntimeError):
    """A requested motion cannot be executed (unreachable, through a joint limit, or a singularity): the arm
    refuses it, and the attempt that asked for it cannot be run (an invalid episode, named by its phase)."""


def _quintic(tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Quintic time scaling and its derivative d s / d tau, for tau in [0, 1]."""
    t2 = tau * tau
    s = t2 * tau * (10.0 - 15.0 * tau + 6.0 * t2)
    ds = 30.0 * t2 * (1.0 - 2.0 * tau + t2)
    return s, ds


def _duration(distance: float, speed: float, accel: float) -> float:
    """Shortest quintic duration that keeps peak speed and acceleration within limits."""
    if distance <= 0.0:
        return 0.0
    return max(_QUINTIC_PEAK_VEL * distance / speed, math.sqrt(_QUINTIC_PEAK_ACC * distance / accel))


def _trapezoid_timing(distance: float, speed: float, accel: float) -> tuple[float, float]:
    """(duration s, fraction of it spent accelerating) of a trapezoidal velocity profile: constant ``accel`` up
    to ``speed``, cruise, constant deceleration (triangular when ``speed`` is not reached), as URScript's movej
    and MoveIt 1.0's iterative parabolic time parameterization give."""
    if distance <= 0.0:
        return 0.0, 0.5
    t_acc = speed / accel
    if distance >= speed * t_acc:                 # reaches the cruise speed
        duration = distance / speed + t_acc
        return duration, t_acc / duration
    return 2.0 * math.sqrt(distance / accel), 0.5


def _trapezoid(tau: np.ndarray, f: float) -> tuple[np.ndarray, np.ndarray]:
    """Trapezoidal time scaling with acceleration fraction ``f`` (0 < f <= 1/2) and its derivative d s / d tau,
    for tau in [0, 1]: s'' = +-1 / (f (1 - f)) while accelerating and decelerating, s' = 1 / (1 - f) between."""
    k = 1.0 / (f * (1.0 - f))
    rest = 1.0 - tau
    s = np.where(tau < f, 0.5 * k * tau * tau,
                 np.where(tau <= 1.0 - f, (tau - 0.5 * f) / (1.0 - f), 1.0 - 0.5 * k * rest * rest))
    ds = np.where(tau < f, k * tau, np.where(tau <= 1.0 - f, 1.0 / (1.0 - f), k * rest))
    return s, ds


@dataclass(frozen=True)
class JointPath:
    """A joint reference sampled once per physics step: ``q_rad[k]``, ``qd_rad_s[k]`` at ``t_s[k]``."""

    t_s: np.ndarray        # (N,) time from the start of the motion, s
    q_rad: np.ndarray      # (N, 6)
    qd_rad_s: np.ndarray   # (N, 6)

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1]) if len(self.t_s) else 0.0


class Arm:
    """Kinematics and motions of the scene's UR5. Motions step the simulation through ``scene.step``."""

    def __init__(self, scene: Scene):
        self.scene = scene
        m = scene.model
        self._dt = float(m.opt.timestep)
        ids = np.asarray(scene.arm_actuator_ids, dtype=int)
        self._act = slice(int(ids[0]), int(ids[0]) + 6) if np.all(np.diff(ids) == 1) else ids
        kp = m.actuator_gainprm[ids, 0].copy()
        kv = -m.actuator_biasprm[ids, 2].copy()
        damping = m.dof_damping[scene.arm_dof_adr].copy()
        self._feedforward_s = (kv + damping) / kp
        self._build_kinematics()
        self._ik_cfg = mink.Configuration(self._kin_model)
        self._ik_task = mink.FrameTask(TCP_SITE, "site", position_cost=1.0, orientation_cost=0.3,
                                       lm_damping=1e-3)
        self._ik_limits = [mink.ConfigurationLimit(self._kin_model, gain=0.5)]
        jr = self._kin_model.jnt_range
        self.q_min_rad = jr[:, 0].copy()
        self.q_max_rad = jr[:, 1].copy()

    # ------------------------------------------------------------ kinematics
    def _build_kinematics(self) -> None:
        """Arm-only model with the tcp and the camera's optical frame as sites on ``wrist_3_link``."""
        sm, sd = self.scene.model, mujoco.MjData(self.scene.model)
        mujoco.mj_forward(sm, sd)      # cam_xpos / cam_xmat come from mj_camlight
        w3 = sm.body("wrist_3_link").id
        world_T_w3 = make_T(sd.xmat[w3].reshape(3, 3), sd.xpos[w3])
        cam = sm.camera(CAMERA).id
        world_T_tcp = make_T(sd.site_xmat[self.scene.tcp_site_id].reshape(3, 3),
                             sd.site_xpos[self.scene.tcp_site_id])
        world_T_opt = world_T_optical_from_camera(sd.cam_xpos[cam], sd.cam_xmat[cam])
        spec = mujoco.MjSpec.from_file(str(UR5_XML))
        body = spec.body("wrist_3_link")
        for name, T in ((TCP_SITE, T_inv(world_T_w3) @ world_T_tcp),
                        ("camera_optical", T_inv(world_T_w3) @ world_T_opt)):
            body.add_site(name=name, pos=T[:3, 3].tolist(), quat=mat_to_quat_wxyz(T[:3, :3]).tolist())
        self._kin_model = spec.compile()
        self._kin_data = mujoco.MjData(self._kin_model)
        km = self._kin_model
        assert tuple(km.joint(i).name for i in range(km.njnt)) == ARM_JOINTS
        self._kin_sites = {"flange": km.site("flange").id, "tcp": km.site(TCP_SITE).id,
                           "camera": km.site("camera_optical").id}
        self._jacp = np.zeros((3, km.nv))
        self._jacr = np.zeros((3, km.nv))

    def fk(self, q6) -> dict[str, np.ndarray]:
        """World poses at joint angles ``q6`` (rad): ``flange`` (tool0), ``tcp`` and ``camera`` (the wrist
        camera's optical frame: x right, y down, z forward). No simulation state changes."""
        d = self._kin_data
        d.qpos[:] = np.asarray(q6, dtype=float).reshape(6)
        mujoco.mj_kinematics(self._kin_model, d)
        return {k: make_T(d.site_xmat[s].reshape(3, 3), d.site_xpos[s]) for k, s in self._kin_sites.items()}

    def _tcp_error(self, q: np.ndarray, T_target: np.ndarray) -> tuple[np.ndarray, float, float]:
        """World-frame 6-vector (position error, rotation vector) from the tcp at ``q`` to the target.
        Leaves the kinematic data at ``q``."""
        d = self._kin_data
        d.qpos[:] = q
        mujoco.mj_kinematics(self._kin_model, d)
        sid = self._kin_sites["tcp"]
        e_p = T_target[:3, 3] - d.site_xpos[sid]
        e_r = _log_so3(T_target[:3, :3] @ d.site_xmat[sid].reshape(3, 3).T)
        return np.concatenate([e_p, e_r]), math.sqrt(e_p @ e_p), math.sqrt(e_r @ e_r)

    def ik(self, world_T_tcp, q_init=None, max_iter: int = 60) -> np.ndarray | None:
        """Joint angles (rad) putting the tcp at ``world_T_tcp`` within 1 mm and 1 deg, joint limits kept.

        mink differential IK iterated from ``q_init`` (default: the current reference), so the answer is
        the solution nearest to it that the iteration finds; if that fails, from the home pose and a few
        other seeds (each once). Returns None when no seed converges. ``q_init`` is iterated ``max_iter``
        times (it may wander before it converges); a fallback seed that has stopped converging (unreachable
        poses, a joint limit in the way: ``IK_STALL_*``) is given up early, its answer still taken if it is
        within the tolerances.
        """
        T = np.asarray(world_T_tcp, dtype=float)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise InputError(f"world_T_tcp = {T!r}: expected a finite 4x4 transform")
        q0 = self.q_ref() if q_init is None else np.asarray(q_init, dtype=float).reshape(6)
        seeds = [np.clip(q0, self.q_min_rad, self.q_max_rad), self.scene.home_qpos]
        for flip in (np.array([0, 0, 0, 0, 0, np.pi]), np.array([0, 0, 0, np.pi, np.pi, 0]),
                     np.array([np.pi / 2, 0, 0, 0, 0, 0]), np.array([-np.pi / 2, 0, 0, 0, 0, 0])):
            seeds.append(np.clip(self.scene.home_qpos + flip, self.q_min_rad, self.q_max_rad))
        target = mink.SE3.from_matrix(T)
        self._ik_task.set_target(target)
        cfg = self._ik_cfg
        for k, seed in enumerate(seeds):
            if any(np.array_equal(seed, earlier) for earlier in seeds[:k]):
                continue                       # the same iteration again (q_init at home)
            cfg.update(q=seed.copy())
            best: list[float] = []             # the smallest error so far, after each iteration
            for it in range(max_iter):
                _, ep, er = self._tcp_error(cfg.q, T)
                if ep < 1e-5 and er < 1e-4:
                    break
                best.append(min(ep + 0.1 * er, best[-1]) if best else ep + 0.1 * er)
                if k and it >= IK_STALL_CHECK_FROM and best[-1] > IK_STALL_RATIO * best[-1 - IK_STALL_WINDOW]:
                    break
                v = mink.solve_ik(cfg, [self._ik_task], 1.0, "daqp", damping=1e-4, limits=self._ik_limits)
                cfg.integrate_inplace(v, 1.0)
            q = cfg.q.copy()
            _, ep, er = self._tcp_error(q, T)
            if ep <= IK_POSITION_TOL_M and er <= IK_ROTATION_TOL_RAD and self.within_limits(q):
                return q
        return None

    def within_limits(self, q6) -> bool:
        q = np.asarray(q6, dtype=float)
        return bool(np.all(q >= self.q_min_rad - 1e-9) and np.all(q <= self.q_max_rad + 1e-9))

    # ------------------------------------------------------------ state
    def q(self) -> np.ndarray:
        """Measured arm joint angles, rad."""
        return self.scene.data.qpos[self.scene.arm_qpos_adr].copy()

    def q_ref(self) -> np.ndarray:
        """The servo's current position reference (the last commanded pose once a motion has ended)."""
        return self.scene.data.ctrl[self._act].copy()

    # ------------------------------------------------------------ execution
    def _check_target(self, q_target) -> np.ndarray:
        q = np.asarray(q_target, dtype=float)
        if q.shape != (6,) or not np.all(np.isfinite(q)):
            raise InputError(f"joint target {q_target!r}: expected 6 finite angles (rad)")
        bad = np.flatnonzero((q < self.q_min_rad) | (q > self.q_max_rad))
        if bad.size:
            j = int(bad[0])
            raise InputError(f"joint target {ARM_JOINTS[j]} = {q[j]:.4f} rad: outside "
                             f"[{self.q_min_rad[j]:.4f}, {self.q_max_rad[j]:.4f}]")
        return q

    def joint_path(self, q_target, max_speed_rad_s=None, max_accel_rad_s2=None,
                   q_start=None, profile: str = "quintic") -> JointPath:
        """A synchronised joint move from ``q_start`` (default: the current reference): every joint on the same
        time scaling, the one moving furthest within the speed and acceleration limits. ``profile``:
        ``"quintic"`` (smooth, zero acceleration at both ends: the rig's own moves) or ``"trapezoid"``
        (constant acceleration, cruise, constant deceleration: URScript's movej and MoveIt 1.0's
        time-parameterized plans, for the stability test)."""
        q1 = self._check_target(q_target)
        v = DEFAULT_JOINT_SPEED_RAD_S if max_speed_rad_s is None else float(max_speed_rad_s)
        a = DEFAULT_JOINT_ACCEL_RAD_S2 if max_accel_rad_s2 is None else float(max_accel_rad_s2)
        if not (v > 0 and math.isfinite(v)):
            raise InputError(f"max_speed_rad_s = {max_speed_rad_s}: must be positive")
        if not (a > 0 and math.isfinite(a)):
            raise InputError(f"max_accel_rad_s2 = {max_accel_rad_s2}: must be positive")
        if profile not in ("quintic", "trapezoid"):
            raise InputError(f"profile = {profile!r}: expected 'quintic' or 'trapezoid'")
        v = min(v, MAX_JOINT_SPEED_RAD_S)
        q0 = self.q_ref() if q_start is None else np.asarray(q_start, dtype=float)
        delta = q1 - q0
        distance = float(np.max(np.abs(delta)))
        if profile == "trapezoid":
            T, f = _trapezoid_timing(distance, v, a)
        else:
            T = _duration(distance, v, a)
        n = max(1, int(math.ceil(T / self._dt - 1e-9)))
        T = n * self._dt                          # whole steps: the limits are kept (slightly undershot)
        t = np.arange(1, n + 1) * self._dt
        s, ds = _trapezoid(t / T, f) if profile == "trapezoid" else _quintic(t / T)
        return JointPath(t_s=t, q_rad=q0 + np.outer(s, delta), qd_rad_s=np.outer(ds / T, delta))

    @overload
    def execute(self, path: JointPath, settle_s: float = ..., *, track_tcp: Literal[True],
                kinematic: bool = ...) -> np.ndarray: ...

    @overload
    def execute(self, path: JointPath, settle_s: float = ..., track_tcp: Literal[False] = ...,
                kinematic: bool = ...) -> None: ...

    def execute(self, path: JointPath, settle_s: float = 0.05, track_tcp: bool = False,
                kinematic: bool = False) -> np.ndarray | None:
        """Stream a joint path to the servos, one reference per physics step, then hold its last
        pose for ``settle_s``. With ``track_tcp``, returns the measured tcp positions (one per physics step,
        (N, 3)) during the motion.

        ``kinematic``: the arm follows the reference exactly and nothing is simulated (only the clock and the
        kinematics advance): for a motion the caller has checked touches nothing. The arm ends at rest on its
        reference, as a settled servo does."""
        d, scene, act = self.scene.data, self.scene, self._act
        ctrl = path.q_rad + path.qd_rad_s * self._feedforward_s
        tcp = scene.tcp_site_id
        out = np.empty((len(ctrl), 3)) if track_tcp else None
        # a servo reference every physics step: one held for two steps is a staircase whose stairs (9 mrad at the
        # wrist's peak speed) jerk the hand and shake held objects loose (assets/ur5_robotiq/README.md)
        for k in range(len(ctrl)):
            d.ctrl[act] = ctrl[k]
            if kinematic:
                scene.advance_kinematic(1, path.q_rad[k], path.qd_rad_s[k])
            else:
                scene.step()
            if out is not None:
                out[k] = d.site_xpos[tcp]
        if len(ctrl):
            d.ctrl[act] = path.q_rad[-1]
            if kinematic:
                d.qvel[scene.arm_dof_adr] = 0.0
        self.wait(settle_s, kinematic=kinematic)
        if kinematic:
            mujoco.mj_forward(scene.model, d)     # every derived quantity (cameras, sites, contacts) up to date
        return out

    def wait(self, duration_s: float, chunk_steps: int = 4, kinematic: bool = False) -> None:
        """Hold the current reference for ``duration_s`` (steps in chunks so step hooks run often; with
        ``kinematic``, the clock advances with the arm held on its reference and nothing simulated)."""
        n = int(round(max(0.0, duration_s) / self._dt))
        q = self.q_ref()
        zero = np.zeros(6)
        while n > 0:
            k = min(chunk_steps, n)
            if kinematic:
                self.scene.advance_kinematic(k, q, zero)
            else:
                self.scene.step(k)
            n -= k

    def move_joints(self, q_target, max_speed_rad_s=None, settle_s: float = 0.05,
                    max_accel_rad_s2=None, kinematic: bool = False, profile: str = "quintic") -> None:
        """Joint move to ``q_target`` (rad) within the speed limit (default URScript's 1.05 rad/s, at most
        180 deg/s) and acceleration limit (default 1.4 rad/s^2) on the time scaling ``profile`` (see
        :meth:`joint_path`), then settle (``kinematic``: see :meth:`execute`)."""
        self.execute(self.joint_path(q_target, max_speed_rad_s, max_accel_rad_s2, profile=profile), settle_s,
                     kinematic=kinematic)

    def rotate_joint(self, joint_name: str, delta_rad: float, speed_rad_s: float,
                     settle_s: float = 0.05, max_accel_rad_s2=None, profile: str = "quintic") -> None:
        """Turn one joint by ``delta_rad`` from the current reference at peak speed ``speed_rad_s``."""
        if joint_name not in ARM_JOINTS:
            raise InputError(f"joint {joint_name!r}: not one of {', '.join(ARM_JOINTS)}")
        q = self.q_ref()
        q[ARM_JOINTS.index(joint_name)] += float(delta_rad)
        self.move_joints(q, max_speed_rad_s=speed_rad_s, settle_s=settle_s, max_accel_rad_s2=max_accel_rad_s2,
                         profile=profile)

    # ------------------------------------------------------------ straight lines
    def plan_linear(self, world_T_tcp_target, speed_m_s: float = 0.1, q_start=None,
                    accel_m_s2: float = DEFAULT_LINEAR_ACCEL_M_S2) -> JointPath | None:
        """Joint path moving the tcp on a straight line (orientation slerped) to the target, or None when the
        line leaves the reachable set, crosses a joint limit or a singularity (IK error > 1 mm / 1 deg), or
        passes so near one that the joint speed limit would stretch it beyond ``MAX_LINE_STRETCH`` times its
        Cartesian duration."""
        T1 = np.asarray(world_T_tcp_target, dtype=float)
        if T1.shape != (4, 4) or not np.all(np.isfinite(T1)):
            raise InputError(f"world_T_tcp_target = {T1!r}: expected a finite 4x4 transform")
        if not (speed_m_s > 0 and math.isfinite(speed_m_s)):
            raise InputError(f"speed_m_s = {speed_m_s}: must be positive")
        q0 = self.q_ref() if q_start is None else np.asarray(q_start, dtype=float).reshape(6)
        T0 = self.fk(q0)["tcp"]
        dist = float(np.linalg.norm(T1[:3, 3] - T0[:3, 3]))
        rot = Rotation.from_matrix(T0[:3, :3].T @ T1[:3, :3]).as_rotvec()   # in the start tcp frame
        angle = float(np.linalg.norm(rot))
        T = max(_duration(dist, speed_m_s, accel_m_s2),
                _duration(angle, DEFAULT_ANGULAR_SPEED_RAD_S, DEFAULT_ANGULAR_ACCEL_RAD_S2), self._dt)
        # a line that only the joint speed limit can stretch to many times its Cartesian duration passes near
        # a singularity (the wrist spins): not followable, as the real controller would refuse it
        T_max = MAX_LINE_STRETCH * T + 0.5
        for _ in range(4):
            if T > T_max:
                return None
            path = self._line_path(q0, T0, T1, rot, T)
            if path is None:
                return None
            peak = float(np.max(np.abs(path.qd_rad_s)))
            if peak <= MAX_JOINT_SPEED_RAD_S:
                return path
            T *= 1.05 * peak / MAX_JOINT_SPEED_RAD_S
        return None

    def _line_path(self, q0, T0, T1, rot, T: float) -> JointPath | None:
        n_steps = max(1, int(math.ceil(T / self._dt - 1e-9)))
        T = n_steps * self._dt
        n_knots = max(2, int(math.ceil(n_steps / KNOT_STEPS)) + 1)
        t_k = np.linspace(0.0, T, n_knots)
        s, _ = _quintic(t_k / T)
        q = q0.copy()
        qs = np.empty((n_knots, 6))
        qs[0] = q0
        R0 = T0[:3, :3]
        R_k = R0 @ Rotation.from_rotvec(s[:, None] * rot).as_matrix()          # (n_knots, 3, 3)
        p_k = T0[:3, 3] + s[:, None] * (T1[:3, 3] - T0[:3, 3])
        Tj = np.eye(4)
        for j in range(1, n_knots):
            Tj[:3, :3] = R_k[j]
            Tj[:3, 3] = p_k[j]
            q = self._dls(q, Tj)
            if q is None:
                return None
            qs[j] = q
        spline = CubicSpline(t_k, qs, axis=0, bc_type="clamped")
        t = np.arange(1, n_steps + 1) * self._dt
        return JointPath(t_s=t, q_rad=spline(t), qd_rad_s=spline(t, 1))

    def _dls(self, q: np.ndarray, T_target: np.ndarray, iters: int = 6) -> np.ndarray | None:
        """Damped least-squares steps from ``q`` to the target; None if it ends outside 1 mm / 1 deg or the
        joint limits."""
        m, d = self._kin_model, self._kin_data
        sid = self._kin_sites["tcp"]
        q = q.copy()
        lam2 = 1e-6
        for _ in range(iters):
            e, ep, er = self._tcp_error(q, T_target)     # leaves d at q (mj_kinematics)
            if ep < 1e-6 and er < 1e-5:
                break
            mujoco.mj_comPos(m, d)
            mujoco.mj_jacSite(m, d, self._jacp, self._jacr, sid)
            J = np.vstack([self._jacp, self._jacr])
            q = q + J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(6), e)
        _, ep, er = self._tcp_error(q, T_target)
        if ep > IK_POSITION_TOL_M or er > IK_ROTATION_TOL_RAD or not self.within_limits(q):
            return None
        return q

    def move_linear(self, world_T_tcp_target, speed_m_s: float = 0.1, settle_s: float = 0.05,
                    accel_m_s2: float = DEFAULT_LINEAR_ACCEL_M_S2, path: JointPath | None = None) -> float:
        """Move the tcp on a straight line to ``world_T_tcp_target`` at peak speed ``speed_m_s``.

        Returns the largest distance (m) of the measured tcp from the planned segment during the motion and
        the settle. Raises MotionError (before moving) when the line cannot be followed. ``path``: the same
        line already planned by :meth:`plan_linear` from the current reference, used instead of planning again.
        """
        q0 = self.q_ref()
        p0 = self.fk(q0)["tcp"][:3, 3]
        if path is None:
            path = self.plan_linear(world_T_tcp_target, speed_m_s, q_start=q0, accel_m_s2=accel_m_s2)
        if path is None:
            raise MotionError("straight tcp line to the target is not reachable within the joint limits")
        track = self.execute(path, settle_s=0.0, track_tcp=True)
        n_settle = int(round(settle_s / self._dt))
        tcp = self.scene.tcp_site_id
        settled = []
        for _ in range(n_settle):
            self.scene.step()
            settled.append(self.scene.data.site_xpos[tcp].copy())
        tail = np.array(settled).reshape(-1, 3)
        pts = np.vstack([track, tail]) if len(tail) else track
        return float(np.max(_distance_to_segment(pts, p0, np.asarray(world_T_tcp_target)[:3, 3])))


def _log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vector (axis x angle, rad) of a rotation matrix; numpy only, for the IK inner loops."""
    c = max(-1.0, min(1.0, (R[0, 0] + R[1, 1] + R[2, 2] - 1.0) * 0.5))
    w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    angle = math.acos(c)
    if angle < 1e-7:
        return 0.5 * w
    if angle > math.pi - 1e-4:
        return Rotation.from_matrix(R).as_rotvec()
    return w * (angle / (2.0 * math.sin(angle)))


def _distance_to_segment(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (m) of each point in ``p`` (N, 3) from the segment a-b."""
    ab = b - a
    L2 = float(ab @ ab)
    if L2 < 1e-18:
        return np.linalg.norm(p - a, axis=1)
    t = np.clip((p - a) @ ab / L2, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)
