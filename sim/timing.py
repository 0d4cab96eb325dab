"""Wall time per part of a simulation step (``swarmlab bench --parts``)."""

from __future__ import annotations

import time

STEP_PARTS = ("neighbours", "collision counters", "law", "dynamics", "neighbour bounds", "metrics")
"""The parts of :meth:`sim.simulation.Simulation.step`, in the order they run: neighbour sets
(with any candidate renewals), the per-step collision counters, the algorithm's law (with its
inputs), the dynamics (with the divergence check), the finder's drift bounds, and the metrics
on sample steps."""


class PartTimes:
    """Accumulates the wall time [s] of each part of the step, between marks.

    ``start()`` at the top of a step, then ``mark(part)`` after each part: the time since the
    previous mark (or the start) is added to ``seconds[part]``.
    """

    def __init__(self) -> None:
        self.seconds: dict[str, float] = dict.fromkeys(STEP_PARTS, 0.0)
        self._last = 0.0

    def start(self) -> None:
        """Begin a step."""
        self._last = time.perf_counter()

    def mark(self, part: str) -> None:
        """End ``part`` (one of ``STEP_PARTS``)."""
        now = time.perf_counter()
        self.seconds[part] += now - self._last
        self._last = now


class NoPartTimes(PartTimes):
    """The same calls, timing nothing (the default: no clock reads in the step)."""

    def start(self) -> None:
        """Nothing."""

    def mark(self, part: str) -> None:
        """Nothing."""
