"""`collect.py selftest`: one verdict line and exit 0 on the rig as it is; each of its checks finds a real fault
(an episode file changed by one byte, a journal line that is not what the episode gave); bad input is refused
before anything is written."""

from __future__ import annotations

import json

import pytest
from conftest import collect

from rig.campaign.check import check_campaign
from rig.campaign.journal import JOURNAL, mcap_path, read_journal
from rig.campaign.selftest import pick_episode, rerun_problems


@pytest.mark.slow
def test_selftest_passes_with_one_verdict_line_and_keeps_its_campaign_when_asked(tmp_path):
    out = tmp_path / "st"
    r = collect("selftest", "--objects", "salt,soap_box", "--attempts", "3", "--upright", "1", "--out", out)
    assert r.returncode == 0, r.stdout + r.stderr[-3000:]
    lines = r.stdout.splitlines()
    assert len(lines) == 1 and lines[0].startswith("selftest: PASS: 6 episodes (2 objects x 3 attempts, seed 0)")
    assert "check: no violations" in lines[0] and "replay: labels match" in lines[0]
    assert "salt/002 simulated again byte for byte" in lines[0]         # the last attempt of the first object
    records = read_journal(out)
    assert len(records) == 6 and check_campaign(out) == []

    # the re-run finds one byte changed in the episode file it compares with (the check finds it too: a CRC)
    pick = pick_episode(records, ("salt", "soap_box"))
    assert pick.episode_id == "salt/002"
    path = mcap_path(out, "salt", 2)
    data = bytearray(path.read_bytes())
    at = len(data) // 2
    data[at] ^= 0xFF
    path.write_bytes(bytes(data))
    problems = rerun_problems(out, records, pick)
    assert problems == [f"salt/002: simulated again, its episode file differs from byte {at} "
                        f"({len(data)} bytes, the campaign's {len(data)})"]
    assert check_campaign(out)

    # and a journal line that is not what the attempt gives (another success ratio before it)
    wrong = pick.replace(success_ratio_before=0.25)
    assert any("success_ratio_before = " in p and "the journal's 0.25" in p
               for p in rerun_problems(out, records, wrong))


@pytest.mark.slow
def test_selftest_without_out_leaves_nothing_behind(tmp_path, monkeypatch):
    monkeypatch.setenv("TMPDIR", str(tmp_path))
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", None)          # read TMPDIR again
    r = collect("selftest", "--objects", "salt", "--attempts", "1", "--upright", "1")
    assert r.returncode == 0, r.stderr[-3000:]
    assert r.stdout.startswith("selftest: PASS: 1 episode (1 object x 1 attempts") and r.stdout.count("\n") == 1
    assert list(tmp_path.iterdir()) == []


def test_selftest_refuses_bad_input_with_one_error_line(tmp_path):
    for args, names in ((["--objects", "no_such_thing"], "no_such_thing"), (["--upright", "9"], "--upright 9"),
                        (["--attempts", "0"], "--attempts")):
        r = collect("selftest", *args, "--out", tmp_path / "x")
        assert r.returncode == 2, (args, r.stderr)
        assert r.stderr.strip().splitlines()[-1].startswith(("error: ", "collect.py selftest: error: "))
        assert names in r.stderr.strip().splitlines()[-1] and r.stdout == ""
        assert not (tmp_path / "x").exists()
    taken = tmp_path / "taken"
    taken.mkdir()
    (taken / JOURNAL).write_text(json.dumps({}) + "\n")
    r = collect("selftest", "--objects", "salt", "--attempts", "1", "--out", taken)
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1].startswith(f"error: --out {taken}")
    assert (taken / JOURNAL).read_text() == "{}\n"
