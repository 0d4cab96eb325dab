"""Bounds on the reads of a run's results (the response limit, the heavy reads at once) and
the slots that bound any kind of request at once (:class:`Slots`).

Response limit: an answer that grows with a run (``/metrics``, ``/trajectory``, ``/analysis``)
is sized from an upper bound on its JSON before anything is built (:func:`refuse_past_limit`):
past ``SWARMLAB_MAX_RESPONSE_BYTES`` it is a 413 whose detail names the parameter and the
largest value of it that fits.

Heavy reads: a read whose answer may pass ``SWARMLAB_HEAVY_READ_BYTES`` (and the CSV export of
such a run) is built in the thread pool (the routes are plain ``def``), holding one of
``SWARMLAB_MAX_HEAVY_READS`` slots (:class:`HeavyReads`); with none free it is a 429 with
``Retry-After``, so a few large reads never starve the small ones of memory and the GIL.
The live controls hold slots of their own the same way (``server.api.routes.live``).
"""

from __future__ import annotations

import math
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from fastapi import HTTPException

from server.api.columnar import JSON_NUMBER_BYTES, JSON_OBJECT_BYTES

JSON_KEY_BYTES = 64
"""Bound on one quoted key of a JSON object, its colon and brackets [bytes]."""

POINT_BYTES = 2 * JSON_NUMBER_BYTES + 3
"""Bound on one ``[east,north],`` point of an analysis trajectory [bytes]."""

CYLINDER_BYTES = 3 * JSON_NUMBER_BYTES + 3
"""Bound on one ``[north,east,radius],`` cylinder of the analysis [bytes]."""

REFERENCES_BYTES = 1024
"""Bound on the ``references`` object of the analysis (six named numbers) [bytes]."""

RETRY_AFTER_BOUNDS = (1, 60)
"""Range of the ``Retry-After`` of a 429 when every slot is taken [s]."""


def metrics_json_bytes(points: int, series: int) -> int:
    """Upper bound on a ``/metrics`` answer [bytes]: ``points`` samples of ``time`` and of
    ``series`` series."""
    columns = 1 + series
    return JSON_OBJECT_BYTES + columns * (JSON_KEY_BYTES + points * JSON_NUMBER_BYTES)


def analysis_json_bytes(points: int, frames: int, agents: int, series: int, cylinders: int) -> int:
    """Upper bound on an ``/analysis`` answer [bytes]: ``points`` samples of ``time`` and of
    ``series`` series, ``frames`` top-view points of each of ``agents`` agents, ``cylinders``
    obstacles."""
    return (
        metrics_json_bytes(points, series)
        + REFERENCES_BYTES
        + agents * (frames * POINT_BYTES + 3)
        + cylinders * CYLINDER_BYTES
    )


def csv_bytes(samples: int, series: int) -> int:
    """Upper bound on a ``metrics.csv`` export [bytes]: a header, then ``samples`` rows of
    ``time`` and ``series`` cells."""
    return (1 + samples) * (1 + series) * JSON_NUMBER_BYTES


def largest_fitting(size_of: Callable[[int], int], limit: int, low: int, high: int) -> int | None:
    """The largest ``value`` in ``low..high`` with ``size_of(value) <= limit`` (``size_of``
    non-decreasing), or None when even ``low`` does not fit."""
    if size_of(low) > limit:
        return None
    while low < high:
        middle = (low + high + 1) // 2
        if size_of(middle) <= limit:
            low = middle
        else:
            high = middle - 1
    return low


def refuse_past_limit(
    what: str, size: int, limit: int, parameter: str, fit: int | None, other_way: str
) -> None:
    """413 when an answer of up to ``size`` bytes passes ``limit``: the detail names
    ``parameter`` and ``fit``, its largest value that fits (None: none does), and
    ``other_way``, another way to the data."""
    if size <= limit:
        return
    if fit is None:
        ask = f"even the smallest {parameter} does not fit"
    else:
        ask = f"{parameter} ≤ {fit} fits"
    raise HTTPException(
        413,
        f"{what} may take up to {size:,} bytes of JSON, past this server's limit of "
        f"{limit:,} bytes (SWARMLAB_MAX_RESPONSE_BYTES): {ask} the limit; or {other_way}",
    )


def refuse_metrics_past_limit(points: int, series: int, limit: int, other_way: str) -> int:
    """413 when ``points`` samples of ``series`` series pass ``limit`` (naming the largest
    ``max_points`` that fits and ``other_way``); else the answer's bound [bytes]."""
    size = metrics_json_bytes(points, series)
    fit = largest_fitting(lambda n: metrics_json_bytes(n, series), limit, 2, max(points, 2))
    refuse_past_limit(
        f"the {points} samples of {series} series", size, limit, "max_points", fit, other_way
    )
    return size


class Slots:
    """At most ``slots`` holders at once; one more is refused at once with a 429 and
    ``Retry-After`` (the mean time recent holders kept a slot), never queued.

    Thread-safe: the holders may be routes of the thread pool or of the event loop.

    Args:
        slots: holders at once.
    """

    def __init__(self, slots: int) -> None:
        self.slots = slots
        self._free = threading.Semaphore(slots)
        self._lock = threading.Lock()
        self._busy = 0
        self._durations: deque[float] = deque(maxlen=16)

    @property
    def busy(self) -> int:
        """Slots held now."""
        with self._lock:
            return self._busy

    @contextmanager
    def take(self, refusal: str) -> Iterator[None]:
        """Hold a slot for the block; with none free, a 429 whose detail is ``refusal``."""
        if not self._free.acquire(blocking=False):
            raise HTTPException(429, refusal, headers={"Retry-After": str(self.retry_after())})
        with self._lock:
            self._busy += 1
        start = time.monotonic()
        try:
            yield
        finally:
            with self._lock:
                self._busy -= 1
                self._durations.append(time.monotonic() - start)
            self._free.release()

    def retry_after(self) -> int:
        """Seconds until a slot is likely to free up: the mean hold time of recent holders,
        within RETRY_AFTER_BOUNDS."""
        with self._lock:
            mean = sum(self._durations) / len(self._durations) if self._durations else 1.0
        low, high = RETRY_AFTER_BOUNDS
        return int(min(high, max(low, math.ceil(mean))))


class HeavyReads(Slots):
    """At most ``slots`` heavy reads at once; one more is a 429 with ``Retry-After``.

    A read counts as heavy when its answer may pass ``threshold`` bytes; smaller reads take
    no slot.

    Args:
        slots: heavy reads built at once (SWARMLAB_MAX_HEAVY_READS).
        threshold: size from which a read is heavy (SWARMLAB_HEAVY_READ_BYTES) [bytes].
    """

    def __init__(self, slots: int, threshold: int) -> None:
        super().__init__(slots)
        self.threshold = threshold

    @contextmanager
    def hold(self, size: int, what: str) -> Iterator[None]:
        """Hold a slot while building an answer of up to ``size`` bytes (none below the
        threshold); a 429 naming ``what`` when every slot is taken."""
        if size <= self.threshold:
            yield
            return
        refusal = (
            f"{self.slots} large reads are in progress (SWARMLAB_MAX_HEAVY_READS), "
            f"{what} is one more (up to {size:,} bytes); retry later or ask for fewer points"
        )
        with self.take(refusal):
            yield
