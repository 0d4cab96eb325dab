"""Threads of the compiled swarm kernels, and the policy that chooses how many.

The per-agent kernels (both laws, the neighbour finder's row update and its grid search, the
quadcopter swarm's step) share the agents out among numba's threads: ``prange`` over agents,
or over at most ``CHUNKS`` contiguous chunks where a loop needs scratch arrays (one set per
chunk). Agents are independent in these loops (each writes only its own rows), so results are
bit-identical for any number of threads, and the number may change from one step to the next.

How many: a step is about three parallel regions, each a fork and a join of every thread.
When another process keeps a core busy, the thread that loses its core holds up the join of
every region: a 1024-agent step on two cores took 2.3 times as long as on one, an 80-agent
one 14 times. So a :class:`ThreadPolicy` per simulation chooses the threads of each step:

- one thread below ``MIN_PARALLEL_AGENTS`` (every loop is one chunk there: nothing to share);
- otherwise it starts on one thread, times ``WINDOW`` steps, then a window on every core
  (unless other processes run on the cores at ``VETO_STEPS`` looks in a row:
  :func:`other_processes_take_cores`, Linux's count of running tasks), and keeps the faster:
  more threads on cores that look free win unless ``GAIN`` slower (the first steps of a run
  often gain little from threads), any other change must be ``GAIN`` faster. Starting on
  one thread bounds what a wrong look costs: had it started on every core beside a busy
  one it missed, a 100-step run would have taken a fifth longer than on one thread; the
  comparison that fails instead costs a few steps. It compares again now and then:
  ``RECHECK`` windows after a change won by less than ``CLEAR_WIN`` (a lucky window?), then
  after ``FIRST_INTERVAL`` steps, twice as long after each comparison that keeps the choice,
  at most ``MAX_INTERVAL``; at once when the steps become ``RISE`` times slower than when it
  chose. A comparison stops as soon as its time passes the choice's (the slowest step aside,
  or one step alone), skips more threads while other processes run on the cores (but at the
  longest interval), and all of them cost at most ``BUDGET`` of the steps' time;
- one thread when the steps wait between them (``PACED``: a live session at its real-time
  pace), where more threads would not be faster in wall time and their idle threads spin on
  the core the browser draws with (libgomp's ``GOMP_SPINCOUNT``: about 9 ms after each
  region here).

Metrics samples are not in a step's time (``Simulation`` ends the clock before them).

Which threads a thread's kernels may use: every core (``NUMBA_NUM_THREADS``) chosen by the
policy, or at most ``limit`` of them (:func:`auto_threads`), or exactly ``n``
(:func:`set_threads`, which switches the policy off). Both apply to the calling thread only,
as numba's setting does.

Layers: the threads need a thread-safe numba threading layer, OpenMP (Debian's ``libgomp1``)
or TBB; without one ``PARALLEL`` is False and the kernels run serially, rather than on numba's
workqueue layer, which aborts when two threads launch kernels at once (a live session and a
REST run in one server).

BLAS: OpenBLAS's threads keep spinning for a while after each call and then fight the
kernels' threads for the cores (at 128 agents, a dense λ2 each simulated second made every
step four times slower on 2 cores). The metrics therefore call BLAS inside
:func:`one_blas_thread`.
"""

from __future__ import annotations

import importlib
import math
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, contextmanager

import numba
from threadpoolctl import ThreadpoolController

CHUNKS = 16
"""Most chunks of one parallel loop (more than threads, so that uneven rows balance out)."""

MIN_CHUNK = 64
"""Fewest agents per chunk (smaller loops run as one chunk)."""

MIN_PARALLEL_AGENTS = 2 * MIN_CHUNK
"""Smaller swarms run on one thread: their loops are one chunk each (the grid search's
chunks of 8 rows aside), so a second thread only adds a fork and a join to every region."""

WINDOW = 8
"""Steps timed per candidate in a comparison."""

SETTLE = 1
"""Steps not timed after the thread count changes (a sleeping thread wakes up)."""

FIRST_INTERVAL = 256
"""Steps from a change of choice to the next comparison."""

MAX_INTERVAL = 4096
"""Most steps between two comparisons (the interval doubles while the choice stands)."""

GAIN = 0.05
"""How much faster the other count must be to be chosen."""

RISE = 1.5
"""Steps this many times slower than when the choice was made start a comparison at once."""

PACED = 0.5
"""A thread that waits between its steps this share of the time or more (a live session at
its real-time pace) keeps one thread."""

VETO_STEPS = 3
"""Steps in a row at which other processes must hold the cores to skip a comparison."""

RECHECK = 4
"""Windows from a change of choice to the comparison that confirms it."""

CLEAR_WIN = 0.2
"""A count this much faster than the choice is no lucky window: no confirming comparison
(a later slowdown still starts one, ``RISE``)."""

KEPT_DECISIONS = 500
"""``ThreadPolicy.decisions`` keeps the last 500 to 1000."""

BUDGET = 0.03
"""Most of the steps' wall time that comparisons may cost beyond the choice's pace (a
comparison waits until it is within it: where the other count is far slower, as on a crowded
machine, they become rare)."""


def _thread_safe_layer() -> bool:
    for module in ("numba.np.ufunc.tbbpool", "numba.np.ufunc.omppool"):
        try:
            importlib.import_module(module)
        except ImportError:  # e.g. libgomp.so.1 missing
            continue
        return True
    return False


PARALLEL: bool = _thread_safe_layer()
if PARALLEL:
    numba.config.THREADING_LAYER = "threadsafe"


class _ThreadSetting(threading.local):
    """The calling thread's setting (numba's thread count is per thread too)."""

    def __init__(self) -> None:
        self.pinned = False  # set_threads: exactly numba's count, no policy
        self.limit: int | None = None  # auto_threads(limit): the policy's most
        self.count: int | None = None  # numba's count as last set here (None: not yet)


_setting = _ThreadSetting()


def _cores() -> int:
    return numba.config.NUMBA_NUM_THREADS if PARALLEL else 1


def _apply(n: int) -> None:
    """Make numba's count for the calling thread ``n`` (a call only when it changes)."""
    if _setting.count != n:
        if PARALLEL:
            numba.set_num_threads(n)
        _setting.count = n


def set_threads(n: int) -> int:
    """Run this thread's kernels on exactly ``n`` threads (1 to the cores numba saw), with
    no policy; returns the number now in use (1 without a thread-safe layer)."""
    if n < 1:
        raise ValueError(f"threads: must be >= 1, got {n}")
    _setting.pinned = True
    _apply(min(n, _cores()))
    return threads()


def auto_threads(limit: int | None = None) -> int:
    """Let the policy choose this thread's kernel threads, at most ``limit`` (default: every
    core numba saw); returns the most it may choose."""
    if limit is not None and limit < 1:
        raise ValueError(f"threads: must be >= 1, got {limit}")
    _setting.pinned = False
    _setting.limit = limit
    return max_threads()


def threads() -> int:
    """The threads this thread's kernels use now."""
    return numba.get_num_threads() if PARALLEL else 1


def max_threads() -> int:
    """The most threads the policy may choose for this thread's kernels."""
    limit = _setting.limit
    return _cores() if limit is None else min(limit, _cores())


def is_pinned() -> bool:
    """Whether this thread's kernels run on a fixed count (:func:`set_threads`)."""
    return _setting.pinned


@contextmanager
def thread_setting() -> Iterator[None]:
    """A block after which the calling thread's setting (count, limit, policy or not) is as
    before it."""
    saved = (_setting.pinned, _setting.limit, threads())
    try:
        yield
    finally:
        _setting.pinned, _setting.limit = saved[0], saved[1]
        _setting.count = None  # unknown: set again below
        _apply(saved[2])


def other_processes_take_cores(extra: int) -> bool:
    """Whether the tasks running now, other than this process's, leave fewer than ``extra``
    cores free besides the calling thread (Linux's counts of running tasks: ``/proc/loadavg``
    and ``/proc/self/task``). False when it cannot tell."""
    running, ours = running_tasks(), our_running_tasks()
    if running is None or ours is None:
        return False
    return running - ours > (os.cpu_count() or 1) - 1 - extra


def running_tasks() -> int | None:
    """Tasks running on the machine now, the caller included (None: not known)."""
    try:
        with open("/proc/loadavg", "rb") as handle:
            return int(handle.read().split()[3].split(b"/")[0])
    except (OSError, ValueError, IndexError):
        return None


def our_running_tasks() -> int | None:
    """This process's threads running now, the caller included (None: not known), e.g.
    the kernels' idle threads, which spin for a while after each parallel region."""
    try:
        tasks = os.listdir("/proc/self/task")
    except OSError:
        return None
    running = 0
    for task in tasks:
        try:
            with open(f"/proc/self/task/{task}/stat", "rb") as handle:
                state = handle.read().rsplit(b")", 1)[1].split()[0]
        except (OSError, IndexError):
            continue  # the thread ended
        running += state == b"R"
    return max(running, 1)


class ThreadPolicy:
    """The kernel threads of one simulation's steps, chosen from their measured wall time.

    Call :meth:`begin` before and :meth:`end` after each step, in the thread that steps (the
    count applies to it). With a pinned count (:func:`set_threads`) it does nothing; below
    ``MIN_PARALLEL_AGENTS`` agents, or with one core, it runs every step on one thread.
    Otherwise see the module's docstring. A window's time is the sum of its steps but the
    slowest. ``most`` replaces the calling thread's :func:`max_threads`; ``clock``
    (seconds), ``apply`` (sets the calling thread's count) and ``cores_taken`` (whether
    other processes leave fewer than n more cores free) can be replaced, e.g. by tests.

    Attributes:
        steps_at: steps taken at each thread count (pinned steps included).
        decisions: (step, threads chosen, {threads: mean step seconds}) per comparison
            (no times when it chose without one).
    """

    def __init__(
        self,
        agents: int,
        *,
        clock: Callable[[], float] = time.perf_counter,
        apply: Callable[[int], None] = _apply,
        window: int = WINDOW,
        first_interval: int = FIRST_INTERVAL,
        max_interval: int = MAX_INTERVAL,
        budget: float = BUDGET,
        most: int | None = None,
        cores_taken: Callable[[int], bool] | None = None,
    ) -> None:
        if window < 3 or first_interval < 1 or max_interval < first_interval:
            raise ValueError("ThreadPolicy: needs window >= 3, 1 <= first <= max interval")
        self.agents = agents
        self.steps_at: dict[int, int] = {}
        self.decisions: list[tuple[int, int, dict[int, float]]] = []
        self._clock = clock
        self._apply = apply
        self._window = window
        self._first = first_interval
        self._max = max_interval
        self._budget = budget
        self._most = most
        self._taken = cores_taken or other_processes_take_cores
        self._top = 0  # the candidates' largest count; 0: not started
        self._start: float | None = None
        self._last_end: float | None = None
        self._gaps: deque[float] = deque(maxlen=window)  # wall time between steps [s]

    # ---------------------------------------------------------------- per step

    def begin(self) -> None:
        """Before a step: set the calling thread's count for it, start its clock."""
        self._start = None
        if _setting.pinned:
            count = _setting.count if _setting.count is not None else threads()
            self.steps_at[count] = self.steps_at.get(count, 0) + 1
            return
        top = max_threads() if self._most is None else self._most
        if self.agents < MIN_PARALLEL_AGENTS:
            top = 1
        if top != self._top:
            self._restart(top)
        count = self._running
        self._apply(count)
        self.steps_at[count] = self.steps_at.get(count, 0) + 1
        if top > 1:
            self._start = self._clock()
            if self._last_end is not None:
                self._gaps.append(self._start - self._last_end)

    def end(self) -> None:
        """After a step: its wall time feeds the choice."""
        if self._start is None:
            return
        self._last_end = self._clock()
        seconds = self._last_end - self._start
        self._start = None
        self._steps += 1
        self._elapsed += seconds
        if self._charging:  # a comparison's steps, and the step back: what they cost more
            self._excess = max(0.0, self._excess + seconds - self._ref)
        if self._probe is not None and seconds >= self._limit:
            self._finish(won=False)  # one step took the whole window's time: no need to see more
        elif self._settle:
            self._settle -= 1
            if not self._settle and self._probe is None:
                self._charging = False
        elif self._probe is None:
            self._exploit(seconds)
        else:
            self._compare(seconds)

    @property
    def choice(self) -> int:
        """The thread count chosen (the one steps run at outside comparisons)."""
        return self._choice

    # ---------------------------------------------------------------- the choice

    def _restart(self, top: int) -> None:
        """Start over with candidates 1 and ``top`` (and ``top - 1`` from 3 cores: a busy
        core costs one thread, not all of them): on one thread, a comparison after the
        first window."""
        self._top = top
        self._candidates = sorted({1, top - 1, top} - {0})
        self._gaps.clear()
        self._last_end = None
        self._choice = self._running = 1
        self._recent: deque[float] = deque(maxlen=self._window)
        self._reference = 0.0  # mean step of the choice when it was made
        self._ref = 0.0  # mean step of the choice when the comparison started
        self._since_check = 0
        self._steps = 0
        self._elapsed = 0.0  # wall time of the timed steps [s]
        self._excess = 0.0  # what the comparisons cost more than the choice would have [s]
        self._charging = False
        self._excess_before = 0.0
        self._decided_at = 0
        self._interval = 0  # compare as soon as a window is timed
        self._turn = 0  # which alternative the next comparison tries
        self._settle = SETTLE + 1  # the first steps load and touch everything
        self._probe: int | None = None
        self._probe_times: list[float] = []
        self._vetoes = 0  # steps in a row at which other processes had the cores

    def _exploit(self, seconds: float) -> None:
        """A step at the chosen count: compare when due (and within the budget), or when the
        steps became slower."""
        self._recent.append(seconds)
        self._since_check += 1
        if len(self._recent) < self._window:
            return
        due = self._steps - self._decided_at >= self._interval
        check = self._since_check >= self._window
        if check:
            self._since_check = 0
        if (due or check) and self._choice > 1 and self._paced():
            self._decide(1)  # the steps wait for the clock: threads only burn cores
            return
        if (
            check
            and not due
            and self._reference > 0
            and _trimmed_mean(self._recent) > RISE * self._reference
        ):
            due, self._interval = True, self._first  # the load changed: compare now
            self._decided_at = self._steps
        if not due or len(self._candidates) < 2:
            return
        if self._choice == 1 and self._paced():
            self._decide(1)  # compare again later
        elif self._excess > self._budget * self._elapsed:
            return  # the comparisons have cost enough for now
        else:
            probe = self._next_probe()
            free = probe > self._choice and not self._taken(probe - self._choice)
            if probe > self._choice and not free and self._interval < self._max:
                self._vetoes += 1  # other processes run on the cores the probe needs
                if self._vetoes >= VETO_STEPS:  # busy at each look: compare later
                    self._vetoes = 0
                    self._turn += 1
                    self._decide(self._choice)
                return
            self._vetoes = 0  # (at the longest interval compare anyway, e.g. beside a
            self._start_probe(probe, ties_win=free)  # process of lower priority)

    def _next_probe(self) -> int:
        others = [c for c in self._candidates if c != self._choice]
        return others[self._turn % len(others)]

    def _paced(self) -> bool:
        """Whether the recent steps waited between them ``PACED`` of the time or more (the
        longest wait aside: a metrics sample between two steps)."""
        if len(self._gaps) < 2:
            return False
        waited = sum(self._gaps) - max(self._gaps)
        return waited >= PACED * (waited + sum(self._recent))

    def _decide(self, choice: int) -> None:
        """Run at ``choice`` without comparing (paced steps)."""
        if choice != self._choice:
            self._choice = self._running = choice
            self._recent.clear()
            self._settle = SETTLE
            self._interval = self._first
        else:
            self._interval = min(max(2 * self._interval, self._first), self._max)
        self._reference = 0.0
        self._decided_at = self._steps
        self._since_check = 0
        self._record(choice, {})

    def _start_probe(self, probe: int, *, ties_win: bool) -> None:
        """Time a window on ``probe`` threads: it must be ``GAIN`` faster than the choice,
        or with ``ties_win`` (more threads on cores that look free) not ``GAIN`` slower."""
        self._probe = probe
        self._turn += 1
        self._ref = _trimmed_mean(self._recent)
        # the probe's trimmed sum must stay below this
        margin = 1.0 + GAIN if ties_win else 1.0 / (1.0 + GAIN)
        self._limit = self._ref * (self._window - 1) * margin
        self._probe_times = []
        self._running = self._probe
        self._settle = SETTLE
        self._charging = True
        self._excess_before = self._excess

    def _compare(self, seconds: float) -> None:
        """A step of the probe's window: it loses as soon as its time passes the limit (the
        slowest step aside, time only grows), wins if it has not at the window's end."""
        times = self._probe_times
        times.append(seconds)
        trimmed = sum(times) - max(times)
        if trimmed >= self._limit:
            self._finish(won=False)
        elif len(times) == self._window:
            self._finish(won=True)

    def _finish(self, *, won: bool) -> None:
        times, probe = self._probe_times, self._probe
        assert probe is not None
        trimmed = sum(times) - max(times) if times else 0.0
        means = {self._choice: self._ref}
        if len(times) > 1:
            means[probe] = trimmed / (len(times) - 1)
        self._probe = None
        if won:  # what it cost is not lost; compare again soon in case it was a fluke
            self._choice = probe
            self._recent.clear()
            self._recent.extend(times)
            clear = means.get(probe, math.inf) * (1.0 + CLEAR_WIN) <= self._ref
            self._interval = self._first if clear else min(RECHECK * self._window, self._first)
            self._charging = False
            self._excess = self._excess_before
        else:
            self._running = self._choice
            self._settle = SETTLE
            self._interval = min(max(2 * self._interval, self._first), self._max)
        self._reference = means[self._choice]
        self._decided_at = self._steps
        self._since_check = 0
        self._record(self._choice, means)

    def _record(self, choice: int, means: dict[int, float]) -> None:
        self.decisions.append((self._steps, choice, means))
        if len(self.decisions) > 2 * KEPT_DECISIONS:  # a live session runs for days
            del self.decisions[:KEPT_DECISIONS]


def _trimmed_mean(values: deque[float] | list[float]) -> float:
    """The mean of ``values`` without the largest (a sample's metrics, a preemption)."""
    return (sum(values) - max(values)) / (len(values) - 1)


_blas: ThreadpoolController | None = None


def one_blas_thread() -> AbstractContextManager[object]:
    """A context in which BLAS (numpy's and scipy's OpenBLAS) runs on the calling thread only."""
    global _blas
    if _blas is None:  # inspects the loaded libraries once (scipy's BLAS is loaded by then)
        _blas = ThreadpoolController()
    return _blas.limit(limits=1, user_api="blas")


@numba.njit(cache=True)
def n_chunks(n: int, min_chunk: int = MIN_CHUNK) -> int:
    """The chunks a parallel loop over ``n`` agents uses (1 to ``CHUNKS``, each of at least
    ``min_chunk`` agents when there are several)."""
    return min(CHUNKS, max(n // min_chunk, 1))


@numba.njit(cache=True)
def chunk_range(n: int, chunks: int, chunk: int) -> tuple[int, int]:
    """Agents [start, stop) of chunk ``chunk`` of ``chunks`` over ``n`` agents."""
    size = (n + chunks - 1) // chunks
    return chunk * size, min((chunk + 1) * size, n)
