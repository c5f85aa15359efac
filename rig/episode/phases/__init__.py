"""The phases of one attempt of the protocol (facts §1), in order, each a module with ``NAME`` and
``run(ctx) -> result`` (the interface: :mod:`rig.episode.phase`):

``place`` -> ``scan`` -> ``candidates`` -> ``select`` -> ``approach`` -> ``close`` -> ``lift`` -> ``shake``.

A phase reads the :class:`rig.episode.context.EpisodeContext` (the rig, the episode's inputs, its generators
and earlier phases' results), moves the simulation and returns a typed result (a
:class:`rig.episode.phase.PhaseResult`, looked up by later phases by its type) whose ``message`` is the phase's
line on ``/episode/phase`` and whose ``record_fields()`` and ``draws()`` the runner writes into the record; the
runner checks the physics after each phase. A phase raises :class:`rig.episode.context.EpisodeInvalid` when the
episode cannot be labelled (with what it got so far as ``partial``), and returns a result with
``ends_episode`` true when the protocol stops there (a failed lift: no stability test).
"""

from rig.episode.phase import Phase
from rig.episode.phases import approach, candidates, close, lift, place, scan, select, shake

PROTOCOL: tuple[Phase, ...] = (place, scan, candidates, select, approach, close, lift, shake)
OBSERVE: tuple[Phase, ...] = (place, scan)          # what a grasp predictor sees before it chooses (rig.env)
PHASE_NAMES = tuple(p.NAME for p in PROTOCOL)
