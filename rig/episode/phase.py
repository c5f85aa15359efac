"""The phase interface: what a phase of :mod:`rig.episode.phases` is to the runner.

A phase is a module (or any object) with a ``NAME`` and ``run(ctx) -> result`` (:class:`Phase`); its result is
a :class:`PhaseResult`, whose ``message`` is the phase's ``/episode/phase`` line and whose ``ends_episode`` says
the protocol stops there. A result hands the runner what the phase measured for the record in one typed way:
:meth:`PhaseResult.record_fields` (fields of the :class:`rig.episode.record.EpisodeRecord`) and
:meth:`PhaseResult.draws` (entries of the record's ``errors``); the runner writes both after the phase, so a
phase never writes the record itself. The runner stores each result on the context; a later phase looks it
up by its type (``ctx.result(ScanResult)``).

After every phase, and first when a phase raises, the runner checks the simulation
(:func:`rig.episode.labels.check_physics`): a MuJoCo warning, a non-finite state or an object out of the scene
makes the episode invalid with the physics reason naming the phase. A phase that cannot go on raises
:class:`rig.errors.AttemptError` (:class:`rig.episode.context.EpisodeInvalid` with its reason as it is, with
the result it got so far as ``partial``, or another ``AttemptError`` such as the arm refusing a motion, whose
reason the runner prefixes with the phase's name). Any other exception is a bug and propagates.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol

from rig.episode.record import Draws, RecordFields

if TYPE_CHECKING:                  # (the context imports this module)
    from rig.episode.context import EpisodeContext

__all__ = ["Phase", "PhaseResult", "Unfinished"]


class PhaseResult:
    """The base of every phase's result (each a frozen dataclass with these two fields, or properties)."""

    message: str                   # the phase's line on /episode/phase ('' in a partial result: no line)

    @property
    def ends_episode(self) -> bool:
        """The protocol stops after this phase (a failed lift: no stability test); a result's field or property
        overrides it."""
        return False

    def record_fields(self) -> RecordFields:
        """The record fields this phase measured (the runner writes them into the record after the phase)."""
        return {}

    def draws(self) -> Draws:
        """The draws and measurements this phase logs in the record's ``errors``, in order."""
        return {}


@dataclass(frozen=True)
class Unfinished(PhaseResult):
    """What a phase had measured when it gave up (``EpisodeInvalid(reason, partial=Unfinished(...))``): its
    record fields and draws, and no line of its own (the reason follows)."""

    fields: RecordFields = field(default_factory=lambda: RecordFields())
    drawn: Draws = field(default_factory=lambda: Draws())
    message: str = ""
    ends_episode: bool = False

    def record_fields(self) -> RecordFields:
        return self.fields

    def draws(self) -> Draws:
        return self.drawn

    @staticmethod
    def of(result: PhaseResult | None) -> Unfinished | None:
        """What ``result`` measured, without its line (None for None)."""
        return None if result is None else Unfinished(fields=result.record_fields(), drawn=result.draws())


class Phase(Protocol):
    """A phase of the protocol: one module of :mod:`rig.episode.phases`."""

    NAME: str

    def run(self, ctx: EpisodeContext) -> PhaseResult: ...
