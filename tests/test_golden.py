"""Behaviour is unchanged: a fixed campaign gives the journal and the message payloads recorded in
tests/data/golden_campaign.json (regenerate it with ``python tests/golden.py`` only for a deliberate change)."""

from __future__ import annotations

import json

import pytest
from golden import BEHAVIOUR_VERSION, GOLDEN, fingerprint, library_versions


def test_fixed_campaign_matches_the_golden_fingerprint(tmp_path):
    golden = json.loads(GOLDEN.read_text())
    assert golden.get("behaviour_version") == BEHAVIOUR_VERSION, \
        "the golden fingerprint belongs to another behaviour version: regenerate it (python tests/golden.py)"
    if golden["libraries"] != library_versions():
        pytest.skip(f"golden fingerprint made with {golden['libraries']}, these are {library_versions()}")
    got = fingerprint(tmp_path / "c")
    assert len(got["journal"]) == len(golden["journal"])
    for a, b in zip(got["journal"], golden["journal"]):
        assert a == b, f"journal line of {b['episode_id']} differs"
    assert sorted(got["episodes"]) == sorted(golden["episodes"])
    for eid, want in golden["episodes"].items():
        have = got["episodes"][eid]
        assert have["metadata"] == want["metadata"], eid
        assert have["attachments"] == want["attachments"], eid
        diff = sorted(t for t in set(have["messages"]) | set(want["messages"])
                      if have["messages"].get(t) != want["messages"].get(t))
        assert not diff, f"{eid}: the payloads of {diff} differ"
    # (a deliberate change bumps rig.behaviour.BEHAVIOUR_VERSION and regenerates: see tests/golden.py)


def test_the_golden_script_refuses_a_changed_behaviour_under_the_same_version(tmp_path, monkeypatch):
    """``python tests/golden.py`` rewrites the fingerprint only when the behaviour version moved with it (the
    fingerprint computed here is the recorded one, so the check is the script's and runs no campaign)."""
    import golden
    current = json.loads(GOLDEN.read_text())
    current["libraries"] = library_versions()
    monkeypatch.setattr(golden, "fingerprint", lambda out: json.loads(json.dumps(current)))
    stale = json.loads(json.dumps(current))
    stale["journal"][0]["sim_time_s"] += 1.0            # the behaviour the file holds differs from the rig's
    path = tmp_path / "golden.json"
    monkeypatch.setattr(golden, "GOLDEN", path)
    path.write_text(json.dumps(stale))
    assert golden.main() == 1 and json.loads(path.read_text()) == stale
    stale["behaviour_version"] = BEHAVIOUR_VERSION - 1     # made under an older version: the bump allows it
    path.write_text(json.dumps(stale))
    assert golden.main() == 0 and json.loads(path.read_text()) == current
