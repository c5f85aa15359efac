"""Episode MCAP files: write with rig.io.mcap_writer, read back with rig.io.mcap_reader (and the Node.js checker)."""

from __future__ import annotations

import dataclasses
import json

import cv2
import mujoco
import numpy as np
import pytest
from record_scene import (  # noqa: F401 - model, sim, streams, episode: the module fixtures
    N_CANDIDATES,
    N_SAMPLES,
    START_NS,
    TETRA_M,
    episode,
    make_streams,
    model,
    sim,
    streams,
)

from rig.config import CloudConfig
from rig.errors import InputError
from rig.frames import make_T, pose_dict, quat_wxyz_to_mat, xyzw_to_wxyz
from rig.io.episode_record import metadata_strings
from rig.io.mcap_reader import EpisodeMessage, crop_config, read_episode, read_scan_streams
from rig.io.mcap_writer import write_episode_mcap
from rig.io.scene_geometry import frame_names, scene_geometry
from rig.io.topics import OPTICAL_FRAME, TOPICS
from rig.model.objects import box_object
from rig.sensing.cloud import crop_mask
from rig.sensing.pinhole import Intrinsics, backproject


def _by_topic(ep, topic) -> list[EpisodeMessage]:
    return [m for m in ep["messages"] if m.topic == topic]


def _ns(ts) -> int:
    return ts.seconds * 1_000_000_000 + ts.nanos


def _T(translation, rotation) -> np.ndarray:
    q_wxyz = xyzw_to_wxyz([rotation.x, rotation.y, rotation.z, rotation.w])
    return make_T(quat_wxyz_to_mat(q_wxyz), [translation.x, translation.y, translation.z])


# --------------------------------------------------------------------------------------------------

def test_file_has_every_topic_with_its_schema(episode, streams):
    path, nbytes, ep = episode
    assert path.exists() and nbytes == path.stat().st_size
    assert not path.with_name(path.name + ".tmp").exists()
    expected = {t: 1 for t in TOPICS}
    expected["/tf"] = N_SAMPLES
    expected["/episode/phase"] = len(streams.phases)
    expected["/episode/result"] = len(streams.record_updates) + 1
    assert ep["topics"] == expected
    assert ep["schemas"] == TOPICS
    assert ep["library"].startswith("foxglove-sdk-python")


def test_timestamps_are_start_plus_sim_time(episode, streams):
    _, _, ep = episode

    def at(t_s):
        return START_NS + int(round(t_s * 1e9))

    for m in ep["messages"]:
        assert m.log_time_ns == m.publish_time_ns
        msg = m.message
        if m.topic in ("/scene", "/grasp/candidates"):
            stamps = [_ns(e.timestamp) for e in msg.entities]
        elif m.topic in ("/tf", "/tf_static"):
            stamps = [_ns(t.timestamp) for t in msg.transforms]
        elif m.topic == "/episode/result":
            stamps = [m.log_time_ns]
        else:
            stamps = [_ns(msg.timestamp)]
        assert stamps and set(stamps) == {m.log_time_ns}, m.topic
    tf_times = [m.log_time_ns for m in _by_topic(ep, "/tf")]
    assert tf_times == [at(t) for t in streams.tf_times_s]
    assert _by_topic(ep, "/scene")[0].log_time_ns == START_NS
    assert _by_topic(ep, "/tf_static")[0].log_time_ns == START_NS
    assert _by_topic(ep, "/camera/color/image")[0].log_time_ns == at(streams.image_time_s)
    assert _by_topic(ep, "/scan/points")[0].log_time_ns == at(streams.cloud_time_s)
    assert [m.log_time_ns for m in _by_topic(ep, "/episode/phase")] == [at(p[0]) for p in streams.phases]
    assert [m.message.name for m in _by_topic(ep, "/episode/phase")] == [p[1] for p in streams.phases]
    results = _by_topic(ep, "/episode/result")
    assert [m.log_time_ns for m in results] == [at(t) for t, _ in streams.record_updates] + [at(streams.tf_times_s[-1])]
    assert [m.message for m in results[:-1]] == [r for _, r in streams.record_updates]
    assert ep["messages"][-1].topic == "/episode/result"        # the final record is the file's last message
    assert results[-1].message == ep["record"] and ep["record"]["attempt"] == 3
    logs = [m.log_time_ns for m in ep["messages"]]
    assert logs == sorted(logs)


def _tree(msgs) -> dict:
    tree = {}
    for m in msgs:
        for t in m.message.transforms:
            q = np.array([t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w])
            assert abs(np.linalg.norm(q) - 1.0) < 1e-6 and q[3] >= 0.0     # /tf: float32-precise values
            tree[t.child_frame_id] = (t.parent_frame_id, _T(t.translation, t.rotation))
    return tree


def _compose(tree, frame) -> np.ndarray:
    T = np.eye(4)
    while frame != "world":
        parent, T_pf = tree[frame]
        T, frame = T_pf @ T, parent
    return T


def test_tf_tree_composes_to_the_simulated_world_poses(episode, model, sim):
    _, _, ep = episode
    names = frame_names(model)
    assert names[-1] == "object" and f"body_{model.nbody - 2}" in names   # unnamed body got a name
    moving = {"link1", "link2", "link3", "object"}                           # the bodies with a joint
    static = _tree(_by_topic(ep, "/tf_static"))
    # every fixed frame under its real parent: the jointless body under its parent body, the optical frame
    # under the body that carries the camera
    assert {c: p for c, (p, _) in static.items()} == {f"body_{model.nbody - 2}": "link3", OPTICAL_FRAME: "link2"}
    np.testing.assert_allclose(static[f"body_{model.nbody - 2}"][1][:3, 3], [0.0, 0.05, 0.0], atol=1e-12)
    tf_msgs = _by_topic(ep, "/tf")
    for k in range(N_SAMPLES):
        tree = _tree([tf_msgs[k]])
        assert set(tree) == moving                      # only moving bodies, all of them, in every message
        assert [t.child_frame_id for t in tf_msgs[k].message.transforms] == [n for n in names if n in moving]
        tree.update(static)
        for b in range(1, model.nbody):
            assert tree[names[b]][0] == names[model.body_parentid[b]]
            T = _compose(tree, names[b])
            # float32 precision on /tf (transforms.float32_precise): well under a micrometre and a microradian
            np.testing.assert_allclose(T[:3, 3], sim["xpos"][k][b], atol=5e-7)
            np.testing.assert_allclose(T[:3, :3], quat_wxyz_to_mat(sim["xquat"][k][b]), atol=1e-6)
        np.testing.assert_allclose(_compose(tree, OPTICAL_FRAME), sim["world_T_opt"][k], atol=1e-6)
    for m in tf_msgs:                       # every /tf value is a float32 value (the bits zstd cannot compress)
        for t in m.message.transforms:
            v = np.array([t.translation.x, t.translation.y, t.translation.z, t.rotation.x, t.rotation.y,
                          t.rotation.z, t.rotation.w])
            np.testing.assert_array_equal(v, v.astype(np.float32).astype(np.float64))
    # optical convention: z forward = the MuJoCo camera's -z, y down = its -y, same x
    R_opt = sim["world_T_opt"][-1][:3, :3]
    np.testing.assert_allclose(R_opt[:, 2], -sim["cam_xmat"][:, 2], atol=1e-12)
    np.testing.assert_allclose(R_opt[:, 1], -sim["cam_xmat"][:, 1], atol=1e-12)
    np.testing.assert_allclose(R_opt[:, 0], sim["cam_xmat"][:, 0], atol=1e-12)


def test_frame_tree_of_other_models():
    from rig.io.transforms import FrameTree
    spec = mujoco.MjSpec()
    mocap = spec.worldbody.add_body(name="hand", mocap=True, pos=[0.1, 0, 0])
    mocap.add_site(name="tip", pos=[0, 0, 0.05])
    mocap.add_camera(name="cam", pos=[0, 0, 0.02])
    post = spec.worldbody.add_body(name="post", pos=[0.3, 0, 0])
    post.add_camera(name="tracker", mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACK)
    m = spec.compile()
    tree = FrameTree.from_model(m, "cam", ("tip",))
    assert tree.moving.tolist() == [1]                                     # a mocap body moves
    assert [(f.parent, f.child) for f in tree.static] == [("world", "post"), ("hand", OPTICAL_FRAME), ("hand", "tip")]
    assert tree.static[2].position == pytest.approx((0, 0, 0.05))
    with pytest.raises(ValueError, match="not fixed to its body"):
        FrameTree.from_model(m, "tracker")
    with pytest.raises(ValueError, match="not in the model"):
        FrameTree.from_model(m, "nope")
    with pytest.raises(ValueError, match="used twice"):
        FrameTree.from_model(m, None, ("tip", "tip"))
    spec.worldbody.add_body()                           # body 3, unnamed: frame "body_3" ...
    spec.worldbody.add_body(name="body_3")              # ... and a body named so
    with pytest.raises(ValueError, match="'body_3' is used twice"):
        FrameTree.from_model(spec.compile())


def test_scene_primitives_match_the_model(episode, model):
    _, _, ep = episode
    scene = _by_topic(ep, "/scene")[0].message
    ents = {e.id: e for e in scene.entities}
    assert set(ents) == {"world", "link1", "link2", "link3", "object"}
    for name, e in ents.items():
        assert e.frame_id == name and e.frame_locked
    table = ents["world"].cubes[0]
    assert (table.size.x, table.size.y) == pytest.approx((1.6, 1.2)) and table.size.z < 0.01
    assert table.pose.position.z + table.size.z / 2 == pytest.approx(0.0)      # top face on the plane
    cyl = ents["link1"].cylinders[0]
    assert (cyl.size.x, cyl.size.z, cyl.bottom_scale, cyl.top_scale) == pytest.approx((0.08, 0.2, 1.0, 1.0))
    assert (cyl.color.r, cyl.color.g, cyl.color.b) == pytest.approx((0.1, 0.2, 0.9))
    cap = ents["link2"]                     # capsule = cylinder + 2 end spheres
    assert len(cap.cylinders) == 1 and len(cap.spheres) == 2
    assert sorted(s.pose.position.z for s in cap.spheres) == pytest.approx([0.05 - 0.08, 0.05 + 0.08])
    link3 = ents["link3"]                   # collision box (group 3) and the invisible sphere are left out
    assert not link3.cubes and not link3.spheres and len(link3.triangles) == 1
    tri = link3.triangles[0]
    mesh = model.geom("link3_mesh").dataid[0]
    assert len(tri.points) == model.mesh_vertnum[mesh] and len(tri.indices) == 3 * model.mesh_facenum[mesh]
    # compiled (recentred) vertices + the geom pose give back the vertices as authored in the body frame
    T = _T(tri.pose.position, tri.pose.orientation)
    pts = np.array([[p.x, p.y, p.z] for p in tri.points])
    placed = pts @ T[:3, :3].T + T[:3, 3]
    assert np.abs(placed[:, None, :] - TETRA_M[None, :, :]).sum(-1).min(0).max() < 1e-6
    obj = ents["object"]                    # visual mesh only, no hulls
    assert len(obj.triangles) == 1 and not obj.cubes
    box = box_object(size_m=(0.05, 0.04, 0.12))
    T = _T(obj.triangles[0].pose.position, obj.triangles[0].pose.orientation)
    pts = np.array([[p.x, p.y, p.z] for p in obj.triangles[0].points]) @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(np.sort(pts, axis=0), np.sort(box.visual_vertices, axis=0), atol=1e-6)
    # cached per model content: the same object comes back; another model gets its own
    assert scene_geometry(model) is scene_geometry(model)
    other = mujoco.MjModel.from_xml_string(
        "<mujoco><worldbody><geom type='sphere' size='0.1'/></worldbody></mujoco>")
    assert scene_geometry(other) is not scene_geometry(model)


def test_images_cloud_and_grasps_round_trip(episode, streams):
    _, _, ep = episode
    color = _by_topic(ep, "/camera/color/image")[0].message
    assert (color.encoding, color.width, color.height, color.step) == ("rgb8", 64, 48, 192)
    assert color.frame_id == OPTICAL_FRAME and color.data == streams.rgb.tobytes()
    depth = _by_topic(ep, "/camera/depth/image")[0].message
    assert (depth.encoding, depth.step, depth.frame_id) == ("16UC1", 128, OPTICAL_FRAME)
    np.testing.assert_array_equal(np.frombuffer(depth.data, "<u2").reshape(48, 64), streams.depth_mm)
    for topic in ("/camera/color/camera_info", "/camera/depth/camera_info"):
        cal = _by_topic(ep, topic)[0].message
        assert cal.frame_id == OPTICAL_FRAME and (cal.width, cal.height) == (64, 48)
        assert list(cal.K) == [61.5, 0, 31.5, 0, 61.5, 23.5, 0, 0, 1]
        assert list(cal.P) == [61.5, 0, 31.5, 0, 0, 61.5, 23.5, 0, 0, 0, 1, 0]
        assert cal.distortion_model == "plumb_bob" and list(cal.D) == [0.0] * 5

    cloud = _by_topic(ep, "/scan/points")[0].message
    assert cloud.frame_id == "world" and cloud.pose.orientation.w == 1.0
    assert [(f.name, f.offset) for f in cloud.fields] == [("x", 0), ("y", 4), ("z", 8), ("red", 12),
                                                          ("green", 13), ("blue", 14), ("alpha", 15)]
    arr = np.frombuffer(cloud.data, dtype=[("xyz", "<f4", 3), ("rgba", "u1", 4)])
    assert cloud.point_stride == 16 and len(arr) == 300           # no pixel indices: every point given
    grid = 2.0 ** -11                                             # coordinates on a 0.49 mm grid, exact in float32
    np.testing.assert_array_equal(arr["xyz"], np.round(streams.cloud_points / grid) * grid)
    assert np.abs(arr["xyz"] - streams.cloud_points).max() <= grid / 2
    np.testing.assert_array_equal(arr["rgba"][:, :3], np.rint(streams.cloud_colors * 255).astype(np.uint8))
    assert np.all(arr["rgba"][:, 3] == 255)

    cands = _by_topic(ep, "/grasp/candidates")[0].message.entities
    scores = streams.candidate_scores
    order = np.argsort(-scores, kind="stable")
    assert [e.id for e in cands] == [f"candidate_{r:03d}" for r in range(N_CANDIDATES)]
    for rank, e in enumerate(cands):
        meta = {kv.key: kv.value for kv in e.metadata}
        i = int(meta["index"])
        assert i == order[rank] and meta["rank"] == str(rank)
        assert float(meta["score"]) == pytest.approx(scores[i], abs=1e-4)
        line = e.lines[0]
        np.testing.assert_allclose(_T(line.pose.position, line.pose.orientation), streams.candidates_T[i],
                                   atol=1e-6)                     # float32-precise poses
        assert len(e.texts) == (1 if rank < 5 else 0)
        assert len(e.lines) == (2 if rank < 5 else 1)             # the labelled ones: a leader line to the label
        if e.texts:
            # the label: in a column 15 cm out from the best five's centre, away from the arm's base, the best
            # at the top, 4.5 cm apart, the fifth at the highest grasp point; 3 cm high (a size in the scene, so
            # that a click on it selects its candidate); a leader line in world from it to the marker's stem
            T, best = streams.candidates_T[i], streams.candidates_T[order[:5]][:, :3, 3]
            centre = best.mean(axis=0)
            out = centre[:2] / np.linalg.norm(centre[:2])
            at = e.texts[0].pose.position
            np.testing.assert_allclose([at.x, at.y], centre[:2] + 0.15 * out, atol=1e-6)
            assert at.z == pytest.approx(best[:, 2].max() + 0.045 * (4 - rank), abs=1e-6)
            assert e.texts[0].font_size == 0.03 and not e.texts[0].scale_invariant and e.texts[0].billboard
            leader = e.lines[1]
            assert leader.pose.position.x == 0.0 and leader.pose.orientation.w == 1.0
            ends = [(q.x, q.y, q.z) for q in leader.points]
            np.testing.assert_allclose(ends, [[at.x, at.y, at.z], T[:3, 3] - 0.075 * T[:3, 0]], atol=1e-6)
            assert leader.color == line.color
    label_z = [e.texts[0].pose.position.z for e in cands[:5]]
    assert all(a - b > 0.04 for a, b in zip(label_z, label_z[1:]))      # one above the other: none hides another
    # colour: score normalised to the episode's range, so the best is green and the worst red, whatever the range
    best, worst = cands[0].lines[0].color, cands[-1].lines[0].color
    assert (best.r, best.g, worst.r, worst.g) == (0.0, 1.0, 1.0, 0.0)
    lo, hi = scores.min(), scores.max()
    mid = next(e for e in cands if abs(float({kv.key: kv.value for kv in e.metadata}["score"]) - (lo + hi) / 2) < 0.1)
    assert 0.3 < mid.lines[0].color.r <= 1.0 and 0.3 < mid.lines[0].color.g <= 1.0
    assert {kv.key: kv.value for kv in cands[0].metadata}["colour"] == \
        f"score normalised to this episode's range {lo:.4f} (red) .. {hi:.4f} (green)"
    assert cands[0].texts[0].text.startswith("#0 ")

    sel = _by_topic(ep, "/grasp/selected")[0].message
    assert sel.frame_id == "world"
    np.testing.assert_allclose(_T(sel.pose.position, sel.pose.orientation), streams.selected_T, atol=1e-9)


def test_the_viewers_cloud_is_every_second_row_and_column(model, streams, tmp_path):
    """With the points' pixel indices, /scan/points keeps the points on every second row and column of the depth
    image (a quarter of a full cloud), in their order, colours with them."""
    w, h = streams.camera_info["width"], streams.camera_info["height"]
    rng = np.random.default_rng(4)
    pixels = np.sort(rng.choice(w * h, 300, replace=False))
    s = dataclasses.replace(streams, cloud_pixels=pixels)
    path = tmp_path / "d.mcap"
    write_episode_mcap(path, model, s)
    cloud = _by_topic(read_episode(path), "/scan/points")[0].message
    arr = np.frombuffer(cloud.data, dtype=[("xyz", "<f4", 3), ("rgba", "u1", 4)])
    v, u = np.divmod(pixels, w)
    keep = (u % 2 == 0) & (v % 2 == 0)
    assert 0 < keep.sum() == len(arr) < 300
    grid = 2.0 ** -11
    np.testing.assert_array_equal(arr["xyz"], np.round(streams.cloud_points[keep] / grid) * grid)
    np.testing.assert_array_equal(arr["rgba"][:, :3], np.rint(streams.cloud_colors[keep] * 255).astype(np.uint8))
    for bad in (pixels[:-1], pixels.astype(float)):
        with pytest.raises(ValueError, match="cloud_pixels"):
            write_episode_mcap(tmp_path / "x.mcap", model, dataclasses.replace(streams, cloud_pixels=bad))


def test_scan_streams_for_export(episode, streams, sim):
    path, _, _ = episode
    scan = read_scan_streams(path)
    np.testing.assert_array_equal(scan["rgb"], streams.rgb)
    np.testing.assert_array_equal(scan["depth_mm"], streams.depth_mm)
    assert scan["camera_info"] == streams.camera_info
    t_img = START_NS + int(round(streams.image_time_s * 1e9))
    assert scan["image_log_time_ns"] == t_img
    # composed from /tf_static (the optical frame under link2) and the /tf sample nearest the image
    dts = [abs(START_NS + int(round(t * 1e9)) - t_img) for t in streams.tf_times_s]
    np.testing.assert_allclose(scan["world_T_optical"], sim["world_T_opt"][int(np.argmin(dts))], atol=1e-9)
    # the cloud is computed from the depth image, its calibration and the camera pose (here, with no camera_pose
    # in the record, the frame tree's), cropped to the workspace of the file's config.toml (here the defaults)
    np.testing.assert_array_equal(scan["cloud_world_T_optical"], scan["world_T_optical"])
    intr = Intrinsics(**streams.camera_info)
    full = backproject(streams.depth_mm / 1000.0, intr, scan["world_T_optical"], streams.rgb)
    keep = crop_mask(full.points, CloudConfig())
    np.testing.assert_array_equal(scan["points"], full.points[keep])
    np.testing.assert_array_equal(scan["colors"], full.colors[keep])
    np.testing.assert_array_equal(scan["pixel_index"], full.pixel_index[keep])
    wide = CloudConfig(crop_x_m=(-9.0, 9.0), crop_y_m=(-9.0, 9.0), crop_z_m=(-9.0, 9.0))
    assert len(read_scan_streams(path, wide)["points"]) == np.count_nonzero(streams.depth_mm) == len(full.points)


def test_scan_cloud_from_the_record_camera_pose_and_the_files_crop(model, streams, sim, tmp_path):
    """The record's camera_pose (the pose the robot believed) is the cloud's; the crop is the file's
    config.toml [cloud] box; /scan/points is not needed."""
    world_T_opt = sim["world_T_opt"][3].copy()
    world_T_opt[:3, 3] += [0.01, -0.02, 0.03]
    record = dict(streams.record, camera_pose=pose_dict(world_T_opt))
    full = backproject(streams.depth_mm / 1000.0, Intrinsics(**streams.camera_info), world_T_opt, streams.rgb)
    y_mid = round(float(np.median(full.points[:, 1])), 3)
    crop = f"[cloud]\ncrop_x_m = [-5.0, 5.0]\ncrop_y_m = [-5.0, {y_mid}]\ncrop_z_m = [-5.0, 5.0]\n"
    s = dataclasses.replace(streams, record=record, cloud_points=None, cloud_colors=None, cloud_time_s=None,
                            config_toml=streams.config_toml + crop)
    path = tmp_path / "e.mcap"
    write_episode_mcap(path, model, s)
    assert "/scan/points" not in read_episode(path)["topics"]
    scan = read_scan_streams(path)
    np.testing.assert_allclose(scan["cloud_world_T_optical"], world_T_opt, atol=1e-12)
    full = backproject(s.depth_mm / 1000.0, Intrinsics(**s.camera_info), scan["cloud_world_T_optical"], s.rgb)
    keep = full.points[:, 1] <= y_mid
    assert 0 < keep.sum() < len(full.points)
    np.testing.assert_array_equal(scan["points"], full.points[keep])
    np.testing.assert_array_equal(scan["colors"], full.colors[keep])
    assert crop_config(s.config_toml).crop_y_m == (-5.0, y_mid)
    assert crop_config(None) == CloudConfig() and crop_config("[physics]\nunknown_key = 1\n") == CloudConfig()
    with pytest.raises(InputError, match="cloud.crop_z_m"):
        crop_config("[cloud]\ncrop_z_m = [1.0, 0.0]\n", "x.mcap")


def test_record_metadata_and_config(episode, streams):
    _, _, ep = episode
    md = ep["metadata"]
    assert md["success"] == "true" and md["stable"] == "false" and md["candidate_score"] == "0.5"
    assert md["invalid"] == "null" and md["pool"] == "top" and md["attempt"] == "3"
    assert md["grip_force_n"] == "null"                       # NaN is not JSON: written as null
    assert json.loads(md["grasp_pose"]) == streams.record["grasp_pose"]
    assert all(isinstance(v, str) for v in md.values()) and set(md) == set(streams.record)
    assert ep["record"]["success"] is True and ep["record"]["attempt"] == 3 and ep["record"]["invalid"] is None
    assert ep["record"]["grasp_pose"] == streams.record["grasp_pose"]
    assert ep["config_toml"] == streams.config_toml
    assert metadata_strings({"a": [1, 2], "b": "x", "c": 1.5}) == {"a": "[1,2]", "b": "x", "c": "1.5"}


def test_identical_inputs_give_identical_bytes(model, sim, tmp_path):
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    write_episode_mcap(a, model, make_streams(model, sim, np.random.default_rng(11)))
    write_episode_mcap(b, model, make_streams(model, sim, np.random.default_rng(11)))
    pa, pb = read_episode(a, decode=False), read_episode(b, decode=False)
    assert [(m.topic, m.log_time_ns, m.data) for m in pa["messages"]] == \
           [(m.topic, m.log_time_ns, m.data) for m in pb["messages"]]
    assert a.read_bytes() == b.read_bytes()
    write_episode_mcap(b, model, make_streams(model, sim, np.random.default_rng(12)))   # different input
    assert a.read_bytes() != b.read_bytes()


def test_png_colour_is_lossless(model, streams, tmp_path):
    path = tmp_path / "png.mcap"
    write_episode_mcap(path, model, streams, color_format="png")
    ep = read_episode(path)
    assert ep["schemas"]["/camera/color/image"] == "foxglove.CompressedImage"
    msg = _by_topic(ep, "/camera/color/image")[0].message
    assert msg.format == "png" and msg.frame_id == OPTICAL_FRAME
    bgr = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
    np.testing.assert_array_equal(bgr[:, :, ::-1], streams.rgb)
    np.testing.assert_array_equal(read_scan_streams(path)["rgb"], streams.rgb)
