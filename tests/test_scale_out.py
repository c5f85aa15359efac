"""Past one machine: runs of several seeds (each (seed, object) a stream), the code shipped to Ray's workers through
the job's runtime environment, on a local cluster of several nodes started here; the scaling and cost figures'
shape (never their values: no timed assertions)."""

import json
import shutil
from pathlib import Path

import pytest
from conftest import ROOT, collect, collect_process, comparable, default_signals, refused, tree

from rig.campaign.check import check_campaign
from rig.campaign.journal import read_journal
from rig.campaign.spec import format_seeds, parse_seeds
from rig.errors import InputError

TINY = ["--objects", "salt,soap_box", "--attempts", "2", "--upright", "1"]
ONE = ["--objects", "salt", "--attempts", "2", "--upright", "1"]


# ------------------------------------------------------------------------------------------- seeds


@pytest.mark.parametrize("text, seeds", [("0", (0,)), ("0,1,2", (0, 1, 2)), ("0-3", (0, 1, 2, 3)),
                                         (" 7, 2-4 ,9", (7, 2, 3, 4, 9)), (str(2**63 - 1), (2**63 - 1,))])
def test_seed_lists(text, seeds):
    assert parse_seeds(text) == seeds
    assert parse_seeds(format_seeds(seeds)) == seeds
    assert format_seeds((0, 1, 2, 3, 5, 7, 8)) == "0-3,5,7,8"


@pytest.mark.parametrize("text, needle", [("1,1", "twice"), ("0-3,2", "twice"), ("5-3", "backwards"),
                                          ("x", "'x'"), ("", "''"), ("-1", "'-1'"), ("1,,2", "''"),
                                          (str(2**63), "2^63-1"), ("0-99999", "more than")])
def test_bad_seed_lists(text, needle):
    with pytest.raises(InputError, match=None) as e:
        parse_seeds(text)
    assert needle in str(e.value)


@pytest.mark.parametrize("args, needle", [(["--workers", "0"], "--workers 0"), (["--workers", "1,x"], "--workers 1,x"),
                                          (["--seeds", "2,2"], "--seeds 2,2"), (["--repeat", "0"], "--repeat 0"),
                                          (["--cost", "--cost-attempts", "0"], "--cost-attempts 0")])
def test_bad_scaling_input_is_one_line_naming_the_option(capsys, args, needle):
    from rig.campaign.scaling import main
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and needle in err[0]


@pytest.mark.parametrize("args, needle", [(["--seed", "3,3"], "twice"), (["--seed", "4-2"], "backwards"),
                                          (["--ray-pip"], "--ray-pip"), (["--seed", "1,2", "--out", ""], "--out ''")])
def test_bad_run_input_exits_2_and_writes_nothing(tmp_path, args, needle):
    d = tmp_path / "out"
    r = collect("run", *ONE, "--out", d, *args)
    refused(r, needle)
    assert not d.exists()


# ------------------------------------------------------------------------------------------- several seeds, local


@pytest.fixture(scope="module")
def two_seeds(tmp_path_factory):
    """One run of seeds 3 and 4 (local, two workers), and each seed run alone (local, one worker)."""
    base = tmp_path_factory.mktemp("seeds")
    r = collect("run", *ONE, "--seed", "3,4", "--workers", "2", "--out", base / "both", "--no-progress", check=True)
    alone = {}
    for s in (3, 4):
        alone[s] = base / f"alone_{s}"
        collect("run", *ONE, "--seed", s, "--out", alone[s], "--no-progress", check=True)
    return base / "both", alone, r.stdout


@pytest.mark.slow
def test_several_seeds_are_campaigns_each_equal_to_its_seed_alone(two_seeds):
    both, alone, stdout = two_seeds
    assert sorted(p.name for p in both.iterdir()) == [".lock", "seed_3", "seed_4"]
    lines = [json.loads(x) for x in stdout.splitlines()]
    assert [x["seed"] for x in lines] == [3, 4] and all(x["attempts"] == 2 for x in lines)
    for s in (3, 4):
        d = both / f"seed_{s}"
        assert comparable(d) == comparable(alone[s])
        assert check_campaign(d) == []
        assert collect("check", d).returncode == 0
    assert comparable(both / "seed_3") != comparable(both / "seed_4")
    r = collect("check", both)           # the run's directory is not one campaign: the message says which are
    refused(r, "seed_3, seed_4")


@pytest.mark.slow
def test_several_seeds_resume_per_directory_and_add_seeds(two_seeds, tmp_path):
    both, alone, _ = two_seeds
    d = tmp_path / "both"
    shutil.copytree(both, d)
    j = d / "seed_4" / "episodes.jsonl"
    j.write_text(j.read_text().splitlines()[0] + "\n")           # seed 4 cut after its first attempt
    before3 = tree(d / "seed_3")
    r = collect("run", *ONE, "--seed", "3,4,5", "--out", d, "--resume", "--no-progress")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "seed_5 holds no campaign yet" in r.stderr
    assert tree(d / "seed_3") == before3                          # whole: untouched
    assert comparable(d / "seed_4") == comparable(alone[4])
    for s in (3, 4, 5):
        assert check_campaign(d / f"seed_{s}") == []
    assert len(read_journal(d / "seed_5")) == 2


@pytest.mark.slow
def test_several_seeds_refusals_leave_everything_as_it_was(two_seeds, tmp_path):
    both, _, _ = two_seeds
    # a fresh run into a directory that holds anything
    d = tmp_path / "busy"
    shutil.copytree(both, d)
    before = tree(d)
    refused(collect("run", *ONE, "--seed", "3,4", "--out", d), "--out")
    # resume: seed 3 is there, seed 9 would start, seed 6's directory holds something else
    (d / "seed_6").mkdir()
    (d / "seed_6" / "notes.txt").write_text("mine")
    before = tree(d)
    refused(collect("run", *ONE, "--seed", "3,9,6", "--out", d, "--resume"), "seed_6")
    assert tree(d) == before and not (d / "seed_9").exists()
    # resume of a directory that holds none of the seeds
    refused(collect("run", *ONE, "--seed", "7,8", "--out", d, "--resume"), "none of these campaigns")
    # another configuration than the campaign that is there
    refused(collect("run", "--objects", "salt", "--attempts", "3", "--seed", "3,4", "--out", d, "--resume"),
            "another configuration")
    assert tree(d) == before


# ------------------------------------------------------------------------------------------- a local Ray cluster


@pytest.fixture(scope="module")
def cluster():
    """A local Ray cluster: a head node without CPUs and two worker nodes of one CPU each, so that every task runs
    on a worker node."""
    pytest.importorskip("ray")
    from ray.cluster_utils import Cluster
    c = Cluster(initialize_head=True, head_node_args={"num_cpus": 0, "include_dashboard": False})
    for _ in range(2):
        c.add_node(num_cpus=1)
    c.wait_for_nodes()
    yield c
    c.shutdown()


@pytest.mark.slow
def test_workers_import_the_code_shipped_in_the_runtime_env(cluster):
    import ray

    from rig.campaign.ray_env import connect_ray, worker_report
    versions = connect_ray(cluster.address, 1)
    try:
        reports = ray.get([ray.remote(num_cpus=1)(worker_report).remote(versions) for _ in range(2)])
    finally:
        ray.shutdown()
    for rep in reports:
        assert rep["problems"] == []
        rig_file, cwd = Path(rep["rig"]), Path(rep["cwd"])
        assert "runtime_resources" in cwd.parts and cwd.name.startswith("_ray_pkg_")   # Ray's working_dir
        assert rig_file == cwd / "rig" / "__init__.py"
        assert ROOT.resolve() not in rig_file.parents                                  # not this checkout
        assert rep["data"] == {"rig": str(cwd / "rig"), "objects": str(cwd / "objects"),
                               "assets": str(cwd / "assets")}


def test_a_worker_with_other_versions_is_refused():
    from rig.campaign.ray_env import dependency_versions, mismatch_text, worker_report
    want = dependency_versions()
    assert "mujoco" in want and "numpy" in want
    rep = worker_report({**want, "mujoco": "0.0.1", "no-such-dist": "1.0"})
    assert len(rep["problems"]) == 2
    text = mismatch_text(rep)
    assert "mujoco" in text and "0.0.1" in text and "no-such-dist is not installed" in text and "--ray-pip" in text
    from rig.campaign.ray_env import runtime_env
    env = runtime_env(Path("/nowhere"), pip=True, versions=want)
    assert env["pip"]["packages"] == [f"{k}=={v}" for k, v in want.items()]


@pytest.mark.slow
def test_several_seeds_on_the_cluster_equal_each_seed_alone_locally(cluster, two_seeds, tmp_path):
    _, alone, _ = two_seeds
    d = tmp_path / "cluster"
    r = collect_process("run", *ONE, "--seed", "3,4", "--backend", "ray", "--ray-address", cluster.address,
                        "--out", d, "--no-progress")
    assert r.returncode == 0, r.stderr[-3000:]
    for s in (3, 4):
        assert comparable(d / f"seed_{s}") == comparable(alone[s])
        assert check_campaign(d / f"seed_{s}") == []


@pytest.mark.slow
def test_bench_ray_measures_each_worker_count_up_to_n():
    pytest.importorskip("ray")
    from rig.bench import bench_ray
    r = bench_ray(2, seeds=(0,), objects="salt", attempts=1)
    assert [p["workers"] for p in r["points"]] == [1, 2] and r["identical"]


@pytest.mark.slow
def test_scaling_and_cost_figures_have_their_shape():
    pytest.importorskip("ray")
    from rig.campaign.scaling import format_cost, format_scaling, measure_episode_cost, measure_scaling, run_cost
    r = measure_scaling(workers=(1, 2), seeds=(0,), objects="salt", attempts=1, local=True)
    assert r["streams"] == 1 and r["episodes"] == 1 and r["limit"] == 1 and r["identical"]
    assert [p["workers"] for p in r["points"]] == [1, 2] and all(p["episodes_per_s"] > 0 for p in r["points"])
    assert all(p["ray_vs_local"] > 0 for p in r["points"])
    assert "no gain past 1" in format_scaling(r) and "Ray/local" in format_scaling(r)
    c = measure_episode_cost("salt", 1, workers=1)
    assert c["episodes"] == 1 and c["core_s_per_episode"] > 0 and c["mcap_bytes_per_episode"] > 100_000
    assert "100,000 episodes" in format_cost(c)
    cost = run_cost(100_000, 0.5, 1.5e6, 2e3)
    assert cost["core_hours"] == pytest.approx(100_000 * 0.5 / 3600) and cost["disk_gb"] == pytest.approx(150.2)


@pytest.mark.slow
def test_several_seeds_stopped_by_sigterm_resume_with_the_printed_command(two_seeds, tmp_path):
    import shlex
    import signal
    import subprocess
    import sys
    import time
    both, alone, _ = two_seeds
    d = tmp_path / "stopped"
    p = subprocess.Popen([sys.executable, str(ROOT / "collect.py"), "run", *ONE, "--seed", "3,4", "--workers", "2",
                          "--out", str(d), "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         preexec_fn=default_signals)
    try:
        t0 = time.time()
        while time.time() - t0 < 300 and p.poll() is None:
            lines = sum(len(j.read_text().splitlines()) for j in d.glob("seed_*/episodes.jsonl"))
            if lines >= 1:
                break
            time.sleep(0.05)
        assert p.poll() is None, "the run ended before the test could stop it"
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == 1, err[-3000:]
    last = err.strip().splitlines()[-1]
    assert "interrupted by SIGTERM" in last and "--seed 3,4" in last and "--resume" in last
    cmd = shlex.split(last.split("resume with: ", 1)[1])
    r = subprocess.run([sys.executable, *cmd[1:]], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    for s in (3, 4):
        assert comparable(d / f"seed_{s}") == comparable(alone[s])
        assert check_campaign(d / f"seed_{s}") == []


@pytest.mark.parametrize("address", ["127.0.0.1:1", "no-such-host.invalid:6379"])
def test_an_address_where_no_cluster_answers_is_refused_at_once(tmp_path, address):
    pytest.importorskip("ray")
    d = tmp_path / "out"
    r = collect("run", *ONE, "--backend", "ray", "--ray-address", address, "--out", d)
    refused(r, address)
    assert not d.exists()
