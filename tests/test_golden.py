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
