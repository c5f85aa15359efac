"""`collect.py trial`: one episode of one object, with its file and the live view if asked for."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rig.config import load_config
from rig.episode.context import EpisodeSpec
from rig.episode.observer import EpisodeObserver
from rig.episode.runner import EpisodeRunner, check_force
from rig.errors import InputError
from rig.frames import parse_pose
from rig.io.episode_file import EpisodeFileWriter
from rig.io.live import LiveOptions
from rig.io.live_episode import live_view
from rig.model.objects import resolve_objects

__all__ = ["TrialOptions", "run_trial"]


@dataclass(frozen=True)
class TrialOptions:
    """What `collect.py trial` may set besides the object: the placement, the episode's ``seed`` and scan pose
    ``scan``, a fixed closing force ``force_n`` (N), a given grasp ``grasp`` (a pose string in ``frame``,
    ``world`` or ``object``), the episode file ``out`` (.mcap), the configuration file, the success ratio
    before this attempt (0..1), and the live view ``live``."""

    placement: str = "upright"
    seed: int = 0
    scan: int = 0
    force_n: float | None = None
    grasp: str | None = None
    frame: str = "world"
    out: str | None = None
    config_path: str | None = None
    success_ratio_before: float = 0.0
    live: LiveOptions | None = None


def run_trial(object_spec: str, options: TrialOptions | None = None) -> dict[str, Any]:
    """`collect.py trial`: one episode (validates every input before any work); ``options.out``: its episode
    file; ``options.live`` serves it live as it is simulated."""
    o = options or TrialOptions()
    cfg = load_config(o.config_path)
    names = resolve_objects(object_spec)
    if len(names) != 1:
        raise InputError(f"--object {object_spec!r}: names {len(names)} objects, expected one")
    if not 0 <= o.scan <= 3 or o.scan >= cfg.protocol.scan_poses:
        raise InputError(f"--scan {o.scan}: expected 0..{cfg.protocol.scan_poses - 1}")
    if o.force_n is not None:
        check_force(o.force_n, "--force {}")
    T = parse_pose(o.grasp, "--grasp") if o.grasp is not None else None
    if o.out is not None:
        outp = Path(o.out)
        if outp.suffix != ".mcap":
            raise InputError(f"--out {o.out}: expected a .mcap file name")
        if not outp.parent.exists():
            raise InputError(f"--out {o.out}: directory {outp.parent} does not exist")
    spec = EpisodeSpec(attempt=0, placement=o.placement, scan_index=o.scan, seed=o.seed,
                       success_ratio_before=o.success_ratio_before, force_n=o.force_n,
                       grasp_world_T=T if o.frame == "world" else None,
                       grasp_object_T=T if o.frame != "world" else None)
    runner = EpisodeRunner(cfg, names[0], record_streams=o.out is not None or o.live is not None)
    if o.live is not None:
        runner.attach(live_view(o.live, runner.rig.scene.model))
    observers: tuple[EpisodeObserver, ...] = () if o.out is None else (EpisodeFileWriter(o.out),)
    try:
        return runner.run(spec, observers=observers)
    finally:
        runner.close()
