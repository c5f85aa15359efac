"""Small Foxglove message builders shared by the ``/scene`` geometry and the episode writer.

Quaternions cross the boundary here: they come in MuJoCo order **w x y z** and go into the Foxglove
``Quaternion`` (x y z w fields); every one is written explicitly (never the all-zero default).
"""

from __future__ import annotations

from foxglove.messages import Color, Pose, Quaternion, Timestamp, Vector3

#: ``pose()`` arguments of the identity: origin, quaternion w x y z = (1, 0, 0, 0).
IDENTITY_POSE_ARGS = ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0))


def stamp(t_ns: int) -> Timestamp:
    """A Foxglove timestamp from nanoseconds."""
    sec, nsec = divmod(int(t_ns), 1_000_000_000)
    return Timestamp(sec, nsec)


def pose(p, q_wxyz) -> Pose:
    """A Foxglove pose from a position (m) and a MuJoCo-order (w x y z) quaternion."""
    p = [float(v) for v in p]
    w, x, y, z = (float(v) for v in q_wxyz)
    return Pose(position=Vector3(x=p[0], y=p[1], z=p[2]), orientation=Quaternion(x=x, y=y, z=z, w=w))


def color(rgba) -> Color:
    """A Foxglove colour from r, g, b, a in [0, 1]."""
    r, g, b, a = (float(v) for v in rgba)
    return Color(r=r, g=g, b=b, a=a)
