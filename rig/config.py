"""The rig's configuration: the protocol's numbers, physics, camera, gripper, cloud and candidate settings.

Every number cites its source (``docs/facts.md`` = the project's fact sheet of public numbers; section given as
``§1`` .. ``§7``). A configuration is a tree of frozen dataclasses, loaded from TOML and validated field by
field: an unknown key, a wrong type or an out-of-range value raises :class:`rig.errors.InputError` naming the
offending key (``camera.fx_px = -3``), which the command line prints as one ``error:`` line (exit 2).

Units are in the field names (``_m``, ``_s``, ``_n``, ``_deg``, ``_px``, ``_mm_s``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import stat
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import tomli_w

from rig.errors import InputError
from rig.model import specs


def _f(default: Any, lo: float | None = None, hi: float | None = None, choices: tuple | None = None,
       doc: str = "", kind: type | None = None) -> Any:
    """A config field with its admissible range (inclusive) or choices, and a one-line doc. ``kind``: its type
    when the default (None: filled in after construction) does not say it."""
    return field(default=default, metadata={"lo": lo, "hi": hi, "choices": choices, "doc": doc, "kind": kind})


# Real rig: Robotiq force request 150 of 255 (§4), on the assumed linear map of 0..255 onto 20..235 N.
REAL_RIG_FORCE_N = specs.force_for_register(specs.REAL_RIG_FORCE_REGISTER)


@dataclass(frozen=True)
class PhysicsConfig:
    """MuJoCo options for grasping (reasons in assets/ur5_robotiq/README.md, "Physics options")."""

    timestep_s: float = _f(0.002, 0.0002, 0.005, doc="2 ms: the labels agree with half the step and with twice the"
                                                       " solver effort (docs/physics.md, the convergence study)")
    integrator: str = _f("implicitfast", choices=("implicitfast", "implicit", "euler", "rk4"),
                         doc="implicit damping of the stiff joint servos")
    cone: str = _f("elliptic", choices=("elliptic", "pyramidal"), doc="elliptic: less creep (§4, §7)")
    impratio: float = _f(100.0, 1.0, 1000.0, doc="friction-to-normal impedance ratio: at 100 a held object no longer"
                                                  " creeps in torsion under loads far below its friction capacity"
                                                  " (at 10 it turned 30 deg in a 100 N pinch; docs/physics.md)")
    noslip_iterations: int = _f(0, 0, 50, doc="post-solve no-slip pass: off, because the flat pads' contacts hold"
                                               " without creep (0.2 mm of elastic give) and the pass made labels"
                                               " depend on the step (docs/physics.md)")
    solver_iterations: int = _f(50, 5, 1000, doc="main solver iterations (at most; it stops at solver_tolerance)")
    solver_tolerance: float = _f(1e-8, 1e-14, 1e-3, doc="main solver tolerance (MuJoCo's default)")
    close_timestep_s: float = _f(0.0005, 0.0001, 0.005,
                                 doc="the step while the gripper closes: the fingers strike the object and the"
                                     " linkage's passive joint settles within a few ms; at the main step that"
                                     " impact decides a pinch's fate numerically (docs/physics.md)")
    kinematic_free_moves: bool = _f(True, doc="joint moves that stay clear of the table and the true object by"
                                              " free_move_margin_m (checked before they run) are played back"
                                              " kinematically instead of simulated: nothing they do can change"
                                              " a label, and the file still shows them")
    free_move_margin_m: float = _f(0.01, 0.0, 0.025, doc="clearance a move needs to be played back kinematically"
                                                          " (below the shoulder's 28 mm over the table)")


@dataclass(frozen=True)
class GripperConfig:
    """Robotiq 2F-85 command settings (§4)."""

    force_n: float = _f(round(REAL_RIG_FORCE_N, 1), *specs.GRIP_FORCE_RANGE_N,
                        doc="grip force; default = the real rig's setting 150/255 mapped onto 20-235 N")
    speed_mm_s: float = _f(specs.GRIP_SPEED_RANGE_MM_S[1], *specs.GRIP_SPEED_RANGE_MM_S,
                           doc="finger closing speed; the real rig used full speed")
    pad_friction: float = _f(1.0, 0.05, 3.0, doc="sliding friction of the silicone pads on any object with"
                                                 " contact.pad_model = fixed (their contact priority makes it govern)")


@dataclass(frozen=True)
class CameraConfig:
    """Wrist RealSense D435, colour-aligned depth (§5). Intrinsics in pixels, pinhole, no distortion."""

    width_px: int = _f(640, 16, 1920, doc="image width")
    height_px: int = _f(480, 16, 1080, doc="image height")
    fx_px: float = _f(615.0, 1e-6, None, doc="focal length x; D435 colour 640x480 fx ~615 (§5)")
    fy_px: float = _f(615.0, 1e-6, None, doc="focal length y")
    cx_px: float = _f(319.5, None, None, doc="principal point x, inside the image")
    cy_px: float = _f(239.5, None, None, doc="principal point y, inside the image")
    min_range_m: float = _f(0.17, 0.01, 10.0, doc="closer returns are invalid (0); D435 min range (§5)")
    max_range_m: float = _f(3.0, 0.1, 20.0, doc="farther returns are invalid (0)")
    noise: bool = _f(True, doc="D435 depth noise model on (§5)")
    subpixel_px: float = _f(0.08, 0.0, 1.0, doc="stereo subpixel accuracy s in RMS = Z^2 s / (f B) (§5)")
    baseline_m: float = _f(0.05, 0.001, 1.0, doc="stereo baseline B (§5)")
    depth_fx_px: float = _f(383.0, 1e-6, None, doc="focal length f of the IR stereo pair, 640x480 (§5)")
    edge_invalid_m: float = _f(0.03, 0.0, 1.0,
                               doc="a pixel whose 3x3 neighbourhood spans more depth than this is invalid"
                                   " (occlusion-edge dropout of stereo); 0 disables")
    edge_dropout: float = _f(0.5, 0.0, 1.0, doc="probability that an edge pixel is dropped")
    depth_backend: str = _f("render", choices=("render", "raycast"),
                            doc="render = EGL depth buffer; raycast = mj_multiRay, GL-free")

    def validate(self, prefix: str = "camera") -> None:
        if not (0.0 <= self.cx_px <= self.width_px - 1):
            raise InputError(f"{prefix}.cx_px = {self.cx_px}: principal point outside the image "
                             f"(0..{self.width_px - 1})")
        if not (0.0 <= self.cy_px <= self.height_px - 1):
            raise InputError(f"{prefix}.cy_px = {self.cy_px}: principal point outside the image "
                             f"(0..{self.height_px - 1})")
        if self.max_range_m <= self.min_range_m:
            raise InputError(f"{prefix}.max_range_m = {self.max_range_m}: not above min_range_m")


@dataclass(frozen=True)
class CloudConfig:
    """The paper's point-cloud preprocessing (§2), in `base_link`."""

    crop_x_m: tuple[float, float] = _f((-0.7, -0.3), doc="workspace crop x (§2)")
    crop_y_m: tuple[float, float] = _f((-0.25, 0.25), doc="workspace crop y (§2)")
    crop_z_m: tuple[float, float] = _f((-0.05, 0.6), doc="height band kept (table at z = 0)")
    ransac_distance_m: float = _f(0.0075, 0.0001, 0.1, doc="RANSAC table-plane inlier distance (§2)")
    ransac_iterations: int = _f(200, 1, 100000, doc="RANSAC iterations")
    sor_neighbours: int = _f(20, 1, 1000, doc="statistical outlier removal neighbours (§2)")
    sor_std_ratio: float = _f(1.5, 0.01, 100.0, doc="statistical outlier removal std ratio (§2)")
    normal_radius_m: float = _f(0.1, 0.001, 1.0, doc="normal estimation radius (§2)")
    normal_max_neighbours: int = _f(30, 3, 1000, doc="normal estimation max neighbours (§2)")
    normal_origin_below_m: float = _f(0.05, 0.0, 1.0,
                                      doc="normals point away from a point this far below the bbox centre (§2)")
    downsample_points: int = _f(1024, 1, 10_000_000, doc="random downsampling size (§2)")
    normals_from: str = _f("cropped", choices=("cropped", "object"),
                           doc="normal neighbourhoods from the cropped cloud, table included, as the dataset's"
                               " script did (§2), or from the object points only")


@dataclass(frozen=True)
class CandidateConfig:
    """GPD-style candidate generation (§6) with the 2F-85 hand geometry."""

    voxel_m: float = _f(0.003, 0.0005, 0.05, doc="voxel size of the cloud (§6)")
    normal_radius_m: float = _f(0.03, 0.002, 0.5, doc="normal radius for the sampler (§6)")
    frame_radius_m: float = _f(0.01, 0.002, 0.2, doc="radius of the local reference frame (§6)")
    num_samples: int = _f(500, 1, 100000, doc="sampled points (§6: num_samples counts points)")
    orientations: int = _f(8, 1, 64, doc="hand orientations about the curvature axis, -90..+67.5 deg (§6)")
    lateral_placements: int = _f(10, 1, 100, doc="finger placements along the closing direction (§6)")
    deepen_step_m: float = _f(0.005, 0.0005, 0.05, doc="push the hand deeper in these steps (§6)")
    finger_width_m: float = _f(0.01, 0.001, 0.05, doc="finger width (§6)")
    hand_outer_diameter_m: float = _f(0.105, 0.02, 0.3, doc="hand outer diameter (§6)")
    hand_depth_m: float = _f(0.06, 0.005, 0.2, doc="finger length along the approach (§6)")
    hand_height_m: float = _f(0.02, 0.002, 0.1, doc="hand height (thickness along y) (§6)")
    init_bite_m: float = _f(0.01, 0.0, 0.1, doc="initial bite (§6)")
    max_aperture_m: float = _f(0.085, 0.01, 0.2, doc="2F-85 stroke (§4)")
    friction_cone_deg: float = _f(20.0, 1.0, 89.0, doc="antipodal friction cone half-angle (§6)")
    min_side_points: int = _f(6, 1, 1000, doc="contact points needed per finger side (§6)")
    n_candidates: int = _f(500, 1, 100000, doc="candidates kept per scan (§1)")
    base_depth_m: float = _f(0.02, 0.001, 0.2,
                             doc="depth of the hand-base box behind the fingers, along the approach (estimate)")
    tcp_behind_tips_m: float = _f(0.025, 0.0, 0.2,
                                  doc="grasp origin this far behind the fingertips along the approach (§2)")
    contact_band_m: float = _f(0.006, 0.0005, 0.05,
                               doc="closing-region points this close to a side's outermost point are that"
                                   " finger's contacts (2 voxels)")
    hidden_side_prior: float = _f(0.5, 0.0, 1.0,
                                  doc="score cap of a finger side whose contacts are only virtual (hidden"
                                      " sides of a single view, see hidden_sides)")
    score_centring: bool = _f(False, doc="favour hands whose closing axis passes near the cloud's centroid (a"
                                         " whole-object term GPD's classifier, which sees the hand's"
                                         " neighbourhood only, does not have)")
    stroke_margin_m: float = _f(0.01, 0.0005, 0.085,
                                doc="width margin to the stroke for full marks in the score")
    hidden_sides: str = _f("prior", choices=("none", "prior", "walls"),
                           doc="the unseen sides of a single view: none = only seen points count; prior = the"
                               " cloud's footprint extruded to the table gives virtual contacts for the score"
                               " (capped by hidden_side_prior, as GPD's classifier learned what lies behind a"
                               " silhouette) but no obstacles: collisions are checked against what was seen;"
                               " walls = the virtual points are obstacles too (an oracle of the hidden shape)")


@dataclass(frozen=True)
class ProtocolConfig:
    """One attempt of the Supermarket-6DoF protocol (§1)."""

    preset: str = _f("paper", choices=("paper", "web"),
                     doc="paper: wrist +-90 deg shake; web: the dataset page's elbow-rotation variant (§1)")
    attempts: int = _f(75, 1, 100000, doc="attempts per object (§1)")
    upright: int = _f(25, 0, 100000, doc="upright placements per object, the rest are drops (§1)")
    scan_poses: int = _f(4, 1, 4, doc="scan locations cycled across attempts (§1)")
    pool_size: int = _f(250, 1, 100000, doc="top / bottom pool size of the 80% rule (§1)")
    success_threshold: float = _f(0.8, 0.0, 1.0, doc="the 80% rule's threshold (§1)")
    bottom_noise_position_m: float = _f(0.005, 0.0, 0.1, doc="sigma of the bottom-pool position noise (§1)")
    bottom_noise_rotation_deg: float = _f(5.0, 0.0, 45.0, doc="sigma of the bottom-pool rotation noise (§1)")
    max_replacements: int = _f(25, 0, 10000, doc="unreachable picks replaced from the same pool at most")
    pregrasp_offset_m: float = _f(0.10, 0.0, 0.5, doc="pre-grasp 10 cm back along the approach (§1)")
    planning_scene: str = _f("perceived", choices=("perceived", "true"),
                             doc="what the motion planner checks collisions against: the table and the scanned"
                                 " cloud, as the real rig; or the true object (an oracle, for ablations)")
    lift_height_m: float = _f(0.15, 0.01, 0.5, doc="lift to the test height (§1: 15 cm)")
    shake_angle_deg: float = _f(90.0, 0.0, 180.0, doc="wrist rotation of the stability test (§1)")
    shake_profile: str = _f("moveit", choices=("moveit", "urscript", "peak", "custom"),
                            doc="speed of the stability test's turns (the paper gives none): moveit = MoveIt's"
                                " default scaling 1.0 on ur5_moveit_config's wrist limits, 3.2 rad/s and"
                                " 3.2 rad/s^2, as the same author's public UR5 collection code ran (§3);"
                                " urscript = movej's defaults 1.05 rad/s, 1.4 rad/s^2; peak = the UR5's"
                                " 180 deg/s at 720 deg/s^2; custom = shake_speed_deg_s and shake_accel_deg_s2")
    shake_timing: str = _f("trapezoid", choices=("trapezoid", "quintic"),
                           doc="time scaling of each turn: trapezoid = constant acceleration to the peak speed,"
                               " cruise, constant deceleration, as URScript's movej and MoveIt 1.0's iterative"
                               " parabolic time parameterization run it (90 deg in 1.40 s with moveit);"
                               " quintic = a smooth move of the same peak acceleration (1.68 s; the rig's"
                               " turns before)")
    shake_speed_deg_s: float = _f(180.0, 1.0, math.degrees(specs.UR5_MAX_JOINT_SPEED_RAD_S),
                                  doc="peak wrist speed of the stability test with shake_profile = custom")
    shake_accel_deg_s2: float = _f(720.0, 10.0, 3000.0,
                                   doc="wrist acceleration of the stability test with shake_profile = custom")
    slip_threshold_mm: float = _f(15.0, 0.1, 1000.0,
                                  doc="stable only if the object's centre of mass moved less than this relative to"
                                      " the tcp during the test (estimate: a slip an operator sees)")
    pivot_threshold_deg: float = _f(15.0, 0.1, 180.0,
                                    doc="... and it turned less than this relative to the tcp (the paper saw rigid"
                                        " objects pivot in the grip: estimate of what an operator calls insecure)")
    contact_loss_s: float = _f(0.05, 0.0, 10.0,
                               doc="... and neither pad lost contact for longer than this (a momentary dip of the"
                                   " contact force is not a drop)")
    selection: str = _f("rule", choices=("rule", "top"),
                        doc="rule = the 80% rule (§1); top = always the top pool (to measure the rule's effect)")
    drop_height_m: float = _f(0.20, 0.0, 1.0, doc="release height of a drop (object bottom above table)")
    settle_linear_m_s: float = _f(0.005, 1e-5, 1.0, doc="at rest: linear speed below this ...")
    settle_angular_rad_s: float = _f(0.05, 1e-4, 10.0, doc="... and angular speed below this ...")
    settle_hold_s: float = _f(0.1, 0.0, 10.0, doc="... for this long")
    settle_max_s: float = _f(3.0, 0.1, 60.0, doc="a drop not at rest after this is re-placed")
    max_replacements_placement: int = _f(10, 0, 1000, doc="re-placements of an object resting out of bounds")
    max_retries: int = _f(5, 0, 100, doc="a campaign attempt that ends invalid is tried again with a fresh seed, "
                                         "at most this many times (rig/campaign/protocol.py)")


#: Magnitudes of the default ("calibrated") preset: each source at the typical value of its range
#: (docs/reality_gap.md gives each source, its range and why it sits there).
CALIBRATED_ERRORS: dict[str, float] = {
    "hand_eye_translation_mm": 3.0,
    "hand_eye_rotation_deg": 0.5,
    "link_offset_mm": 0.5,
    "joint_offset_deg": 0.05,
    "disparity_bias_px": 0.1,
    "disparity_correlated_px": 0.06,
    "disparity_correlation_px": 4.0,
    "edge_flying": 0.25,
    "grip_force_sigma_n": 15.0,
}

#: Magnitudes of the "ideal" preset: every error source off (the noise's correlation length stays).
IDEAL_ERRORS: dict[str, float] = {
    "hand_eye_translation_mm": 0.0, "hand_eye_rotation_deg": 0.0, "link_offset_mm": 0.0, "joint_offset_deg": 0.0,
    "disparity_bias_px": 0.0, "disparity_correlated_px": 0.0, "edge_flying": 0.0, "grip_force_sigma_n": 0.0}


@dataclass(frozen=True)
class ErrorsConfig:
    """The reality-gap model's random error sources (docs/reality_gap.md gives each source and range).

    Drawn once per campaign (one robot, one camera unit, one calibration; from the campaign seed): the hand-eye
    calibration error, the UR5's kinematic error, the camera's disparity bias. Drawn per episode (from the
    episode seed): the correlated depth noise, the flying pixels, the grip force. A magnitude not given takes
    its preset's value: ``CALIBRATED_ERRORS`` (the default preset) or ``IDEAL_ERRORS`` (``preset = "ideal"``:
    every source off, the error-free rig, to measure the gap); one given explicitly applies under either.
    """

    preset: str = _f("calibrated", choices=("calibrated", "ideal"),
                     doc="calibrated = the magnitudes below; ideal = all 0 (any given explicitly still applies)")
    hand_eye_translation_mm: float = _f(None, kind=float, lo=0.0, hi=50.0,
                                        doc="RMS of the hand-eye calibration's translation error (easy_handeye on"
                                            " a UR arm: 1-8 mm; per campaign)")
    hand_eye_rotation_deg: float = _f(None, kind=float, lo=0.0, hi=10.0,
                                      doc="RMS of its rotation error (0.2-1.5 deg; per campaign)")
    link_offset_mm: float = _f(None, kind=float, lo=0.0, hi=10.0,
                               doc="sigma per axis of each UR5 link frame's offset between the true arm and the"
                                   " nominal model the planner uses (estimate; per campaign)")
    joint_offset_deg: float = _f(None, kind=float, lo=0.0, hi=5.0,
                                 doc="sigma of each UR5 joint's zero offset (estimate; per campaign)")
    disparity_bias_px: float = _f(None, kind=float, lo=0.0, hi=2.0,
                                  doc="sigma of the camera unit's disparity offset: the D435's <2% at 2 m is"
                                      " ~0.2 px (per campaign)")
    disparity_correlated_px: float = _f(None, kind=float, lo=0.0, hi=2.0,
                                        doc="sigma of the spatially correlated disparity noise of stereo matching"
                                            " (estimate; per scan)")
    disparity_correlation_px: float = _f(None, kind=float, lo=0.5, hi=50.0,
                                         doc="its correlation length, px (the matching window; estimate)")
    edge_flying: float = _f(None, kind=float, lo=0.0, hi=1.0,
                            doc="probability that a pixel at a depth edge floats between fore- and background"
                                " (a flying pixel) instead of being valid or dropped (estimate; per scan)")
    grip_force_sigma_n: float = _f(None, kind=float, lo=0.0, hi=100.0,
                                   doc="sigma of the grip force about the commanded value, clipped at 2 sigma"
                                       " (current-controlled, contact-location dependent: estimate; per episode)")

    def __post_init__(self) -> None:
        preset = {**CALIBRATED_ERRORS, **IDEAL_ERRORS} if self.preset == "ideal" else CALIBRATED_ERRORS
        for name, value in preset.items():
            if getattr(self, name) is None:
                object.__setattr__(self, name, value)


@dataclass(frozen=True)
class ContactConfig:
    """The pads' contact with the object (docs/reality_gap.md, "Contact").

    ``pad_model = "materials"``: the pads' sliding friction is that of silicone on the object's material (the
    catalogue's ``material``) times ``pad_wear``. ``"fixed"``: ``gripper.pad_friction`` on every object. The
    resistance to a held object's turning in the grip comes from the pads' flat faces themselves: each pad
    touches the object at several points spread over the contact patch (2f85.xml).
    """

    pad_model: str = _f("materials", choices=("materials", "fixed"), doc="see the class docstring")
    mu_pet: float = _f(0.8, 0.05, 3.0, doc="silicone on PET (glossy bottle): estimate 0.6-1.2, typical 0.8")
    mu_hdpe: float = _f(0.6, 0.05, 3.0, doc="silicone on HDPE (waxy squeeze bottle): estimate 0.4-0.9, typical 0.6")
    mu_pp: float = _f(0.6, 0.05, 3.0, doc="silicone on PP (tubs, caps): estimate 0.4-0.9, typical 0.6")
    mu_cardboard: float = _f(0.75, 0.05, 3.0, doc="silicone on printed or varnished cardboard: estimate 0.5-1.0,"
                                                      " typical 0.75")
    mu_tinplate: float = _f(0.8, 0.05, 3.0, doc="silicone on a lacquered tinplate can: estimate 0.6-1.1, typical 0.8")
    mu_glass: float = _f(1.0, 0.05, 3.0, doc="silicone on clean glass: estimate 0.7-1.5, typical 1.0")
    pad_wear: float = _f(0.85, 0.3, 1.0, doc="factor on every pad friction: dust and skin oil on pads used for"
                                             " 1500 grasps (estimate 0.7-1.0, typical 0.85)")


@dataclass(frozen=True)
class Config:
    """The whole resolved configuration of a campaign or a trial."""

    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    cloud: CloudConfig = field(default_factory=CloudConfig)
    candidates: CandidateConfig = field(default_factory=CandidateConfig)
    protocol: ProtocolConfig = field(default_factory=ProtocolConfig)
    errors: ErrorsConfig = field(default_factory=ErrorsConfig)
    contact: ContactConfig = field(default_factory=ContactConfig)

    def validate(self) -> Config:
        for sec in fields(self):
            _validate_section(getattr(self, sec.name), sec.name)
        self.camera.validate()
        p = self.protocol
        if p.upright > p.attempts:
            raise InputError(f"protocol.upright = {p.upright}: above protocol.attempts = {p.attempts}")
        if 2 * p.pool_size > self.candidates.n_candidates:
            raise InputError(f"protocol.pool_size = {p.pool_size}: top and bottom pools do not fit "
                             f"candidates.n_candidates = {self.candidates.n_candidates}")
        for name in ("crop_x_m", "crop_y_m", "crop_z_m"):
            lo, hi = getattr(self.cloud, name)
            if not lo < hi:
                raise InputError(f"cloud.{name} = [{lo}, {hi}]: empty interval")
        return self

    def replace(self, **sections: dict[str, Any]) -> Config:
        """A copy with some fields of some sections changed: ``cfg.replace(gripper={"force_n": 20})``."""
        new = {k: dataclasses.replace(getattr(self, k), **(_preset_values(v) if k == "errors" else v))
               for k, v in sections.items()}
        return dataclasses.replace(self, **new).validate()

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for sec in fields(self):
            obj = getattr(self, sec.name)
            out[sec.name] = {f.name: (list(v) if isinstance(v := getattr(obj, f.name), tuple) else v)
                             for f in fields(obj)}
        return out

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_dict())


def _preset_values(values: dict[str, Any]) -> dict[str, Any]:
    """``[errors]`` changes with the new preset's magnitudes under the ones given explicitly (a replace copies
    the old section's resolved magnitudes otherwise)."""
    if isinstance(values, dict) and "preset" in values:
        preset = IDEAL_ERRORS if values["preset"] == "ideal" else CALIBRATED_ERRORS
        return {**CALIBRATED_ERRORS, **preset, **values}
    return values


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _check_bool(value: Any, key: str, default: Any) -> bool:
    if not isinstance(value, bool):
        raise InputError(f"{key} = {value!r}: expected true or false")
    return value


def _check_int(value: Any, key: str, default: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise InputError(f"{key} = {value!r}: expected an integer")
    return value


def _check_float(value: Any, key: str, default: Any) -> float:
    if not _is_number(value):
        raise InputError(f"{key} = {value!r}: expected a number")
    value = float(value)
    if not math.isfinite(value):
        raise InputError(f"{key} = {value!r}: not a finite number")
    return value


def _check_str(value: Any, key: str, default: Any) -> str:
    if not isinstance(value, str):
        raise InputError(f"{key} = {value!r}: expected a string")
    return value


def _check_tuple(value: Any, key: str, default: Any) -> tuple:
    if not isinstance(value, (list, tuple)) or len(value) != len(default) or not all(map(_is_number, value)):
        raise InputError(f"{key} = {value!r}: expected a list of {len(default)} numbers")
    value = tuple(float(v) for v in value)
    if not all(math.isfinite(v) for v in value):
        raise InputError(f"{key} = {list(value)!r}: not a list of finite numbers")
    return value


#: The type check (and conversion) of a config value, by the field's type.
_TYPE_CHECKS = {bool: _check_bool, int: _check_int, float: _check_float, str: _check_str, tuple: _check_tuple}


def _check_range(value: Any, md: Any, key: str) -> None:
    lo, hi = md.get("lo"), md.get("hi")
    if lo is not None and value < lo:
        raise InputError(f"{key} = {value}: below the minimum {lo}")
    if hi is not None and value > hi:
        raise InputError(f"{key} = {value}: above the maximum {hi}")


def _check_value(value: Any, f: dataclasses.Field, key: str, default: Any) -> Any:
    """Type-check and range-check one value, converting ints to floats and lists to tuples."""
    want = f.metadata.get("kind") or type(default)
    check = _TYPE_CHECKS.get(want)
    if check is not None:
        value = check(value, key, default)
    md = f.metadata
    if md.get("choices") and value not in md["choices"]:
        raise InputError(f"{key} = {value!r}: expected one of {', '.join(map(str, md['choices']))}")
    if want in (int, float):
        _check_range(value, md, key)
    return value


def _validate_section(obj: Any, name: str) -> None:
    for f in fields(obj):
        default = f.default if f.default is not dataclasses.MISSING else None
        _check_value(getattr(obj, f.name), f, f"{name}.{f.name}", default)


#: Settings of earlier rigs that no longer exist, with what replaced them. A campaign's or an episode file's
#: ``config.toml`` made by an earlier rig still reads (they are dropped: ``retired="ignore"``); a user's
#: configuration that sets one is refused with the reason.
RETIRED_KEYS: dict[str, str] = {
    "gripper.pad_torsional_friction_m": "the pads' flat faces give the torsional friction since behaviour 5",
    "contact.torsion": "the pads' flat faces give the torsional friction since behaviour 5",
    "contact.compliance_depth_mm": "the pads' flat faces give the contact patch since behaviour 5",
    "contact.min_patch_radius_mm": "the pads' flat faces give the contact patch since behaviour 5",
}


def config_from_dict(data: dict[str, Any], source: str = "config", retired: str = "refuse") -> Config:
    """Build and validate a Config from a nested dict; unknown sections or keys are refused. A retired key
    (:data:`RETIRED_KEYS`) is refused with its reason, or dropped with ``retired="ignore"`` (the stored
    configuration of an earlier rig's campaign or episode file)."""
    if not isinstance(data, dict):
        raise InputError(f"{source}: expected a table of sections")
    sections = {f.name: f for f in fields(Config)}
    kwargs: dict[str, Any] = {}
    for sec_name, values in data.items():
        if sec_name not in sections:
            raise InputError(f"{source}: unknown section [{sec_name}] "
                             f"(known: {', '.join(sections)})")
        if not isinstance(values, dict):
            raise InputError(f"{source}: [{sec_name}] must be a table")
        cls = sections[sec_name].default_factory
        assert isinstance(cls, type) and dataclasses.is_dataclass(cls)  # every section is a dataclass
        known = {f.name: f for f in fields(cls)}
        checked = {}
        values = _renamed(sec_name, values, source)
        for key, value in values.items():
            if f"{sec_name}.{key}" in RETIRED_KEYS:
                if retired == "ignore":
                    continue
                raise InputError(f"{source}: {sec_name}.{key} is retired: {RETIRED_KEYS[f'{sec_name}.{key}']}")
            if key not in known:
                raise InputError(f"{source}: unknown key {sec_name}.{key}")
            checked[key] = _check_value(value, known[key], f"{sec_name}.{key}", known[key].default)
        kwargs[sec_name] = cls(**checked)
    return Config(**kwargs).validate()


def _renamed(sec_name: str, values: dict, source: str) -> dict:
    """Keys of earlier versions, read as their successors (a campaign's ``config.toml`` of 0.1.0 still reads):
    ``candidates.support_walls = true/false`` is ``hidden_sides = "walls"/"none"``."""
    if sec_name == "candidates" and "support_walls" in values:
        values = dict(values)
        old = values.pop("support_walls")
        if not isinstance(old, bool):
            raise InputError(f"{source}: candidates.support_walls = {old!r}, expected true or false")
        if "hidden_sides" in values:
            raise InputError(f"{source}: candidates.support_walls (0.1.0) and its successor hidden_sides are both"
                             " given")
        values["hidden_sides"] = "walls" if old else "none"
    return values


MAX_TOML_BYTES = 4 * 2**20


def read_toml_text(path: str | Path, what: str = "config") -> str:
    """The text of a TOML file; InputError (naming the file) when it cannot be read, is a directory or is not
    UTF-8 text (TOML files are UTF-8)."""
    p = Path(path)
    if str(path) == "":
        raise InputError(f"{what} '': empty file name")
    try:
        if stat.S_ISDIR(os.stat(p).st_mode):
            raise IsADirectoryError
        # non-blocking: a FIFO given as a configuration must not block the open (it is refused below)
        with os.fdopen(os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0)), "rb") as f:
            if not stat.S_ISREG(os.fstat(f.fileno()).st_mode):
                raise InputError(f"{what} {p}: not a regular file, not a TOML file")
            raw = f.read(MAX_TOML_BYTES + 1)     # a bound: a huge file is not a configuration
    except IsADirectoryError:
        raise InputError(f"{what} {p}: is a directory, not a TOML file") from None
    except OSError as e:
        raise InputError(f"cannot read {what} {p}: {e.strerror}") from None
    if len(raw) > MAX_TOML_BYTES:
        raise InputError(f"{what} {p}: larger than {MAX_TOML_BYTES // 2**20} MiB, not a configuration file")
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise InputError(f"{what} {p}: not UTF-8 text (byte {e.start}: {raw[e.start:e.start + 1]!r}); "
                         f"TOML files are UTF-8") from None


def parse_toml(text: str, source: str, invalid: str) -> dict[str, Any]:
    """TOML text as a dict. InputError ``"{invalid}: {reason}"`` when it is not valid TOML, and one naming
    ``source`` when it nests too deeply for the parser to follow (valid TOML, but a configuration nests its
    tables two levels deep at most: Python's ``tomllib`` recurses once per level and stops at about 300)."""
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(f"{invalid}: {e}") from None
    except RecursionError:
        raise InputError(f"{source}: arrays or tables nested too deeply to read (a configuration nests two "
                         f"levels deep)") from None


def load_config(path: str | Path | None) -> Config:
    """Load a TOML configuration file (None = the defaults)."""
    if path is None:
        return Config().validate()
    p = Path(path)
    data = parse_toml(read_toml_text(path), f"config {p}", f"config {p} is not valid TOML")
    return config_from_dict(data, source=str(p))


def config_from_toml(text: str, source: str = "config", retired: str = "refuse") -> Config:
    data = parse_toml(text, source, f"{source} is not valid TOML")
    return config_from_dict(data, source=source, retired=retired)


def shake_rates_rad(p: ProtocolConfig) -> tuple[float, float]:
    """(peak speed rad/s, acceleration rad/s^2) of the stability test's turns for ``p.shake_profile``."""
    if p.shake_profile == "moveit":
        return min(specs.MOVEIT_WRIST_SPEED_RAD_S, specs.UR5_MAX_JOINT_SPEED_RAD_S), specs.MOVEIT_WRIST_ACCEL_RAD_S2
    if p.shake_profile == "urscript":
        return specs.URSCRIPT_MOVEJ_SPEED_RAD_S, specs.URSCRIPT_MOVEJ_ACCEL_RAD_S2
    if p.shake_profile == "peak":
        return specs.UR5_MAX_JOINT_SPEED_RAD_S, math.radians(720.0)
    return math.radians(p.shake_speed_deg_s), math.radians(p.shake_accel_deg_s2)
