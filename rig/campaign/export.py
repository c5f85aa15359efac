"""`collect.py export DIR --format supermarket6dof --to OUT`: a campaign in the real dataset's layout (facts §2).

Layout, exactly as the dataset's own loaders read it (``data_loading_tools.py``, ``process_clouds.py``,
``GraspLoader.py``), one entry per attempt ``<n>`` (0-based) of object ``<id>`` (the dataset's object id):

- ``OUT/grasp_ds/json_files/<id>/<n>``: the attempt's JSON document, a file with **no extension** (the loaders
  open that name as it is, and list these names to find the processed clouds);
- ``rgb_images/<id>/<n>.png``: 8-bit colour, stored as a normal PNG (BGR order for OpenCV readers);
- ``depth_images/<id>/<n>.png``: 16-bit, millimetres, 0 = no return, as the real data holds it (``cv2.imread``
  with its default flags, as ``data_loading_tools.py`` calls it, returns it as 8-bit 3-channel: the loader's own
  quirk; ``cv2.IMREAD_UNCHANGED`` gives the millimetres);
- ``point_clouds/<id>/<n>.pcd``: the scan's world-frame cloud cropped to the workspace, ``x y z rgb``, metres, at
  the depth image's full resolution: the 16-bit depth image back-projected through its calibration from the camera
  pose the robot computed its cloud with (the record's ``camera_pose``), cropped to the campaign's workspace box
  (:func:`rig.io.mcap_reader.scan_cloud`); the robot's own cloud up to the depth image's millimetre rounding;
- ``point_clouds_processed/<id>/<n>.pcd``: the paper's preprocessing of that cloud
  (:func:`rig.sensing.cloud.preprocess`: crop, table plane removed, outliers removed, 1024 points), ``x y z
  normal_x normal_y normal_z``, what ``process_clouds.py`` writes and ``GraspLoader.py`` reads.

JSON keys as in the real dataset (its messages converted to dicts, ROS order x y z w everywhere):
``object_id``; ``translation`` [x, y, z] and ``rotation`` [x, y, z, w]: the ``base_link`` -> ``camera_link``
transform at the scan (``camera_link`` as in the RealSense ROS driver: x forward, y left, z up; the optical frame
is z forward, x right, y down); ``camera_info`` (sensor_msgs/CameraInfo); ``grasp_pose`` and ``robot_pose``
(geometry_msgs/PoseStamped in ``base_link``: the grasp frame and the UR5 tool flange); ``success`` and
``stable_success`` (0/1).

The loaders iterate every object and every attempt, so the export needs every attempt of every exported object
labelled: a campaign that is still running, has a malformed or rule-breaking journal line, an episode file that
is not whole or does not hold its journal line, or an attempt without a labelled try (missing, or invalid after
the last retry) is refused (exit 2), unless ``allow_incomplete`` (``--allow-incomplete``), which writes the
labelled attempts and names the others in a warning. The dataset's loaders read objects 1..20 and attempts
0..74; a note on stderr says when an export holds fewer. A campaign without one labelled attempt is refused
(nothing written). ``grasp_ds/`` appears whole or not at all; a failed export leaves ``OUT`` as it was (a folder it
created is removed). One export at a time writes into ``OUT`` (a lock on the folder itself), and the temporary
folder an export killed before its end left there is removed by the next export into it.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import shutil
import sys
from pathlib import Path

import cv2
import numpy as np

from rig.atomic import atomic_dir, is_temporary, make_dirs
from rig.campaign.check import Campaign, episode_problem, readable_campaign
from rig.campaign.journal import mcap_path
from rig.campaign.lock import CampaignLock
from rig.episode.context import draw_generators
from rig.episode.record import EpisodeRecord
from rig.errors import InputError
from rig.frames import OPTICAL_R_CAMERA_LINK, T_from_pose_dict, mat_to_quat_wxyz, wxyz_to_xyzw
from rig.io.mcap_reader import read_episode, scan_streams
from rig.io.pcd import write_pcd
from rig.sensing.cloud import preprocess
from rig.sensing.pinhole import Intrinsics

#: The dataset's folders under ``grasp_ds/`` and the extension of each one's files (facts §2).
FOLDERS = {"json_files": "", "rgb_images": ".png", "depth_images": ".png", "point_clouds": ".pcd",
           "point_clouds_processed": ".pcd"}
#: What the dataset's loaders iterate: objects 1..20, attempts 0..74.
DATASET_OBJECTS, DATASET_ATTEMPTS = 20, 75


def _stamp(t_ns: int) -> dict:
    return {"secs": int(t_ns // 1_000_000_000), "nsecs": int(t_ns % 1_000_000_000)}


def pose_stamped(pose: dict, frame_id: str = "base_link", t_ns: int = 0, seq: int = 0) -> dict:
    (x, y, z), (qx, qy, qz, qw) = pose["position"], pose["orientation"]
    return {"header": {"seq": seq, "stamp": _stamp(t_ns), "frame_id": frame_id},
            "pose": {"position": {"x": x, "y": y, "z": z},
                     "orientation": {"x": qx, "y": qy, "z": qz, "w": qw}}}


def dataset_path(root: Path, folder: str, object_id: int, attempt: int) -> Path:
    """``root/<folder>/<object_id>/<attempt><ext>``: the name the dataset's loaders build."""
    return Path(root) / folder / str(int(object_id)) / f"{int(attempt)}{FOLDERS[folder]}"


def _describe(attempts: dict[str, list[int]]) -> str:
    return "; ".join(f"{name} {a[:8]}{'...' if len(a) > 8 else ''}" for name, a in attempts.items())


def _prepare_to(to: Path) -> list[Path]:
    """Check that ``to`` can take ``grasp_ds/`` and create it if needed; the folders created, deepest first."""
    if str(to).strip() == "":
        raise InputError("--to '': an empty directory name")
    if to.exists() or to.is_symlink():
        if not to.is_dir():
            raise InputError(f"--to {to}: not a directory")
        if (to / "grasp_ds").exists() or (to / "grasp_ds").is_symlink():
            raise InputError(f"--to {to}: already holds grasp_ds/")
        if not os.access(to, os.W_OK | os.X_OK):
            raise InputError(f"--to {to}: not writable")
        return []
    probe = to.parent
    while not (probe.exists() or probe.is_symlink()):
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise InputError(f"--to {to}: cannot be created ({probe} is not a writable directory)")
    return make_dirs(to, "--to")


def remove_dead_temporaries(to: Path) -> list[Path]:
    """The temporary ``grasp_ds/`` folders (``.grasp_ds.<random>.tmp``) that an export killed before its rename
    left in ``to``, removed; called under the lock of ``to``, so none belongs to a live export."""
    gone = [p for p in to.iterdir() if p.name.startswith(".grasp_ds.") and is_temporary(p.name) and p.is_dir()
            and not p.is_symlink()]
    for p in gone:
        shutil.rmtree(p, ignore_errors=True)
    return gone


def _exportable(directory: Path, camp: Campaign, gaps: dict, allow_incomplete: bool) -> list[EpisodeRecord]:
    """The campaign's records to export, or InputError: none labelled, or attempts not run or unlabelled without
    ``allow_incomplete``."""
    records = [r for r in camp.records() if r.object in camp.objects]
    if not records:
        raise InputError(f"{directory}: the journal holds no episodes")
    if not any(r.invalid is None for r in records):
        raise InputError(f"{directory}: no attempt to export: none of its {len(records)} journalled attempts has a "
                         f"labelled try; nothing written")
    missing, unlabelled = gaps["missing"], gaps["unlabelled"]
    if (missing or unlabelled) and not allow_incomplete:
        why = []
        if missing:
            why.append(f"attempts not run: {_describe(missing)} (finish it with `run ... --resume`)")
        if unlabelled:
            why.append(f"attempts without a labelled try: {_describe(unlabelled)}")
        raise InputError(f"{directory}: the dataset's loaders read every attempt of every object, and this "
                         f"campaign lacks some: {'; '.join(why)}; --allow-incomplete exports the labelled "
                         f"attempts only")
    return records


def export_campaign(directory: Path, fmt: str, to: Path, allow_incomplete: bool = False) -> int:
    """Write the campaign in the real dataset's layout; returns the number of attempts exported."""
    if fmt != "supermarket6dof":
        raise InputError(f"--format {fmt!r}: only supermarket6dof is known")
    directory, to = Path(directory), Path(to)
    camp, gaps = readable_campaign(directory, "export")
    if to.resolve().is_relative_to(directory.resolve()):
        raise InputError(f"--to {to}: inside the campaign {directory} (the export would change the campaign it "
                         f"reads; give a folder outside it)")
    records = _exportable(directory, camp, gaps, allow_incomplete)
    missing, unlabelled = gaps["missing"], gaps["unlabelled"]
    made = _prepare_to(to)
    try:
        with CampaignLock.acquire(to, "--to", busy="another export is writing into it; wait for it to end"):
            if (to / "grasp_ds").exists() or (to / "grasp_ds").is_symlink():
                raise InputError(f"--to {to}: already holds grasp_ds/")     # again, under the lock
            remove_dead_temporaries(to)
            n = _write(directory, camp, records, to / "grasp_ds")
    except BaseException:
        for p in made:
            with contextlib.suppress(OSError):
                p.rmdir()
        raise
    proto = camp.config.protocol
    if missing or unlabelled:
        print(f"warning: exported the labelled attempts only; left out: {_describe(missing)} {_describe(unlabelled)}"
              .rstrip(), file=sys.stderr)
    if len(camp.objects) != DATASET_OBJECTS or proto.attempts != DATASET_ATTEMPTS:
        print(f"note: this export holds {len(camp.objects)} object(s) x {proto.attempts} attempts; the dataset's "
              f"loaders iterate objects 1..{DATASET_OBJECTS} x attempts 0..{DATASET_ATTEMPTS - 1}", file=sys.stderr)
    return n


def _write(directory: Path, camp: Campaign, records: list[EpisodeRecord], root: Path) -> int:
    n = 0
    with atomic_dir(root) as tmp:           # grasp_ds/ appears whole or not at all
        for sub in FOLDERS:
            (tmp / sub).mkdir()
        for r in records:
            if r.invalid is not None:
                continue
            oid, a = int(r.object_id), int(r.attempt)
            path = mcap_path(directory, r.object, a)
            ep = read_episode(path, decode=False)
            prob = episode_problem(ep, r.to_json())
            if prob:
                raise InputError(f"{path}: {prob}")
            # the robot's cloud, computed again from the depth image, its calibration and the record's camera pose
            scan = scan_streams(ep, path, camp.config.cloud, frame_tree=False)
            if r.grasp_pose is None or r.robot_pose is None:
                raise InputError(f"{path}: labelled, but the record lacks its grasp or robot pose")
            T_from_pose_dict(r.grasp_pose)  # a malformed pose fails here, not in a user's loader
            # the camera pose the robot believed (the one its cloud was computed with), as the real dataset holds
            # its calibrated transform; a record without it gives the frame tree's
            world_T_opt = np.asarray(scan["cloud_world_T_optical"], float)
            R_link = world_T_opt[:3, :3] @ OPTICAL_R_CAMERA_LINK
            q_xyzw = wxyz_to_xyzw(mat_to_quat_wxyz(R_link))
            t_ns = int(scan.get("image_log_time_ns", 0))
            doc = {"object_id": oid,
                   "translation": [float(v) for v in world_T_opt[:3, 3]],
                   "rotation": [float(v) for v in q_xyzw],
                   "camera_info": Intrinsics(**scan["camera_info"]).camera_info_dict(stamp_ns=t_ns),
                   "grasp_pose": pose_stamped(r.grasp_pose, t_ns=t_ns),
                   "robot_pose": pose_stamped(r.robot_pose, t_ns=t_ns),
                   "success": int(bool(r.success)), "stable_success": int(bool(r.stable))}
            for sub in FOLDERS:
                (tmp / sub / str(oid)).mkdir(exist_ok=True)
            dataset_path(tmp, "json_files", oid, a).write_text(json.dumps(doc, indent=1))
            for folder, image in (("rgb_images", cv2.cvtColor(scan["rgb"], cv2.COLOR_RGB2BGR)),
                                  ("depth_images", scan["depth_mm"].astype(np.uint16))):
                dest = dataset_path(tmp, folder, oid, a)
                if not cv2.imwrite(str(dest), image):
                    raise OSError(errno.EIO, "cannot write the image", str(dest))
            write_pcd(dataset_path(tmp, "point_clouds", oid, a), scan["points"], scan.get("colors"))
            proc = preprocess(scan["points"], scan.get("colors"), camp.config.cloud,
                              draw_generators(int(r.seed))["cloud"])
            write_pcd(dataset_path(tmp, "point_clouds_processed", oid, a), proc.points, normals=proc.normals)
            n += 1
    return n
