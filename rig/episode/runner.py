"""One attempt of the Supermarket-6DoF protocol (facts §1), from placement to labels: the phases in order.

:class:`EpisodeRunner` builds the rig once for one object (:class:`rig.episode.context.Rig`) and runs episodes
on it, resetting the model each time. An episode is a function of its :class:`EpisodeSpec` (seed, placement,
scan index, success ratio, optionally a given grasp) and the configuration alone: every random draw comes from
generators spawned from the seed (:func:`rig.episode.context.draw_generators`).

The phases (:mod:`rig.episode.phases`) run in order; after each, its message is logged (one ``/episode/phase``
line), the simulation checked (:func:`rig.episode.labels.check_physics`: a warning, a non-finite state or the
object out of the scene makes the episode invalid, ``physics warning ... during <phase>``), the record fields
and draws its result gives (:meth:`rig.episode.phase.PhaseResult.record_fields`, ``draws``) written into the
record, the record as it stands kept for ``/episode/result`` and its wall, simulated and physics time recorded
(``last_timings``, read by ``bench``). The live view and the episode file are observers
(:mod:`rig.episode.observer`) attached to the runner or to one episode: the runner calls them and imports
neither. A phase that raises :class:`rig.errors.AttemptError` (:class:`EpisodeInvalid`; the arm refusing a
motion, :class:`rig.robot.arm.MotionError`; a degenerate cloud) ends the episode with ``invalid`` = the reason
and no labels, so one attempt that cannot be run never stops a campaign. Any other exception is a bug and
propagates out of :meth:`EpisodeRunner.run_episode`: a campaign stops rather than record it as an invalid
episode.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from rig.behaviour import BEHAVIOUR_VERSION
from rig.config import Config
from rig.episode import phases as protocol_phases
from rig.episode.context import EpisodeContext, EpisodeInvalid, EpisodeSpec, Rig, draw_generators
from rig.episode.grip import GripMonitor
from rig.episode.labels import check_physics
from rig.episode.observer import EpisodeObserver
from rig.episode.phase import Phase, PhaseResult, Unfinished
from rig.episode.phases.scan import ScanResult
from rig.episode.record import PLACEMENTS, EpisodeRecord, episode_id
from rig.episode.recorder import Recorder
from rig.errors import AttemptError, InputError
from rig.frames import T_from_pose_dict, pose_dict
from rig.model.specs import GRIP_FORCE_RANGE_N

__all__ = ["EpisodeInvalid", "EpisodeRunner", "EpisodeSpec", "check_force"]

PHASES = protocol_phases.PHASE_NAMES
RECORD_FIELDS = frozenset(f.name for f in dataclasses.fields(EpisodeRecord))


def check_force(force_n: float, what: str = "grip force {} N") -> float:
    """The grip force (N) if the 2F-85 can apply it, else InputError (``what`` names the value)."""
    lo, hi = GRIP_FORCE_RANGE_N
    if not lo <= force_n <= hi:
        raise InputError(f"{what.format(force_n)}: outside the 2F-85's {lo:g}-{hi:g} N")
    return float(force_n)


def apply_result(ctx: EpisodeContext, result: PhaseResult) -> None:
    """Write what a phase measured into the episode: its record fields into the record, its draws after the
    earlier phases' (the record's ``errors``). TypeError for a key that is no field of the record."""
    for name, value in result.record_fields().items():
        if name not in RECORD_FIELDS:
            raise TypeError(f"{type(result).__name__}.record_fields(): {name!r} is no field of the record")
        setattr(ctx.record, name, value)
    ctx.errors.update(result.draws())


def check_physics_after(scene, name: str, measured: PhaseResult | None, cause: BaseException | None = None
                        ) -> None:
    """:func:`rig.episode.labels.check_physics` after phase ``name``: EpisodeInvalid with the physics reason,
    keeping what the phase had measured (``measured``: its result or partial result) without its line."""
    try:
        check_physics(scene, name)
    except EpisodeInvalid as broken:
        raise EpisodeInvalid(str(broken), partial=Unfinished.of(measured)) from cause


class EpisodeRunner:
    """Runs episodes of one object on one model, built once and reset per episode.

    ``record_streams``: record the body poses for an episode file (off for trials without a file, replay and
    the grasp-evaluation environment). ``phases``: the protocol's phases (:data:`rig.episode.phases.PROTOCOL`);
    a different sequence of modules with the same interface replaces them. ``observers``
    (:class:`rig.episode.observer.EpisodeObserver`, such as the live view): called through every recorded
    episode; :meth:`attach` adds one later.
    """

    def __init__(self, config: Config, object_name: str, record_streams: bool = True,
                 phases: Sequence[Phase] = protocol_phases.PROTOCOL, observers: Sequence[EpisodeObserver] = (),
                 calibration_seed: int = 0):
        self.config = config
        self.rig = Rig(config, object_name, calibration_seed=calibration_seed)
        self.record_streams = record_streams
        self.phases = tuple(phases)
        self.last_timings: dict[str, dict[str, float]] = {}
        self.last_context: EpisodeContext | None = None
        self.observers: list[EpisodeObserver] = []
        for o in observers:
            self.attach(o)

    def attach(self, observer: EpisodeObserver) -> None:
        """Call ``observer`` through every episode this runner records from now on (recording is turned on)."""
        self.observers.append(observer)
        self.record_streams = True

    # the rig's parts, for callers that reach into one
    @property
    def obj(self):
        return self.rig.obj

    @property
    def scene(self):
        return self.rig.scene

    @property
    def object_id(self) -> int:
        return self.rig.object_id

    def close(self) -> None:
        """Free the camera's GL context (a worker moving on to the next object)."""
        self.rig.close()

    # ----------------------------------------------------------------------------------------- episodes
    def _check(self, spec: EpisodeSpec) -> float:
        if spec.placement not in PLACEMENTS:
            raise InputError(f"placement {spec.placement!r}: expected upright or drop")
        if not 0 <= spec.scan_index < len(self.rig.scan_poses):
            raise InputError(f"scan index {spec.scan_index}: expected 0..{len(self.rig.scan_poses) - 1}")
        return check_force(self.config.gripper.force_n if spec.force_n is None else float(spec.force_n))

    def _new_context(self, spec: EpisodeSpec, force: float, record_streams: bool,
                     observers: tuple[EpisodeObserver, ...]) -> EpisodeContext:
        rig, cfg = self.rig, self.config
        rec = EpisodeRecord(
            episode_id=episode_id(rig.obj.name, spec.attempt), object=rig.obj.name, object_id=rig.object_id,
            attempt=int(spec.attempt), placement=spec.placement, scan_index=int(spec.scan_index),
            seed=int(spec.seed), n_candidates=0, success_ratio_before=float(spec.success_ratio_before),
            sim_time_s=0.0, wall_time_s=0.0, replacements=0, placement_tries=0, grip_force_setting_n=force,
            protocol=cfg.protocol.preset, calibration_seed=rig.calibration.seed, behaviour_version=BEHAVIOUR_VERSION)
        return EpisodeContext(rig=rig, spec=spec, force_n=force, rngs=draw_generators(spec.seed), record=rec,
                              recorder=Recorder(enabled=record_streams,
                                                observers=observers if record_streams else ()),
                              grip=GripMonitor(rig.gripper, rig.scene))

    def run_episode(self, spec: EpisodeSpec, phases: Sequence[Phase] | None = None, record_streams: bool | None = None,
                    continue_from: EpisodeContext | None = None, observers: Sequence[EpisodeObserver] = ()
                    ) -> EpisodeContext:
        """Run one episode (all the runner's phases, or ``phases``); returns its finished context, whose
        ``record`` is the episode record. ``observers``: called through this episode only, after the runner's
        (:class:`rig.io.episode_file.EpisodeFileWriter` writes its file).

        ``continue_from``: the context of this runner's last episode, stopped early (``phases``), to go on
        from where its simulation stands with the phases it has not run yet, under ``spec`` (the same episode
        with a given grasp: :meth:`continue_with_grasp`); its ``wall_time_s`` then counts the rest only.

        An :class:`rig.errors.AttemptError` from a phase makes the episode invalid (its record says why); any
        other exception propagates (InputError: bad input; anything else: a bug), the scene left as it was."""
        wall0 = time.perf_counter()
        ctx = self._begin(spec, record_streams, continue_from, observers)
        sc = self.rig.scene
        todo = [p for p in (self.phases if phases is None else phases) if p.NAME not in ctx.results]
        timings: dict[str, dict[str, float]] = {}
        sc.step_hooks.append(ctx.recorder.on_step)
        sc.step_hooks.append(ctx.grip.on_step)
        try:
            if continue_from is None:
                self._start(ctx)
            self._run_phases(ctx, todo, timings)
        finally:
            sc.step_hooks.remove(ctx.recorder.on_step)
            sc.step_hooks.remove(ctx.grip.on_step)
        self._finish(ctx, wall0, timings)
        return ctx

    def _begin(self, spec: EpisodeSpec, record_streams: bool | None, continue_from: EpisodeContext | None,
               observers: Sequence[EpisodeObserver]) -> EpisodeContext:
        """A new episode's context (the rig reset), or ``continue_from`` going on under ``spec``."""
        if continue_from is None:
            force = self._check(spec)
            streams = self.record_streams if record_streams is None else record_streams
            self.rig.reset()
            self.rig.scene.physics_wall_s = 0.0
            return self._new_context(spec, force, streams, (*self.observers, *observers))
        ctx = continue_from
        ctx.spec = spec
        if ctx.recorder.enabled:
            ctx.recorder.observers = (*ctx.recorder.observers, *observers)
        return ctx

    def _start(self, ctx: EpisodeContext) -> None:
        """The observers told of a new episode; the first sample and record at sim time 0."""
        sc, recorder = self.rig.scene, ctx.recorder
        for o in recorder.observers:
            o.start(ctx)
        if recorder.enabled:
            recorder.sample_tf(sc)
            recorder.record(sc.data.time, ctx.record)

    def _run_phases(self, ctx: EpisodeContext, todo: Sequence[Phase], timings: dict[str, dict[str, float]]
                    ) -> None:
        """The phases in order, each result written into the record and logged; an AttemptError ends the
        episode invalid."""
        sc, recorder = self.rig.scene, ctx.recorder
        mark = [time.perf_counter(), sc.data.time, sc.physics_wall_s]
        for phase in todo:
            try:
                result = self._run_phase(ctx, phase, timings, mark)
            except AttemptError as e:
                self._invalid(ctx, phase.NAME, e)
                return
            ctx.results[phase.NAME] = result
            apply_result(ctx, result)
            recorder.sample_if_new(sc)
            recorder.phase(sc.data.time, phase.NAME, result.message)
            for o in recorder.observers:
                o.outputs(ctx)
            recorder.record(sc.data.time, ctx.record)
            if result.ends_episode:
                return

    def _run_phase(self, ctx: EpisodeContext, phase: Phase, timings: dict[str, dict[str, float]],
                   mark: list[float]) -> PhaseResult:
        """One phase, timed (wall, sim and physics seconds), and the simulation checked after it; the physics
        check comes first when the phase raised, so a blown-up simulation is reported as that."""
        sc = self.rig.scene
        try:
            try:
                result = phase.run(ctx)
            finally:
                now = time.perf_counter()
                timings[phase.NAME] = {"wall_s": now - mark[0], "sim_s": sc.data.time - mark[1],
                                       "physics_s": sc.physics_wall_s - mark[2]}
                mark[:] = [now, sc.data.time, sc.physics_wall_s]
        except Exception as e:
            check_physics_after(sc, phase.NAME, e.partial if isinstance(e, EpisodeInvalid) else None, cause=e)
            raise
        check_physics_after(sc, phase.NAME, result)
        return result

    def _invalid(self, ctx: EpisodeContext, name: str, e: AttemptError) -> None:
        """Phase ``name`` gave up: what it had measured into the record, its partial line, the reason, and no
        labels (an EpisodeInvalid's reason as it is; another AttemptError's named by the phase)."""
        sc, rec, recorder = self.rig.scene, ctx.record, ctx.recorder
        recorder.sample_if_new(sc)
        partial = e.partial if isinstance(e, EpisodeInvalid) else None
        if partial is not None:
            apply_result(ctx, partial)
            if partial.message:          # its line comes before the reason
                recorder.phase(sc.data.time, name, partial.message)
        reason = str(e) if isinstance(e, EpisodeInvalid) else f"{name}: {e}"
        rec.invalid = reason
        rec.success = rec.stable = None
        rec.grip_force_n = rec.slip_mm = None
        recorder.phase(sc.data.time, "invalid", reason)

    def _finish(self, ctx: EpisodeContext, wall0: float, timings: dict[str, dict[str, float]]) -> None:
        """The record's closing fields (contacts, grip force, draws, final pose, times); the observers told."""
        sc, rec = self.rig.scene, ctx.record
        rec.other_contacts = ctx.grip.other_contacts()
        if rec.invalid is None and rec.success is not None:
            force = ctx.grip.grip_force_n()
            rec.grip_force_n = None if force is None else round(force, 3)
        rec.errors = {"calibration": self.rig.calibration.to_json(), **ctx.errors}
        rec.final_object_pose = pose_dict(sc.world_T_object())
        rec.sim_time_s = round(float(sc.data.time), 6)
        rec.wall_time_s = round(time.perf_counter() - wall0, 4)
        self.last_timings = timings
        self.last_context = ctx
        for o in ctx.recorder.observers:
            o.finish(ctx)

    def run(self, spec: EpisodeSpec | None = None, *, observers: Sequence[EpisodeObserver] = (),
            **spec_fields: Any) -> dict[str, Any]:
        """Run one episode; returns its record as JSON values (the journal line). Either an
        :class:`EpisodeSpec` or its fields as keywords (``attempt``, ``placement``, ``scan_index``, ``seed``,
        ``success_ratio_before``, ``grasp_world_T``, ``grasp_object_T``, ``force_n``); ``observers``: see
        :meth:`run_episode`."""
        spec = EpisodeSpec(**spec_fields) if spec is None else spec
        return self.run_episode(spec, observers=observers).record.to_json()

    def observe(self, *, placement: str, scan_index: int, seed: int, attempt: int = 0) -> dict[str, Any]:
        """The episode's scan without executing anything: place, move to the scan pose, capture, preprocess.

        Returns ``{"capture", "cloud", "processed", "world_T_object"}``. An episode run later with the same
        seed, placement and scan index sees exactly this scan (every draw comes from the seed), so a predictor
        can look at it, choose a grasp and have it executed with ``run(..., grasp_world_T=...)``, or, cheaper,
        with :meth:`continue_with_grasp` on ``last_context``, from the simulation as this scan left it.
        ``attempt`` numbers the episode (its record and id).
        """
        spec = EpisodeSpec(attempt=attempt, placement=placement, scan_index=scan_index, seed=seed,
                           success_ratio_before=0.0)
        ctx = self.run_episode(spec, phases=protocol_phases.OBSERVE, record_streams=False)
        if ctx.record.invalid is not None:
            raise EpisodeInvalid(ctx.record.invalid)
        scan = ctx.result(ScanResult)
        assert ctx.record.object_pose is not None        # a valid scan: the place phase has run to its end
        return {"capture": scan.capture, "cloud": scan.cloud, "processed": scan.processed,
                "world_T_optical": scan.world_T_optical,
                "world_T_object": T_from_pose_dict(ctx.record.object_pose)}

    def continue_with_grasp(self, ctx: EpisodeContext, grasp_world_T: np.ndarray) -> dict[str, Any]:
        """Finish the episode :meth:`observe` stopped after its scan (``ctx``: this runner's last context) with the
        grasp ``grasp_world_T`` (4x4, tcp frame, base_link), from the simulation as the scan left it: the
        record that :meth:`run` with that grasp gives, without simulating the placement and the scan again.
        InputError when another episode has run on this runner since."""
        if ctx is not self.last_context or set(ctx.results) != {p.NAME for p in protocol_phases.OBSERVE}:
            raise InputError("continue_with_grasp: not the scan of this runner's last episode (observe() again)")
        spec = dataclasses.replace(ctx.spec, grasp_world_T=np.asarray(grasp_world_T, float), grasp_object_T=None)
        return self.run_episode(spec, continue_from=ctx).record.to_json()

    def preview_placement(self, seed: int, placement: str, scan_index: int = 0) -> np.ndarray:
        """The resting pose ``world_T_object`` that episode ``seed`` (scanned from ``scan_index``) will place the
        object in (no recording)."""
        spec = EpisodeSpec(attempt=0, placement=placement, scan_index=scan_index, seed=seed,
                           success_ratio_before=0.0)
        ctx = self.run_episode(spec, phases=(protocol_phases.place,), record_streams=False)
        if ctx.record.object_pose is None:          # the placement gave up before it had a pose
            raise EpisodeInvalid(ctx.record.invalid or "no placement")
        return T_from_pose_dict(ctx.record.object_pose)

    def plan_grasp(self, world_T_grasp: np.ndarray, q_from: np.ndarray | None = None):
        """Whether a grasp can be executed from ``q_from`` (default: the first scan pose) with the object at
        its current pose: the plan, or None with the reason in ``rig.planner.last_failure``."""
        q = self.rig.scan_poses[0].q if q_from is None else q_from
        return self.rig.planner.plan(np.asarray(world_T_grasp, float), q)
