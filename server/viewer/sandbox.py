"""A sandbox for every student: private copies of the class demo, within limits that keep
the demo smooth.

When the presenter lets students open a sandbox (the Class folder's switch), an audience
browser's "My own swarm" forks the demo into a :class:`Sandbox`: a simulation of its own,
with the demo's configuration as it is now (live changes included) **from t = 0**, not the
demo's current state, so that every student starts from the same calm start and Reset means
the same thing. Its scene and panel go to that browser alone (``server.viewer.sandbox_panel``).

Limits (:class:`SandboxLimits`, ``SWARMLAB_SANDBOX_*`` settings), all explicit:

- at most ``max_sandboxes`` open at once (30), one per browser;
- at most ``max_agents`` drones each (40), ``end_time`` simulated seconds each (20 min), no
  trajectory kept (a sandbox records its metrics only);
- stepped by one worker thread at a lower OS priority than the demo's thread, which uses at
  most ``cpu_share`` of a core, and less while the demo falls behind real time (it halves
  its share, then wins it back slowly); a sandbox that cannot keep real time slows down, it
  never races to catch up;
- idle (its owner touched none of its controls) for ``idle_pause`` seconds: paused; for
  ``idle_close``: closed; closed when its browser leaves; turning the switch off closes them
  all.
"""

from __future__ import annotations

import contextlib
import logging
import math
import os
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal, Protocol

from server.live import LiveSession
from sim.config import Config, ConfigError, apply_overrides, validate_config

log = logging.getLogger(__name__)

CloseReason = Literal["back", "idle", "left", "switched off", "stopped"]

SLICE = 0.004
"""Longest batch of one sandbox's steps before the worker moves to the next [s of wall time]."""
WATCH_PERIOD = 1.0
"""How often the worker checks that the demo keeps real time [s of wall time]."""
BEHIND = 0.95
"""The demo falls behind when it advanced less than this share of real time."""
MIN_SHARE = 0.05
"""Least share of a core the sandboxes keep while the demo falls behind."""
NICE = 10
"""How much lower than the demo's the worker thread's OS priority is (Linux nice)."""


@dataclass(frozen=True)
class SandboxLimits:
    """The limits of the students' sandboxes (see the module docstring).

    Attributes:
        max_sandboxes: open at once. max_agents: drones per sandbox.
        end_time: simulated time per sandbox [s]. idle_pause, idle_close: wall time without
            its owner touching a control before a sandbox is paused, closed [s].
        cpu_share: most of one core the sandboxes' stepping uses.
    """

    max_sandboxes: int = 30
    max_agents: int = 40
    end_time: float = 1200.0
    idle_pause: float = 300.0
    idle_close: float = 900.0
    cpu_share: float = 0.6

    def __post_init__(self) -> None:
        checks = {
            "max_sandboxes": self.max_sandboxes >= 0,
            "max_agents": self.max_agents >= 1,
            "end_time": self.end_time > 0,
            "idle_pause": self.idle_pause > 0,
            "idle_close": self.idle_close >= self.idle_pause,
            "cpu_share": 0 < self.cpu_share <= 1,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"sandbox limits: {name} = {getattr(self, name)} is out of range")


def fork_config(config: Config, limits: SandboxLimits) -> Config:
    """A sandbox's configuration: ``config`` (the demo's, live changes included) with at most
    ``limits.max_agents`` drones and ``limits.end_time`` seconds, recording no trajectory, and
    one swarm (a demo of two swarms side by side forks its first)."""
    data = config.model_dump(mode="python")
    changes = {
        "swarm.nb_agents": min(config.swarm.nb_agents, limits.max_agents),
        "sim.end_time": min(config.sim.end_time, limits.end_time),
        "sim.record_trajectory": False,
        "compare.algorithm": None,
    }
    return validate_config(apply_overrides(data, changes))


class SandboxSession(LiveSession):
    """A sandbox's simulation: a live session without a thread of its own (the manager's
    worker calls :meth:`advance`) that refuses a restart beyond the sandbox's limits."""

    def __init__(self, config: Config, limits: SandboxLimits) -> None:
        self.limits = limits
        self._check(config)
        super().__init__(config, speed=1.0, playing=True)

    def _check(self, config: Config) -> None:
        most = self.limits.max_agents
        if config.swarm.nb_agents > most:
            raise ConfigError(f"swarm.nb_agents: at most {most} drones in your own swarm")
        if config.sim.end_time > self.limits.end_time:
            raise ConfigError(f"sim.end_time: at most {self.limits.end_time:g} s in your own swarm")

    def reset(self, config: Config | None = None) -> None:
        """Start over from t = 0 (with ``config``, within the limits)."""
        if config is not None:
            self._check(config)
        super().reset(config)


class SandboxView(Protocol):
    """What shows a sandbox to its owner (``server.viewer.sandbox_panel.SandboxPanel``)."""

    def draw(self, now: float) -> None:
        """Send the sandbox's latest state if it is due (called by the worker only)."""
        ...

    def close(self, reason: CloseReason) -> None:
        """Take the sandbox's scene and panel away from its browser."""
        ...


ViewFactory = Callable[["Sandbox"], SandboxView]


class SandboxRefused(Exception):
    """Why no sandbox was opened, in words for the student."""


@dataclass
class Sandbox:
    """One student's simulation: its owner (a client id of the audience's viser server),
    when the owner last touched it [s, the manager's clock], whether it was paused for
    idleness, and its view (set once built)."""

    owner: int
    session: SandboxSession
    last_active: float
    idle_paused: bool = False
    closed: bool = False
    view: SandboxView | None = None

    def __post_init__(self) -> None:
        self.lock = threading.Lock()
        """Held while the worker steps or draws it, and while it closes."""


class SandboxManager:
    """The students' sandboxes: opening, limits, idleness and the worker that steps them.

    Args:
        demo: the class demo (forked from, and watched: the sandboxes yield to it).
        limits: the limits in force.
        clock: the wall clock of idleness [s] (tests inject one).
    """

    def __init__(
        self,
        demo: LiveSession,
        limits: SandboxLimits | None = None,
        *,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.demo = demo
        self.limits = limits or SandboxLimits()
        self._clock = clock
        self._lock = threading.Lock()
        self._boxes: dict[int, Sandbox] = {}
        self._enabled = False
        self.share = self.limits.cpu_share
        """Share of a core the worker uses now (lowered while the demo falls behind)."""
        self._watch: tuple[float, float] | None = None
        self._watch_generation = -1
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.on_change: Callable[[], None] = lambda: None
        """Called after a sandbox opened or closed, or the switch moved."""

    # ---------------------------------------------------------------- the switch

    @property
    def enabled(self) -> bool:
        """Whether students may open a sandbox."""
        return self._enabled

    def set_enabled(self, enabled: bool) -> None:
        """Let students open sandboxes, or not (off closes every open one)."""
        self._enabled = enabled
        if not enabled:
            for box in self.sandboxes():
                self.close(box.owner, "switched off")
        self.on_change()

    # ---------------------------------------------------------------- opening and closing

    def sandboxes(self) -> list[Sandbox]:
        """The open sandboxes."""
        with self._lock:
            return list(self._boxes.values())

    def get(self, owner: int) -> Sandbox | None:
        """The sandbox of browser ``owner``, if open."""
        with self._lock:
            return self._boxes.get(owner)

    def open(self, owner: int, view: ViewFactory | None = None) -> Sandbox:
        """Fork the demo for browser ``owner`` (its open sandbox if it has one) and show it
        with ``view(sandbox)``.

        Raises:
            SandboxRefused: sandboxes are off, all are in use, or the fork failed.
        """
        if not self._enabled:
            raise SandboxRefused("The presenter has not opened sandboxes.")
        with self._lock:
            box = self._boxes.get(owner)
            if box is not None:
                return box
            if len(self._boxes) >= self.limits.max_sandboxes:
                most = self.limits.max_sandboxes
                raise SandboxRefused(f"All {most} sandboxes are in use; try again later.")
            try:
                session = SandboxSession(fork_config(self.demo.config, self.limits), self.limits)
            except ConfigError as err:
                raise SandboxRefused(f"Could not copy the demo: {err}") from err
            box = Sandbox(owner, session, self._clock())
            self._boxes[owner] = box
        try:
            box.view = view(box) if view is not None else None
        except Exception:
            self.close(owner, "stopped")
            raise
        self.on_change()
        return box

    def close(self, owner: int, reason: CloseReason) -> bool:
        """Close browser ``owner``'s sandbox (whether it had one)."""
        with self._lock:
            box = self._boxes.pop(owner, None)
        if box is None:
            return False
        with box.lock:
            box.closed = True
            view = box.view
        if view is not None:
            try:
                view.close(reason)
            except Exception:  # a browser gone mid-close must not stop the others
                log.exception("closing a sandbox's view failed")
        log.info("sandbox of browser %s closed (%s)", owner, reason)
        self.on_change()
        return True

    def close_all(self) -> None:
        """Close every sandbox (the server stops)."""
        for box in self.sandboxes():
            self.close(box.owner, "stopped")

    # ---------------------------------------------------------------- idleness

    def touch(self, owner: int) -> None:
        """Browser ``owner`` used its sandbox: it is not idle (a pause for idleness ends)."""
        box = self.get(owner)
        if box is None:
            return
        box.last_active = self._clock()
        box.idle_paused = False

    def reap(self) -> list[int]:
        """Pause the sandboxes idle for ``idle_pause``, close those idle for ``idle_close``;
        returns the owners of the closed ones."""
        now = self._clock()
        closed = []
        for box in self.sandboxes():
            idle = now - box.last_active
            if idle >= self.limits.idle_close:
                self.close(box.owner, "idle")
                closed.append(box.owner)
            elif idle >= self.limits.idle_pause and not box.idle_paused:
                box.idle_paused = True
                box.session.pause()
        return closed

    # ---------------------------------------------------------------- stepping

    def watch_demo(self, now: float, status: Mapping[str, Any] | None = None) -> None:
        """Every :data:`WATCH_PERIOD`: halve ``share`` if the demo fell behind real time (at
        its speed) since the last check, else win back a tenth of the limit."""
        status = self.demo.status() if status is None else status
        if self._watch is None or status["generation"] != self._watch_generation:
            self._watch, self._watch_generation = (now, status["time"]), status["generation"]
            return
        wall0, sim0 = self._watch
        if now - wall0 < WATCH_PERIOD:
            return
        self._watch = (now, status["time"])
        speed = status["speed"]
        keeping = not status["playing"] or status["finished"] or not math.isfinite(speed)
        if not keeping and status["time"] - sim0 < BEHIND * speed * (now - wall0):
            self.share = max(MIN_SHARE, self.share / 2)
        else:
            self.share = min(self.limits.cpu_share, self.share + self.limits.cpu_share / 10)

    def step_round(self, now: float | None = None) -> int:
        """Step every playing sandbox once (a batch of at most :data:`SLICE`) and draw it;
        returns how many stepped."""
        stepped = 0
        for box in self.sandboxes():
            with box.lock:
                if box.closed:
                    continue
                try:
                    stepped += box.session.advance(SLICE)
                    if box.view is not None:
                        box.view.draw(time.perf_counter() if now is None else now)
                except Exception:  # one broken sandbox must not stop the others
                    log.exception("sandbox of browser %s failed", box.owner)
        return stepped

    def start(self) -> None:
        """Start the worker thread (idempotent)."""
        if self._thread is None or not self._thread.is_alive():
            self._stop.clear()
            self._thread = threading.Thread(target=self._run, name="sandboxes", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        """Stop the worker and close every sandbox."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        self.close_all()

    def _run(self) -> None:
        with contextlib.suppress(OSError, AttributeError):  # Linux: nice is per thread
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), NICE)
        last_reap = -math.inf
        while not self._stop.is_set():
            start, cpu = time.perf_counter(), time.thread_time()
            if start - last_reap >= 1.0:
                last_reap = start
                self.reap()
            self.watch_demo(start)
            stepped = self.step_round()
            # at most `share` of a core: the CPU time used over the round and the rest that
            # follows it (time spent waiting for the interpreter does not count); idle: a nap
            used, busy = time.thread_time() - cpu, time.perf_counter() - start
            rest = used / self.share - busy if stepped else 0.02
            self._stop.wait(max(rest, 0.001))
