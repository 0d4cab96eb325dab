"""Whether numba is compiling a kernel right now, in any thread of this process.

A kernel compiles on its first use on a machine (then loads from numba's cache), which takes
seconds: a live control that waits behind one would time out. numba announces each compilation
(``numba:compile`` events, not sent for a kernel loaded from the cache); :data:`WATCH` counts
them, so that a waiting control can answer at once that the engine is compiling.
"""

from __future__ import annotations

import threading
from typing import Any

from numba.core import event


class CompileWatch(event.Listener):
    """Counts the compilations in progress and those finished since the process started."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._active = 0
        self._finished = 0

    def on_start(self, event: Any) -> None:
        with self._lock:
            self._active += 1

    def on_end(self, event: Any) -> None:
        with self._lock:
            self._active -= 1
            self._finished += 1

    @property
    def active(self) -> bool:
        """A kernel is compiling now."""
        with self._lock:
            return self._active > 0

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
            "the engine is compiling a kernel (its first use on this machine); try again in a "
            "few seconds ('swarmlab warm' compiles every kernel once after installing)"
        )
