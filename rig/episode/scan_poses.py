"""The scan: four predefined wrist-camera viewpoints, cycled across attempts, and one RGB-D capture (facts §1).

The four scan poses are arm configurations from which ``wrist_camera`` looks at the centre of the workspace
(facts §2: ``base_link`` x in [-0.7, -0.3], y in [-0.25, 0.25]) from four directions: obliquely from the left
(azimuth +30 deg about the workspace centre, seen from the robot's side), obliquely from the right (-30 deg),
steeply from above (75 deg elevation) and low from the front (45 deg). A UR5 (850 mm reach) on the same table
cannot put the camera behind or beside a workspace whose far edge is 0.7 m away and still see all of it with
the colour camera's 69 x 42 deg field of view, so the four views fan out over the reachable half-space.
Each is found once per model by IK on the camera pose (``world_T_optical`` -> ``world_T_tcp`` through the
model's fixed ``tcp_T_optical``), searching the viewing distance (and then the elevation) from the preferred
one until the pose is reachable and every corner of the workspace volume (table to ``VIEW_VOLUME_TOP_M`` above
it) projects inside the image, within the depth range. They are therefore fixed by the geometry of the rig,
the same for every episode, and the index is recorded in the episode. For the default camera geometry they are
a table (:mod:`rig.episode.scan_table`, written by ``python -m rig.episode.scan_poses`` and checked against the
search by the tests), as the real rig's four viewpoints are taught joint configurations; any other camera
geometry is searched once per process.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rig.config import Config
from rig.episode import scan_table
from rig.episode.placement import WORKSPACE_X_M, WORKSPACE_Y_M
from rig.frames import T_inv, make_T
from rig.model.scene import build_scene
from rig.robot.arm import Arm
from rig.sensing.pinhole import Intrinsics, look_at_world_R_optical

# (azimuth, elevation) of the camera seen from the workspace centre; azimuth 0 = towards the robot (+x)
SCAN_VIEWS_DEG = ((30.0, 45.0), (-30.0, 45.0), (0.0, 75.0), (0.0, 45.0))
WORKSPACE_CENTRE_M = np.array([(WORKSPACE_X_M[0] + WORKSPACE_X_M[1]) / 2, (WORKSPACE_Y_M[0] + WORKSPACE_Y_M[1]) / 2,
                               0.05])
VIEW_VOLUME_TOP_M = 0.15   # objects up to 15 cm tall are wholly in view anywhere in the workspace


def workspace_corners() -> np.ndarray:
    xs, ys, zs = WORKSPACE_X_M, WORKSPACE_Y_M, (0.0, VIEW_VOLUME_TOP_M)
    return np.array([[x, y, z] for x in xs for y in ys for z in zs])


def look_at_optical(camera_pos, target) -> np.ndarray:
    """``world_T_optical`` of a camera at ``camera_pos`` looking at ``target`` (z forward, image y down)."""
    return make_T(look_at_world_R_optical(camera_pos, target), camera_pos)


def tcp_T_optical(scene) -> np.ndarray:
    """The fixed hand-eye transform: the optical frame of ``wrist_camera`` in the ``tcp`` frame."""
    return scene.tcp_T_camera_optical()


def points_in_view(optical_T_points: np.ndarray, points_m: np.ndarray, intr, min_range_m: float,
                   max_range_m: float, margin_px: float) -> bool:
    """Every point (in the frame ``optical_T_points`` maps from) projects inside the image, ``margin_px`` from
    its border, and lies within the depth range."""
    T = optical_T_points
    pc = (T[:3, :3] @ np.asarray(points_m, float).T).T + T[:3, 3]
    z = pc[:, 2]
    if np.any(z < min_range_m) or np.any(z > max_range_m):
        return False
    u = intr.fx * pc[:, 0] / z + intr.cx
    v = intr.fy * pc[:, 1] / z + intr.cy
    return bool(np.all((u >= margin_px) & (u <= intr.width - 1 - margin_px) &
                       (v >= margin_px) & (v <= intr.height - 1 - margin_px)))


def views_workspace(world_T_opt: np.ndarray, intr, min_range_m: float, max_range_m: float,
                    margin_px: float = 4.0) -> bool:
    """Every workspace corner projects inside the image and lies within the depth range."""
    return points_in_view(T_inv(world_T_opt), workspace_corners(), intr, min_range_m, max_range_m, margin_px)


def object_in_view(world_T_object: np.ndarray, vertices_m: np.ndarray, world_T_opt: np.ndarray, intr,
                   min_range_m: float, max_range_m: float, margin_px: float = 2.0) -> bool:
    """Every vertex of the object (object frame, m) at ``world_T_object`` projects inside the image and lies
    within the depth range of a camera at ``world_T_opt``: the object is wholly in view."""
    return points_in_view(T_inv(world_T_opt) @ world_T_object, vertices_m, intr, min_range_m, max_range_m,
                          margin_px)


@dataclass(frozen=True)
class ScanPose:
    index: int
    q: np.ndarray                 # (6,) arm joint angles, rad
    world_T_optical: np.ndarray   # camera optical pose at q
    distance_m: float
    elevation_deg: float
    azimuth_deg: float


def view_world_T_optical(azimuth_deg: float, elevation_deg: float, distance_m: float) -> np.ndarray:
    """``world_T_optical`` of a camera ``distance_m`` from the workspace centre, in the direction (azimuth,
    elevation; :data:`SCAN_VIEWS_DEG`), looking at the centre."""
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    cam = WORKSPACE_CENTRE_M + distance_m * np.array([np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)])
    return look_at_optical(cam, WORKSPACE_CENTRE_M)


def find_scan_poses(scene, arm, intr, min_range_m: float, max_range_m: float) -> list[ScanPose]:
    """The four scan poses of this rig (see the module docstring). Raises RuntimeError if one is not found."""
    h_T_opt = tcp_T_optical(scene)
    opt_T_tcp = T_inv(h_T_opt)
    poses = []
    q_seed = np.asarray(scene.home_qpos, float)
    for k, (az, elev0) in enumerate(SCAN_VIEWS_DEG):
        best, best_cost = None, np.inf
        for elev in (elev0, elev0 + 5.0, elev0 - 5.0, elev0 + 10.0, elev0 - 10.0):
            for dist in np.arange(0.55, 0.951, 0.025):
                w_T_opt = view_world_T_optical(az, elev, dist)
                if not views_workspace(w_T_opt, intr, min_range_m, max_range_m):
                    continue
                q = arm.ik(w_T_opt @ opt_T_tcp, q_init=q_seed)
                if q is None:
                    continue
                # prefer the preferred elevation, then the configuration closest to home (short, natural moves)
                cost = abs(elev - elev0) / 5.0 + float(np.max(np.abs(np.asarray(q) - q_seed)))
                if cost < best_cost:
                    best_cost = cost
                    best = ScanPose(index=k, q=np.asarray(q, float), world_T_optical=w_T_opt,
                                    distance_m=float(dist), elevation_deg=float(elev), azimuth_deg=float(az))
            if best is not None:
                break
        if best is None:
            raise RuntimeError(f"no reachable scan pose {k} (azimuth {az} deg) sees the whole workspace")
        poses.append(best)
    return poses


_CACHE: dict = {}   # per process: camera settings -> the four scan poses (robot and camera geometry only)

#: The camera settings the search reads (:func:`find_scan_poses`): the intrinsics and the depth range.
GEOMETRY_FIELDS = ("width_px", "height_px", "fx_px", "fy_px", "cx_px", "cy_px", "min_range_m", "max_range_m")


def camera_geometry(camera) -> dict:
    """The settings of ``camera`` (:class:`rig.config.CameraConfig`) the scan poses depend on."""
    return {name: getattr(camera, name) for name in GEOMETRY_FIELDS}


def tabled_scan_poses(camera) -> list[ScanPose] | None:
    """The scan poses of :mod:`rig.episode.scan_table` if ``camera`` has the geometry they were found for,
    else None. The table holds what the search finds on the nominal rig (tests/test_scan.py checks it), so a
    process need not search for the default camera (about 0.6 s of IK)."""
    if camera_geometry(camera) != scan_table.CAMERA_GEOMETRY:
        return None
    return [ScanPose(index=k, q=np.array(q_rad, dtype=float), world_T_optical=view_world_T_optical(az, elev, dist),
                     distance_m=dist, elevation_deg=elev, azimuth_deg=az)
            for k, (az, elev, dist, q_rad) in enumerate(scan_table.POSES)]


def scan_poses_for(camera, scene=None, arm=None) -> list[ScanPose]:
    """The four scan poses for these camera settings (:class:`rig.config.CameraConfig`): the table's for the
    default camera geometry (:func:`tabled_scan_poses`), else found once per process (about 0.6 s of IK) and
    remembered. ``scene``/``arm``: a nominal scene and arm to search with (a bare scene is built if absent).
    Raises RuntimeError if no pose works (see :func:`find_scan_poses`)."""
    if camera not in _CACHE:
        poses = tabled_scan_poses(camera)
        _CACHE[camera] = search_scan_poses(camera, scene, arm) if poses is None else poses
    return _CACHE[camera]


def search_scan_poses(camera, scene=None, arm=None) -> list[ScanPose]:
    """:func:`find_scan_poses` for these camera settings, on ``scene``/``arm`` or on a bare nominal scene."""
    if scene is None:
        scene = build_scene(Config(camera=camera))
        scene.reset()
        arm = Arm(scene)
    return find_scan_poses(scene, arm, Intrinsics.from_config(camera), camera.min_range_m, camera.max_range_m)


def remember_scan_poses(camera, poses) -> None:
    """Take scan poses found elsewhere (the campaign's parent process, for its workers) for these camera
    settings, so that a worker does not search again; the search is deterministic, so they are the same."""
    if poses:
        _CACHE.setdefault(camera, list(poses))


def table_source(camera, poses: list[ScanPose]) -> str:
    """The text of :mod:`rig.episode.scan_table` for ``poses`` found for ``camera``."""
    def joints(q) -> str:
        return ", ".join(repr(float(v)) for v in q)

    rows = "\n".join(f"    ({p.azimuth_deg!r}, {p.elevation_deg!r}, {float(p.distance_m)!r},\n"
                     f"     ({joints(p.q[:3])},\n      {joints(p.q[3:])})),"
                     for p in poses)
    geometry = ",\n".join(f"    {k!r}: {v!r}" for k, v in camera_geometry(camera).items())
    return f'''"""The four scan poses of the default camera geometry, as :func:`rig.episode.scan_poses.find_scan_poses`
finds them on the nominal rig: written by ``python -m rig.episode.scan_poses``, not by hand.

Regenerate it after a change to the arm, the tool stack, the camera's default geometry or the search;
tests/test_scan.py fails until then. A process takes these instead of searching (about 0.6 s of IK), as the real
rig replays four taught viewpoints.
"""

#: The camera settings the poses were found for (rig.episode.scan_poses.GEOMETRY_FIELDS).
CAMERA_GEOMETRY = {{
{geometry},
}}

#: One row per scan index: (azimuth_deg, elevation_deg, distance_m, the arm's joint angles in rad, shoulder_pan
#: to wrist_3). The camera pose follows from the first three (rig.episode.scan_poses.view_world_T_optical).
POSES = (
{rows}
)
'''


if __name__ == "__main__":
    from pathlib import Path

    from rig.config import CameraConfig

    cam = CameraConfig()
    found = search_scan_poses(cam)
    out = Path(__file__).with_name("scan_table.py")
    out.write_text(table_source(cam, found))
    print(f"wrote {out.name}: {len(found)} scan poses")
