"""The simulated rig: UR5 + FT-300 + Robotiq 2F-85 + wrist D435 on a table, composed with ``mujoco.MjSpec``.

Frames (see the README): world = the robot's ROS ``base_link`` (z up); the table top is the plane z = 0; the arm base
stands on the table at the origin; the workspace is x in [-0.7, -0.3], y in [-0.25, 0.25] (facts §2). Named
handles are collected once in :class:`Scene`; the model is built once and reset per episode (facts §7).

Composition: ``ur5.xml`` (arm, sites ``base`` and ``flange``) <- ``rig.xml`` (FT-300 spacer, D435 with camera
``wrist_camera``, and ``2f85.xml`` with the ``tcp`` site and pads ``left_pad``/``right_pad``) attached at the
``flange`` site. ``MjSpec.attach`` keeps the parent's ``<option>``, so the physics options are set here on the
composed model from :class:`rig.config.PhysicsConfig`.

Quaternions in this module are MuJoCo order w x y z.
"""

from __future__ import annotations

import contextlib
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import mujoco
import numpy as np

from rig.config import Config, PhysicsConfig
from rig.frames import T_inv, make_T, mat_to_quat_wxyz, world_T_optical_from_camera
from rig.model.objects import OBJECT_BODY, OBJECT_JOINT, ObjectModel, attach_object
from rig.sensing.pinhole import apply_intrinsics

ASSET_DIR = Path(__file__).resolve().parents[2] / "assets" / "ur5_robotiq"
UR5_XML = ASSET_DIR / "ur5.xml"
GRIPPER_XML = ASSET_DIR / "2f85.xml"
RIG_XML = ASSET_DIR / "rig.xml"

ARM_JOINTS: tuple[str, ...] = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
                               "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
ARM_ACTUATORS: tuple[str, ...] = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
GRIPPER_ACTUATOR = "fingers"
GRIPPER_TENDON = "fingers_gap"
GRIPPER_JOINTS: tuple[str, ...] = tuple(f"{side}_{link}_joint" for side in ("left", "right")
                                       for link in ("driver", "coupler", "spring_link", "follower"))
#: The pads: one body per finger whose geoms (coplanar tiles of the silicone face) are its contact surfaces.
PAD_BODIES: tuple[str, str] = ("left_pad", "right_pad")
#: Each finger's links, palm to tip (the bodies whose contacts with an object hold it from that side).
_FINGER_LINKS = ("driver", "coupler", "spring_link", "follower", "pad")
FINGER_BODIES: tuple[tuple[str, ...], tuple[str, ...]] = (tuple(f"left_{link}" for link in _FINGER_LINKS),
                                                          tuple(f"right_{link}" for link in _FINGER_LINKS))
TCP_SITE, FLANGE_SITE, BASE_SITE = "tcp", "flange", "base"
CAMERA = "wrist_camera"
TABLE_GEOM = "table"

HOME_KEY = "home"   # the keyframe of ur5.xml holding the safe home pose (arm qpos and servo references)

# Where an attached object rests after reset (bottom centre, world frame): the workspace centre (facts §2).
OBJECT_DEFAULT_POS_M = (-0.5, 0.0, 0.0)

# Table slab (top at z = 0) under the arm base and the whole workspace, and the floor below it.
TABLE_HALF_SIZE_M = (0.60, 0.55, 0.02)
TABLE_CENTRE_XY_M = (-0.35, 0.0)          # covers x in [-0.95, 0.25], y in [-0.55, 0.55]
FLOOR_Z_M = -0.75

_INTEGRATORS = {"euler": mujoco.mjtIntegrator.mjINT_EULER, "rk4": mujoco.mjtIntegrator.mjINT_RK4,
                "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
                "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST}
_CONES = {"elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC, "pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL}


@contextlib.contextmanager
def quiet_mujoco() -> Iterator[list[str]]:
    """Collect MuJoCo's compile-time warnings instead of printing them (and writing MUJOCO_LOG.TXT).

    Attaching the tool stack with an empty prefix (so that names stay ``tcp``, ``left_pad``, ...) makes
    MuJoCo warn that the model may not save to XML correctly; the rig never saves the composed model.
    """
    msgs: list[str] = []
    old = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(msgs.append)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)
            yield msgs
    finally:
        mujoco.set_mju_user_warning(old)


def apply_physics(spec: mujoco.MjSpec, physics: PhysicsConfig) -> None:
    """Set the composed model's physics options (reasons: assets/ur5_robotiq/README.md, "Physics options")."""
    opt = spec.option
    opt.timestep = physics.timestep_s
    opt.integrator = _INTEGRATORS[physics.integrator]
    opt.cone = _CONES[physics.cone]
    opt.impratio = physics.impratio
    opt.noslip_iterations = physics.noslip_iterations
    opt.iterations = physics.solver_iterations
    opt.tolerance = physics.solver_tolerance


def robot_spec() -> mujoco.MjSpec:
    """The UR5 with the tool stack (FT-300, 2F-85, D435) attached at its flange, no table, no options set."""
    with quiet_mujoco():
        arm = mujoco.MjSpec.from_file(str(UR5_XML))
        tool = mujoco.MjSpec.from_file(str(RIG_XML))
        _copy_option(arm, tool)
        arm.attach(tool, site=arm.site(FLANGE_SITE), prefix="")
    return arm


def _copy_option(parent: mujoco.MjSpec, child: mujoco.MjSpec) -> None:
    """Give the child the parent's options so that attaching reports no option conflict (parent's win)."""
    for name in ("timestep", "integrator", "cone", "impratio", "noslip_iterations", "iterations"):
        setattr(child.option, name, getattr(parent.option, name))


def _add_environment(spec: mujoco.MjSpec, config: Config) -> None:
    """Table (top at z = 0), floor, lights and render settings."""
    spec.add_texture(name="floor_grid", type=mujoco.mjtTexture.mjTEXTURE_2D,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER, width=256, height=256,
                     rgb1=[0.42, 0.44, 0.47], rgb2=[0.36, 0.38, 0.41])
    spec.add_material(name="floor_mat", textures=["", "floor_grid"], texrepeat=[8, 8], reflectance=0.05)
    spec.add_material(name="table_mat", rgba=[0.70, 0.66, 0.58, 1.0], specular=0.1, shininess=0.2)
    spec.add_material(name="leg_mat", rgba=[0.25, 0.25, 0.27, 1.0])
    wb = spec.worldbody
    hx, hy, hz = TABLE_HALF_SIZE_M
    cx, cy = TABLE_CENTRE_XY_M
    table = wb.add_geom(name=TABLE_GEOM, type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, hz],
                        pos=[cx, cy, -hz], material="table_mat")
    table.friction = [0.6, 0.005, 0.0001]
    table.condim = 3
    leg_h = (-FLOOR_Z_M - 2 * hz) / 2
    for sx in (-1, 1):
        for sy in (-1, 1):
            leg = wb.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.025, 0.025, leg_h],
                              pos=[cx + sx * (hx - 0.05), cy + sy * (hy - 0.05), -2 * hz - leg_h],
                              material="leg_mat")
            leg.contype = 0
            leg.conaffinity = 0
            leg.group = 2
    floor = wb.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05],
                        pos=[0, 0, FLOOR_Z_M], material="floor_mat")
    floor.condim = 3
    # the arm base stands on the table: that contact is the mount, not a collision
    spec.add_exclude(bodyname1="world", bodyname2="base_link")

    key = wb.add_light(name="key_light", type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                       pos=[-0.3, -0.6, 2.0], dir=[0.15, 0.3, -1.0])
    # Lighting of a lit room (the wrist camera renders in linear light, rig.sensing.camera): a horizontal surface
    # takes about 0.95 of its colour, a vertical one about 0.45 in linear light (0.73 in sRGB): most of a room's
    # light is indirect (the ambient term), the rest from above.
    key.diffuse = [0.32, 0.32, 0.32]
    key.specular = [0.2, 0.2, 0.2]
    key.castshadow = True
    for name, pos in (("fill_left", [-0.6, 0.8, 1.2]), ("fill_right", [-0.6, -0.8, 1.2])):
        fill = wb.add_light(name=name, type=mujoco.mjtLightType.mjLIGHT_SPOT, pos=pos,
                            dir=[0.1, -0.6 * np.sign(pos[1]), -1.0])
        fill.diffuse = [0.08, 0.08, 0.08]
        fill.specular = [0.05, 0.05, 0.05]
        fill.cutoff = 70
        fill.castshadow = False
    spec.visual.headlight.ambient = [0.4, 0.4, 0.4]
    spec.visual.headlight.diffuse = [0.12, 0.12, 0.12]
    spec.visual.headlight.specular = [0.0, 0.0, 0.0]
    g = spec.visual.global_
    g.offwidth = max(int(g.offwidth), int(config.camera.width_px), 640)
    g.offheight = max(int(g.offheight), int(config.camera.height_px), 480)
    spec.visual.quality.shadowsize = 2048
    spec.visual.map.znear = 0.005


def build_spec(config: Config, obj: ObjectModel | None = None,
               customize: Callable[[mujoco.MjSpec], None] | None = None) -> mujoco.MjSpec:
    """The scene's spec, before compiling: robot, table, lights, optional object, physics options.

    ``customize(spec)`` runs last (before the camera intrinsics): tests use it to add fixtures.
    """
    spec = robot_spec()
    spec.modelname = "supermarket6dof_rig"
    _add_environment(spec, config)
    if obj is not None:
        attach_object(spec, obj, pos=OBJECT_DEFAULT_POS_M)
    apply_physics(spec, config.physics)
    if customize is not None:
        customize(spec)
    apply_intrinsics(spec.camera(CAMERA), config.camera)
    return spec


@dataclass
class Scene:
    """A compiled rig with named handles. Build with :func:`build_scene`.

    ``home_qpos``: the arm's home pose (rad), from the ``home`` keyframe of ``ur5.xml``.
    ``step_hooks``: callables run once with ``(scene,)`` after every :meth:`step` call (recorders, checks).
    ``physics_wall_s``: wall time spent inside ``mj_step`` since the build (take differences per episode).
    """

    model: mujoco.MjModel
    data: mujoco.MjData
    config: Config
    arm_joint_names: tuple[str, ...]
    arm_qpos_adr: np.ndarray
    arm_dof_adr: np.ndarray
    arm_actuator_ids: np.ndarray
    gripper_actuator_id: int
    tcp_site_id: int
    flange_site_id: int
    base_site_id: int
    camera_id: int
    object_body_id: int | None
    object_qpos_adr: int | None
    home_qpos: np.ndarray
    gripper_tendon_id: int = -1
    pad_body_ids: tuple[int, int] = (-1, -1)
    pad_geom_ids: tuple[int, ...] = ()        # every pad tile, left then right
    table_geom_id: int = -1
    object_dof_adr: int | None = None
    physics_wall_s: float = 0.0
    step_hooks: list = field(default_factory=list)

    # ---------------------------------------------------------------- state
    def reset(self, arm_qpos=None) -> None:
        """Reset: ``mj_resetData``, arm at home (or ``arm_qpos``, rad), servo targets = that pose, gripper
        open at the configured force and speed, object at its default rest pose; then ``mj_forward``."""
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        q = self.home_qpos if arm_qpos is None else np.asarray(arm_qpos, dtype=float).reshape(6)
        d.qpos[self.arm_qpos_adr] = q
        d.ctrl[self.arm_actuator_ids] = q
        d.ctrl[self.gripper_actuator_id] = 0.0
        force_n = float(self.config.gripper.force_n)
        m.actuator_forcerange[self.gripper_actuator_id] = (-force_n, force_n)
        m.tendon_damping[self.gripper_tendon_id] = force_n / (self.config.gripper.speed_mm_s / 1000.0)
        mujoco.mj_forward(m, d)

    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` physics steps (timed into ``physics_wall_s``), then run each step hook once."""
        t0 = time.perf_counter()
        mujoco.mj_step(self.model, self.data, nstep)
        self.physics_wall_s += time.perf_counter() - t0
        for hook in self.step_hooks:
            hook(self)

    @contextlib.contextmanager
    def timestep(self, timestep_s: float) -> Iterator[None]:
        """Step at ``timestep_s`` (s) inside the block (a phase that needs a finer step), then at the
        model's step again. Code that counts steps reads ``model.opt.timestep`` when it starts."""
        old = float(self.model.opt.timestep)
        self.model.opt.timestep = float(timestep_s)
        try:
            yield
        finally:
            self.model.opt.timestep = old

    def advance_kinematic(self, nstep: int, arm_q: np.ndarray, arm_qd: np.ndarray) -> None:
        """Advance the clock by ``nstep`` steps with the arm *placed* at ``arm_q`` (rad, velocities ``arm_qd``)
        instead of simulated: for motions the rig has checked touch nothing (rig.robot.moves.move_via).
        Every other joint keeps its state; the kinematics are updated for the step hooks (the recorder)."""
        d = self.data
        d.qpos[self.arm_qpos_adr] = arm_q
        d.qvel[self.arm_dof_adr] = arm_qd
        d.time += nstep * self.model.opt.timestep
        mujoco.mj_kinematics(self.model, d)
        for hook in self.step_hooks:
            hook(self)

    # ---------------------------------------------------------------- frames
    def world_T_site(self, site_id: int) -> np.ndarray:
        """4x4 pose of a site in the world (base_link) frame, from the current data."""
        d = self.data
        return make_T(d.site_xmat[site_id].reshape(3, 3), d.site_xpos[site_id])

    def world_T_tcp(self) -> np.ndarray:
        return self.world_T_site(self.tcp_site_id)

    def world_T_camera_optical(self) -> np.ndarray:
        """Optical frame of ``wrist_camera`` (x right, y down, looking along +z) in the world."""
        d = self.data
        return world_T_optical_from_camera(d.cam_xpos[self.camera_id], d.cam_xmat[self.camera_id])

    def tcp_T_camera_optical(self) -> np.ndarray:
        """The hand-eye transform: the camera's optical frame in the tcp frame (constant, rigid mount)."""
        return T_inv(self.world_T_tcp()) @ self.world_T_camera_optical()

    # ---------------------------------------------------------------- object
    def set_object_pose(self, world_T_object) -> None:
        """Put the object's frame (bottom centre, z up) at ``world_T_object`` (4x4), at rest."""
        if self.object_qpos_adr is None or self.object_dof_adr is None:
            raise RuntimeError("this scene has no object")
        T = np.asarray(world_T_object, dtype=float)
        a = self.object_qpos_adr
        self.data.qpos[a:a + 3] = T[:3, 3]
        self.data.qpos[a + 3:a + 7] = mat_to_quat_wxyz(T[:3, :3])
        self.data.qvel[self.object_dof_adr:self.object_dof_adr + 6] = 0.0
        mujoco.mj_forward(self.model, self.data)

    def world_T_object(self) -> np.ndarray:
        if self.object_body_id is None:
            raise RuntimeError("this scene has no object")
        d, b = self.data, self.object_body_id
        return make_T(d.xmat[b].reshape(3, 3), d.xpos[b])


def build_scene(config: Config, obj: ObjectModel | None = None,
                customize: Callable[[mujoco.MjSpec], None] | None = None) -> Scene:
    """Compile the rig (and ``obj``, if given) and return a :class:`Scene` reset to the home pose."""
    spec = build_spec(config, obj, customize)
    with quiet_mujoco():
        model = spec.compile()
    scene = scene_from_model(model, config)
    # pad contact friction from the configuration (the pads have contact priority: theirs governs)
    model.geom_friction[list(scene.pad_geom_ids), 0] = config.gripper.pad_friction
    return scene


def scene_from_model(model: mujoco.MjModel, config: Config) -> Scene:
    """Wrap a compiled rig model (from :func:`build_spec`) into a :class:`Scene`, reset to home."""
    data = mujoco.MjData(model)
    jids = [model.joint(n).id for n in ARM_JOINTS]
    obj_body = obj_qadr = obj_dadr = None
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, OBJECT_BODY) >= 0:
        obj_body = model.body(OBJECT_BODY).id
        j = model.joint(OBJECT_JOINT).id
        obj_qadr, obj_dadr = int(model.jnt_qposadr[j]), int(model.jnt_dofadr[j])
    qpos_adr = np.array([model.jnt_qposadr[j] for j in jids], dtype=int)
    pad_bodies = (int(model.body(PAD_BODIES[0]).id), int(model.body(PAD_BODIES[1]).id))
    scene = Scene(
        model=model, data=data, config=config,
        arm_joint_names=ARM_JOINTS,
        arm_qpos_adr=qpos_adr,
        arm_dof_adr=np.array([model.jnt_dofadr[j] for j in jids], dtype=int),
        arm_actuator_ids=np.array([model.actuator(n).id for n in ARM_ACTUATORS], dtype=int),
        gripper_actuator_id=int(model.actuator(GRIPPER_ACTUATOR).id),
        tcp_site_id=int(model.site(TCP_SITE).id),
        flange_site_id=int(model.site(FLANGE_SITE).id),
        base_site_id=int(model.site(BASE_SITE).id),
        camera_id=int(model.camera(CAMERA).id),
        object_body_id=obj_body, object_qpos_adr=obj_qadr, object_dof_adr=obj_dadr,
        home_qpos=model.key_qpos[model.key(HOME_KEY).id][qpos_adr].copy(),
        gripper_tendon_id=int(model.tendon(GRIPPER_TENDON).id),
        pad_body_ids=pad_bodies,
        pad_geom_ids=tuple(g for b in pad_bodies for g in range(model.ngeom)
                           if model.geom_bodyid[g] == b and model.geom_contype[g] | model.geom_conaffinity[g]),
        table_geom_id=int(model.geom(TABLE_GEOM).id),
    )
    scene.reset()
    return scene
