"""Grasps whose outcome is known without the simulation, and their execution by the whole rig.

For an object standing upright (the object frame: z up, x along its longest horizontal extent, y the narrow
one), the **centred** grasps close across the narrow dimension, y, through the centre of mass, in the middle
of the pads, where a 2F-85 user pinches: :data:`FINGERTIP_SHIFT_M` toward the fingertips from the pads'
centres, so that the object sits above the fingers' equilibrium line (within 1.3 mm of the pads' centres at
most widths) and the fingers grip in parallel (assets/ur5_robotiq/README.md):

- **side**: the approach horizontal, along the object's x (for a round object: along the line from the robot
  to the object), the closing axis horizontal; raised above the centre of mass, by at most
  :data:`SIDE_MAX_RAISE_M`, where the hand (68 mm thick) would otherwise meet the table: a short object
  allows no side grasp. Where the arm reaches no level one, the approach is pitched down (still centred,
  across the same dimension);
- **top**: the approach straight down, the pads' centres at the centre of mass's height, where the object
  allows it: the open hand is backed off along the approach until it clears the object by
  :data:`CLEARANCE_M` (its proximal links would otherwise land on the object's top), and the grasp is kept
  only while the pads' centres stay within :data:`TOP_MAX_ABOVE_COM_M` of the centre of mass's height.

Any roboticist expects such a grasp to lift the object and hold it through the stability test: the friction
capacity ``2 mu N`` is many times the weight. The **misses** are the same grasps moved 10 cm beside the object
(along the closing axis, beyond the object's side) or 15 cm above it: they close on air and must fail.

:func:`run_suite` executes them through the protocol's own phases (the ideal preset: no perception or
calibration error, so a failure is the physics'), on the object placed upright by the episode seed; each grasp
is tried in the world orientations the object allows (both signs of the closing axis, both ends for a long
object, a few azimuths about the robot's line of sight for a round one) until the planner accepts one and the
arm does not strike the object it holds (a forearm that sweeps into a tall object during the stability test
knocks it loose: the record's ``other_contacts`` names the link, and the next orientation is tried). A grasp
with no such orientation in its placement is reported as not executed: it says nothing about the hold.

``python -m rig.validation.obvious [--objects all] [--forces 100,235] [--seeds 0,1,2] [--variant "half step"]``
prints the table (``--variant``: :mod:`rig.validation.variants`); the tests run a part of it at the rig's step and
at half of it.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any

import mujoco
import numpy as np
import trimesh

from rig.config import Config
from rig.episode.context import EpisodeSpec
from rig.episode.runner import EpisodeRunner
from rig.errors import InputError
from rig.frames import T_inv, make_T, mat_to_quat_wxyz
from rig.model.objects import ObjectModel, load_object, resolve_objects
from rig.model.scene import GRIPPER_XML, TCP_SITE, quiet_mujoco
from rig.robot.gripper import GRIPPER_BASE_BODY, GripperGeometry
from rig.validation import args
from rig.validation.variants import VARIANTS, variants

CLEARANCE_M = 0.002              # the open hand clears the object by this at the grasp pose
FINGERTIP_SHIFT_M = 0.004        # the centre of mass this far toward the fingertips from the pads' centres
HAND_HALF_THICKNESS_M = 0.034    # the gripper housing's half thickness (2f85.xml): a side grasp's hand reaches
TABLE_CLEARANCE_M = 0.01         # ... this far below the tcp, and must stay this far above the table
SIDE_MAX_RAISE_M = 0.02          # a side grasp is raised at most this far above the centre of mass
BACKOFF_STEP_M = 0.001
SIDE_MAX_BACKOFF_M = 0.012       # a side grasp backed off further than this no longer centres the pads
TOP_MAX_ABOVE_COM_M = 0.03       # a top grasp whose pads stay further above the centre of mass is left out
BESIDE_M = 0.10                  # misses: the tcp this far beyond the object's side along the closing axis
ABOVE_M = 0.15                   # ... or the whole hand this far higher
SIDE_PITCHES_DEG = (20.0, 40.0)  # a side grasp's approach pitched down by these when no level one is reachable
ROUND_TOLERANCE_M = 0.006        # an object whose widths along x and y differ less than this is round


@dataclass(frozen=True)
class ObviousGrasp:
    """One grasp of the suite, in the object frame (tcp frame: x = approach, z = closing).

    ``kind``: side | top; ``variant``: centred | beside | above; ``expect_hold``: whether it must succeed and
    be stable (the misses must fail); ``candidates``: the object-frame grasps of the same meaning, in the order
    they are tried (the first the planner accepts is executed)."""

    object: str
    kind: str
    variant: str
    expect_hold: bool
    candidates: tuple = field(default=(), repr=False)


class HandClearance:
    """The open 2F-85 alone with an object's collision hulls, to test whether the open hand at a grasp pose
    clears the object (the hand is a mocap body moved to the pose; nothing is simulated)."""

    def __init__(self, obj: ObjectModel, clearance_m: float = CLEARANCE_M):
        spec = mujoco.MjSpec.from_file(str(GRIPPER_XML))
        spec.body(GRIPPER_BASE_BODY).mocap = True
        # the object on a free joint (never stepped): MuJoCo skips contacts between two static bodies, and a
        # mocap body is one
        body = spec.worldbody.add_body(name="object")
        body.add_freejoint()
        for i, (hv, hf) in enumerate(obj.hulls):
            spec.add_mesh(name=f"hull_{i}", uservert=np.asarray(hv, float).ravel().tolist(),
                          userface=np.asarray(hf, np.int32).ravel().tolist())
            g = body.add_geom(name=f"hull_{i}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=f"hull_{i}", mass=0.1)
            g.margin = clearance_m
            g.gap = 0.0
        with quiet_mujoco():
            self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        tcp = m.site(TCP_SITE)
        self.base_T_tcp = make_T(_quat_mat(tcp.quat), tcp.pos)
        self._hull_geoms = {m.geom(f"hull_{i}").id for i in range(len(obj.hulls))}

    def clear(self, object_T_tcp: np.ndarray) -> bool:
        """Whether the open hand with its tcp at ``object_T_tcp`` stays ``clearance_m`` clear of the object."""
        T = np.asarray(object_T_tcp, float) @ T_inv(self.base_T_tcp)
        self.data.mocap_pos[0] = T[:3, 3]
        self.data.mocap_quat[0] = mat_to_quat_wxyz(T[:3, :3])
        mujoco.mj_forward(self.model, self.data)
        for c in self.data.contact[:self.data.ncon]:
            if (c.geom1 in self._hull_geoms) != (c.geom2 in self._hull_geoms):
                return False
        return True


def _quat_mat(q_wxyz) -> np.ndarray:
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, np.asarray(q_wxyz, float))
    return R.reshape(3, 3)


def _slice_extent(obj: ObjectModel, z_m: float, axis: np.ndarray) -> tuple[float, float]:
    """The extent (min, max) along ``axis`` (object frame, horizontal) of the visual mesh's cross-section at the
    height ``z_m``."""
    segments = trimesh.intersections.mesh_plane(_visual_mesh(obj.name, obj), [0.0, 0.0, 1.0], [0.0, 0.0, z_m])
    if len(segments) == 0:
        raise ValueError(f"{obj.name}: no cross-section at {z_m:.3f} m")
    p = segments.reshape(-1, 3) @ (axis / np.linalg.norm(axis))
    return float(p.min()), float(p.max())


_MESHES: dict = {}


def _visual_mesh(name: str, obj: ObjectModel) -> trimesh.Trimesh:
    if name not in _MESHES:
        _MESHES[name] = trimesh.Trimesh(obj.visual_vertices, obj.visual_faces, process=False)
    return _MESHES[name]


def _frame(approach: np.ndarray, closing: np.ndarray, origin: np.ndarray) -> np.ndarray:
    x = approach / np.linalg.norm(approach)
    z = closing - (closing @ x) * x
    z /= np.linalg.norm(z)
    return make_T(np.column_stack([x, np.cross(z, x), z]), origin)


def is_round(obj: ObjectModel) -> bool:
    """Whether the cross-section at the centre of mass is round: its widths along x, y and the diagonals
    agree within :data:`ROUND_TOLERANCE_M` (a square box is not round)."""
    z = obj.com_m[2]
    widths = [np.subtract(*_slice_extent(obj, z, np.array([math.cos(a), math.sin(a), 0.0]))[::-1])
              for a in np.radians([0.0, 45.0, 90.0, 135.0])]
    return max(widths) - min(widths) < ROUND_TOLERANCE_M


def centred(obj: ObjectModel, approach: np.ndarray, closing: np.ndarray, clearance: HandClearance,
            geometry: GripperGeometry, kind: str) -> np.ndarray | None:
    """The centred grasp with this approach and closing direction (object frame), backed off until the open
    hand clears the object; None when the object does not allow it (module docstring)."""
    com = np.asarray(obj.com_m, float).copy()
    if kind == "side":
        low = HAND_HALF_THICKNESS_M + TABLE_CLEARANCE_M          # the tcp's lowest height for a level hand
        if com[2] < low - SIDE_MAX_RAISE_M:
            return None
        com[2] = max(com[2], low)
    lo, hi = _slice_extent(obj, com[2], closing / np.linalg.norm(closing))
    width = hi - lo
    if width > geometry.stroke_m - 0.004:
        return None
    centre = com.copy()
    centre += (0.5 * (lo + hi) - com @ closing) * closing / (closing @ closing)   # on the slice's mid-line
    a = approach / np.linalg.norm(approach)
    lead = geometry.pad_lead_m(width) + FINGERTIP_SHIFT_M     # the tcp this much further back
    limit = SIDE_MAX_BACKOFF_M if kind == "side" else TOP_MAX_ABOVE_COM_M
    back = 0.0
    while back <= limit + 1e-9:
        T = _frame(a, closing, centre - (lead + back) * a)
        if clearance.clear(T):
            return T
        back += BACKOFF_STEP_M
    return None


def _approach_options(obj: ObjectModel, world_T_object: np.ndarray, kind: str) -> list[tuple]:
    """(approach, closing) pairs in the object frame, in the order they are tried in this placement. A side
    grasp is tried level first, then with its approach pitched down by :data:`SIDE_PITCHES_DEG` (about the
    closing axis: still centred and across the same dimension), which the arm reaches in more placements."""
    R = world_T_object[:3, :3]
    if kind == "top":
        down = R.T @ np.array([0.0, 0.0, -1.0])
        if is_round(obj):
            radial = R.T @ np.append(world_T_object[:2, 3], 0.0)
            if np.linalg.norm(radial) < 1e-6:                  # the object at the robot's base: any azimuth
                radial = np.array([1.0, 0.0, 0.0])
            base = np.cross(down, radial)
            closings = [base, -base, radial, -radial]
        else:
            closings = [np.array([0.0, 1.0, 0.0]), np.array([0.0, -1.0, 0.0])]
        return [(down, c) for c in closings]
    options = []
    if is_round(obj):
        com_w = world_T_object[:3, :3] @ obj.com_m + world_T_object[:3, 3]
        az0 = math.atan2(com_w[1], com_w[0]) if np.linalg.norm(com_w[:2]) > 1e-6 else 0.0
        for daz in (0, 30, -30, 60, -60, 90, -90):
            az = az0 + math.radians(daz)
            a = R.T @ np.array([math.cos(az), math.sin(az), 0.0])
            c = np.cross(R.T @ np.array([0.0, 0.0, 1.0]), a)
            options += [(a, c), (a, -c)]
    else:
        for a in (np.array([1.0, 0.0, 0.0]), np.array([-1.0, 0.0, 0.0])):
            options += [(a, np.array([0.0, 1.0, 0.0])), (a, np.array([0.0, -1.0, 0.0]))]
    down = R.T @ np.array([0.0, 0.0, -1.0])
    pitched = []
    for pitch in SIDE_PITCHES_DEG:
        p = math.radians(pitch)
        pitched += [(math.cos(p) * a + math.sin(p) * down, c) for a, c in options]
    return options + pitched


def miss(obj: ObjectModel, object_T_grasp: np.ndarray, variant: str) -> np.ndarray:
    """The centred grasp moved beside the object (``"beside"``: the tcp :data:`BESIDE_M` beyond its side along
    the closing axis) or above it (``"above"``: :data:`ABOVE_M` higher, and at least 3 cm over its top)."""
    T = np.array(object_T_grasp, float)
    if variant == "beside":
        z = T[:3, 2]
        lo, hi = _slice_extent(obj, T[2, 3], z)
        T[:3, 3] += (hi - T[:3, 3] @ z + BESIDE_M + 0.0425) * z       # the near pad 10 cm beyond the side
    elif variant == "above":
        hand_low = T[2, 3] - 0.06                                      # the fingers' lowest point (approx.)
        T[2, 3] += max(ABOVE_M, obj.height_m + 0.03 - hand_low)
    else:
        raise ValueError(f"variant {variant!r}: expected beside or above")
    return T


@lru_cache(maxsize=32)
def _clearance(name: str) -> HandClearance:
    return HandClearance(load_object(name))


def grasps_for_placement(obj: ObjectModel, world_T_object: np.ndarray) -> list[ObviousGrasp]:
    """The suite's grasps for this object in this placement (the world orientation decides which
    object-frame directions are tried first)."""
    geom = GripperGeometry.nominal()
    clear = _clearance(obj.name)
    out = []
    for kind in ("side", "top"):
        cands = []
        for approach, closing in _approach_options(obj, world_T_object, kind):
            T = centred(obj, approach, closing, clear, geom, kind)
            if T is not None:
                cands.append(T)
        if not cands:
            continue
        out.append(ObviousGrasp(obj.name, kind, "centred", True, tuple(cands)))
        for variant in ("beside", "above"):
            out.append(ObviousGrasp(obj.name, kind, variant, False, tuple(miss(obj, T, variant) for T in cands)))
    return out


@dataclass(frozen=True)
class Outcome:
    object: str
    kind: str
    variant: str
    force_n: float
    seed: int
    expect_hold: bool
    success: bool | None
    stable: bool | None
    slip_mm: float | None
    pivot_deg: float | None
    invalid: str | None

    @property
    def executed(self) -> bool:
        """False when no orientation of the grasp could be executed in this placement: the planner refused
        every one (:data:`UNREACHABLE`), or the arm struck the object in every one it accepted
        (:data:`ARM_STRIKES`). Such a grasp says nothing about the physics of the hold."""
        return not (self.invalid or "").startswith((UNREACHABLE, ARM_STRIKES))

    @property
    def as_expected(self) -> bool:
        if not self.executed:
            return True
        if self.invalid is not None:
            return False
        return bool(self.success and self.stable) if self.expect_hold else not self.success


UNREACHABLE = "no orientation the planner accepts"
ARM_STRIKES = "the arm strikes the object in every orientation the planner accepts"


def hand_bodies(model: mujoco.MjModel) -> frozenset[str]:
    """The names of the gripper's bodies (``gripper_base`` and everything below it)."""
    root = model.body(GRIPPER_BASE_BODY).id
    ids = {root}
    for b in range(model.nbody):            # parents come before their children in MuJoCo's body order
        if model.body_parentid[b] in ids:
            ids.add(b)
    return frozenset(model.body(b).name for b in ids)


def arm_strikes(other_contacts, hand: frozenset[str]) -> str | None:
    """The first body outside the hand (the arm, the wrist camera, the force sensor) that touched the object
    during the close, the lift or the stability test (the record's ``other_contacts``), or None. A grasp
    whose own arm knocks the object is not an obvious hold: the suite tries the grasp's next orientation,
    as a roboticist would choose one whose arm clears the object."""
    for row in other_contacts or ():
        if row["link"] not in hand:
            return row["link"]
    return None


def _try_orientations(runner: EpisodeRunner, hand: frozenset[str], w_T_o: np.ndarray, g, force: float,
                      seed: int) -> tuple[Any, str | None]:
    """Run grasp ``g`` at ``force`` (N) in its first orientation the planner accepts whose arm clears the
    object: (the last episode's record or None when none ran, the body that struck the object or None)."""
    rec, struck = None, None
    for o_T_g in g.candidates:
        if runner.plan_grasp(w_T_o @ o_T_g) is None:
            continue
        spec = EpisodeSpec(attempt=0, placement="upright", scan_index=0, seed=seed,
                           success_ratio_before=0.0, grasp_object_T=o_T_g, force_n=force)
        rec = runner.run_episode(spec).record
        if rec.invalid is not None and rec.invalid.startswith("given grasp infeasible"):
            continue
        struck = arm_strikes(rec.other_contacts, hand)
        if struck is None:
            break
    return rec, struck


def _outcome(name: str, g, force: float, seed: int, rec: Any, struck: str | None) -> Outcome:
    """The outcome of grasp ``g`` from :func:`_try_orientations`' record and struck body."""
    if rec is None or (rec.invalid or "").startswith("given grasp infeasible"):
        return Outcome(name, g.kind, g.variant, force, seed, g.expect_hold, None, None, None, None, UNREACHABLE)
    if struck is not None:
        return Outcome(name, g.kind, g.variant, force, seed, g.expect_hold, None, None, None, None,
                       f"{ARM_STRIKES}: {struck}")
    return Outcome(name, g.kind, g.variant, force, seed, g.expect_hold, rec.success,
                   rec.stable, rec.slip_mm, (rec.errors or {}).get("pivot_deg"), rec.invalid)


def run_suite(objects: list[str], forces_n=(100.0, 235.0), seeds=(0, 1, 2), config: Config | None = None,
              kinds=("side", "top"), variants=("centred", "beside", "above"), progress=None) -> list[Outcome]:
    """Execute the suite (module docstring) with ``config`` (default: the ideal preset)."""
    cfg = config or Config().replace(errors={"preset": "ideal"})
    out = []
    for name in objects:
        runner = EpisodeRunner(cfg, name, record_streams=False)
        hand = hand_bodies(runner.scene.model)
        try:
            for seed in seeds:
                w_T_o = runner.preview_placement(seed, "upright")
                for g in grasps_for_placement(runner.obj, w_T_o):
                    if g.kind not in kinds or g.variant not in variants:
                        continue
                    for force in forces_n:
                        o = _outcome(name, g, force, seed, *_try_orientations(runner, hand, w_T_o, g, force, seed))
                        out.append(o)
                        if progress:
                            progress(o)
        finally:
            runner.close()
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rig.validation.obvious", description=__doc__.split("\n\n")[0])
    ap.add_argument("--objects", default="all")
    ap.add_argument("--forces", default="100,235", type=args.forces_n, help="grip forces, N")
    ap.add_argument("--seeds", default="0,1,2", type=args.seeds)
    ap.add_argument("--variant", default="reference", choices=VARIANTS,
                    help="the rig's numerical settings, half the step, or twice the solver effort")
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args(argv)
    cfg = variants(Config().replace(errors={"preset": "ideal"}))[a.variant]
    try:
        names = resolve_objects(a.objects)
    except InputError as e:
        ap.error(str(e))
    forces, seeds = a.forces, a.seeds

    def show(o: Outcome) -> None:
        if a.json:
            print(json.dumps(o.__dict__), flush=True)
        else:
            flag = ("ok " if o.as_expected else "BAD") if o.executed else "n/a"
            print(f"{flag} {o.object:24s} {o.kind:4s} {o.variant:8s} {o.force_n:5.0f} N seed {o.seed}: success "
                  f"{o.success} stable {o.stable} slip {o.slip_mm} pivot {o.pivot_deg} {o.invalid or ''}",
                  flush=True)
    res = run_suite(names, forces, seeds, cfg, progress=show)
    done = [o for o in res if o.executed]
    bad = [o for o in done if not o.as_expected]
    print(f"{len(done) - len(bad)} of {len(done)} executed grasps as expected ({len(res) - len(done)} could not be"
          " executed in their placement)", file=sys.stderr)
    return 0 if not bad else 1


if __name__ == "__main__":
    sys.exit(main())
