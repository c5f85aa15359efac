"""Every message, in an episode file and on the live stream, against the schema its channel advertises, as a
viewer reads it (tests/viewer_model.py): the record on ``/episode/result`` with its nullable fields, the
protobuf topics, and the live stream followed as Lichtblick 1.28's WebSocket player follows it, whose message
definitions a new session empties."""

from __future__ import annotations

import json

import jsonschema
import pytest
from conftest import collect
from test_live import free_port
from viewer_model import LichtblickClient, file_problems, lichtblick_schema_problems

from rig.episode.record import EpisodeRecord
from rig.io import live as live_mod
from rig.io.episode_record import ALWAYS_SET, RESULT_JSON_SCHEMA
from rig.io.mcap_reader import read_episode
from rig.io.topics import TOPIC_RESULT, TOPICS

VALIDATOR = jsonschema.Draft202012Validator(RESULT_JSON_SCHEMA)


def _errors(record: dict) -> list[str]:
    return [e.message for e in VALIDATOR.iter_errors(record)]


def test_the_record_schema_is_valid_and_lichtblick_reads_it():
    jsonschema.Draft202012Validator.check_schema(RESULT_JSON_SCHEMA)
    assert lichtblick_schema_problems(RESULT_JSON_SCHEMA) == []
    # the check is one Lichtblick would make: a type list in `properties` is refused, so the nullable fields
    # are typed where the viewer does not read
    assert lichtblick_schema_problems({"type": "object", "properties": {"success": {"type": ["boolean", "null"]}}})
    assert set(RESULT_JSON_SCHEMA["properties"]) == set(ALWAYS_SET)


def test_a_record_validates_with_its_fields_unset_and_set_and_not_with_wrong_types():
    start = EpisodeRecord(episode_id="salt/000", object="salt", object_id=19, attempt=0, placement="upright",
                          scan_index=0, seed=3, success_ratio_before=0.0, sim_time_s=0.0).to_json(wall_time=False)
    assert start["success"] is None and start["invalid"] is None
    assert _errors(start) == []
    pose = {"position": [0.1, 0.2, 0.3], "orientation": [0.0, 0.0, 0.0, 1.0]}
    done = dict(start, n_candidates=500, pool="top", candidate_rank=3, candidate_score=0.4, grasp_pose=pose,
                robot_pose=pose, success=True, stable=False, grip_force_n=41.0, slip_mm=2.5, errors={"a": 1},
                retry=1, retries=[{"retry": 0, "seed": 7, "invalid": "object knocked off the table"}])
    assert _errors(done) == []
    assert _errors(dict(start, invalid="no reachable pick")) == []
    for bad in (dict(done, success="yes"), dict(done, grasp_pose={"position": [0, 0]}), dict(start, seed=None),
                dict(start, no_such_key=1), {k: v for k, v in start.items() if k != "invalid"},
                dict(done, retries=[{"retry": 0}])):
        assert _errors(bad), bad


def test_every_message_of_an_episode_file_validates_against_its_channels_schema(tmp_path):
    out = tmp_path / "e.mcap"
    r = collect("trial", "--object", "salt", "--seed", "4", "--out", out)
    assert r.returncode == 0, r.stderr[-2000:]
    assert file_problems(out) == []
    records = [json.loads(m.data) for m in read_episode(out, decode=False)["messages"] if m.topic == TOPIC_RESULT]
    assert len(records) >= 5 and records[0]["success"] is None       # nulls before the lift: valid all the same


def test_the_live_stream_as_lichtblick_follows_it(tmp_path):
    """A viewer that forgets its message definitions at each new session (each episode after the first) still
    holds the record's when each record arrives, and every message validates against its channel's schema."""
    port = free_port()
    viewer = LichtblickClient(port)
    viewer.start()
    out = tmp_path / "c"
    try:
        r = collect("run", "--objects", "salt", "--attempts", "2", "--upright", "1", "--live", "--live-port", port,
                    "--live-speed", "0", "--no-progress", "--out", out)
        assert r.returncode == 0, r.stderr[-3000:]
    finally:
        live_mod.close_all()
    viewer.join(30)
    assert not viewer.is_alive() and viewer.error is None, viewer.error
    assert len(viewer.sessions) == 2                       # connected; the second episode's new session
    assert viewer.problems == []
    assert {t for t, _, _ in viewer.messages} == set(TOPICS)
    # each episode's fixed frames, scene, images, cloud, candidates and record come on a subscription made in its
    # own session (a channel advertised again, its latest message sent again): on an older one they could come
    # before the viewer took in the session, whose seek clears the 3D panel (no robot, table or object)
    for session, topics in enumerate(viewer.fresh):
        assert topics >= set(TOPICS) - live_mod.NOT_LATCHED, (session, sorted(set(TOPICS) - topics))
    finals = [json.loads([m.data for m in read_episode(f, decode=False)["messages"] if m.topic == TOPIC_RESULT][-1])
              for f in sorted((out / "episodes" / "salt").glob("*.mcap"))]
    sent = [json.loads(p) for t, _, p in viewer.messages if t == TOPIC_RESULT]
    assert len(finals) == 2 and {r["episode_id"] for r in sent} == {f["episode_id"] for f in finals}
    for f in sorted((out / "episodes" / "salt").glob("*.mcap")):
        assert file_problems(f) == [], f


@pytest.fixture(autouse=True)
def _no_servers_left():
    yield
    live_mod.close_all()
