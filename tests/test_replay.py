"""A real episode's MCAP: every topic readable, deterministic payloads, the Node.js reader, and `replay`."""

import json
import subprocess
from pathlib import Path

import pytest
from conftest import collect, node_checker
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from rig.io.mcap_reader import read_episode

TOPICS = {"/tf", "/tf_static", "/scene", "/camera/color/image", "/camera/depth/image", "/camera/color/camera_info",
          "/camera/depth/camera_info", "/scan/points", "/grasp/candidates", "/grasp/selected", "/episode/phase",
          "/episode/result"}




@pytest.fixture(scope="module")
def episode(tmp_path_factory):
    d = tmp_path_factory.mktemp("ep")
    paths = []
    for name in ("a.mcap", "b.mcap"):
        r = collect("trial", "--object", "salt", "--placement", "drop", "--seed", "4", "--scan", "1",
                    "--out", d / name)
        assert r.returncode == 0, r.stderr[-3000:]
        paths.append(d / name)
    return paths


def payloads(path):
    with open(path, "rb") as f:
        return [(c.topic, m.log_time, m.publish_time, m.data) for _, c, m in make_reader(f).iter_messages()]


def test_every_topic_metadata_and_attachment(episode):
    ep = read_episode(episode[0])
    assert TOPICS <= set(ep["topics"])
    rec = ep["record"]
    assert rec["object"] == "salt" and rec["placement"] == "drop" and rec["scan_index"] == 1
    assert ep["metadata"]["episode_id"] == "salt/000" and ep["metadata"]["success"] in ("true", "false")
    assert "[protocol]" in ep["config_toml"]
    tf_times = sorted(m.log_time_ns for m in ep["messages"] if m.topic == "/tf")
    gaps = [b - a for a, b in zip(tf_times, tf_times[1:])]
    assert max(gaps) <= 1e9 / 30 + 1  # >= 30 Hz of sim time
    assert (tf_times[-1] - tf_times[0]) / 1e9 == pytest.approx(rec["sim_time_s"], abs=0.05)


def test_fixed_frames_once_on_tf_static_moving_bodies_on_tf(episode):
    ep = read_episode(episode[0])
    start = ep["messages"][0].log_time_ns
    static = [m for m in ep["messages"] if m.topic == "/tf_static"]
    assert len(static) == 1 and static[0].log_time_ns == start
    parents = {t.child_frame_id: t.parent_frame_id for t in static[0].message.transforms}
    # the welded bodies (the pads on their fingertip links), the optical frame under the camera's body, the grasp
    # frame and the tool flange
    assert parents == {"base_link": "world", "ft300": "wrist_3_link", "d435": "ft300", "gripper_base": "ft300",
                       "left_pad": "left_follower", "right_pad": "right_follower",
                       "wrist_camera_optical": "d435", "tcp": "gripper_base", "flange": "wrist_3_link"}
    tf = [m for m in ep["messages"] if m.topic == "/tf"]
    moving = [t.child_frame_id for t in tf[0].message.transforms]
    assert all([t.child_frame_id for t in m.message.transforms] == moving for m in tf)
    assert not set(moving) & set(parents)
    assert {"shoulder_link", "wrist_3_link", "left_follower", "object"} <= set(moving)
    for m in ep["messages"]:                     # every frame a message names is in the tree
        frame = getattr(m.message, "frame_id", None)
        assert frame in (None, "world") or frame in parents or frame in moving, (m.topic, frame)


def test_the_record_on_episode_result_as_the_episode_goes(episode):
    ep = read_episode(episode[0])
    results = [m for m in ep["messages"] if m.topic == "/episode/result"]
    times = [m.log_time_ns for m in results]
    assert times[0] == ep["messages"][0].log_time_ns and times == sorted(set(times))   # one per time
    assert ep["messages"][-1] is results[-1] and results[-1].message == ep["record"]   # the final one last
    assert results[0].message["success"] is None and results[0].message["seed"] == 4   # the inputs, no labels
    phases = {m.message.name: m.log_time_ns for m in ep["messages"] if m.topic == "/episode/phase"}
    for m in results[:-1]:
        labelled = m.message["success"] is not None
        assert labelled == (m.log_time_ns >= phases["lift"]), m.message    # labels from the lift on
        assert m.message["sim_time_s"] == pytest.approx((m.log_time_ns - times[0]) / 1e9, abs=1e-6)


def test_the_viewers_cloud_is_a_quarter_of_the_scan(episode):
    """/scan/points (for the 3D view) holds the scan's points on every second row and column of the depth image:
    a quarter of the full cloud that the depth image, its calibration and the record's camera pose give
    (read_scan_streams, what export writes), each within the depth image's millimetre rounding of it."""
    import numpy as np
    from scipy.spatial import cKDTree

    from rig.io.mcap_reader import read_scan_streams

    ep = read_episode(episode[0])
    cloud = next(m for m in ep["messages"] if m.topic == "/scan/points").message
    assert cloud.frame_id == "world" and [f.name for f in cloud.fields] == ["x", "y", "z", "red", "green", "blue",
                                                                            "alpha"]
    shown = np.frombuffer(cloud.data, dtype=[("xyz", "<f4", 3), ("rgba", "u1", 4)])
    scan = read_scan_streams(episode[0])
    width = scan["camera_info"]["width"]
    v, u = np.divmod(scan["pixel_index"], width)
    even = (u % 2 == 0) & (v % 2 == 0)
    assert len(shown) == pytest.approx(even.sum(), rel=0.01) and len(shown) < 0.27 * len(scan["points"])
    gap, nearest = cKDTree(scan["points"][even]).query(shown["xyz"].astype(np.float64))
    # half a millimetre of depth along a ray (at most 1.3 x) and the 0.49 mm grid: 1.1 mm; those farther are the
    # points on a face of the workspace box that one crop keeps and the other not
    close = gap <= 1.1e-3
    assert np.median(gap) < 5e-4 and close.mean() > 0.99
    assert np.array_equal(shown["rgba"][close, :3], scan["colors"][even][nearest[close]])


def test_two_runs_give_identical_payloads(episode):
    a, b = payloads(episode[0]), payloads(episode[1])
    assert len(a) == len(b) > 0
    diff = [x[0] for x, y in zip(a, b) if x != y]
    assert diff == []                                      # every message, /episode/result included
    ea, eb = read_episode(episode[0]), read_episode(episode[1])
    assert ea["metadata"] == eb["metadata"] and "wall_time_s" not in ea["metadata"]
    assert "wall_time_s" not in ea["record"]               # measured wall time lives in the journal only
    assert ea["config_toml"] == eb["config_toml"]
    assert Path(episode[0]).read_bytes() == Path(episode[1]).read_bytes()


def test_node_reader_decodes_every_message(episode):
    r = subprocess.run([*node_checker(), "--json", str(episode[0])], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


def test_replay_matches(episode):
    r = collect("replay", episode[0])
    assert r.returncode == 0, r.stdout + r.stderr
    assert "match" in r.stdout


def _rewrite_with_labels_flipped(src: Path, dst: Path, behaviour_version: int | None = None) -> None:
    with open(src, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        meta = list(reader.iter_metadata())
        atts = list(reader.iter_attachments())
        msgs = list(reader.iter_messages())
    with open(dst, "wb") as out:
        w = Writer(out, compression=CompressionType.ZSTD)
        w.start()
        sch = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        chan = {cid: w.register_channel(c.topic, c.message_encoding, sch.get(c.schema_id, 0), c.metadata)
                for cid, c in summary.channels.items()}
        for _s, c, m in msgs:
            data = m.data
            if c.topic == "/episode/result":
                rec = json.loads(data)
                rec["success"] = not rec["success"]
                if behaviour_version is not None:
                    rec["behaviour_version"] = behaviour_version
                data = json.dumps(rec).encode()
            w.add_message(chan[c.id], m.log_time, data, m.publish_time)
        for md in meta:
            d = dict(md.metadata)
            if md.name == "episode":
                d["success"] = "false" if d["success"] == "true" else "true"
                if behaviour_version is not None:
                    d["behaviour_version"] = str(behaviour_version)
            w.add_metadata(md.name, d)
        for a in atts:
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        w.finish()


def test_replay_of_altered_labels_fails(episode, tmp_path):
    bad = tmp_path / "altered.mcap"
    _rewrite_with_labels_flipped(episode[0], bad)
    r = collect("replay", bad)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "success" in r.stdout and "behaviour version" not in r.stdout
    # a file of another rig's behaviour says so beside the differences
    from rig.behaviour import BEHAVIOUR_VERSION
    assert read_episode(episode[0])["record"]["behaviour_version"] == BEHAVIOUR_VERSION
    old = tmp_path / "older.mcap"
    _rewrite_with_labels_flipped(episode[0], old, behaviour_version=BEHAVIOUR_VERSION - 1)
    r = collect("replay", old)
    assert r.returncode == 1 and f"behaviour version {BEHAVIOUR_VERSION - 1}" in r.stdout, r.stdout + r.stderr


def test_replay_refuses_bad_files(episode, tmp_path):
    text = tmp_path / "x.mcap"
    text.write_text("hello, not an mcap\n")
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(episode[0].read_bytes()[: episode[0].stat().st_size // 2])
    with open(episode[0], "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        msgs = list(reader.iter_messages())
    bare = tmp_path / "bare.mcap"
    with open(bare, "wb") as out:
        w = Writer(out)
        w.start()
        sch = {sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        chan = {cid: w.register_channel(c.topic, c.message_encoding, sch.get(c.schema_id, 0))
                for cid, c in summary.channels.items() if c.topic != "/episode/result"}
        for _s, c, m in msgs:
            if c.id in chan:
                w.add_message(chan[c.id], m.log_time, m.data, m.publish_time)
        w.finish()
    for p in (text, cut, bare, tmp_path / "missing.mcap"):
        r = collect("replay", p)
        assert r.returncode == 2, (p, r.stdout, r.stderr)
        assert r.stderr.strip().splitlines()[-1].startswith("error:")
        assert "Traceback" not in r.stderr


def test_replay_of_an_invalid_given_grasp_episode_matches(tmp_path):
    out = tmp_path / "inv.mcap"
    r = collect("trial", "--object", "salt", "--grasp", "-1.5 0 0.1 0 0.7071 0 0.7071", "--out", out)
    assert r.returncode == 0, r.stderr[-2000:]
    rec = json.loads(r.stdout)
    assert rec["invalid"] and rec["success"] is None and rec["grasp_pose"] is not None
    r = collect("replay", out)
    assert r.returncode == 0, r.stdout + r.stderr
