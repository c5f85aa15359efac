"""Collision checks of arm motions before they run: the planner the real rig had in MoveIt, kept simple.

A joint-space move is *clear* when, at configurations sampled along it (at most ``STEP_RAD`` apart in every
joint), no geom of the moving robot (every body below ``base_link``) touches an obstacle, as MuJoCo's own
collision detection finds it on a private copy of the model and its own data (the simulation is never
touched). "Touches" means closer than ``margin_m``: the copy's robot geoms get that collision margin, so that
MuJoCo reports every robot-obstacle pair nearer than it. Contacts between the robot's own links are not modelled
(the UR5 model has no self-collision pairs). The margin must stay below the UR5 shoulder's height over the table
it stands on (28 mm), or every configuration counts as touching.

What the planner knows of the world is its *planning scene*:

- ``perceived`` (the default, as the real rig): the table, and the object only as the robot saw it: the points
  of the last scan (the preprocessed object cloud, in the believed world frame), each voxel of
  ``OBSTACLE_VOXEL_M`` a sphere of ``OBSTACLE_RADIUS_M``, like an occupancy map of one view. The planning model
  is the rig without the object (and with nominal kinematics); before a scan it knows only the table.
- ``true``: an oracle that checks against the true object at its true pose (the physics model itself), kept
  for measuring what perception costs.
"""

from __future__ import annotations

import copy

import mujoco
import numpy as np

STEP_RAD = np.radians(4.0)    # sample spacing along a joint path
MARGIN_M = 0.003              # contacts closer than this count (a small safety margin)
OBSTACLE_VOXEL_M = 0.01       # the perceived object: one sphere per occupied 1 cm voxel of the scan ...
OBSTACLE_RADIUS_M = 0.007     # ... covering its points (a voxel's half diagonal is 8.7 mm; points lie on faces)
MAX_OBSTACLES = 600           # spheres in the planning model (a 25 x 25 cm face at 1 cm is 625 voxels)
_PARKED_M = (0.0, 0.0, -10.0)  # unused spheres, far below the floor


def moving_geoms(model: mujoco.MjModel) -> np.ndarray:
    """Mask of the geoms of every body below ``base_link`` (the moving robot)."""
    base = model.body("base_link").id
    moving = np.zeros(model.nbody, bool)
    for b in range(model.nbody):
        p = b
        while p != 0 and p != base:
            p = model.body_parentid[p]
        moving[b] = p == base and b != base
    return moving[model.geom_bodyid]


def add_obstacle_spheres(spec: mujoco.MjSpec, n: int = MAX_OBSTACLES) -> None:
    """Add ``n`` parked sphere geoms ``obstacle_<i>`` to the world body of a planning model."""
    for i in range(n):
        g = spec.worldbody.add_geom(name=f"obstacle_{i}", type=mujoco.mjtGeom.mjGEOM_SPHERE,
                                    size=[OBSTACLE_RADIUS_M, 0, 0], pos=list(_PARKED_M))
        g.contype, g.conaffinity, g.group = 1, 1, 5


class ClearanceChecker:
    """Checks robot configurations and joint paths against a planning scene (module docstring).

    ``model``: the planning model (for ``perceived``: the rig without the object, with obstacle spheres; for
    ``true``: the physics model). It is copied: the margins and obstacle spheres go into the copy, and later
    changes to ``model`` are not seen. ``state_source``: the data whose ``qpos`` the checks start from (the
    object's pose for ``true``); the arm joints are then set to the configuration checked.
    """

    def __init__(self, model: mujoco.MjModel, arm_qpos_adr: np.ndarray, state_source: mujoco.MjData | None = None,
                 object_body_id: int | None = None, margin_m: float = MARGIN_M):
        m = copy.copy(model)     # MjModel's copy is a deep copy (mj_copyModel)
        self.model = m
        self.margin_m = float(margin_m)
        self.arm_qpos_adr = np.asarray(arm_qpos_adr, int)
        self._source = state_source
        self._moving_geom = moving_geoms(m)
        # contacts are generated for pairs closer than the larger of their geoms' margins; the broadphase reads
        # each body's compiled body_margin (the largest of its geoms'), so both are set
        m.geom_margin[:] = 0.0
        m.geom_margin[self._moving_geom] = self.margin_m
        m.body_margin[:] = 0.0
        np.maximum.at(m.body_margin, m.geom_bodyid, m.geom_margin)
        self.data = mujoco.MjData(m)
        env_bodies = {m.body("world").id}
        if object_body_id is not None:
            env_bodies.add(object_body_id)
        self._env_geom = np.isin(m.geom_bodyid, list(env_bodies))
        self._obstacles = np.array([i for i in range(m.ngeom) if (m.geom(i).name or "").startswith("obstacle_")],
                                   dtype=int)
        if len(self._obstacles):
            # the obstacle spheres are world geoms moved after compiling: the world body's bounding-volume
            # hierarchy (the midphase) was built with them parked and would never report them
            m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_MIDPHASE)
            m.geom_contype[self._obstacles] = m.geom_conaffinity[self._obstacles] = 0   # parked: none collide
        self.n_obstacles = 0
        # The placed spheres only take part in a check when some robot geom's bounding sphere, grown by its
        # margin, reaches the box around them: otherwise MuJoCo's own bounding-sphere test would reject every
        # robot-sphere pair, so leaving them out finds the same contacts for a quarter of the cost.
        self._robot_geoms = np.flatnonzero(self._moving_geom)
        self._robot_reach_m = m.geom_rbound[self._robot_geoms] + m.geom_margin[self._robot_geoms]
        self._robot_bounded = bool(np.all(m.geom_rbound[self._robot_geoms] > 0))   # no plane among them
        self._obstacle_box: tuple[np.ndarray, np.ndarray] | None = None
        self._obstacles_on = False

    def set_obstacles(self, points_m: np.ndarray | None) -> int:
        """The perceived object: one sphere per occupied voxel of ``points_m`` ((N, 3), world frame); None or
        empty = nothing perceived. Returns the number of spheres placed (at most the model's pool)."""
        m = self.model
        centres = np.zeros((0, 3))
        if points_m is not None and len(points_m):
            p = np.asarray(points_m, float)
            cell = np.floor(p / OBSTACLE_VOXEL_M).astype(np.int64)
            _, inv = np.unique(cell, axis=0, return_inverse=True)
            inv = inv.ravel()
            sums = np.zeros((inv.max() + 1, 3))
            np.add.at(sums, inv, p)
            centres = sums / np.bincount(inv)[:, None]
        k = min(len(centres), len(self._obstacles))
        if len(centres) > k:     # keep an even subset rather than one end of the cloud
            centres = centres[np.linspace(0, len(centres) - 1, k).round().astype(int)]
        m.geom_pos[self._obstacles] = _PARKED_M
        m.geom_pos[self._obstacles[:k]] = centres
        self.n_obstacles = int(k)
        m.geom_contype[self._obstacles] = m.geom_conaffinity[self._obstacles] = 0   # on again when in reach
        self._obstacles_on = False
        self._obstacle_box = None
        if k:
            r = float(m.geom_rbound[self._obstacles[:k]].max())
            self._obstacle_box = (centres.min(axis=0) - r, centres.max(axis=0) + r)
        return self.n_obstacles

    def _switch_obstacles(self, on: bool) -> None:
        """The placed spheres collide (``on``) or not; the parked ones never do."""
        if on != self._obstacles_on:
            used = self._obstacles[:self.n_obstacles]
            self.model.geom_contype[used] = self.model.geom_conaffinity[used] = int(on)
            self._obstacles_on = on

    def _obstacles_in_reach(self) -> bool:
        """Whether a robot geom (at the data's current kinematics) may come within its margin of a placed
        sphere: its bounding sphere grown by the margin reaches the spheres' box (conservative)."""
        if self._obstacle_box is None:         # no sphere placed
            return False
        if not self._robot_bounded:
            return True
        lo, hi = self._obstacle_box
        p = self.data.geom_xpos[self._robot_geoms]
        gap = np.maximum(lo - p, 0.0) + np.maximum(p - hi, 0.0)
        return bool(np.any(np.einsum("ij,ij->i", gap, gap) <= self._robot_reach_m ** 2))

    def _sync(self) -> None:
        if self._source is not None:
            self.data.qpos[:] = self._source.qpos

    def config_clear(self, q6) -> bool:
        """True when the robot at ``q6`` touches no obstacle of the planning scene."""
        self._sync()
        return self._clear_at(np.asarray(q6, float))

    def _clear_at(self, q6: np.ndarray) -> bool:
        m, d = self.model, self.data
        d.qpos[self.arm_qpos_adr] = q6
        mujoco.mj_kinematics(m, d)     # poses, then contacts: nothing else of mj_fwdPosition is read
        if self._obstacle_box is not None:
            self._switch_obstacles(self._obstacles_in_reach())
        mujoco.mj_collision(m, d)
        for i in range(d.ncon):        # every contact is nearer than the margin (the model's geom margins)
            c = d.contact[i]
            g1, g2 = c.geom1, c.geom2
            if (self._moving_geom[g1] and self._env_geom[g2]) or (self._moving_geom[g2] and self._env_geom[g1]):
                return False
        return True

    def path_clear(self, q_from, q_to) -> bool:
        """True when the straight joint-space path from ``q_from`` to ``q_to`` is clear (both ends included)."""
        q0, q1 = np.asarray(q_from, float), np.asarray(q_to, float)
        n = max(2, int(np.ceil(np.max(np.abs(q1 - q0)) / STEP_RAD)) + 1)
        self._sync()
        # check the end first (most likely to collide), then the rest from the start
        for s in np.concatenate([[1.0], np.linspace(0.0, 1.0, n)[:-1]]):
            if not self._clear_at(q0 + s * (q1 - q0)):
                return False
        return True
