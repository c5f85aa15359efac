"""`collect.py export DIR --format supermarket6dof --to OUT`: a campaign in the real dataset's layout (facts §2).

Layout, one entry per valid attempt (invalid episodes carry no labels and are left out):
``OUT/grasp_ds/json_files/<object_id>/<attempt>.json``, ``rgb_images/<object_id>/<attempt>.png`` (8-bit RGB
stored as a normal PNG, i.e. BGR order for OpenCV readers), ``depth_images/<object_id>/<attempt>.png`` (16-bit,
millimetres, 0 = no return), ``point_clouds/<object_id>/<attempt>.pcd`` (the scan's world-frame cloud, x y z
rgb, metres).

JSON keys as in the real dataset (its messages converted to dicts, ROS order x y z w everywhere):
``object_id``; ``translation`` [x, y, z] and ``rotation`` [x, y, z, w]: the ``base_link`` -> ``camera_link``
transform at the scan (``camera_link`` as in the RealSense ROS driver: x forward, y left, z up; the optical frame
is z forward, x right, y down); ``camera_info`` (sensor_msgs/CameraInfo); ``grasp_pose`` and ``robot_pose``
(geometry_msgs/PoseStamped in ``base_link``: the grasp frame and the UR5 tool flange); ``success`` and
``stable_success`` (0/1).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from rig.campaign.journal import mcap_path, read_campaign_config, read_journal
from rig.errors import InputError
from rig.frames import OPTICAL_R_CAMERA_LINK
from rig.io.atomic import atomic_dir


def _stamp(t_ns: int) -> dict:
    return {"secs": int(t_ns // 1_000_000_000), "nsecs": int(t_ns % 1_000_000_000)}


def pose_stamped(pose: dict, frame_id: str = "base_link", t_ns: int = 0, seq: int = 0) -> dict:
    (x, y, z), (qx, qy, qz, qw) = pose["position"], pose["orientation"]
    return {"header": {"seq": seq, "stamp": _stamp(t_ns), "frame_id": frame_id},
            "pose": {"position": {"x": x, "y": y, "z": z},
                     "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}}


def export_campaign(directory: Path, fmt: str, to: Path) -> int:
    """Write the campaign in the real dataset's layout; returns the number of attempts exported."""
    import cv2

    from rig.io.mcap_reader import read_scan_streams
    from rig.sensing.camera import Intrinsics
    from rig.io.pcd import write_pcd
    from rig.frames import T_from_pose_dict, mat_to_quat_wxyz, wxyz_to_xyzw

    if fmt != "supermarket6dof":
        raise InputError(f"--format {fmt!r}: only supermarket6dof is known")
    directory, to = Path(directory), Path(to)
    if not directory.is_dir():
        raise InputError(f"{directory}: not a directory")
    read_campaign_config(directory)
    records = read_journal(directory)
    if not records:
        raise InputError(f"{directory}: the journal holds no episodes")
    root = to / "grasp_ds"
    try:
        to.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise InputError(f"--to {to}: cannot create: {e.strerror}") from None
    if root.exists():
        raise InputError(f"--to {to}: already holds grasp_ds/")
    n = 0
    with atomic_dir(root) as tmp:           # grasp_ds/ appears whole or not at all
        for r in records:
            if r.get("invalid") is not None:
                continue
            oid, a = int(r["object_id"]), int(r["attempt"])
            scan = read_scan_streams(mcap_path(directory, r["object"], a))
            world_T_opt = np.asarray(scan["world_T_optical"], float)
            R_link = world_T_opt[:3, :3] @ OPTICAL_R_CAMERA_LINK
            q_xyzw = wxyz_to_xyzw(mat_to_quat_wxyz(R_link))
            t_ns = int(scan.get("image_log_time_ns", 0))
            doc = {"object_id": oid,
                   "translation": [float(v) for v in world_T_opt[:3, 3]],
                   "rotation": [float(v) for v in q_xyzw],
                   "camera_info": Intrinsics(**scan["camera_info"]).camera_info_dict(stamp_ns=t_ns),
                   "grasp_pose": pose_stamped(r["grasp_pose"], t_ns=t_ns),
                   "robot_pose": pose_stamped(r["robot_pose"], t_ns=t_ns),
                   "success": int(bool(r["success"])), "stable_success": int(bool(r["stable"]))}
            T_from_pose_dict(r["grasp_pose"])  # a malformed pose fails here, not in a user's loader
            for sub in ("json_files", "rgb_images", "depth_images", "point_clouds"):
                (tmp / sub / str(oid)).mkdir(parents=True, exist_ok=True)
            (tmp / "json_files" / str(oid) / f"{a}.json").write_text(json.dumps(doc, indent=1))
            cv2.imwrite(str(tmp / "rgb_images" / str(oid) / f"{a}.png"),
                        cv2.cvtColor(scan["rgb"], cv2.COLOR_RGB2BGR))
            cv2.imwrite(str(tmp / "depth_images" / str(oid) / f"{a}.png"), scan["depth_mm"].astype(np.uint16))
            write_pcd(tmp / "point_clouds" / str(oid) / f"{a}.pcd", scan["points"], scan.get("colors"))
            n += 1
    return n
