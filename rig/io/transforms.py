"""The frame tree of an episode file: ``/tf_static`` holds every fixed frame, ``/tf`` every moving body.

A MuJoCo body is a frame named after it (:func:`rig.io.scene_geometry.frame_names`) whose parent is its MuJoCo
parent body's frame, so Foxglove shows the model's kinematic tree. Which topic a frame is on:

- **fixed** (``/tf_static``): a body welded to its parent (no joint, not a mocap body), whose pose in its
  parent is the model's ``body_pos`` / ``body_quat``; the optical frame of the wrist camera
  (:data:`rig.io.topics.OPTICAL_FRAME`) under the body that carries the camera (the camera's ``cam_pos`` /
  ``cam_quat`` turned to the optical convention, :data:`rig.frames.CAM_R_OPTICAL`); and the named sites asked
  for (the grasp frame ``tcp``, the tool flange ``flange``) under their bodies. One FrameTransforms message
  with all of them, stamped at the episode start: Foxglove keeps a transform until it is replaced, and after a
  seek it is given the latest message of each topic, so one message holding the whole fixed tree keeps every
  fixed frame resolvable at any time of the episode.
- **moving** (``/tf``): every body with a joint (or mocap), relative to its parent, one FrameTransforms per
  pose sample holding all of them (again so that the latest message alone is the whole moving tree), each value
  rounded to float32 (:func:`float32_precise`: the schema's doubles hold float32 values, which compress).

The frame names are the model's names, so they are the same in every episode of a rig and across rigs that
share the robot; a name used twice (a site named like a body) is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from rig.frames import CAM_R_OPTICAL, mat_to_quat_wxyz_mujoco, quat_mul_wxyz, quat_rotate_wxyz
from rig.io import wire
from rig.io.scene_geometry import frame_names
from rig.io.topics import OPTICAL_FRAME

#: The optical frame in a MuJoCo camera's frame as a quaternion w x y z: a half turn about x
#: (:data:`rig.frames.CAM_R_OPTICAL`).
CAM_Q_OPTICAL = mat_to_quat_wxyz_mujoco(CAM_R_OPTICAL)


def _unit_wxyz(q) -> np.ndarray:
    q = np.asarray(q, dtype=float)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    return np.where(q[..., :1] < 0, -q, q)


def parent_relative_poses(parent_ids: np.ndarray, world_pos: np.ndarray,
                          world_quat_wxyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``parent_T_body`` of every body from world poses.

    Args:
        parent_ids: (nbody,) MuJoCo ``body_parentid``.
        world_pos: (S, nbody, 3) world positions, metres.
        world_quat_wxyz: (S, nbody, 4) world orientations, w x y z.

    Returns:
        Positions (S, nbody, 3) and unit quaternions (S, nbody, 4, w x y z, w >= 0) of each body in its
        parent body's frame (body 0, the world, is its own parent and gets the identity).
    """
    q = np.asarray(world_quat_wxyz, dtype=float)
    norm = np.linalg.norm(q, axis=-1, keepdims=True)
    if np.any(norm < 1e-9) or not np.all(np.isfinite(q)):
        raise ValueError("tf_xquat holds a zero or non-finite quaternion")
    q = q / norm
    p = np.asarray(world_pos, dtype=float)
    qp, pp = q[:, parent_ids], p[:, parent_ids]
    qp_conj = qp * np.array([1.0, -1.0, -1.0, -1.0])
    rel_q = _unit_wxyz(quat_mul_wxyz(qp_conj, q))
    rel_p = quat_rotate_wxyz(qp_conj, p - pp)
    return rel_p, rel_q


def float32_precise(a) -> np.ndarray:
    """``a`` rounded to the nearest float32 values, as float64: what ``/tf`` and the candidates' poses carry in
    the schemas' doubles. Relative error 6e-8 (0.06 um at 1 m, 1e-7 rad): far below what a viewer draws (it
    renders in float32), while the bits beyond float32 of a simulated pose, which zstd cannot compress, go.
    The records (``/episode/result``) keep every pose at full precision."""
    return np.asarray(a, dtype=np.float64).astype(np.float32).astype(np.float64)


def _xyz(a) -> tuple[float, float, float]:
    """A 3-vector as a tuple of floats."""
    x, y, z = map(float, a)
    return x, y, z


def _wxyz(a) -> tuple[float, float, float, float]:
    """A quaternion (w x y z) as a tuple of floats."""
    w, x, y, z = map(float, a)
    return w, x, y, z


@dataclass(frozen=True)
class StaticFrame:
    """One fixed frame: ``parent_T_child`` = (``position`` m, ``quat_wxyz`` unit, w >= 0)."""

    parent: str
    child: str
    position: tuple[float, float, float]
    quat_wxyz: tuple[float, float, float, float]


@dataclass(frozen=True)
class FrameTree:
    """The frames of one model: which are fixed (``static``) and which bodies move (``moving``)."""

    names: tuple[str, ...]             # frame of every body, index = body id
    parent_ids: np.ndarray             # MuJoCo body_parentid
    moving: np.ndarray                 # ids of the bodies on /tf, ascending
    static: tuple[StaticFrame, ...]    # the /tf_static frames: fixed bodies by id, then the optical frame, sites

    @classmethod
    def from_model(cls, model: mujoco.MjModel, camera: str | None = None,
                   sites: tuple[str, ...] = ()) -> FrameTree:
        """The tree of ``model``; ``camera``: the MuJoCo camera (fixed to its body) whose optical frame is
        published; ``sites``: named sites published as fixed frames. ValueError if one is missing or a frame
        name is used twice."""
        names = frame_names(model)
        parents = np.asarray(model.body_parentid, dtype=np.int64)
        moving = np.array([b for b in range(1, model.nbody)
                           if model.body_jntnum[b] > 0 or model.body_mocapid[b] >= 0], dtype=np.int64)
        static = [StaticFrame(names[parents[b]], names[b], _xyz(model.body_pos[b]),
                              _wxyz(_unit_wxyz(model.body_quat[b])))
                  for b in range(1, model.nbody) if b not in set(moving.tolist())]
        n_bodies = len(static)
        if camera is not None:
            c = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
            if c < 0:
                raise ValueError(f"camera {camera!r} is not in the model")
            if int(model.cam_mode[c]) != int(mujoco.mjtCamLight.mjCAMLIGHT_FIXED):
                raise ValueError(f"camera {camera!r} is not fixed to its body: its optical frame would move")
            q = _unit_wxyz(quat_mul_wxyz(np.asarray(model.cam_quat[c], dtype=float), CAM_Q_OPTICAL))
            static.append(StaticFrame(names[int(model.cam_bodyid[c])], OPTICAL_FRAME,
                                      _xyz(model.cam_pos[c]), _wxyz(q)))
        for site in sites:
            s = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
            if s < 0:
                raise ValueError(f"site {site!r} is not in the model")
            static.append(StaticFrame(names[int(model.site_bodyid[s])], site, _xyz(model.site_pos[s]),
                                      _wxyz(_unit_wxyz(model.site_quat[s]))))
        every = list(names) + [f.child for f in static[n_bodies:]]
        dup = next((n for n in every if every.count(n) > 1), None)
        if dup is not None:
            raise ValueError(f"frame name {dup!r} is used twice")
        return cls(names=tuple(names), parent_ids=parents, moving=moving, static=tuple(static))

    def static_message(self, t_ns: int) -> bytes:
        """The serialized ``/tf_static`` FrameTransforms: every fixed frame, stamped ``t_ns``."""
        if not self.static:
            return b""
        ts = wire.timestamp_field(t_ns)
        p = np.array([f.position for f in self.static])
        q = np.array([f.quat_wxyz for f in self.static])
        poses = wire.pose_fields(p, q).tobytes()
        size = wire.POSE_SIZE
        return b"".join(wire.frame_transform_entry(wire.frame_ids_field(f.parent, f.child),
                                                   poses[i * size:(i + 1) * size], ts)
                        for i, f in enumerate(self.static))

    def tf_messages(self, times_ns, xpos, xquat) -> list[bytes]:
        """The serialized ``/tf`` FrameTransforms of S pose samples: every moving body relative to its parent.

        Args:
            times_ns: (S,) sample times, ns.
            xpos: (S, nbody, 3) world positions (``data.xpos`` copies), metres.
            xquat: (S, nbody, 4) world orientations (``data.xquat`` copies), w x y z.
        """
        times_ns = [int(t) for t in times_ns]
        if not times_ns or not len(self.moving):
            return [b"" for _ in times_ns]
        nbody = len(self.names)
        pos, quat = np.asarray(xpos, dtype=float), np.asarray(xquat, dtype=float)
        if pos.shape != (len(times_ns), nbody, 3) or quat.shape != (len(times_ns), nbody, 4):
            raise ValueError(f"tf samples must be ({nbody}, 3) and ({nbody}, 4), got {pos.shape[1:]} and "
                             f"{quat.shape[1:]}")
        rel_p, rel_q = parent_relative_poses(self.parent_ids, pos, quat)
        poses = wire.pose_fields(float32_precise(rel_p[:, self.moving]), float32_precise(rel_q[:, self.moving]))
        ids = [wire.frame_ids_field(self.names[int(self.parent_ids[b])], self.names[int(b)]) for b in self.moving]
        size = wire.POSE_SIZE
        out = []
        heads: dict[int, list[bytes]] = {}    # each entry's key and length, by the timestamp field's length
        for k, t_ns in enumerate(times_ns):
            ts = wire.timestamp_field(t_ns)
            row = memoryview(poses[k].tobytes())
            head = heads.get(len(ts))
            if head is None:
                head = heads[len(ts)] = [wire.frame_transform_entry_key(len(fid) + size + len(ts)) for fid in ids]
            parts: list = []
            for i, fid in enumerate(ids):     # the bytes of wire.frame_transform_entry, without a call each
                parts += (head[i], fid, row[i * size:(i + 1) * size], ts)
            out.append(b"".join(parts))
        return out
