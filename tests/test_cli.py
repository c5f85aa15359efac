"""The command line's front door: help, the object list, the benchmark's JSON."""

import json
import os

import pytest
from conftest import ROOT, collect, collect_process


def test_help_lists_every_subcommand():
    # the script itself, in a process of its own and with no GL backend chosen: headless by default
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    r = collect_process("--help", env=env)
    assert r.returncode == 0
    for sub in ("run", "trial", "check", "replay", "objects", "report", "export", "bench", "study", "view"):
        assert sub in r.stdout


def test_objects_list_json():
    r = collect("objects", "list", "--json")
    assert r.returncode == 0, r.stderr
    rows = json.loads(r.stdout)
    assert [row["id"] for row in rows][:20] == list(range(1, 21))
    for row in rows:
        assert set(row) == {"id", "name", "height_m", "mass_kg", "hulls", "source"}
        assert row["source"] in ("measured", "estimated", "imported")
    names = {row["name"] for row in rows}
    assert {"diced_tomatoes_can", "salt", "fish_flakes", "sunscreen_tube"} <= names


def test_objects_list_table_names_each_material():
    r = collect("objects", "list")
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert "material" in lines[0].split()
    assert any(" cardboard " in line and "soap_box" in line for line in lines)


def test_objects_import_refuses_an_unknown_material(tmp_path):
    mesh = tmp_path / "box.obj"
    mesh.write_text("v 0 0 0\nv 0.05 0 0\nv 0 0.05 0\nv 0 0 0.05\nf 1 3 2\nf 1 2 4\nf 1 4 3\nf 2 3 4\n")
    r = collect("objects", "import", mesh, "--name", "steel_box", "--mass", "0.1", "--material", "steel")
    assert r.returncode == 2
    last = r.stderr.strip().splitlines()[-1]
    assert last.startswith("error:") and "'steel'" in last and "pet, hdpe, pp" in last


def test_unknown_subcommand_and_missing_args_exit_2():
    assert collect("fly").returncode == 2
    assert collect("trial").returncode == 2
    r = collect("check", ROOT / "no_such_dir")
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1].startswith("error:")


def test_bench_json_has_the_figures():
    r = collect("bench", "--episodes", "1", "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout)
    assert out["episode_wall_s"] > 0 and out["physics_floor_s"] > 0
    assert out["physics_floor_s"] < out["episode_wall_s"]
    for phase in ("place", "scan", "candidates", "select", "approach", "close", "lift"):
        assert phase in out["phases"]
    assert out["steps_per_s"] > 1000
    assert out["machine_speed"] > 0


def _bench_result(machine_speed):
    return {"episodes": 1, "objects_run": ["salt"], "build_s": 0.3, "steps_per_s": 55_000.0 * machine_speed,
            "machine_speed": machine_speed, "cpu_count": 2, "phases": {"place": 0.01}, "phases_sim_s": {"place": 1},
            "episode_wall_s": 0.25, "physics_floor_s": 0.1, "overhead_ratio": 2.5, "sim_time_s": 10.0,
            "scan_capture_s": 0.06, "record_wall_s": 0.02, "mcap_bytes": 580_000, "mcap_ratio": 0.41,
            "goals": {"episode_wall_s": {"value": 0.25, "goal": "<= 0.3", "met": True}}}


def test_bench_table_says_when_the_machine_is_too_slow_for_the_time_goals():
    from rig.bench import format_table
    slow, usual = format_table(_bench_result(0.21)), format_table(_bench_result(1.02))
    assert "machine speed 0.21 of the reference" in slow and "not comparable here" in slow
    assert "machine speed 1.02 of the reference" in usual and "not comparable" not in usual


def test_the_machine_speed_reference_follows_the_mujoco_version():
    """A faster MuJoCo is not a faster machine: each version is measured against its own reference, a newer
    one without a reference against the newest older one, and the table says which."""
    from rig.bench import REFERENCE_STEPS_PER_S, format_table, reference_steps_per_s
    assert reference_steps_per_s("4.1.0") == (REFERENCE_STEPS_PER_S["4.1"], "4.1")
    assert reference_steps_per_s("4.2.3") == (REFERENCE_STEPS_PER_S["4.2"], "4.2")
    assert reference_steps_per_s("4.10.0") == (REFERENCE_STEPS_PER_S["4.2"], "4.2")
    assert reference_steps_per_s("3.3.0") == (REFERENCE_STEPS_PER_S["4.1"], "4.1")
    assert REFERENCE_STEPS_PER_S["4.2"] > REFERENCE_STEPS_PER_S["4.1"]
    r = _bench_result(0.9)
    r["mujoco"] = "4.2.0"
    assert "(65700 steps/s at rest under MuJoCo 4.2, where" in format_table(r)
    r["mujoco"] = "4.3.1"
    assert "under MuJoCo 4.2; 4.3.1 has no reference of its own" in format_table(r)


def test_bench_repeat_needs_campaign_and_a_count():
    r = collect("bench", "--repeat", "3")
    assert r.returncode == 2 and r.stderr.strip().splitlines()[-1] == \
        "error: --repeat 3: needs --campaign (it repeats the two campaigns)"
    r = collect("bench", "--campaign", "--repeat", "0")
    assert r.returncode == 2 and "--repeat" in r.stderr.strip().splitlines()[-1]


def test_bench_pairs_are_summarised_by_their_median_ratio():
    from rig.bench import pair_summary

    def pair(eps2, eps1):
        return {"workers_2": {"episodes_per_s": eps2}, "workers_1": {"episodes_per_s": eps1}}

    s = pair_summary([pair(4.0, 2.0), pair(3.0, 2.0), pair(4.5, 2.0)])      # ratios 2.0, 1.5, 2.25
    assert s["speedup"] == 2.0 and s["speedups"] == [2.0, 1.5, 2.25] and s["pairs"] == 3
    assert s["workers_2"]["episodes_per_s"] == 4.0                         # the pair at the median is shown
    assert s["implied_1500_s"] == 1500.0 / 4.0


def test_bench_pairs_take_turns_at_which_campaign_runs_first(monkeypatch):
    import rig.bench as bench
    runs = []
    monkeypatch.setattr(bench, "in_child", lambda fn, objects, attempts, upright, w: runs.append(w) or
                        {"episodes_per_s": float(w)})
    s = bench._bench_campaign(attempts=1, repeat=3)
    assert runs == [2, 1, 1, 2, 2, 1] and s["speedups"] == [2.0, 2.0, 2.0]


_IN_CHILD = """
import os, sys
from rig.bench import in_child
print(in_child(os.getpid) != os.getpid())
try:
    in_child(int, "x")
except RuntimeError as e:
    print(e)
try:
    in_child(os._exit, 3)
except RuntimeError as e:
    print(e)
"""


@pytest.mark.slow
def test_bench_campaigns_run_in_a_forked_child_that_reports_its_failures():
    import subprocess
    import sys
    r = subprocess.run([sys.executable, "-c", _IN_CHILD], capture_output=True, text=True, cwd=ROOT, timeout=120)
    lines = r.stdout.splitlines()
    assert r.returncode == 0 and lines[0] == "True", r.stdout + r.stderr
    assert lines[1].startswith("bench: int failed: ValueError")
    assert lines[2] == "bench: the process running _exit died (exit code 3)"
