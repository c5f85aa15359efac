"""Command line: argparse and dispatch only (the command line the README documents).

Exit codes: 0 done; 2 bad input (the last line on stderr is ``error: ...`` naming the offending value, no
traceback, nothing half-written); 1 anything else. An interrupted run (Ctrl-C, SIGTERM, SIGHUP, a worker killed,
a full disk, any failure once the campaign directory exists) exits 1 with a last line that ends with the exact
command that resumes it.

Each command imports the modules it runs inside its ``_cmd_*`` function, the one place where own modules are
imported late: ``--help``, and a command refusing its arguments, answer without the seconds that the physics
stack (mujoco, the renderer, torch for ``study``) takes to import.
"""

from __future__ import annotations

import argparse
import errno
import json
import shlex
import sys
import traceback
from pathlib import Path

from rig import signals
from rig.errors import MAX_SEED, InputError, WorkerFailed, say
from rig.signals import stop_on_signals


def _nonneg_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is negative")
    return v


def _pos_int(text: str) -> int:
    v = _nonneg_int(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be at least 1")
    return v




def _seed(text: str) -> int:
    v = _nonneg_int(text)
    if v > MAX_SEED:
        raise argparse.ArgumentTypeError(f"{text!r} is above the largest seed 2^63-1 = {MAX_SEED}")
    return v


def _float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if v != v or v in (float("inf"), float("-inf")):
        raise argparse.ArgumentTypeError(f"{text!r} is not finite")
    return v


def _port(text: str) -> int:
    v = _nonneg_int(text)
    if not 1 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port (1..65535)")
    return v


def _add_live_arguments(p: argparse.ArgumentParser, per_worker: bool) -> None:
    g = p.add_argument_group("live view (Foxglove WebSocket; Foxglove, or Lichtblick 1.22.1 or later)")
    g.add_argument("--live", action="store_true",
                   help="serve the episode stream while it is simulated, at ws://HOST:PORT (off by default)")
    g.add_argument("--live-port", type=_port, default=None,
                   help="port (default 8765" + ("; local worker k serves port + k)" if per_worker else ")"))
    g.add_argument("--live-host", default=None,
                   help="address to listen on (default 127.0.0.1; another is reachable from the network and the "
                        "stream is unauthenticated)")
    g.add_argument("--live-speed", type=_float, default=None,
                   help="simulated seconds per wall second (default 1: the real rig's pace; 0: as fast as it runs)")


def _live_options(a, ports: int = 1):
    """The live view's options from the command line (None when off); warns on stderr when the address is
    reachable from other machines. The server itself says where it serves once it has started."""
    given = [flag for flag, v in (("--live-port", a.live_port), ("--live-host", a.live_host),
                                  ("--live-speed", a.live_speed)) if v is not None]
    if not a.live:
        if given:
            raise InputError(f"{given[0]}: needs --live")
        return None
    from rig.io.live import DEFAULT_HOST, DEFAULT_PORT, check_live_options, is_loopback
    opts = check_live_options(a.live_host if a.live_host is not None else DEFAULT_HOST,
                              a.live_port if a.live_port is not None else DEFAULT_PORT,
                              a.live_speed if a.live_speed is not None else 1.0, ports)
    if not is_loopback(opts.host):
        print(f"warning: --live-host {opts.host}: the live stream is unauthenticated and unencrypted; anyone who "
              f"can reach this address can watch it", file=sys.stderr)
    return opts


def _add_run(sub) -> None:
    """The ``run`` command's arguments."""
    r = sub.add_parser("run", help="a collection campaign: the full protocol, objects in parallel")
    r.add_argument("--objects", default="all", help="all | NAME,... | ID,... (default all)")
    r.add_argument("--attempts", type=_pos_int, default=None, help="attempts per object (default 75)")
    r.add_argument("--upright", type=_nonneg_int, default=None,
                   help="upright placements per object (default 25; with --attempts alone, the same proportion)")
    r.add_argument("--seed", default="0",
                   help="campaign seed, 0..2^63-1 (default 0); several (0,1,2 or 0-9): one campaign per seed, in "
                        "OUT/seed_<seed>/, all run at once")
    r.add_argument("--workers", type=_pos_int, default=1,
                   help="parallel worker processes (default 1; a local Ray's CPUs)")
    r.add_argument("--backend", choices=("local", "ray"), default="local")
    r.add_argument("--ray-address", default=None, help="Ray cluster address (else RAY_ADDRESS, else local)")
    r.add_argument("--ray-pip", action="store_true",
                   help="Ray: the cluster installs the dependencies on its nodes, pinned to this machine's versions "
                        "(default: the nodes' Python has them)")
    r.add_argument("--out", default="runs/campaign",
                   help="campaign directory, or the run's directory with several seeds (default runs/campaign)")
    r.add_argument("--resume", action="store_true", help="continue an interrupted campaign in --out")
    r.add_argument("--config", default=None, help="TOML configuration file")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    _add_live_arguments(r, per_worker=True)


def _add_trial(sub) -> None:
    """The ``trial`` command's arguments."""
    t = sub.add_parser("trial", help="one episode; prints its record as one JSON line")
    t.add_argument("--object", required=True, help="object name or id")
    t.add_argument("--placement", choices=("upright", "drop"), default="upright")
    t.add_argument("--seed", type=_seed, default=0, help="episode seed, 0..2^63-1")
    t.add_argument("--scan", type=int, default=0, help="scan pose index 0..3")
    t.add_argument("--force", type=_float, default=None, help="grip force, N (20-235)")
    t.add_argument("--grasp", default=None, help='execute this grasp: "x y z qx qy qz qw" (m, quaternion x y z w)')
    t.add_argument("--frame", choices=("world", "object"), default="world", help="frame of --grasp")
    t.add_argument("--out", default=None, help="write the episode MCAP here")
    t.add_argument("--config", default=None, help="TOML configuration file")
    _add_live_arguments(t, per_worker=False)


def _add_check(sub) -> None:
    """The ``check`` command's arguments."""
    c = sub.add_parser("check", help="validate a campaign against the protocol and its episode files")
    c.add_argument("dir")
    c.add_argument("--quick", action="store_true",
                   help="read only each episode file's summary and metadata (not every CRC, record and message)")


def _add_replay(sub) -> None:
    """The ``replay`` command's arguments."""
    rp = sub.add_parser("replay", help="re-simulate a recorded episode and compare the labels")
    rp.add_argument("file")


def _add_selftest(sub) -> None:
    """The ``selftest`` command's arguments."""
    stt = sub.add_parser("selftest", help="a small campaign, checked byte by byte, one episode simulated again and "
                                           "replayed: one verdict line, exit 0 (pass) or 1 (fail)")
    stt.add_argument("--objects", default=None, help="NAME,... | ID,... (default diced_tomatoes_can,salt,soap_box)")
    stt.add_argument("--attempts", type=_pos_int, default=None, help="attempts per object (default 8)")
    stt.add_argument("--upright", type=_nonneg_int, default=None, help="upright placements per object (default 3)")
    stt.add_argument("--seed", type=_seed, default=0, help="campaign seed (default 0)")
    stt.add_argument("--workers", type=_pos_int, default=1, help="parallel worker processes (default 1)")
    stt.add_argument("--out", default=None, help="keep the campaign in this new directory (default: a temporary "
                                                 "one, removed)")
    stt.add_argument("--config", default=None, help="TOML configuration file")


def _add_objects(sub) -> None:
    """The ``objects`` command's arguments."""
    o = sub.add_parser("objects", help="the object catalogue")
    osub = o.add_subparsers(dest="objects_command", required=True, metavar="ACTION")
    ol = osub.add_parser("list", help="list the catalogue")
    ol.add_argument("--json", action="store_true")
    ob = osub.add_parser("build", help="regenerate object meshes and CoACD hulls")
    ob.add_argument("name", nargs="?", default=None)
    oi = osub.add_parser("import", help="import a mesh (.ply, .obj, .stl) as a new object")
    oi.add_argument("mesh")
    oi.add_argument("--name", required=True)
    oi.add_argument("--mass", type=_float, required=True, help="mass, kg")
    oi.add_argument("--scale", type=_float, default=1.0, help="scale to metres (0.001 for millimetres)")
    oi.add_argument("--force", action="store_true", help="replace an existing object of that name")
    oi.add_argument("--material", default=None,
                    help="the surface the gripper's pads touch: pet, hdpe, pp, cardboard, tinplate or glass "
                         "(default pp)")


def _add_report(sub) -> None:
    """The ``report`` command's arguments."""
    rep = sub.add_parser("report", help="per-object table and the success-vs-stable plot")
    rep.add_argument("dir")


def _add_export(sub) -> None:
    """The ``export`` command's arguments."""
    e = sub.add_parser("export", help="the campaign in the real dataset's layout")
    e.add_argument("dir")
    e.add_argument("--format", required=True, choices=("supermarket6dof",))
    e.add_argument("--to", required=True)
    e.add_argument("--allow-incomplete", action="store_true",
                   help="export the labelled attempts of a campaign that lacks some (default: refuse it)")


def _add_view(sub) -> None:
    """The ``view`` command's arguments."""
    v = sub.add_parser("view", help="the grasp-evaluation environment in dm_control's interactive viewer "
                                    "(needs a display; writes nothing)")
    v.add_argument("--object", required=True, help="object name or id")
    v.add_argument("--seed", type=_nonneg_int, default=0, help="the environment's seed (default 0)")
    v.add_argument("--config", default=None, help="TOML configuration file")


def _add_study(sub) -> None:
    """The ``study`` command's arguments."""
    st = sub.add_parser("study", help="the paper's grasp-success study (three representations, 5-fold "
                        "cross-validation, or train on one directory and test on another)")
    st.add_argument("dir", nargs="?", default=None, help="a campaign or a directory in the real dataset's layout")
    st.add_argument("--train", default=None, help="train on this directory (with --test, instead of DIR)")
    st.add_argument("--test", default=None, help="test on this directory (with --train)")
    st.add_argument("--out", default=None, help="output directory (default DIR/study, or TEST/study_from_TRAIN)")
    st.add_argument("--epochs", type=_pos_int, default=200, help="epochs per model (default 200, the paper's)")
    st.add_argument("--folds", type=_pos_int, default=5, help="cross-validation folds (default 5)")
    st.add_argument("--representations", default="all", help="all | pose,grasp_frame,gripper (default all)")
    st.add_argument("--labels", default="success,stable", help="success,stable (default both)")
    st.add_argument("--points", type=_pos_int, default=1024, help="object points per cloud (default 1024)")
    st.add_argument("--width", choices=("full", "small"), default="full",
                    help="full = the paper's PointNet++ SSG; small = a quick preset (default full)")
    st.add_argument("--seed", type=_nonneg_int, default=0)
    st.add_argument("--device", choices=("auto", "cpu", "cuda", "mps"), default="auto")
    st.add_argument("--batch-size", type=_pos_int, default=32, help="default 32, the paper's")
    st.add_argument("--threads", type=_nonneg_int, default=0,
                    help="torch CPU threads per training run (default: torch's choice)")
    st.add_argument("--jobs", type=_pos_int, default=1,
                    help="training runs at once in worker processes, on the CPU (default 1)")


def _add_bench(sub) -> None:
    """The ``bench`` command's arguments."""
    b = sub.add_parser("bench", help="timing of the episode phases against the physics floor and the goals")
    b.add_argument("--episodes", type=_pos_int, default=8)
    b.add_argument("--json", action="store_true")
    b.add_argument("--object", default=None,
                   help="one object (default: a few catalogue objects in turn)")
    b.add_argument("--campaign", action="store_true",
                   help="also time the same 40 episodes as a campaign with 1 and with 2 workers")
    b.add_argument("--repeat", type=_pos_int, default=1, metavar="N",
                   help="with --campaign: N pairs of the two runs, the speed-up their median (default 1)")
    b.add_argument("--full", action="store_true",
                   help="also time the whole 20 x 75 campaign on 2 workers (minutes)")
    b.add_argument("--ray", type=_pos_int, default=0, metavar="N",
                   help="also measure a multi-stream run on a local Ray cluster of 1..N workers")
    b.add_argument("--objects", action="store_true",
                   help="also time the physics with each catalogue object in the scene")


def build_parser() -> argparse.ArgumentParser:
    # argparse exits 2 with ``collect.py: error: ...`` on bad arguments, the usage-error exit status of every command
    p = argparse.ArgumentParser(prog="collect.py", description="The simulated Supermarket-6DoF collection rig "
                "(UR5 + Robotiq 2F-85 + wrist D435 in MuJoCo).")
    sub = p.add_subparsers(dest="command", required=True, metavar="SUBCOMMAND")
    for add in (_add_run, _add_trial, _add_check, _add_replay, _add_selftest, _add_objects, _add_report, _add_export,
                _add_view, _add_study, _add_bench):
        add(sub)
    return p


def _program() -> list[str]:
    """How this program was started: ``rig`` (the console script) or ``python collect.py``."""
    argv0 = sys.argv[0] if sys.argv else ""
    if Path(argv0).name == "rig":
        return ["rig"]
    if Path(argv0).name == "collect.py":
        return ["python", argv0]
    return ["python", "collect.py"]


#: The attribute holding the resume command on the exception that ends a campaign run (read by :func:`_hint`
#: when the command reports it): the exception may be of any type, so the attribute is set by name.
_RESUME_HINT = "resume_hint"


def resume_command(a, specs) -> str:
    """The exact command that resumes the campaigns ``a`` (the parsed ``run`` arguments) started."""
    from rig.campaign.spec import format_seeds
    specs = specs if isinstance(specs, list | tuple) else [specs]
    spec = specs[0]
    p = spec.config.protocol
    args = [*_program(), "run", "--objects", ",".join(spec.objects), "--attempts", str(p.attempts),
            "--upright", str(p.upright), "--seed", format_seeds(s.seed for s in specs), "--workers", str(a.workers)]
    if a.backend != "local":
        args += ["--backend", a.backend]
    if a.ray_address:
        args += ["--ray-address", a.ray_address]
    if getattr(a, "ray_pip", False):
        args.append("--ray-pip")
    args += ["--out", str(a.out)]
    if a.config:
        args += ["--config", str(a.config)]
    if a.no_progress:
        args.append("--no-progress")
    return shlex.join(args + ["--resume"])


def _cmd_run(a) -> int:
    from rig.campaign.journal import CONFIG
    from rig.campaign.runner import RunOptions, every_try_invalid, run_campaigns
    from rig.campaign.spec import campaign_specs, parse_seeds
    if a.live and a.backend == "ray":
        raise InputError("--live: not with --backend ray (its workers may run on other machines)")
    if a.ray_pip and a.backend != "ray":
        raise InputError("--ray-pip: needs --backend ray")
    seeds = parse_seeds(a.seed)
    specs = campaign_specs(objects=a.objects, attempts=a.attempts, upright=a.upright, seeds=seeds,
                           config_path=a.config, out=a.out)
    live = _live_options(a, ports=max(1, min(a.workers, len(specs) * len(specs[0].objects))))
    try:
        options = RunOptions(workers=a.workers, backend=a.backend, ray_address=a.ray_address, ray_pip=a.ray_pip,
                             resume=a.resume, progress=not a.no_progress, live=live)
        summaries = run_campaigns(specs, options, root=None if len(specs) == 1 else Path(a.out))
    except InputError:
        raise
    except BaseException as e:
        if isinstance(e, Exception | KeyboardInterrupt) and any((s.out / CONFIG).is_file() for s in specs):
            setattr(e, _RESUME_HINT, resume_command(a, specs))
        raise
    if len(specs) == 1:
        print(json.dumps(summaries[0]["total"]))
    else:
        for spec, summary in zip(specs, summaries):
            print(json.dumps({"seed": spec.seed, "out": str(spec.out), **summary["total"]}))
    why = every_try_invalid(specs, summaries)
    if why:
        say(f"error: {why}")
        return 1
    return 0


def _cmd_trial(a) -> int:
    from rig.trial import TrialOptions, run_trial
    live = _live_options(a)
    record = run_trial(a.object, TrialOptions(placement=a.placement, seed=a.seed, scan=a.scan, force_n=a.force,
                                              grasp=a.grasp, frame=a.frame, out=a.out, config_path=a.config,
                                              live=live))
    print(json.dumps(record))
    return 0


def _cmd_check(a) -> int:
    from rig.campaign.check import check_campaign
    violations = check_campaign(Path(a.dir), quick=a.quick)
    for v in violations:
        print(v)
    if violations:
        print(f"{len(violations)} violation(s)", file=sys.stderr)
        return 1
    print("ok: no violations")
    return 0


def _cmd_replay(a) -> int:
    from rig.io.replay import replay_file
    ok, lines = replay_file(Path(a.file))
    for line in lines:
        print(line)
    return 0 if ok else 1


def _cmd_selftest(a) -> int:
    from rig.campaign import selftest
    attempts = selftest.DEFAULT_ATTEMPTS if a.attempts is None else a.attempts
    upright = a.upright if a.upright is not None else (
        selftest.DEFAULT_UPRIGHT if a.attempts is None else None)   # with --attempts alone, the default proportion
    result = selftest.run_selftest(objects=a.objects or selftest.DEFAULT_OBJECTS, attempts=attempts, upright=upright,
                                   seed=a.seed, workers=a.workers, out=a.out, config_path=a.config)
    for line in result.problems:
        print(line, file=sys.stderr)
    print(result.verdict)
    return 0 if result.ok else 1


def _cmd_objects(a) -> int:
    from rig.model import objects
    if a.objects_command == "list":
        print(json.dumps(objects.list_objects_json()) if a.json else objects.objects_table())
        return 0
    if a.objects_command == "build":
        names = None if a.name is None else objects.resolve_objects(a.name)
        for s in objects.build_objects(names):
            print(json.dumps(s))
        return 0
    if a.objects_command == "import":
        print(json.dumps(objects.import_mesh(a.mesh, a.name, a.mass, scale=a.scale, force=a.force,
                                             material=a.material)))
        return 0
    raise InputError(f"unknown objects action {a.objects_command!r}")


def _cmd_report(a) -> int:
    from rig.campaign.report import write_report
    for p in write_report(Path(a.dir)):
        print(p)
    return 0


def _cmd_export(a) -> int:
    from rig.campaign.export import export_campaign
    if a.to == "":
        raise InputError("--to '': an empty directory name")
    n = export_campaign(Path(a.dir), a.format, Path(a.to), allow_incomplete=a.allow_incomplete)
    print(f"exported {n} attempts to {a.to}")
    return 0


def _cmd_view(a) -> int:
    from rig.view import run_view
    run_view(a.object, seed=a.seed, config_path=a.config)
    return 0


def _cmd_study(a) -> int:
    from rig.study.cli import run_study_command
    for p in run_study_command(a):
        print(p)
    return 0


def _cmd_bench(a) -> int:
    from rig.bench import run_bench
    if a.repeat > 1 and not a.campaign:
        raise InputError(f"--repeat {a.repeat}: needs --campaign (it repeats the two campaigns)")
    result = run_bench(episodes=a.episodes, object_name=a.object, campaign=a.campaign, objects=a.objects,
                       full=a.full, ray_workers=a.ray, repeat=a.repeat)
    if a.json:
        print(json.dumps(result))
    else:
        from rig.bench import format_table
        print(format_table(result))
    return 0


COMMANDS = {"run": _cmd_run, "trial": _cmd_trial, "check": _cmd_check, "replay": _cmd_replay,
            "objects": _cmd_objects, "report": _cmd_report, "export": _cmd_export, "bench": _cmd_bench,
            "view": _cmd_view, "study": _cmd_study, "selftest": _cmd_selftest}


#: OS errors of the machine, not of the program: one line naming the file, no traceback.
_ENVIRONMENT_ERRNOS = {errno.ENOSPC: "no space left on device", errno.EDQUOT: "disk quota exceeded",
                       errno.EROFS: "read-only file system", errno.EACCES: "permission denied",
                       errno.EPERM: "operation not permitted", errno.EIO: "input/output error"}


def _hint(e: BaseException) -> str:
    cmd = getattr(e, _RESUME_HINT, None)
    return f"; every finished episode is kept, resume with: {cmd}" if cmd else ""


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        with stop_on_signals():
            return COMMANDS[args.command](args)
    except InputError as e:
        say(f"error: {e}")
        return 2
    except KeyboardInterrupt as e:  # Ctrl-C, and SIGTERM / SIGHUP during a run (the same path): exit 1
        name = getattr(e, "signal_name", None) or signals.last_signal
        say(f"error: interrupted{f' by {name}' if name else ''}{_hint(e)}")
        return 1
    except BrokenPipeError:
        return 1
    except MemoryError as e:     # an input asking for more memory than the machine has: one line, no traceback
        say(f"error: out of memory: the command needs more memory than this machine gives it "
            f"(a configuration or input too large for it){_hint(e)}")
        return 2
    except OSError as e:
        if e.errno == errno.ENAMETOOLONG:       # a name given on the command line (or made from one) too long
            say(f"error: file name too long{f': {e.filename}' if e.filename else ''}")
            return 2
        environment = _ENVIRONMENT_ERRNOS.get(e.errno) if e.errno is not None else None
        if environment is None:
            traceback.print_exc()
        where = f": {e.filename}" if e.filename else ""
        what = environment or (e.strerror or f"{type(e).__name__}: {e}")
        say(f"error: {what}{where}{_hint(e)}")
        return 1
    except WorkerFailed as e:  # a bug or a dead worker in a campaign: one line, the traceback in its log file
        say(f"error: {type(e).__name__}: {e}{_hint(e)}")
        return 1
    except Exception as e:  # anything else: exit 1, with the traceback for a bug report
        traceback.print_exc()
        say(f"error: {type(e).__name__}: {e}{_hint(e)}")
        return 1


if __name__ == "__main__":
    sys.exit(main())
