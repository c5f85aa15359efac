"""What the phases of one episode share: the rig built once per object, the episode's inputs, its random
generators, its record and what each phase has produced so far.

Data flows one way: :class:`EpisodeSpec` (inputs) -> phases (each reads the context and returns a typed
result, which the runner stores on the context) -> :class:`rig.episode.record.EpisodeRecord` and the episode
file. Every random draw of an episode comes from a generator spawned from ``spec.seed``, one per draw site
(:data:`DRAW_SITES`), so a change in one step's number of draws does not shift another's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TypeVar, overload

import mujoco
import numpy as np

from rig.config import Config
from rig.episode.phase import PhaseResult
from rig.episode.record import Draws, EpisodeRecord
from rig.episode.recorder import Recorder
from rig.episode.scan_poses import scan_poses_for
from rig.errors import AttemptError
from rig.model.calibration import apply_kinematic_errors, draw_calibration
from rig.model.objects import catalog, load_object
from rig.model.scene import build_scene
from rig.robot.arm import Arm
from rig.robot.clearance import ClearanceChecker
from rig.robot.contact import pad_friction
from rig.robot.gripper import Gripper
from rig.robot.planning import GraspPlanner
from rig.sensing.camera import DepthCamera
from rig.sensing.pinhole import Intrinsics

if TYPE_CHECKING:       # (the grip monitor imports the labels, which import this module)
    from rig.episode.grip import GripMonitor

DRAW_SITES = ("place", "camera", "cloud", "candidates", "select", "gripper")

R = TypeVar("R", bound=PhaseResult)


class EpisodeInvalid(AttemptError):
    """The episode cannot be labelled; the message is the reason recorded in ``invalid`` (as it is). ``partial``:
    what the failing phase got before it gave up: its record fields and draws go into the record, and its line,
    unless empty, is logged before the reason (:class:`rig.episode.phase.Unfinished`: fields only)."""

    def __init__(self, reason: str, partial: PhaseResult | None = None):
        super().__init__(reason)
        self.partial = partial


@dataclass(frozen=True)
class EpisodeSpec:
    """The inputs of one episode (what ``replay`` needs to run it again).

    ``grasp_world_T`` (base_link) or ``grasp_object_T`` (object frame after placement): a given grasp
    (4x4, tcp frame) executed instead of a sampled one. ``force_n``: the grip force, None = the configured.
    ``placed_world_T_object``: a given rest pose (4x4, base_link) the object is set down in and left to
    settle, instead of a drawn placement (the physics studies re-run recorded grasps on their recorded
    placements; the placement's generator is then not drawn from).
    """

    attempt: int
    placement: str
    scan_index: int
    seed: int
    success_ratio_before: float
    grasp_world_T: np.ndarray | None = None
    grasp_object_T: np.ndarray | None = None
    force_n: float | None = None
    placed_world_T_object: np.ndarray | None = None

    @property
    def given_grasp(self) -> bool:
        return self.grasp_world_T is not None or self.grasp_object_T is not None


def draw_generators(seed: int) -> dict[str, np.random.Generator]:
    """One generator per draw site, spawned from the episode seed."""
    children = np.random.SeedSequence(int(seed)).spawn(len(DRAW_SITES))
    return {name: np.random.default_rng(s) for name, s in zip(DRAW_SITES, children)}


class Rig:
    """The simulated rig with one object: model, arm, gripper, camera, scan poses and planner, built once and
    reset per episode.

    ``calibration_seed`` (the campaign seed; 0 for a lone trial) draws what this rig gets wrong for all its
    episodes (:mod:`rig.model.calibration`): the hand-eye calibration error the perception uses, the arm's
    kinematic error built into the physics model, the camera's disparity bias. The pads' sliding friction is
    set for the object's material (:mod:`rig.robot.contact`).
    """

    def __init__(self, config: Config, object_name: str, calibration_seed: int = 0):
        self.config = config
        self.obj = load_object(object_name)
        self.object_id = int(next(r["id"] for r in catalog() if r["name"] == object_name))
        self.scene = build_scene(config, self.obj)
        # everything the robot computes (IK, the scan poses, the planner) uses the nominal arm: built first,
        # from the model before the calibration's errors go into it
        self.arm = Arm(self.scene)
        self.gripper = Gripper(self.scene)
        self.camera = DepthCamera(self.scene.model, "wrist_camera", config.camera)
        self.intr = Intrinsics.from_config(config.camera)
        self.scene.reset()
        # the scan poses depend on the nominal robot and the camera only: found once per process
        self.scan_poses = scan_poses_for(config.camera, self.scene, self.arm)
        self.planner = GraspPlanner(self.scene, self.arm, config)
        # the true rig: the arm's kinematic errors into the physics model, the pads' friction for the material
        self.calibration = draw_calibration(calibration_seed, config.errors)
        apply_kinematic_errors(self.scene.model, self.calibration)
        # the truth, for motions played back without physics: the true arm (a copy of the physics model made
        # after its errors went in) and the true object, with a wider margin
        sc = self.scene
        self.free_space = ClearanceChecker(sc.model, sc.arm_qpos_adr, sc.data, sc.object_body_id,
                                           margin_m=config.physics.free_move_margin_m)
        self.material = getattr(self.obj, "material", "pp")
        self.pad_mu = pad_friction(self.material, config)
        self.scene.model.geom_friction[list(self.scene.pad_geom_ids), 0] = self.pad_mu
        self.scene.reset()
        m = self.scene.model
        self.body_names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, i) or f"body_{i}"
                           for i in range(m.nbody)]

    def reset(self) -> None:
        """The start of an episode: the model reset (arm at home, gripper open, object at its rest pose) and the
        planner knowing nothing of the object."""
        self.scene.reset()
        self.planner.perceive(None)

    def believed_world_T_optical(self, q6: np.ndarray) -> np.ndarray:
        """Where the robot believes its camera's optical frame is at joint angles ``q6`` (measured): the
        nominal forward kinematics and the hand-eye calibration, errors included."""
        return self.arm.fk(q6)["camera"] @ self.calibration.optical_T_believed

    def close(self) -> None:
        """Free the camera's GL context (a worker moving on to the next object)."""
        self.camera.close()


@dataclass
class EpisodeContext:
    """One episode in progress. Phases read the rig, the inputs and earlier results and return their own result
    (stored here under the phase's name by the runner, looked up by its type); the runner writes the record
    fields and draws each result gives into ``record`` and ``errors``."""

    rig: Rig
    spec: EpisodeSpec
    force_n: float
    rngs: dict[str, np.random.Generator]
    record: EpisodeRecord
    recorder: Recorder
    grip: GripMonitor                  # samples the grip from the start of the close (the runner makes it)
    results: dict[str, PhaseResult] = field(default_factory=dict)
    errors: Draws = field(default_factory=lambda: Draws())   # the phases' draws so far (written by the runner)

    @property
    def config(self) -> Config:
        return self.rig.config

    @overload
    def result(self, kind: type[R]) -> R: ...

    @overload
    def result(self, kind: str) -> PhaseResult: ...

    def result(self, kind: type[R] | str) -> R | PhaseResult:
        """The result of an earlier phase, by its type (``ctx.result(ScanResult)``; or by the phase's name);
        KeyError if that phase has not run."""
        if isinstance(kind, str):
            return self.results[kind]
        found = self.find(kind)
        if found is None:
            raise KeyError(kind.__name__)
        return found

    def find(self, kind: type[R]) -> R | None:
        """The result of type ``kind``, None if no phase has given one."""
        return next((r for r in self.results.values() if isinstance(r, kind)), None)
