"""Whether numba is compiling a kernel right now, and in which thread.

A kernel compiles on its first use on a machine (then loads from numba's cache), which takes
seconds: a live control that waits behind one would time out. numba announces each compilation
(``numba:compile`` events, sent in the compiling thread and not for a kernel loaded from the
cache); :data:`WATCH` counts them per thread, so that a control waiting for a simulation
thread can answer at once that this thread is compiling.
"""

from __future__ import annotations

import threading
from collections import Counter
from typing import Any

from numba.core import event


class CompileWatch(event.Listener):
    """Counts the compilations in progress, by thread, and those finished since the process
    started."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._active: Counter[int] = Counter()  # thread ident -> compilations in progress
        self._finished = 0

    def on_start(self, event: Any) -> None:
        with self._lock:
            self._active[threading.get_ident()] += 1

    def on_end(self, event: Any) -> None:
        with self._lock:
            self._active[threading.get_ident()] -= 1
            self._finished += 1

    def compiling(self, thread: int | None) -> bool:
        """Whether thread ``thread`` (an ident) is compiling a kernel now."""
        with self._lock:
            return thread is not None and self._active[thread] > 0

    @property
    def finished(self) -> int:
        """Kernels compiled (not loaded from the cache) so far, nested ones included."""
        with self._lock:
            return self._finished


WATCH = CompileWatch()
event.register("numba:compile", WATCH)


class EngineCompiling(TimeoutError):
    """A control was not taken because the simulation thread is compiling a kernel."""

    def __init__(self) -> None:
        super().__init__(
            "the live simulation is compiling a kernel (its first use since installing); try "
            "again in a few seconds ('swarmlab warm' compiles every kernel once after installing)"
        )
