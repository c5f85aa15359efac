"""Ray's side of the Ray backend (:mod:`rig.campaign.ray_backend`): the job's runtime environment, the connection
and the check of the workers' dependencies against the driver's.

**The code travels with the job** (Ray's runtime environment): :func:`connect_ray` copies what a worker needs, the
``rig`` package, the object catalogue ``objects/`` and the robot's ``assets/``, in the checkout's layout (the data
are found relative to the package: ``rig.model.objects.catalog.OBJECTS_DIR``, ``rig.model.scene.ASSET_DIR``), and
passes that copy to ``ray.init`` as the job's ``working_dir``. Ray zips it (about 2.5 MiB), stores it in the
cluster once per content and unpacks it on every node that runs a worker, ahead of the node's own ``PYTHONPATH``:
a worker imports this driver's code even where an older ``rig`` is installed. Nothing is installed by hand.

**The dependencies** (mujoco, numpy, ...): the nodes' Python must have them, at this machine's versions: each
worker compares its versions of the project's dependencies with the driver's before it runs a stream, and a
difference is an error (the same physics needs the same mujoco and numpy). With ``pip=True`` (``run --ray-pip``)
the job's runtime environment also installs them on every node, pinned to the driver's versions (Ray's pip
plugin: a virtualenv per node, cached for the job's life; the nodes need ``virtualenv`` and a package index).

This module imports nothing of the rig that needs the dependencies (mujoco, numpy): its probe runs in a worker that
may lack them, and says which.
"""

from __future__ import annotations

import os
import re
import shutil
import socket
import sys
import tempfile
from importlib import metadata
from pathlib import Path

import rig
from rig.errors import InputError
from rig.workers import WORKER_ENV

__all__ = ["DISTRIBUTION", "connect_ray", "dependency_versions", "mismatch_text", "runtime_env", "stage_package",
           "task_env", "worker_report"]

#: The distribution whose dependencies the workers must have.
DISTRIBUTION = "supermarket6dof-rig"


# ----------------------------------------------------------------------------------------- the runtime environment


def package_sources() -> dict[str, Path]:
    """What a worker needs from this checkout, by the name it has in the shipped copy: the package and the data
    that the package finds relative to itself."""
    # late: a worker without the dependencies (mujoco) still reports which ones it lacks (worker_report)
    from rig.model.objects.catalog import OBJECTS_DIR
    from rig.model.scene import ASSET_DIR
    return {"rig": Path(rig.__file__).resolve().parent, "objects": Path(OBJECTS_DIR),
            "assets": Path(ASSET_DIR).parent}


def stage_package(dest: Path) -> Path:
    """Copy :func:`package_sources` into ``dest`` (created), in the checkout's layout; returns ``dest``."""
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", ".*.tmp")
    dest.mkdir(parents=True, exist_ok=True)
    for name, src in package_sources().items():
        if not src.is_dir():
            raise InputError(f"--backend ray: {src} is missing: the package must run from a checkout that holds "
                             f"rig/, objects/ and assets/")
        shutil.copytree(src, dest / name, ignore=ignore)
    return dest


def dependency_versions() -> dict[str, str]:
    """The project's dependencies (not its extras) and the versions installed here."""
    try:
        reqs = metadata.requires(DISTRIBUTION) or []
    except metadata.PackageNotFoundError:
        raise InputError(f"--backend ray: the {DISTRIBUTION} distribution is not installed here (pip install -e .): "
                         f"its dependencies are what the workers are checked against") from None
    out = {}
    for r in reqs:
        if "extra" in r.partition(";")[2]:
            continue
        m = re.match(r"[A-Za-z0-9._-]+", r.strip())
        assert m is not None        # a requirement (PEP 508) starts with the distribution's name
        name = m.group(0)
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            raise InputError(f"--backend ray: {name}, a dependency of {DISTRIBUTION}, is not installed here") from None
    return dict(sorted(out.items()))


def runtime_env(staged: Path, pip: bool = False, versions: dict[str, str] | None = None) -> dict:
    """The job's runtime environment: the staged code as ``working_dir``, the workers' thread settings and, with
    ``pip``, the dependencies pinned to this machine's versions."""
    env: dict = {"working_dir": str(staged), **task_env()}
    if pip:
        versions = dependency_versions() if versions is None else versions
        env["pip"] = {"packages": [f"{k}=={v}" for k, v in versions.items()], "pip_check": False}
    return env


def task_env() -> dict:
    """The tasks' own runtime environment: the thread settings again, for a Ray that the caller initialised
    (Ray merges it into the job's)."""
    return {"env_vars": {k: os.environ.get(k, v) for k, v in WORKER_ENV.items()}}


def worker_report(expected: dict[str, str]) -> dict:
    """In a worker: where ``rig`` comes from, the working directory, the node, and how this Python's packages
    differ from the driver's ``expected`` versions (a list of sentences, empty when they match)."""
    problems = []
    for name, want in expected.items():
        try:
            have = metadata.version(name)
        except metadata.PackageNotFoundError:
            problems.append(f"{name} is not installed (the driver has {want})")
            continue
        if have != want:
            problems.append(f"{name} {have} (the driver has {want})")
    data = {}
    try:
        sources = package_sources()
    except ImportError as e:           # a dependency missing: said above
        sources = {}
        if not problems:
            problems.append(f"the rig cannot be imported ({e})")
    for name, d in sources.items():
        data[name] = str(d)
        if not d.is_dir():
            problems.append(f"{d} is missing (the package arrived without its {name}/)")
    try:
        import ray  # optional (the ray extra): here in a Ray worker
        node = ray.util.get_node_ip_address()
    except Exception:
        node = "?"
    return {"rig": str(Path(rig.__file__).resolve()), "cwd": str(Path.cwd().resolve()), "node": node,
            "python": sys.version.split()[0], "data": data, "problems": problems}


def mismatch_text(report: dict) -> str:
    return (f"the Ray worker on node {report['node']} differs from the driver: {'; '.join(report['problems'])}. "
            f"Give the nodes the driver's versions of the dependencies, or run with --ray-pip")


def connect_ray(ray_address: str | None, workers: int, pip: bool = False) -> dict[str, str]:
    """Connect to the cluster at ``--ray-address`` (else ``RAY_ADDRESS``), or start a local Ray with ``workers``
    CPUs, with the runtime environment that ships this code (see the module docstring); then run one probe task
    that checks a worker's dependencies against this machine's. Returns the versions the streams check against.

    A Ray that the caller initialised already is used as it is (with the caller's runtime environment)."""
    try:
        import ray  # optional (the ray extra), and seconds of import time: only for --backend ray
    except ImportError:
        raise InputError("--backend ray: ray is not installed (pip install -e '.[ray]')") from None
    versions = dependency_versions()
    if ray.is_initialized():
        return versions
    address = ray_address or os.environ.get("RAY_ADDRESS")
    if address:
        _check_reachable(address, "--ray-address" if ray_address else "RAY_ADDRESS")
    with tempfile.TemporaryDirectory(prefix="rig-ray-package-") as td:
        env = runtime_env(stage_package(Path(td) / "package"), pip=pip, versions=versions)
        try:
            if address:
                ray.init(address=address, log_to_driver=False, runtime_env=env)
            else:
                # "local": a new private instance, even where a cluster started by `ray start` is running
                ray.init(address="local", num_cpus=max(1, workers), include_dashboard=False, log_to_driver=False,
                         runtime_env=env)
        except (ConnectionError, RuntimeError, ValueError) as e:
            if address:
                raise InputError(f"--ray-address {address}: cannot connect to a Ray cluster ({e})") from None
            raise InputError(f"--backend ray: cannot start a local Ray ({e})") from None
        # the package is in the cluster's store once ray.init returns: the copy can go
    probe = ray.remote(num_cpus=1, runtime_env=task_env())(worker_report)
    try:
        report = ray.get(probe.remote(versions))
    except ray.exceptions.RuntimeEnvSetupError as e:
        ray.shutdown()
        raise InputError(f"--backend ray: the cluster cannot set up the job's runtime environment"
                         f"{' (--ray-pip)' if pip else ''}: {_last_lines(str(e))}") from None
    except ray.exceptions.RayError as e:
        ray.shutdown()
        raise InputError(f"--backend ray: a worker could not run the rig: {_last_lines(str(e))}") from None
    if report["problems"]:
        ray.shutdown()
        raise InputError(f"--backend ray: {mismatch_text(report)}")
    return versions


def _check_reachable(address: str, what: str = "--ray-address", timeout_s: float = 5.0) -> None:
    """A ``HOST:PORT`` address where nothing listens is refused at once (InputError): Ray itself would retry for
    minutes. Other forms (``auto``, ``ray://...``) are left to Ray."""
    m = re.fullmatch(r"(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9_.-]+):([0-9]{1,5})", address.strip())
    if not m:
        return
    host, port = m.group(1).strip("[]"), int(m.group(2))
    try:
        socket.create_connection((host, port), timeout=timeout_s).close()
    except OSError as e:
        raise InputError(f"{what} {address}: no Ray cluster answers there "
                         f"({e.strerror or type(e).__name__})") from None


def _last_lines(text: str, n: int = 6) -> str:
    lines = [x for x in text.strip().splitlines() if x.strip()]
    return " | ".join(lines[-n:])
