"""The labels and the episode's integrity checks, with their explicit thresholds.

- **Held**: both pads touch the object with a normal force of at least :data:`HOLD_FORCE_N` each.
- **Success** (after the lift), the real label's meaning ("the gripper closed on the object and lifted it"; the
  real rig read the gripper's object-detected status after the lift): held, the gripper not fully closed (pad
  gap at least :data:`MIN_GAP_M`), and the object lifted: off the table, its centre of mass at least
  :data:`MIN_RISE_M` higher than before. An object that hangs or has turned in the grip but is off the table is a
  success; whether it is secure is the stability test's question.
- **Stable** (after the stability test, ``rig.episode.phases.shake``): the object stayed secure: no contact
  loss longer than ``protocol.contact_loss_s``, still held at the end, and its motion relative to the ``tcp``
  below ``protocol.slip_threshold_mm`` and ``protocol.pivot_threshold_deg`` (checked every
  :data:`CHECK_PERIOD_S` of sim time).
- **Invalid**: a MuJoCo warning or a non-finite state, or the object leaving the scene (below the table or
  beyond 2 m): :func:`check_physics`, which the runner calls after every phase, raises :class:`EpisodeInvalid`
  with the reason naming the phase (``non-finite state during lift``).
"""

from __future__ import annotations

import mujoco
import numpy as np

from rig.episode.context import EpisodeInvalid

HOLD_FORCE_N = 1.0       # a pad "touches" the object with at least this normal force
MIN_GAP_M = 0.002        # below this pad gap the gripper counts as fully closed (nothing between the pads)
MIN_RISE_M = 0.02        # lifted: the centre of mass 2 cm higher than before the lift (and off the table)
CHECK_PERIOD_S = 0.010   # the stability test's hold and slip checks

_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL,
             mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_CONTACTFULL,
             mujoco.mjtWarning.mjWARN_CNSTRFULL)


def check_physics(scene, where: str) -> None:
    """Raise :class:`EpisodeInvalid` on a MuJoCo warning, a non-finite state or an object out of the scene."""
    d = scene.data
    for w in _WARNINGS:
        if d.warning[w].number > 0:
            raise EpisodeInvalid(f"physics warning {w.name} during {where}")
    if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
        raise EpisodeInvalid(f"non-finite state during {where}")
    p = scene.world_T_object()[:3, 3]
    if p[2] < -0.05 or abs(p[0]) > 2.0 or abs(p[1]) > 2.0:
        raise EpisodeInvalid(f"object left the scene during {where}")


def object_in_tcp(scene) -> np.ndarray:
    """The object's centre of mass in the tcp frame (m)."""
    d, tcp = scene.data, scene.tcp_site_id
    return d.site_xmat[tcp].reshape(3, 3).T @ (d.xipos[scene.object_body_id] - d.site_xpos[tcp])


def object_R_in_tcp(scene) -> np.ndarray:
    """The object's orientation in the tcp frame (3x3)."""
    R_tcp = scene.data.site_xmat[scene.tcp_site_id].reshape(3, 3)
    R_obj = scene.data.xmat[scene.object_body_id].reshape(3, 3)
    return R_tcp.T @ R_obj


def touches_table(scene) -> bool:
    """Whether any of the object's geoms is in contact with the table."""
    d, m = scene.data, scene.model
    n = d.ncon
    if n == 0:
        return False
    g1, g2 = d.contact.geom1[:n], d.contact.geom2[:n]
    t, b = scene.table_geom_id, scene.object_body_id
    other = np.where(g1 == t, g2, np.where(g2 == t, g1, -1))
    other = other[other >= 0]
    return bool(np.any(m.geom_bodyid[other] == b))


def holds(contacts) -> bool:
    """Whether these contacts (:class:`rig.robot.gripper.ObjectContacts`) hold the object: both fingers press on
    it with at least HOLD_FORCE_N each, on any of their links (an encompassing grip holds it with the proximal
    links too)."""
    fl, fr = contacts.fingers
    return fl >= HOLD_FORCE_N and fr >= HOLD_FORCE_N


def held(gripper, scene) -> tuple[bool, float]:
    """(the object is held now (:func:`holds`), the mean pad normal force N)."""
    c = gripper.object_contacts(scene.object_body_id)
    return holds(c), 0.5 * (c.pads[0] + c.pads[1])
