"""What the hand does to the object from the close to the end of the stability test, sampled every
:data:`rig.episode.labels.CHECK_PERIOD_S` of simulated time.

- **Held** (each sample): both fingers press on the object with at least
  :data:`rig.episode.labels.HOLD_FORCE_N`, on any of their links (:func:`rig.episode.labels.holds`).
- **Grip force** (the record's ``grip_force_n``): the mean pad normal force (the mean of the two pads) over the
  samples from the end of the close while the object is held, up to the first sample at which it is not: the
  force that held it, not diluted by zeros after a drop. None if it was never held.
- **Other contacts** (the record's ``other_contacts``): every robot body other than the two pads that touched
  the object during the close, the lift and the stability test, with its peak normal force over the samples
  (N), by body name.

Phases that watch the grip (the stability test's slip and pivot) subscribe to the samples instead of reading
the contacts again (:meth:`GripMonitor.subscribe`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import mujoco

from rig.episode.labels import CHECK_PERIOD_S, holds


@dataclass(frozen=True)
class GripSample:
    time_s: float
    held: bool
    pad_force_n: float          # mean of the two pads' normal forces, N


class GripMonitor:
    """Samples the grip of one episode (module docstring). Inactive until :meth:`start`; its
    :meth:`on_step` is a scene step hook."""

    def __init__(self, gripper, scene, period_s: float = CHECK_PERIOD_S):
        self.gripper, self.scene, self.period_s = gripper, scene, float(period_s)
        self.active = False
        self.holding = False          # logging the grip force (from the end of the close)
        self.lost = False             # the object was held, then not, since the logging started
        self.forces_n: list[float] = []
        self.peaks_n: dict[int, float] = {}
        self._next_t = 0.0
        self._observers: list[Callable[[GripSample], None]] = []

    def start(self) -> None:
        """Start sampling (the close begins)."""
        self.active = True
        self._next_t = float(self.scene.data.time)

    def start_holding(self) -> None:
        """Start logging the grip force (the fingers have stopped on the object)."""
        self.holding = True

    def stop(self) -> None:
        self.active = False

    def subscribe(self, observer: Callable[[GripSample], None]) -> Callable[[], None]:
        """Call ``observer`` with every sample from now on; returns the function that unsubscribes it."""
        self._observers.append(observer)
        return lambda: self._observers.remove(observer)

    def on_step(self, _scene=None) -> None:
        if self.active and self.scene.data.time >= self._next_t - 1e-9:
            self._next_t = float(self.scene.data.time) + self.period_s
            self.sample()

    def sample(self) -> GripSample:
        """Read the contacts now (normally called by :meth:`on_step`)."""
        c = self.gripper.object_contacts(self.scene.object_body_id)
        held = holds(c)
        pad = 0.5 * (c.pads[0] + c.pads[1])
        for body, f in c.others.items():
            if f > 0.0 and f > self.peaks_n.get(body, 0.0):
                self.peaks_n[body] = f
        if self.holding and not self.lost:
            if held:
                self.forces_n.append(pad)
            else:
                self.lost = True
        s = GripSample(time_s=float(self.scene.data.time), held=held, pad_force_n=pad)
        for observer in tuple(self._observers):
            observer(s)
        return s

    def grip_force_n(self) -> float | None:
        """The record's ``grip_force_n`` (module docstring), N, or None."""
        return sum(self.forces_n) / len(self.forces_n) if self.forces_n else None

    def other_contacts(self) -> list[dict]:
        """The record's ``other_contacts``: ``[{"link": body name, "peak_force_n": N}]``, by name."""
        m = self.scene.model
        rows = [{"link": mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b) or f"body_{b}",
                 "peak_force_n": round(float(f), 3)} for b, f in self.peaks_n.items()]
        return sorted(rows, key=lambda r: r["link"])
