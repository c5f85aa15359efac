"""Campaign integrity, second pass: a resume that knows the rig it resumes (the stamp's digests of the objects and
the robot's assets), a lock that cannot be walked around, no campaign inside another, exports that clean up
after a killed one and refuse to write nothing, a resume that says what it does with unjournalled files, and a
run that labels nothing failing. Each test names the case it covers."""

import json
import shutil
import sys
import tomllib

import pytest
from conftest import collect, comparable, last_line, refused, tree
from test_integrity import spawn_running

import rig.model.objects.catalog  # noqa: F401  (the module, not the function the package exports)
from rig.campaign.check import check_campaign
from rig.episode.context import EpisodeInvalid
from rig.model import scene
from rig.model.objects.load import clear_cache

catalog_module = sys.modules["rig.model.objects.catalog"]

ARGS = ["--objects", "salt", "--attempts", "2", "--upright", "1", "--seed", "5", "--no-progress"]
ARGS2 = ["--objects", "salt,soap_box", "--attempts", "4", "--upright", "2", "--seed", "5"]


@pytest.fixture(scope="module")
def made(tmp_path_factory):
    """A finished two-attempt campaign of salt and the object set it was made with (a copy of the repository's)."""
    root = tmp_path_factory.mktemp("stamp")
    shutil.copytree(catalog_module.OBJECTS_DIR, root / "objects")
    mp = pytest.MonkeyPatch()
    try:
        mp.setattr(catalog_module, "OBJECTS_DIR", root / "objects")
        collect("run", *ARGS, "--out", root / "ref", check=True)
    finally:
        mp.undo()
        clear_cache()
    return root


@pytest.fixture
def cut(made, tmp_path, monkeypatch):
    """A copy of the campaign with its last attempt not run, and of its object set, which the rig then uses."""
    shutil.copytree(made / "objects", tmp_path / "objects")
    shutil.copytree(made / "ref", tmp_path / "c")
    j = tmp_path / "c" / "episodes.jsonl"
    j.write_text(j.read_text().splitlines()[0] + "\n")
    (tmp_path / "c" / "episodes" / "salt" / "001.mcap").unlink()
    monkeypatch.setattr(catalog_module, "OBJECTS_DIR", tmp_path / "objects")
    yield tmp_path
    clear_cache()


def _edit_salt(objects, old, new):
    p = objects / "catalog.toml"
    text = p.read_text()
    i = text.index('name = "salt"')
    j = text.index(old, i)
    p.write_text(text[:j] + new + text[j + len(old):])


# ------------------------------------------------------------------------------ 1. the stamp covers the rig's files


def test_resume_refuses_an_object_re_imported_between_run_and_resume(cut):
    mesh = cut / "box.ply"
    shutil.copy(cut / "objects" / "soap_box" / "visual.ply", mesh)
    collect("objects", "import", mesh, "--name", "salt", "--mass", "0.9", "--material", "glass", "--force",
            check=True)
    before = tree(cut / "c")
    r = collect("run", *ARGS, "--out", cut / "c", "--resume")
    refused(r, "object salt")
    assert "catalogue entry" in last_line(r.stderr) and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert tree(cut / "c") == before
    v = check_campaign(cut / "c")
    assert any(x.startswith("stamp: object salt:") for x in v), v


def test_resume_refuses_rebuilt_object_files_and_names_them(cut):
    hulls = cut / "objects" / "salt" / "hulls.npz"
    hulls.write_bytes(hulls.read_bytes() + b"\0")
    r = collect("run", *ARGS, "--out", cut / "c", "--resume")
    refused(r, "object salt: its files hulls.npz")
    assert "stamp: object salt: its files hulls.npz" in "\n".join(check_campaign(cut / "c"))
    assert collect("check", cut / "c").returncode == 1


def test_resume_refuses_an_edited_catalogue_entry_and_ignores_comments(cut):
    # a comment, blank lines and an edited justification change no value: resume continues
    _edit_salt(cut / "objects", "mass_kg = 0.8", "mass_kg = 0.8   # weighed again\n\n")
    _edit_salt(cut / "objects", 'friction_note = "', 'friction_note = "re-read: ')
    r = collect("run", *ARGS, "--out", cut / "c", "--resume")
    assert r.returncode == 0, r.stderr
    assert check_campaign(cut / "c") == []
    # the mass edited: refused, and check reports it
    (cut / "c" / "episodes.jsonl").write_text((cut / "c" / "episodes.jsonl").read_text().splitlines()[0] + "\n")
    _edit_salt(cut / "objects", "mass_kg = 0.8", "mass_kg = 0.85")
    r = collect("run", *ARGS, "--out", cut / "c", "--resume")
    refused(r, "object salt: its catalogue entry")
    assert collect("check", cut / "c").returncode == 1


def test_resume_refuses_changed_robot_assets(cut, monkeypatch):
    assets = cut / "assets"
    shutil.copytree(scene.ASSET_DIR, assets)
    (assets / "README.md").write_text("documentation is not an asset\n")
    monkeypatch.setattr(scene, "ASSET_DIR", assets)
    r = collect("check", cut / "c")
    assert "stamp:" not in r.stdout, r.stdout
    (assets / "2f85.xml").write_text((assets / "2f85.xml").read_text().replace("<mujoco", "<mujoco ", 1))
    refused(collect("run", *ARGS, "--out", cut / "c", "--resume"), "the robot's assets 2f85.xml")
    assert any(x.startswith("stamp: the robot's assets 2f85.xml") for x in check_campaign(cut / "c"))


def test_a_stamp_without_digests_resumes_with_a_warning_and_records_them(made, cut):
    cfg = cut / "c" / "config.toml"
    data = tomllib.loads(cfg.read_text())
    del data["campaign"]["object_digests"], data["campaign"]["asset_digests"]
    import tomli_w
    cfg.write_text(tomli_w.dumps(data))
    r = collect("check", cut / "c")
    assert "predates the stamp's file digests" in r.stderr
    r = collect("run", *ARGS, "--out", cut / "c", "--resume")
    assert r.returncode == 0, r.stderr
    assert "predates the stamp's file digests" in r.stderr
    assert tomllib.loads(cfg.read_text()) == tomllib.loads((made / "ref" / "config.toml").read_text())
    assert check_campaign(cut / "c") == [] and comparable(cut / "c") == comparable(made / "ref")


# ------------------------------------------------------------------------------ 2. the lock is the directory's


@pytest.mark.slow
def test_deleting_the_lock_file_under_a_running_writer_lets_no_second_writer_in(tmp_path):
    d = tmp_path / "live"
    p = spawn_running(ARGS2, d)
    try:
        (d / ".lock").unlink()
        r = collect("run", *ARGS2, "--out", d, "--resume", "--no-progress")
        refused(r, "being written by another run")
        assert len(r.stderr.strip().splitlines()) == 1
        refused(collect("check", d), "still running")
    finally:
        out, err = p.communicate(timeout=600)
    assert p.returncode == 0, err[-3000:]
    assert check_campaign(d) == []


# ------------------------------------------------------------------------------ 3. smaller things


def test_no_campaign_inside_another(made, tmp_path):
    d = tmp_path / "c"
    shutil.copytree(made / "ref", d)
    before = tree(d)
    for inner in (d / "inner", d / "episodes" / "salt" / "deeper" / "x"):
        refused(collect("run", *ARGS, "--out", inner), f"inside the campaign {d}")
    assert tree(d) == before
    # a config.toml of something else is no campaign
    (tmp_path / "project").mkdir()
    (tmp_path / "project" / "config.toml").write_text("[tool]\nx = 1\n")
    collect("run", *ARGS, "--out", tmp_path / "project" / "runs" / "a", check=True)


def test_an_export_removes_a_killed_exports_temporary_folder(made, tmp_path):
    to = tmp_path / "ds"
    dead = to / ".grasp_ds.0123456789ab.tmp"
    (dead / "json_files" / "19").mkdir(parents=True)
    (dead / "json_files" / "19" / "0").write_text("{}")
    collect("export", made / "ref", "--format", "supermarket6dof", "--to", to, check=True)
    assert sorted(p.name for p in to.iterdir()) == ["grasp_ds"]


def test_an_export_into_the_campaign_it_reads_is_refused(made, tmp_path):
    d = tmp_path / "c"
    shutil.copytree(made / "ref", d)
    before = tree(d)
    for to in (d / "episodes" / "ds", d):
        refused(collect("export", d, "--format", "supermarket6dof", "--to", to), f"inside the campaign {d}")
    assert tree(d) == before


def test_an_export_of_zero_attempts_says_so_and_writes_nothing(made, tmp_path):
    d = tmp_path / "c"
    shutil.copytree(made / "ref", d)
    lines = []
    for line in (d / "episodes.jsonl").read_text().splitlines():
        r = json.loads(line)
        r.update(invalid="object left the table", success=None, stable=None, grip_force_n=None, slip_mm=None,
                 success_ratio_before=0.0)
        lines.append(json.dumps(r))
    (d / "episodes.jsonl").write_text("\n".join(lines) + "\n")
    for extra in ([], ["--allow-incomplete"]):
        r = collect("export", d, "--format", "supermarket6dof", "--to", tmp_path / "ds", *extra)
        refused(r, "no attempt to export")
        assert not (tmp_path / "ds").exists()


def test_resume_removes_episode_files_without_a_journal_line_and_says_so(made, tmp_path):
    d = tmp_path / "c"
    shutil.copytree(made / "ref", d)
    (d / "episodes.jsonl").write_text((d / "episodes.jsonl").read_text().splitlines()[0] + "\n")
    shutil.copy(d / "episodes" / "salt" / "000.mcap", d / "episodes" / "salt" / "007.mcap")
    r = collect("run", *ARGS, "--out", d, "--resume")
    assert r.returncode == 0, r.stderr
    said = [x for x in r.stderr.splitlines() if "no kept journal line" in x]
    assert len(said) == 1 and "removed 2 episode file(s)" in said[0], r.stderr
    assert check_campaign(d) == [] and comparable(d) == comparable(made / "ref")


def test_a_run_whose_every_try_is_invalid_fails_and_says_why(tmp_path, monkeypatch):
    import rig.episode.phases.place as place

    def run(ctx):
        raise EpisodeInvalid("object left the table (forced by the test)")

    monkeypatch.setattr(place, "run", run)
    cfg = tmp_path / "c.toml"
    cfg.write_text("[protocol]\nmax_retries = 1\n")
    r = collect("run", *ARGS, "--out", tmp_path / "c", "--config", cfg)
    assert r.returncode == 1, r.stderr
    last = last_line(r.stderr)
    assert last.startswith("error: every try ended invalid: 4 tries of 2 attempts") and "forced by the test" in last
    assert "Traceback" not in r.stderr
    recs = [json.loads(x) for x in (tmp_path / "c" / "episodes.jsonl").read_text().splitlines()]
    assert len(recs) == 2 and all(x["invalid"] for x in recs)


@pytest.mark.slow
def test_a_writer_holding_only_the_lock_file_is_still_refused(tmp_path):
    """A writer of a file system without directory locks (or an earlier rig) holds ``DIR/.lock`` alone."""
    import fcntl
    import os
    d = tmp_path / "held"
    d.mkdir()
    fd = os.open(d / ".lock", os.O_RDWR | os.O_CREAT, 0o666)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.write(fd, f"{os.getpid()}\n".encode())
        refused(collect("run", *ARGS, "--out", d), f"pid {os.getpid()}")
        assert sorted(p.name for p in d.iterdir()) == [".lock"]
    finally:
        os.close(fd)


@pytest.mark.slow
def test_a_second_export_into_the_same_folder_is_refused_while_the_first_writes(made, tmp_path):
    from rig.campaign.lock import CampaignLock
    to = tmp_path / "ds"
    to.mkdir()
    with CampaignLock.acquire(to, "--to", busy="another export is writing into it; wait for it to end"):
        refused(collect("export", made / "ref", "--format", "supermarket6dof", "--to", to), "another export")
    assert list(to.iterdir()) == []
