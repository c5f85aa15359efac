"""The live view of the episodes one runner simulates: their messages served as they are made.

The runner and its recorder call a :class:`LiveEpisode` at the points where the episode file's inputs come
into being: the start (``/tf_static``, ``/scene``), each ``/tf`` sample, each phase line and record, the end of
each phase (the images, cloud, candidates and selected grasp once the phase that makes them has run) and the
end (the final record). Every message is made by the file's own encoder
(:class:`rig.io.episode_messages.EpisodeEncoder`) from the same inputs (:func:`rig.episode.runner.episode_streams`),
so a viewer sees what the file will hold; the server (:class:`rig.io.live.LiveServer`) paces the stream and
moves the viewers' clock.
"""

from __future__ import annotations

from rig.episode.record import start_ns_for
from rig.io.episode_messages import GROUPS, EpisodeEncoder, latest_time_s


class LiveEpisode:
    """Streams a runner's episodes to ``server``; ``rig``: the runner's rig (its model is encoded once)."""

    def __init__(self, server, rig):
        from rig.episode.runner import FILE_CAMERA, FILE_SITES

        self.server = server
        self.encoder = EpisodeEncoder(rig.scene.model, FILE_CAMERA, FILE_SITES)
        self.start_ns = 0
        self._sent: set[str] = set()

    def _publish(self, items) -> None:
        for topic, t_ns, payload in items:
            self.server.publish(topic, t_ns, payload)

    def start(self, ctx) -> None:
        """A new episode (the scene just reset): the viewers' clock moves to its start; fixed frames, scene."""
        self.start_ns = start_ns_for(ctx.rig.object_id, ctx.spec.attempt)
        self._sent = set()
        self.server.begin_episode(self.start_ns)
        self._publish(self.encoder.opening(self.start_ns))

    def tf(self, t_s: float, xpos, xquat) -> None:
        for topic, t_ns, payload in self.encoder.tf(self.start_ns, [t_s], [xpos], [xquat]):
            self.server.advance(t_ns)
            self.server.publish(topic, t_ns, payload)

    def phase(self, t_s: float, name: str, message: str) -> None:
        self._publish([self.encoder.phase(self.start_ns, t_s, name, message)])

    def record(self, t_s: float, record: dict) -> None:
        self._publish([self.encoder.result(self.start_ns, t_s, record)])

    def outputs(self, ctx) -> None:
        """After a phase: the groups of topics whose inputs the episode now has, each sent once."""
        from rig.episode.runner import episode_streams

        pending = [g for g in GROUPS if g not in self._sent]
        if not pending:
            return
        streams = episode_streams(ctx)
        for g in pending:
            items = self.encoder.group(g, streams)
            if items:
                self._publish(items)
                self._sent.add(g)

    def finish(self, ctx) -> None:
        """The episode is over: what is still unsent, then the final record (its last message)."""
        from rig.episode.runner import episode_streams

        self.outputs(ctx)
        streams = episode_streams(ctx)
        self._publish([self.encoder.result(self.start_ns, latest_time_s(streams), streams.record)])
