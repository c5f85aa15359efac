"""Shared test helpers."""

from __future__ import annotations

import contextlib
import io
import os
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
NODE_CHECKER = ROOT / ".ci" / "mcap_check" / "check.mjs"


def children(pid: int) -> list[int]:
    """The pids of ``pid``'s child processes (from /proc)."""
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                fields = (p / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(p.name))
    return out


def default_signals() -> None:
    """``preexec_fn`` for a command a test stops with a signal: SIGINT, SIGTERM and SIGHUP at their default
    disposition in the child. The rig keeps a signal ignored at start ignored (as under ``nohup``), and a shell
    starts background jobs with SIGINT ignored, so without this the test would depend on how pytest was started."""
    import signal
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, signal.SIG_DFL)


def node_checker() -> list[str]:
    """The command that runs the independent Node MCAP checker.

    Skips the test when node or the checker's npm packages are missing, except in CI (``.ci/run`` sets
    ``RIG_REQUIRE_NODE_CHECKER=1``), where a missing checker fails the test instead of hiding it.
    """
    node = shutil.which("node")
    ready = node is not None and (NODE_CHECKER.parent / "node_modules" / "@mcap" / "core").is_dir()
    if not ready:
        why = "node or .ci/mcap_check/node_modules missing (run `npm ci` in .ci/mcap_check)"
        if os.environ.get("RIG_REQUIRE_NODE_CHECKER") == "1":
            pytest.fail(why)
        pytest.skip(why)
    return [node, str(NODE_CHECKER)]


# ------------------------------------------------------------------------------------------- the command line


@dataclass
class CliResult:
    returncode: int
    stdout: str
    stderr: str


def collect(*args, cwd=None, check: bool = False) -> CliResult:
    """``collect.py ARGS`` run in this process (the same ``rig.cli.main`` the script calls): exit code, stdout
    and stderr. Use :func:`collect_process` where a separate process is the point (signals, the script's own
    start-up, Ray)."""
    from rig.cli import main

    out, err = io.StringIO(), io.StringIO()
    old = os.getcwd()
    try:
        if cwd is not None:
            os.chdir(cwd)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main([str(a) for a in args])
            except SystemExit as e:          # argparse: --help (0) and usage errors (2)
                code = e.code if isinstance(e.code, int) else 1
    finally:
        os.chdir(old)
    r = CliResult(int(code), out.getvalue(), err.getvalue())
    if check and r.returncode != 0:
        raise AssertionError(f"collect.py {' '.join(map(str, args))} -> {r.returncode}\n{r.stdout}\n{r.stderr}")
    return r


def collect_process(*args, cwd=None, check: bool = False, timeout: float = 900,
                    env: dict | None = None) -> subprocess.CompletedProcess:
    """``python collect.py ARGS`` as a separate process."""
    r = subprocess.run([sys.executable, str(ROOT / "collect.py"), *map(str, args)], capture_output=True,
                       text=True, cwd=cwd, timeout=timeout, env=env)
    if check and r.returncode != 0:
        raise AssertionError(f"collect.py {' '.join(map(str, args))} -> {r.returncode}\n{r.stdout}\n{r.stderr}")
    return r


# ------------------------------------------------------------------------------------------- campaign checks


def comparable(directory) -> list[dict]:
    """A campaign's journal without the measured wall times (what two runs of one seed must agree on)."""
    from rig.campaign.journal import read_journal
    return [{k: v for k, v in r.to_json().items() if k != "wall_time_s"} for r in read_journal(directory)]


def tree(d) -> dict:
    """Every file and folder under ``d`` with its bytes; lock files by name only (taking a lock writes the pid)."""
    return {str(p.relative_to(d)): (p.read_bytes() if p.is_file() and p.name != ".lock" else None)
            for p in sorted(Path(d).rglob("*"))}


def last_line(text: str) -> str:
    lines = text.strip().splitlines()
    return lines[-1] if lines else ""


def refused(r, needle: str | None = None) -> None:
    """Exit 2, the last stderr line an ``error:`` naming ``needle``, no traceback."""
    assert r.returncode == 2, (r.returncode, r.stdout[-2000:], r.stderr[-3000:])
    last = last_line(r.stderr)
    assert "error:" in last and "Traceback" not in r.stderr, r.stderr[-3000:]
    if needle is not None:
        assert needle in last, last


# ------------------------------------------------------------------------------------------- shared models


@pytest.fixture(scope="session")
def rig_scene():
    """The composed rig without an object (arm, gripper, camera, table), built once for the session. Tests
    reset it before use."""
    from rig.config import Config
    from rig.model.scene import build_scene
    return build_scene(Config().validate())


@pytest.fixture(scope="session")
def can_runner():
    """An episode runner for the diced tomatoes can (no recording), built once for the session."""
    from rig.config import Config
    from rig.episode.runner import EpisodeRunner
    runner = EpisodeRunner(Config().validate(), "diced_tomatoes_can", record_streams=False)
    yield runner
    runner.close()
