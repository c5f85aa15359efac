"""The mechanics bench: the 2F-85 alone holding a primitive of known mass and friction, against the mechanics
a textbook gives.

The gripper (``2f85.xml``, fixed, approach along +z) closes with force ``F`` on a box or a cylinder standing
between its pads at the pads' height (gravity off: only the applied load acts), with the rig's physics
options. Then a load grows slowly on the object (quasi-static: 40 N/s, 1 N m/s):

- **slip onset**: a force along the hand-thickness axis (out of the linkage's plane). Coulomb friction at the
  two pads gives way at ``2 mu N`` (``N``: each pad's measured normal force). Onset = the object slides: its
  speed exceeds :data:`SLIDE_SPEED_M_S` (the pads' elastic give, under 1 mm up to the limit, moves it far
  slower under this ramp);
- **torsional capacity**: a torque about the closing axis, the stability test's pivot. The patch model
  (:mod:`rig.robot.contact`): ``2 mu N mean|r|``, ``mean|r|`` of the contact patch under uniform pressure (a
  box face: the pad's overlap with it; a cylinder: a strip along its axis across or along the pad). Onset =
  the object turns faster than :data:`SLIDE_RATE_RAD_S`.

The primitive stands :data:`ABOVE_PAD_CENTRE_M` toward the fingertips from the pads' centres, where the pads
press it in a parallel grip with the linkage on its stop: the bench measures the contact, not the fingers'
equilibrium line (near the pads' centres a round object makes the fingertips curl; see
assets/ur5_robotiq/README.md).

The tolerances: slip onset within 10% of ``2 mu N``, torsional capacity within 20% of the patch model,
at the rig's step and at half of it. ``python -m rig.validation.mechanics`` prints the table.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh

from rig.config import PhysicsConfig
from rig.model.scene import GRIPPER_ACTUATOR, GRIPPER_TENDON, GRIPPER_XML, PAD_BODIES, apply_physics, quiet_mujoco
from rig.robot.contact import uniform_mean_radius_m
from rig.robot.gripper import GripperGeometry
from rig.validation import args

SLIDE_SPEED_M_S = 0.005
SLIDE_RATE_RAD_S = 0.087          # 5 deg/s
ABOVE_PAD_CENTRE_M = 0.004
CYLINDER_SECTIONS = 64
FORCE_RATE_N_S = 40.0
TORQUE_RATE_NM_S = 1.0
CLOSE_S = 1.0


@dataclass(frozen=True)
class Primitive:
    """A test object: ``kind`` box (``size_m`` = extents along the hand thickness x, closing y, approach z) or
    cylinder (``size_m`` = (radius, length), its axis ``axis`` = "x" (across the pads) or "z" (along them))."""

    name: str
    kind: str
    size_m: tuple
    axis: str = "x"
    mass_kg: float = 0.5
    mu: float = 0.5

    @property
    def width_m(self) -> float:
        """Its width across the closing axis."""
        return self.size_m[1] if self.kind == "box" else 2 * self.size_m[0]

    def patch_m(self) -> tuple[float, float]:
        """The contact patch on each pad (across the hand x, along the finger z), m, for the patch model."""
        if self.kind == "box":
            return min(self.size_m[0], 0.022), min(self.size_m[2], 0.0375)
        length = min(self.size_m[1], 0.022 if self.axis == "x" else 0.0375)
        return (length, 0.0) if self.axis == "x" else (0.0, length)


PRIMITIVES = (
    Primitive("box 40 x 60 x 50 mm (face over the whole pad)", "box", (0.04, 0.06, 0.05)),
    Primitive("box 40 x 60 x 16 mm (a band across the pad)", "box", (0.04, 0.06, 0.016)),
    Primitive("cylinder r 30 mm across the pad", "cylinder", (0.03, 0.06), axis="x"),
    Primitive("cylinder r 30 mm along the pad", "cylinder", (0.03, 0.06), axis="z"),
)


@dataclass(frozen=True)
class BenchResult:
    primitive: str
    force_n: float
    timestep_s: float
    pad_normal_n: float              # mean of the two pads' normal forces after closing
    slip_onset_n: float | None
    slip_predicted_n: float          # 2 mu N
    turn_onset_nm: float | None
    turn_predicted_nm: float         # 2 mu N mean|r|

    @property
    def slip_error(self) -> float | None:
        return None if self.slip_onset_n is None else self.slip_onset_n / self.slip_predicted_n - 1.0

    @property
    def turn_error(self) -> float | None:
        return None if self.turn_onset_nm is None else self.turn_onset_nm / self.turn_predicted_nm - 1.0


def _scene(p: Primitive, physics: PhysicsConfig) -> tuple[mujoco.MjModel, mujoco.MjData]:
    spec = mujoco.MjSpec.from_file(str(GRIPPER_XML))
    apply_physics(spec, physics)
    spec.option.gravity = [0.0, 0.0, 0.0]
    g = GripperGeometry.nominal()
    z = g.tcp_from_base_m + g.pad_lead_m(p.width_m) + ABOVE_PAD_CENTRE_M
    body = spec.worldbody.add_body(name="probe", pos=[0.0, 0.0, z])
    body.add_freejoint()
    if p.kind == "box":
        g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[s / 2 for s in p.size_m])
    else:
        mesh = trimesh.creation.cylinder(radius=p.size_m[0], height=p.size_m[1], sections=CYLINDER_SECTIONS)
        # a flat facet faces each pad, as on a smooth bottle (a polygon's vertex line facing the pad would
        # touch it along an edge of two facets, ~3 deg apart)
        mesh.apply_transform(trimesh.transformations.rotation_matrix(math.pi / CYLINDER_SECTIONS, [0, 0, 1]))
        if p.axis == "x":
            mesh.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [0, 1, 0]))
        spec.add_mesh(name="probe_hull", uservert=np.asarray(mesh.vertices, float).ravel().tolist())
        g = body.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="probe_hull")
    g.mass = p.mass_kg
    g.friction = [p.mu, 0.005, 0.0001]
    with quiet_mujoco():
        m = spec.compile()
    pads = {m.body(b).id for b in PAD_BODIES}
    for gid in range(m.ngeom):
        if m.geom_bodyid[gid] in pads:
            m.geom_friction[gid, 0] = p.mu          # the pads have contact priority: theirs governs
    return m, mujoco.MjData(m)


def _close(m: mujoco.MjModel, d: mujoco.MjData, force_n: float) -> None:
    a, t = m.actuator(GRIPPER_ACTUATOR).id, m.tendon(GRIPPER_TENDON).id
    m.actuator_forcerange[a] = (-force_n, force_n)
    m.tendon_damping[t] = force_n / 0.15
    d.ctrl[a] = 255.0
    mujoco.mj_step(m, d, int(round(CLOSE_S / m.opt.timestep)))


def _pad_normal_n(m: mujoco.MjModel, d: mujoco.MjData) -> float:
    pads = {m.body(b).id for b in PAD_BODIES}
    f6, total = np.zeros(6), 0.0
    for i in range(d.ncon):
        c = d.contact[i]
        if m.geom_bodyid[c.geom1] in pads or m.geom_bodyid[c.geom2] in pads:
            mujoco.mj_contactForce(m, d, i, f6)
            total += f6[0]
    return total / 2.0


def _pad_contact_centroid(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    """The normal-force-weighted centre of the pads' contact points (world, m)."""
    pads = {m.body(b).id for b in PAD_BODIES}
    f6, w, c = np.zeros(6), 0.0, np.zeros(3)
    for i in range(d.ncon):
        con = d.contact[i]
        if m.geom_bodyid[con.geom1] in pads or m.geom_bodyid[con.geom2] in pads:
            mujoco.mj_contactForce(m, d, i, f6)
            w += f6[0]
            c += f6[0] * con.pos
    return c / w


def _onset(m: mujoco.MjModel, d: mujoco.MjData, torque: bool, limit: float) -> float | None:
    """The load (N, or N m with ``torque``) at which the probe gives way under a slowly growing load, applied
    at the centre of the pads' contacts (a load at the centre of mass, off the contacts' centre, would add a
    turning moment to a pull)."""
    b = m.body("probe").id
    dof = int(m.jnt_dofadr[m.body_jntadr[b]])
    rate = TORQUE_RATE_NM_S if torque else FORCE_RATE_N_S
    point_b = d.xmat[b].reshape(3, 3).T @ (_pad_contact_centroid(m, d) - d.xpos[b])   # in the probe's frame
    zero, force, moment = np.zeros(3), np.zeros(3), np.zeros(3)
    t0, load = float(d.time), 0.0
    while load <= limit:
        load = rate * (d.time - t0)
        if torque:
            moment[1] = load                              # about the closing axis (gripper y)
        else:
            force[0] = load                               # along the hand thickness (gripper x)
        d.qfrc_applied[:] = 0.0
        point = d.xpos[b] + d.xmat[b].reshape(3, 3) @ point_b
        mujoco.mj_applyFT(m, d, force if not torque else zero, moment, point, b, d.qfrc_applied)
        mujoco.mj_step(m, d)
        v = d.qvel[dof:dof + 6]
        if torque and np.linalg.norm(v[3:]) > SLIDE_RATE_RAD_S:
            return load
        if not torque and np.linalg.norm(v[:3]) > SLIDE_SPEED_M_S:
            return load
    return None


def bench(p: Primitive, force_n: float, physics: PhysicsConfig) -> BenchResult:
    """Both measurements for one primitive at one grip force (each on a fresh close)."""
    m, d = _scene(p, physics)
    _close(m, d, force_n)
    n = _pad_normal_n(m, d)
    slip_pred = 2.0 * p.mu * n
    slip = _onset(m, d, torque=False, limit=3.0 * slip_pred)
    m, d = _scene(p, physics)
    _close(m, d, force_n)
    n2 = _pad_normal_n(m, d)
    turn_pred = 2.0 * p.mu * n2 * uniform_mean_radius_m(*p.patch_m())
    turn = _onset(m, d, torque=True, limit=3.0 * turn_pred)
    return BenchResult(p.name, force_n, physics.timestep_s, n, slip, slip_pred, turn, turn_pred)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rig.validation.mechanics", description=__doc__.split("\n\n")[0])
    ap.add_argument("--forces", default="50,100,200", type=args.forces_n, help="grip forces, N")
    a = ap.parse_args(argv)
    base = PhysicsConfig()
    ok = True
    print("| primitive | F N | step ms | pad N | slip onset N | 2 mu N | error | turn onset N m | patch N m | error |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for physics in (base, dataclasses.replace(base, timestep_s=base.timestep_s / 2)):
        for p in PRIMITIVES:
            for f in a.forces:
                r = bench(p, f, physics)
                se, te = r.slip_error, r.turn_error
                ok &= se is not None and abs(se) <= 0.10 and te is not None and abs(te) <= 0.20
                print(f"| {p.name} | {f:.0f} | {1000 * physics.timestep_s:g} | {r.pad_normal_n:.1f} | "
                      f"{r.slip_onset_n or float('nan'):.1f} | {r.slip_predicted_n:.1f} | "
                      f"{(se or float('nan')) * 100:+.1f}% | {r.turn_onset_nm or float('nan'):.3f} | "
                      f"{r.turn_predicted_nm:.3f} | {(te or float('nan')) * 100:+.1f}% |", flush=True)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
