"""Exact neighbour sets step after step, from per-agent candidate lists and drift bounds.

:class:`NeighbourFinder` returns, at every step, the sets :func:`sim.neighbors.select_neighbours`
would return, doing work only where a set may have changed. Candidate lists come from an exact
uniform-grid search (:func:`nearest_others`).
"""

from __future__ import annotations

import time

import numba
import numpy as np
import numpy.typing as npt

from sim.neighbors import Neighbours, select_neighbours
from sim.parallel import PARALLEL, chunk_range, n_chunks

CANDIDATES = 32
"""Candidates kept per agent between two rebuilds of its candidate list."""

SPARE_CANDIDATES = 8
"""Lists hold at least 2 nn + this many candidates (so that a few coincident candidates, which
are no neighbours, and a large cap nn still leave room between the k-th and the last)."""

LOCAL_PERCENTILE = 90.0
"""The cells of the local drift bound are at least this percentile of the candidate lists'
``far`` at the last rebuild (any size gives exact results; this one rarely caps ``lim``)."""

LOCAL_MIN_AGENTS = 256
"""Smaller swarms use the global drift bound only (the local one then saves less than it costs)."""

RENEW_AHEAD = 6.0
"""When some candidate lists run out, also renew those that would within this many steps."""


class NeighbourFinder:
    """Exact neighbour sets at every step, reusing per-agent candidate lists.

    Let D be the largest change of any pair distance since a given moment, accumulated by
    :meth:`advance` from the agents' displacements: over one step a pair distance changes by at
    most |d_j - d_i| <= 2 max_i |d_i - mean(d)|. Two bounds make the sets exact:

    - Candidates: each agent keeps its ``candidates`` nearest other agents (from a uniform
      grid, :func:`nearest_others`); every other agent was at least ``far_i`` away then.
      ``lim_i``, a lower bound of the current distance from i to every non-candidate, starts
      at ``far_i`` and drops each step by the larger of two bounds' worst cases (both hold, so
      the larger of the two new values is kept): by the global bound, any pair changes by at
      most the step's D; by a local one, on a grid of cells of side G, a pair closer than G at
      the step's start lies in neighbouring cells, and |d_j - d_i| <= |d_i - c_C| +
      max over the 27 cells C' around i's cell C of (|c_C' - c_C| + max_{l in C'} |d_l -
      c_C'|), c the cell means of the displacements; pairs at G or more stay beyond G - D, so
      lim_i is capped there. In a swarm that expands or turns, neighbours move alike and the
      local bound is several times smaller than D. If the agent's k-th nearest candidate is
      closer than ``lim_i`` (or, with fewer than nn candidates within r, ``lim_i >= r``), no
      non-candidate can be a member, and the k nearest candidates within r (ties by index:
      the insertion compares (distance, index) pairs) are exactly the set of
      :func:`select_neighbours`. Rows failing this get a new candidate list, and rows that
      would fail within ``RENEW_AHEAD`` steps at their last rate are renewed with them, so
      that the grid is built rarely. A row that still fails falls back to the reference.
    - Selection margin: when agent i's set is selected, its farthest member is at ``a_i`` and
      its nearest non-member at ``b_i`` (at least ``lim_i`` for the non-candidates; 0 for a
      coincident candidate). No pair distance moves by more than D since then, so the set
      cannot change while that D stays below ``(b_i - a_i)/2`` and ``r - a_i`` when the cap nn
      is reached, ``r - a_i`` and ``b_i - r`` when fewer than nn agents are within r. Such rows
      only get their members' current distances. Otherwise the row is checked against its
      candidates: still exact if no other candidate is as close as its farthest member (or
      within r, below the cap) and lim_i is beyond it; members are always candidates (the
      first ones of the row), as a row is selected anew whenever its list changes. Else it
      is selected anew.

    Each step one compiled kernel does this for every agent, chunks of rows in parallel
    (:mod:`sim.parallel`): about 0.1 us of one core per agent. The sets equal
    :func:`select_neighbours` at every step (tests check it); rows are nearest-first as of
    the agent's last selection.

    Args:
        r, max_neig: the neighbour rule (see :func:`select_neighbours`).
        candidates: candidate list length (at least 2 nn + ``SPARE_CANDIDATES``).

    Attributes:
        rebuilds: candidate list searches so far; fallbacks: steps answered by the reference;
        renew_seconds: wall time of renewals [s].
    """

    def __init__(self, r: float | None, max_neig: int | None, *, candidates: int = CANDIDATES):
        self.r = r
        self.max_neig = max_neig
        self.candidates = candidates
        self._n = -1
        self._drift = 0.0
        self._step_drift = 0.0
        self.rebuilds = 0
        self.fallbacks = 0
        self.renew_seconds = 0.0
        self._last: tuple[npt.NDArray[np.float64], Neighbours] | None = None
        self._exact_at: npt.NDArray[np.float64] | None = None  # positions the lists cover
        self._lim = np.zeros(0)  # per-agent bounds, from the first selection on (_start)
        self._rate = np.zeros(0)

    def set_rule(self, r: float | None, max_neig: int | None) -> None:
        """Change the rule (a live parameter change); everything is selected anew."""
        if (r, max_neig) != (self.r, self.max_neig):
            self.r, self.max_neig = r, max_neig
            self._n = -1
            self._last = None
            self._exact_at = None

    def advance(self, old_pos: npt.NDArray[np.float64], new_pos: npt.NDArray[np.float64]) -> None:
        """Account for one step that moved the agents from ``old_pos`` to ``new_pos`` (N, 3)."""
        self._last = None
        self._exact_at = None
        if len(old_pos) == 0:
            return
        old_pos = np.ascontiguousarray(old_pos, dtype=np.float64)
        new_pos = np.ascontiguousarray(new_pos, dtype=np.float64)
        tracked = self._n == len(old_pos) and self._m < self._n - 1  # lists to keep exact
        local = tracked and self._reach > 0 and self._n >= LOCAL_MIN_AGENTS
        self._step_drift = _lower_limits(
            old_pos, new_pos, self._lim, self._rate, self._reach if local else 0.0, tracked
        )
        self._drift += self._step_drift

    def __call__(self, pos: npt.NDArray[np.float64]) -> Neighbours:
        """The neighbour sets at positions ``pos`` (N, 3).

        Called again with the same array and no :meth:`advance` in between, it returns the
        same sets without work.
        """
        if self._last is not None and self._last[0] is pos:
            return self._last[1]
        self._exact_at = None
        nbrs = self._compute(pos)
        self._last = (pos, nbrs)
        return nbrs

    def nearest_and_close(
        self, pos: npt.NDArray[np.float64], threshold: float
    ) -> tuple[npt.NDArray[np.float64], int] | None:
        """Each agent's distance to its nearest other agent [m] (coincident ones count, at 0)
        and the number of unordered pairs closer than ``threshold`` [m], over all agents, at
        ``pos`` (the array of the last call), exactly; None when the candidate lists cannot
        vouch for them (then search, e.g. with a k-d tree).

        Every agent outside a row's list is at least ``lim`` away: the nearest candidate is
        the nearest agent when it is within ``lim``, and with ``threshold`` <= every ``lim``
        each close pair is in both rows' lists.
        """
        if self._exact_at is not pos:
            return None
        pos = np.ascontiguousarray(pos, dtype=np.float64)
        nearest, pairs, exact = _nearest_and_close(pos, self._cand, self._lim, threshold)
        return (nearest, pairs) if exact else None

    def _compute(self, pos: npt.NDArray[np.float64]) -> Neighbours:
        given = pos
        n = pos.shape[0]
        if self.max_neig is None or n <= 1 or min(self.max_neig, n - 1) <= 0:
            return select_neighbours(pos, self.r, self.max_neig)
        pos = np.ascontiguousarray(pos, dtype=np.float64)
        radius = np.inf if self.r is None else float(self.r)
        if self._n != n:
            self._start(pos)
        rows = self._all_rows
        # new arrays every step (filled whole by the kernel): the caller may keep the sets
        previous = self._count
        self._idx = np.empty((n, self._k), np.int64)
        self._dist = np.empty((n, self._k))
        self._count = np.empty(n, np.int64)
        self._nearest = np.empty(n)
        slack = self._update(pos, rows, radius, previous)
        if slack.min() <= 0.0:
            start = time.perf_counter()
            stale = rows[slack <= RENEW_AHEAD * np.maximum(self._rate, 1e-9)]
            self._rebuild(pos, stale)
            self._margin[stale] = -np.inf  # members must come from the new lists
            failed = (self._update(pos, stale, radius, self._count) <= 0).any()
            self.renew_seconds += time.perf_counter() - start
            if failed:
                self.fallbacks += 1  # e.g. many coincident agents: the reference, this once
                self._margin[:] = -1.0
                return select_neighbours(pos, self.r, self.max_neig)
        self._exact_at = given
        return Neighbours(self._idx, self._dist, self._count, self._nearest)

    def _update(
        self,
        pos: npt.NDArray[np.float64],
        rows: npt.NDArray[np.int64],
        radius: float,
        previous_count: npt.NDArray[np.int64],
    ) -> npt.NDArray[np.float64]:
        return _update_rows(
            pos,
            self._cand,
            self._lim,
            rows,
            self._k,
            radius,
            self._drift,
            self._drift_at_select,
            self._margin,
            previous_count,
            self._idx,
            self._count,
            self._dist,
            self._nearest,
        )

    def _start(self, pos: npt.NDArray[np.float64]) -> None:
        n = pos.shape[0]
        self._n = n
        self._k = min(self.max_neig or 0, n - 1)
        self._m = min(max(self.candidates, 2 * self._k + SPARE_CANDIDATES), n - 1)
        self._all_rows = np.arange(n, dtype=np.int64)
        self._idx = np.full((n, self._k), -1, np.int64)
        self._dist = np.full((n, self._k), np.inf)
        self._count = np.zeros(n, np.int64)
        self._nearest = np.full(n, np.inf)
        self._margin = np.full(n, -np.inf)  # everything selected anew
        self._drift_at_select = np.zeros(n)
        self._cand = np.zeros((n, self._m), np.int64)
        self._far = np.zeros(n)
        self._lim = np.zeros(n)
        self._rate = np.zeros(n)  # last step's decrease of lim
        self._reach = 0.0
        self._rebuild(pos)

    def _rebuild(
        self, pos: npt.NDArray[np.float64], rows: npt.NDArray[np.int64] | None = None
    ) -> None:
        """New candidate lists (the nearest ``m`` others) for ``rows`` (all: None)."""
        n, m = pos.shape[0], self._m
        self.rebuilds += 1
        if m >= n - 1:
            self._cand = _all_others(n)
            self._far[:] = np.inf
            self._lim[:] = np.inf
            return
        if rows is None:
            rows = self._all_rows
            guess = _typical_spacing(pos) * ((m + 1) / (4.0 * np.pi / 3.0)) ** (1.0 / 3.0)
        else:  # where the farthest candidate is now: the (m + 1)-th nearest is about there
            guess = 1.05 * _farthest_candidates(pos, self._cand, rows)
        self._cand[rows], self._far[rows] = nearest_others(pos, rows, m, guess)
        self._lim[rows] = self._far[rows]
        self._reach = _finite_order_statistic(self._far, LOCAL_PERCENTILE / 100.0)


@numba.njit(cache=True, inline="always")
def _squared_distance(pos: npt.NDArray[np.float64], j: int, x: float, y: float, z: float) -> float:
    """|p_j - (x, y, z)|² [m²], the one expression every distance of the finder comes from."""
    dx = pos[j, 0] - x
    dy = pos[j, 1] - y
    dz = pos[j, 2] - z
    return dx * dx + dy * dy + dz * dz


@numba.njit(cache=True)
def _nearest_and_close(
    pos: npt.NDArray[np.float64],
    cand: npt.NDArray[np.int64],
    lim: npt.NDArray[np.float64],
    threshold: float,
) -> tuple[npt.NDArray[np.float64], int, bool]:
    """(nearest (N,), close pairs, exact) of ``NeighbourFinder.nearest_and_close``."""
    n, m = cand.shape
    nearest = np.empty(n)
    pairs = 0
    for i in range(n):
        if not threshold <= lim[i]:
            return nearest, 0, False
        best = np.inf
        for q in range(m):
            j = cand[i, q]
            d = np.sqrt(_squared_distance(pos, j, pos[i, 0], pos[i, 1], pos[i, 2]))
            best = min(best, d)
            pairs += (d < threshold) & (i < j)  # each close pair is in both lists
        if not best <= lim[i]:
            return nearest, 0, False
        nearest[i] = best
    return nearest, pairs, True


@numba.njit(cache=True)
def _farthest_candidates(
    pos: npt.NDArray[np.float64], cand: npt.NDArray[np.int64], rows: npt.NDArray[np.int64]
) -> npt.NDArray[np.float64]:
    """(len(rows),) distance from each of ``rows`` to its farthest candidate now [m]."""
    out = np.empty(rows.shape[0])
    for t in range(rows.shape[0]):
        i = rows[t]
        widest = 0.0
        for q in range(cand.shape[1]):
            widest = max(
                widest, _squared_distance(pos, cand[i, q], pos[i, 0], pos[i, 1], pos[i, 2])
            )
        out[t] = np.sqrt(widest)
    return out


@numba.njit(cache=True)
def _finite_order_statistic(values: npt.NDArray[np.float64], fraction: float) -> float:
    """The element of rank ``fraction`` (0 to 1) of the finite ``values``, 0 if there are none:
    a cheap percentile without interpolation (quickselect, not sort)."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return 0.0
    return _kth_smallest(finite, int(fraction * (finite.size - 1)))


def _typical_spacing(pos: npt.NDArray[np.float64]) -> float:
    """(bounding-box volume / N)^(1/3) [m], a rough agent spacing."""
    extent = np.maximum(pos.max(axis=0) - pos.min(axis=0), 1e-9)
    return float((np.prod(extent) / pos.shape[0]) ** (1.0 / 3.0))


def _all_others(n: int) -> npt.NDArray[np.int64]:
    """(n, n - 1) every other agent's index, in index order."""
    grid = np.broadcast_to(np.arange(n - 1), (n, n - 1))
    return (grid + (grid >= np.arange(n)[:, None])).astype(np.int64)


GRID_CELL = 0.5
"""Cell size of ``nearest_others`` as a fraction of the typical search distance."""

GRID_MAX_CELLS_PER_AGENT = 8
"""Cap on the cells of the uniform grid of ``_grid_nearest`` (the cell size grows to keep it)."""

GRID_ROWS_PER_CHUNK = 8
"""Fewest rows per parallel chunk of ``_grid_nearest``: a row's search takes about 1 us, so
even a renewal of a few dozen rows is worth sharing among the threads."""


def nearest_others(
    pos: npt.NDArray[np.float64],
    rows: npt.NDArray[np.int64],
    m: int,
    guess: float | npt.NDArray[np.float64],
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """The ``m`` nearest other agents of each of ``rows`` (in no particular order), and the
    distance to the nearest agent left out (m < N - 1), from a uniform grid (cell list).

    Exact for any positions: a row's search covers every cell that meets the cube of half
    side R around it, so every agent within R is examined; R starts at the row's ``guess``
    and grows until at least m + 1 others lie within R, which are then the m + 1 nearest.
    Among agents at the same distance as the (m + 1)-th, lower indices are kept. Coincident
    agents are ordinary members here (at distance 0).

    Args:
        pos: (N, 3) positions [m].
        rows: agents to search for.
        m: list length, 1 <= m < N - 1.
        guess: expected distance of the (m + 1)-th nearest [m], one for all or one per row
            (sets the cell size and the first R; any positive values give the same result).
    """
    guesses = np.broadcast_to(np.asarray(guess, dtype=np.float64), rows.shape)
    return _grid_nearest(pos, rows, m, np.ascontiguousarray(guesses))


@numba.njit(cache=True, parallel=PARALLEL)
def _grid_nearest(
    pos: npt.NDArray[np.float64],
    rows: npt.NDArray[np.int64],
    m: int,
    guesses: npt.NDArray[np.float64],
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """``nearest_others`` for (len(rows),) ``guesses``: invalid ones (not finite, not > 0)
    become 1 m; cells of ``GRID_CELL`` times the median guess (or larger, for at most
    ``GRID_MAX_CELLS_PER_AGENT`` cells per agent)."""
    n = pos.shape[0]
    guess = np.empty(rows.shape[0])
    for t in range(rows.shape[0]):
        g = guesses[t]
        guess[t] = g if np.isfinite(g) and g > 0.0 else 1.0
    median = _kth_smallest(guess.copy(), (rows.shape[0] - 1) // 2)
    lo, cell, dims = _grid_shape(pos, GRID_CELL * median, GRID_MAX_CELLS_PER_AGENT * n)
    start, order = _cell_list(pos, lo, cell, dims)
    out_idx = np.empty((rows.shape[0], m), np.int64)
    out_far = np.empty(rows.shape[0])
    chunks = n_chunks(rows.shape[0], GRID_ROWS_PER_CHUNK)
    for chunk in numba.prange(chunks):  # rows are independent; one scratch set per chunk
        buf_d = np.empty(n)
        buf_s = np.empty(n)
        buf_j = np.empty(n, np.int64)
        start_t, stop_t = chunk_range(rows.shape[0], chunks, chunk)
        for t in range(start_t, stop_t):
            out_far[t] = _nearest_row(
                rows[t], pos, m, lo, cell, dims, guess[t], start, order, out_idx[t], buf_d,
                buf_s, buf_j,
            )  # fmt: skip
    return out_idx, out_far


@numba.njit(cache=True, inline="always")
def _cell_of(
    pos: npt.NDArray[np.float64],
    j: int,
    lo: npt.NDArray[np.float64],
    inv: float,
    dims: npt.NDArray[np.int64],
) -> int:
    """Flat index of agent j's cell in a grid from ``lo`` with cells of side 1/``inv``
    (``dims`` per axis). A product with 1/cell rather than a division: monotonic all the
    same, so a pair closer than a cell's side lies in the same or neighbouring cells."""
    cx = min(int((pos[j, 0] - lo[0]) * inv), dims[0] - 1)
    cy = min(int((pos[j, 1] - lo[1]) * inv), dims[1] - 1)
    cz = min(int((pos[j, 2] - lo[2]) * inv), dims[2] - 1)
    return (cx * dims[1] + cy) * dims[2] + cz


@numba.njit(cache=True)
def _cell_list(
    pos: npt.NDArray[np.float64],
    lo: npt.NDArray[np.float64],
    cell: float,
    dims: npt.NDArray[np.int64],
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    """Agents sorted by cell (counting sort, stable in index order): ``order``, and ``start``,
    where the agents of cell c are ``order[start[c]:start[c + 1]]``."""
    n = pos.shape[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    inv = 1.0 / cell
    key = np.empty(n, np.int64)
    for j in range(n):
        key[j] = _cell_of(pos, j, lo, inv, dims)
    start = np.zeros(nx * ny * nz + 1, np.int64)
    for j in range(n):
        start[key[j] + 1] += 1
    for c in range(nx * ny * nz):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    order = np.empty(n, np.int64)
    for j in range(n):
        order[fill[key[j]]] = j
        fill[key[j]] += 1
    return start, order


@numba.njit(cache=True, inline="always")
def _nearest_row(
    i: int,
    pos: npt.NDArray[np.float64],
    m: int,
    lo: npt.NDArray[np.float64],
    cell: float,
    dims: npt.NDArray[np.int64],
    reach: float,
    start: npt.NDArray[np.int64],
    order: npt.NDArray[np.int64],
    out_idx: npt.NDArray[np.int64],
    buf_d: npt.NDArray[np.float64],
    buf_s: npt.NDArray[np.float64],
    buf_j: npt.NDArray[np.int64],
) -> float:
    """Agent ``i``'s row of ``_grid_nearest``: its m nearest into ``out_idx`` (m,), and the
    (m + 1)-th nearest distance returned; the search starts at half side ``reach``. Distances
    are compared squared (see ``_update_rows``)."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    inv = 1.0 / cell  # the mapping of _cell_of
    xi, yi, zi = pos[i, 0], pos[i, 1], pos[i, 2]
    while True:
        reach_sq = reach * reach
        x0 = max(int((xi - reach - lo[0]) * inv), 0)
        x1 = min(int((xi + reach - lo[0]) * inv), nx - 1)
        y0 = max(int((yi - reach - lo[1]) * inv), 0)
        y1 = min(int((yi + reach - lo[1]) * inv), ny - 1)
        z0 = max(int((zi - reach - lo[2]) * inv), 0)
        z1 = min(int((zi + reach - lo[2]) * inv), nz - 1)
        whole = x0 == 0 and y0 == 0 and z0 == 0 and x1 == nx - 1 and y1 == ny - 1
        whole = whole and z1 == nz - 1
        found = 0
        for cx in range(x0, x1 + 1):
            for cy in range(y0, y1 + 1):
                base = (cx * ny + cy) * nz
                for s in range(start[base + z0], start[base + z1 + 1]):
                    j = order[s]
                    d = _squared_distance(pos, j, xi, yi, zi)
                    buf_d[found] = d  # kept only if found moves on (no branch)
                    buf_j[found] = j
                    found += ((d <= reach_sq) | whole) & (j != i)
        if found > m:
            break
        reach *= 1.4
    # the (m + 1)-th smallest distance, then the m nearest (ties: lower index first)
    if found <= RANK_SELECT_MAX:
        far = _kth_by_rank(buf_d[:found], m)
    else:
        buf_s[:found] = buf_d[:found]
        far = _kth_smallest(buf_s[:found], m)
    kept = 0
    for s in range(found):
        if buf_d[s] < far:
            out_idx[kept] = buf_j[s]
            kept += 1
    if kept < m:  # buf_j is in cell order, not index order: take ties by lowest index
        for _ in range(m - kept):
            best = -1
            for s in range(found):
                if buf_d[s] == far and buf_j[s] >= 0 and (best < 0 or buf_j[s] < buf_j[best]):
                    best = s
            out_idx[kept] = buf_j[best]
            buf_j[best] = -1
            kept += 1
    return np.sqrt(far)


RANK_SELECT_MAX = 96
"""Up to this many values the k-th smallest is found by counting ranks (no branches to
mispredict: about twice as fast as quickselect on 40 to 60 values), above by quickselect."""


@numba.njit(cache=True, inline="always")
def _kth_by_rank(values: npt.NDArray[np.float64], kth: int) -> float:
    """The ``kth`` smallest (0-based) of ``values``: the value with fewer than kth + 1 values
    below it and at least kth + 1 at or below it (O(n²) comparisons, for short arrays)."""
    n = values.shape[0]
    for a in range(n):
        v = values[a]
        below = 0
        at_or_below = 0
        for b in range(n):
            below += values[b] < v
            at_or_below += values[b] <= v
        if below <= kth < at_or_below:
            return v
    return values[0]  # unreachable for 0 <= kth < n


@numba.njit(cache=True)
def _kth_smallest(values: npt.NDArray[np.float64], kth: int) -> float:
    """The ``kth`` smallest (0-based) of ``values``, which it reorders (quickselect)."""
    left, right = 0, values.shape[0] - 1
    while left < right:
        pivot = values[(left + right) // 2]
        a, b = left, right
        while a <= b:
            while values[a] < pivot:
                a += 1
            while values[b] > pivot:
                b -= 1
            if a <= b:
                values[a], values[b] = values[b], values[a]
                a += 1
                b -= 1
        if kth <= b:
            right = b
        elif kth >= a:
            left = a
        else:
            return values[kth]
    return values[kth]


@numba.njit(cache=True)
def _lower_limits(
    old: npt.NDArray[np.float64],
    new: npt.NDArray[np.float64],
    lim: npt.NDArray[np.float64],
    rate: npt.NDArray[np.float64],
    reach: float,
    tracked: bool,
) -> float:
    """The step's drift bound D [m] (any pair distance changed by at most D, 2 max |d_i -
    mean(d)| of the displacements d = new - old, rounded up) and, when ``tracked``, ``lim``
    (N,) lowered in place for the step (see NeighbourFinder), each decrease stored in ``rate``
    (N,): by the local bound on cells of side G when ``reach`` > 0 (G at least ``reach``,
    larger when the cells would be too many), else by D. One call per step, two passes over
    the agents for D and the cells' sums, two more for the local bound.
    """
    n = old.shape[0]
    local = tracked and reach > 0.0
    mean = np.zeros(3)
    lo = old[0].copy()
    hi = old[0].copy()
    for j in range(n):  # the mean displacement, and (for the local bound) the grid's box
        for q in range(3):
            mean[q] += new[j, q] - old[j, q]
            if local:
                lo[q] = min(lo[q], old[j, q])
                hi[q] = max(hi[q], old[j, q])
    mean /= n
    cell, dims = 1.0, np.ones(3, np.int64)
    if local:
        cell, dims = _grid_dims(hi - lo, reach, n)
    n_cells = dims[0] * dims[1] * dims[2] if local else 0
    key = np.empty(n if local else 0, np.int64)  # each agent's cell
    centre = np.zeros((n_cells, 3))  # the cells' mean displacements (sums, first)
    members = np.zeros(n_cells, np.int64)
    inv = 1.0 / cell
    largest = 0.0
    for j in range(n):
        s = 0.0
        for q in range(3):
            e = new[j, q] - old[j, q] - mean[q]
            s += e * e
        largest = max(largest, s)
        if local:
            c = _cell_of(old, j, lo, inv, dims)
            key[j] = c
            members[c] += 1
            for q in range(3):
                centre[c, q] += new[j, q] - old[j, q]
    step_drift = 2.0 * np.sqrt(largest) * (1.0 + 1e-9) + 1e-12
    if local:
        _local_lower_limits(old, new, lim, rate, key, centre, members, cell, dims, step_drift)
    elif tracked:
        for i in range(lim.shape[0]):
            lim[i] -= step_drift
            rate[i] = step_drift
    return step_drift


@numba.njit(cache=True)
def _grid_shape(
    pos: npt.NDArray[np.float64], cell: float, max_cells: int
) -> tuple[npt.NDArray[np.float64], float, npt.NDArray[np.int64]]:
    """Lower corner, cell size (``cell`` or larger, for at most ``max_cells`` cells) and
    cells per axis of a uniform grid over ``pos`` (N, 3), N >= 1."""
    lo = pos[0].copy()
    hi = pos[0].copy()
    for j in range(1, pos.shape[0]):  # one pass over the rows (column views are slower)
        for q in range(3):
            lo[q] = min(lo[q], pos[j, q])
            hi[q] = max(hi[q], pos[j, q])
    cell, dims = _grid_dims(hi - lo, cell, max_cells)
    return lo, cell, dims


@numba.njit(cache=True)
def _grid_dims(
    extent: npt.NDArray[np.float64], cell: float, max_cells: int
) -> tuple[float, npt.NDArray[np.int64]]:
    """Cell size (``cell`` or larger, for at most ``max_cells`` cells) and cells per axis of
    a uniform grid over a box of sides ``extent`` (3,) [m]."""
    cell = max(cell, 1e-9 * max(extent.max(), 1.0))
    while True:
        total = 1.0
        for q in range(3):
            total *= np.floor(extent[q] / cell) + 1.0
        if total <= max_cells:
            break
        cell *= 1.5
    dims = np.empty(3, np.int64)
    for q in range(3):
        dims[q] = int(np.floor(extent[q] / cell)) + 1
    return cell, dims


@numba.njit(cache=True)
def _local_lower_limits(
    old: npt.NDArray[np.float64],
    new: npt.NDArray[np.float64],
    lim: npt.NDArray[np.float64],
    rate: npt.NDArray[np.float64],
    key: npt.NDArray[np.int64],
    centre: npt.NDArray[np.float64],
    members: npt.NDArray[np.int64],
    cell: float,
    dims: npt.NDArray[np.int64],
    step_drift: float,
) -> None:
    """The local bound of ``_lower_limits`` from each agent's cell ``key`` (N,), the cells'
    summed displacements ``centre`` (made means here) and ``members`` counts."""
    n = old.shape[0]
    nx, ny, nz = dims[0], dims[1], dims[2]
    n_cells = nx * ny * nz
    for c in range(n_cells):
        if members[c] > 0:
            for q in range(3):
                centre[c, q] /= members[c]
    spread = np.zeros(n_cells)  # max |d_j - centre| over the cell
    own = np.empty(n)  # |d_i - centre of its cell|
    for j in range(n):
        c = key[j]
        s = 0.0
        for q in range(3):
            e = new[j, q] - old[j, q] - centre[c, q]
            s += e * e
        own[j] = np.sqrt(s)
        spread[c] = max(spread[c], own[j])
    block = np.zeros(n_cells)  # max over the 27 cells C' around C of |c_C' - c_C| + e_C'
    for cx in range(nx):
        for cy in range(ny):
            for cz in range(nz):
                c = (cx * ny + cy) * nz + cz
                if members[c] == 0:
                    continue
                worst = 0.0
                for ax in range(max(cx - 1, 0), min(cx + 2, nx)):
                    for ay in range(max(cy - 1, 0), min(cy + 2, ny)):
                        for az in range(max(cz - 1, 0), min(cz + 2, nz)):
                            o = (ax * ny + ay) * nz + az
                            if members[o] == 0:
                                continue
                            s = 0.0
                            for q in range(3):
                                e = centre[o, q] - centre[c, q]
                                s += e * e
                            worst = max(worst, np.sqrt(s) + spread[o])
                block[c] = worst
    for i in range(n):
        local = (own[i] + block[key[i]]) * (1.0 + 1e-9) + 1e-12
        # pairs closer than G at the start (shrunk by 1e-9: their cells surely touch)
        near = min(lim[i] - local, cell * (1.0 - 1e-9) - step_drift)
        lowered = max(lim[i] - step_drift, near)
        rate[i] = lim[i] - lowered
        lim[i] = lowered


@numba.njit(cache=True, parallel=PARALLEL)
def _update_rows(
    pos: npt.NDArray[np.float64],
    cand: npt.NDArray[np.int64],
    lims: npt.NDArray[np.float64],
    rows: npt.NDArray[np.int64],
    k: int,
    radius: float,
    drift: float,
    drift_at_select: npt.NDArray[np.float64],
    margin: npt.NDArray[np.float64],
    previous_count: npt.NDArray[np.int64],
    idx: npt.NDArray[np.int64],
    count: npt.NDArray[np.int64],
    dist: npt.NDArray[np.float64],
    nearest: npt.NDArray[np.float64],
) -> npt.NDArray[np.float64]:
    """Write the sets of ``rows`` into ``idx``, ``dist``, ``count``, ``nearest`` (whole rows,
    see ``Neighbours``), from the
    candidate lists and ``previous_count``, the sizes of the sets they hold (see
    NeighbourFinder for the bounds).

    A row whose margin still holds keeps its set and gets its members' distances (slack
    ``inf``). Any other row is selected anew from its candidates: the k nearest with
    0 < d < radius, ties by index; its new margin is stored, and its slack returned: > 0 when
    no non-candidate can be a member (the selection is then exact), <= 0 when the candidate
    list must be renewed. Rows are independent; chunks of them run in parallel
    (sim.parallel).

    A selected row keeps its members first in its candidate list, in set order
    (``cand[i, :count[i]]`` is the set), so that a check reads the members'
    distances among the candidates'. Distances are compared squared (one square root per
    member, not per candidate); the square root is monotonic, so the order is that of the
    distances, up to pairs whose squares differ by less than the root's rounding.
    """
    n_rows = rows.shape[0]
    slack = np.empty(n_rows)
    chunks = n_chunks(n_rows)
    for chunk in numba.prange(chunks):  # one scratch set per chunk
        best_d = np.empty(k)
        best_q = np.empty(k, np.int64)
        sq = np.empty(cand.shape[1])
        row = np.empty(cand.shape[1], np.int64)
        start, stop = chunk_range(n_rows, chunks, chunk)
        for t in range(start, stop):
            slack[t] = _update_row(
                rows[t], pos, cand, lims, k, radius, drift, drift_at_select, margin,
                previous_count, idx, count, dist, nearest, best_d, best_q, sq, row,
            )  # fmt: skip
    return slack


@numba.njit(cache=True, inline="always")
def _update_row(
    i: int,
    pos: npt.NDArray[np.float64],
    cand: npt.NDArray[np.int64],
    lims: npt.NDArray[np.float64],
    k: int,
    radius: float,
    drift: float,
    drift_at_select: npt.NDArray[np.float64],
    margin: npt.NDArray[np.float64],
    previous_count: npt.NDArray[np.int64],
    idx: npt.NDArray[np.int64],
    count: npt.NDArray[np.int64],
    dist: npt.NDArray[np.float64],
    nearest: npt.NDArray[np.float64],
    best_d: npt.NDArray[np.float64],
    best_q: npt.NDArray[np.int64],
    sq: npt.NDArray[np.float64],
    row: npt.NDArray[np.int64],
) -> float:
    """Row ``i`` of ``_update_rows`` (its slack); ``best_d``, ``best_q``, ``sq``, ``row`` are
    scratch (squared distances and candidate positions of the set, the candidates' squared
    distances, a reordered candidate row)."""
    m = cand.shape[1]
    xi = pos[i, 0]
    yi = pos[i, 1]
    zi = pos[i, 2]
    c = previous_count[i]
    if drift - drift_at_select[i] < margin[i]:
        for p in range(c):
            sq[p] = _squared_distance(pos, cand[i, p], xi, yi, zi)
        _write_set(i, cand, sq, c, idx, dist, count, nearest)
        return np.inf
    lim = lims[i]  # no non-candidate is closer
    for q in range(m):
        sq[q] = _squared_distance(pos, cand[i, q], xi, yi, zi)
    radius_sq = radius * radius
    # 1. is the current set (the first c candidates) still the k nearest within radius? It
    # is iff no other candidate is as close as its farthest member (c = k) or within radius
    # (c < k), no member is coincident, and no non-candidate can be closer (lim).
    far_sq = 0.0
    coincident_member = False
    for p in range(c):
        far_sq = max(far_sq, sq[p])
        coincident_member |= sq[p] == 0.0
    farthest = np.sqrt(far_sq)
    beyond_lim = farthest < lim if c == k else lim >= radius
    valid = farthest < radius and beyond_lim and not coincident_member and margin[i] != -np.inf
    near_sq = np.inf  # nearest non-member, coincident ones counting as 0
    if valid:
        bound_sq = far_sq if c == k else radius_sq
        for q in range(c, m):
            s = sq[q]
            near_sq = min(near_sq, s)
            if s > 0.0 and (s <= bound_sq if c == k else s < bound_sq):
                valid = False
                break
    if valid:  # same set and order
        cnt = c
    else:  # 2. select anew: insertion keeping (squared distance, index) order
        near_sq = np.inf
        cnt = 0
        for q in range(m):
            s = sq[q]
            j = cand[i, q]
            if s == 0.0:  # coincident: not a neighbour now, may become one next step
                near_sq = 0.0
                continue
            if not s < radius_sq or (
                cnt == k
                and (s > best_d[k - 1] or (s == best_d[k - 1] and j > cand[i, best_q[k - 1]]))
            ):
                near_sq = min(near_sq, s)
                continue
            if cnt == k:
                near_sq = min(near_sq, best_d[k - 1])
            p = cnt if cnt < k else k - 1
            while p > 0 and (
                best_d[p - 1] > s or (best_d[p - 1] == s and cand[i, best_q[p - 1]] > j)
            ):
                best_d[p] = best_d[p - 1]
                best_q[p] = best_q[p - 1]
                p -= 1
            best_d[p] = s
            best_q[p] = q
            if cnt < k:
                cnt += 1
        _members_first(cand[i], best_q, cnt, row)
        for p in range(cnt):
            sq[p] = best_d[p]  # the members' squared distances, in their new places
        farthest = np.sqrt(best_d[cnt - 1]) if cnt > 0 else 0.0
    _write_set(i, cand, sq, cnt, idx, dist, count, nearest)
    nearest_out = min(lim, np.sqrt(near_sq))
    drift_at_select[i] = drift
    if cnt == k:
        margin[i] = min(0.5 * (nearest_out - farthest), radius - farthest)
        return np.inf if lim == np.inf else lim - farthest
    margin[i] = min(radius - farthest, nearest_out - radius)
    if lim == np.inf:
        return np.inf
    if lim >= radius:
        return lim - radius if lim > radius else 1e-300
    return -1.0


@numba.njit(cache=True, inline="always")
def _write_set(
    i: int,
    cand: npt.NDArray[np.int64],
    sq: npt.NDArray[np.float64],
    cnt: int,
    idx: npt.NDArray[np.int64],
    dist: npt.NDArray[np.float64],
    count: npt.NDArray[np.int64],
    nearest: npt.NDArray[np.float64],
) -> None:
    """Row i of the sets: its first ``cnt`` candidates at the square roots of ``sq`` (the
    squared distances), then padding (-1, inf); its size and nearest member's distance."""
    closest = np.inf
    for p in range(cnt):
        idx[i, p] = cand[i, p]
        dist[i, p] = np.sqrt(sq[p])
        closest = min(closest, dist[i, p])
    for p in range(cnt, idx.shape[1]):
        idx[i, p] = -1
        dist[i, p] = np.inf
    count[i] = cnt
    nearest[i] = closest


@numba.njit(cache=True, inline="always")
def _members_first(
    cand_row: npt.NDArray[np.int64],
    member_q: npt.NDArray[np.int64],
    cnt: int,
    row: npt.NDArray[np.int64],
) -> None:
    """Reorder ``cand_row`` (m,) in place: the candidates at positions ``member_q[:cnt]``
    first, in that order, then the others in their order; ``row`` (m,) is scratch."""
    m = cand_row.shape[0]
    for q in range(m):
        row[q] = cand_row[q]
    for p in range(cnt):
        cand_row[p] = row[member_q[p]]
        row[member_q[p]] = -1
    fill = cnt
    for q in range(m):
        if row[q] >= 0:
            cand_row[fill] = row[q]
            fill += 1
