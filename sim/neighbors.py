"""Neighbour selection (spec §5): metric radius r and topological cap nn, as padded arrays.

For agent i the candidates are all j != i with d_ij != 0 (agents at the same point ignore each
other). The metric rule keeps d_ij < r (``inclusive=True``: d_ij <= r, the rule of SwarmLab's
metrics), the topological rule keeps the ``max_neig`` nearest (ties in index order). The result
is directed: j in N_i does not imply i in N_j.

Small swarms use a dense distance matrix; larger ones a k-d tree (scipy's cKDTree), which is
O(N log N).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt
from scipy.spatial import cKDTree

DENSE_MAX_AGENTS = 256
"""Up to this many agents the dense (N, N) distance matrix is used."""


@dataclass(frozen=True)
class Neighbours:
    """Directed neighbour sets as padded arrays, nearest first.

    Attributes:
        idx: (N, k) int64 indices of the neighbours of each agent; -1 past ``count[i]``.
        dist: (N, k) float64 distances [m]; ``inf`` past ``count[i]``.
        count: (N,) int64 number of neighbours of each agent.
    """

    idx: npt.NDArray[np.int64]
    dist: npt.NDArray[np.float64]
    count: npt.NDArray[np.int64]

    @property
    def mask(self) -> npt.NDArray[np.bool_]:
        """(N, k) True where ``idx`` holds a neighbour."""
        return self.idx >= 0

    def pairs(self) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
        """(i, j) index arrays of every directed pair j in N_i."""
        rows, cols = np.nonzero(self.mask)
        return rows.astype(np.int64), self.idx[rows, cols]


def select_neighbours(
    pos: npt.NDArray[np.float64],
    r: float | None,
    max_neig: int | None,
    *,
    inclusive: bool = False,
) -> Neighbours:
    """Neighbour sets of every agent.

    Args:
        pos: (N, 3) positions [m], any Cartesian frame.
        r: metric radius [m]; ``None`` for no radius.
        max_neig: topological cap (nearest kept); ``None`` for no cap.
        inclusive: keep d == r (SwarmLab's metrics) instead of d < r (its algorithms).
    """
    n = pos.shape[0]
    k = n - 1 if max_neig is None else min(max_neig, n - 1)
    if k <= 0:
        return Neighbours(
            np.full((n, 0), -1, np.int64), np.full((n, 0), np.inf), np.zeros(n, np.int64)
        )
    radius = np.inf if r is None else float(r)
    if n <= DENSE_MAX_AGENTS or k >= n - 1:
        idx, dist = _dense(pos, k)
    else:
        idx, dist = _tree(pos, k, radius)
    keep = (dist <= radius) if inclusive else (dist < radius)
    keep &= np.isfinite(dist) & (dist > 0)
    # kept entries are a prefix of each row (sorted ascending); pad the rest
    idx = np.where(keep, idx, -1)
    dist = np.where(keep, dist, np.inf)
    return Neighbours(idx, dist, keep.sum(axis=1).astype(np.int64))


def _dense(
    pos: npt.NDArray[np.float64], k: int
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """The k nearest other agents from the full distance matrix (stable for ties)."""
    diff = pos[np.newaxis, :, :] - pos[:, np.newaxis, :]
    dist = np.sqrt(np.einsum("ijk,ijk->ij", diff, diff))
    dist[dist == 0] = np.inf  # self and coincident agents are not candidates
    order = np.argsort(dist, axis=1, kind="stable")[:, :k]
    return order.astype(np.int64), np.take_along_axis(dist, order, axis=1)


def _tree(
    pos: npt.NDArray[np.float64], k: int, radius: float
) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """The k nearest other agents from a k-d tree (coincident agents are skipped)."""
    tree = cKDTree(pos)
    bound = np.nextafter(radius, np.inf) if np.isfinite(radius) else np.inf
    extra = 1
    while True:
        dist, idx = tree.query(pos, k=k + extra, distance_upper_bound=bound)
        zero = dist == 0
        if zero.sum(axis=1).max() <= extra or extra + k >= pos.shape[0]:
            break
        extra = int(zero.sum(axis=1).max())
    dist = np.where(zero, np.inf, dist)
    order = np.lexsort((idx, dist), axis=1)[:, :k]  # ties by index, as the dense path
    dist = np.take_along_axis(dist, order, axis=1)
    idx = np.take_along_axis(idx, order, axis=1).astype(np.int64)
    return idx, dist


CANDIDATES = 32
"""Candidates kept per agent between two rebuilds of the candidate lists."""

CHURN_LIMIT = 0.3
"""Fraction of candidate lists renewed per step (smoothed) above which reuse is paused."""

DIRECT_STEPS = 50
"""Steps of plain tree queries before candidate lists are tried again."""

RENEW_AHEAD = 20.0
"""When some candidate lists run out, also renew those that would within this many steps."""


class NeighbourFinder:
    """Exact neighbour sets at every step, with work only where a set may have changed.

    Two bounds make this exact. Let D be the largest change of any pair distance since a given
    moment, accumulated by :meth:`advance` from the agents' displacements: over one step a
    pair distance changes by at most |d_j - d_i| <= 2 max_i |d_i - mean(d)|, which is small
    when the swarm migrates together.

    - Candidates: each agent keeps its ``candidates`` nearest agents from a k-d tree; every
      other agent was at least ``far_i`` away then, so it is still at least ``far_i - D``.
    - Selection: when agent i's set is selected from its candidates, its farthest member is
      at ``a_i`` and its nearest non-member at ``b_i`` (``far_i - D`` counting the
      non-candidates). The set cannot change while D since then stays below a margin:
      ``(b_i - a_i)/2`` and ``r - a_i`` when the cap nn is reached, ``r - a_i`` and
      ``b_i - r`` when fewer than nn agents are within r.

    Each step only agents whose margin ran out are selected again (from their candidates, or
    from a new tree when those no longer suffice), and the members' current distances are
    computed. The sets equal :func:`select_neighbours` at every step (a test checks it); rows
    are nearest-first as of the agent's last selection.

    Args:
        r, max_neig: the neighbour rule (see :func:`select_neighbours`).
        candidates: candidate list length.
    """

    def __init__(self, r: float | None, max_neig: int | None, *, candidates: int = CANDIDATES):
        self.r = r
        self.max_neig = max_neig
        self.candidates = candidates
        self._n = -1
        self._drift = 0.0
        self._last_drift = 0.0
        self.rebuilds = 0
        self.reselected = 0

    def set_rule(self, r: float | None, max_neig: int | None) -> None:
        """Change the rule (a live parameter change); everything is selected anew."""
        if (r, max_neig) != (self.r, self.max_neig):
            self.r, self.max_neig = r, max_neig
            self._n = -1

    def advance(self, old_pos: npt.NDArray[np.float64], new_pos: npt.NDArray[np.float64]) -> None:
        """Account for one step that moved the agents from ``old_pos`` to ``new_pos`` (N, 3)."""
        disp = new_pos - old_pos
        disp -= disp.mean(axis=0)
        largest = float(np.sqrt(np.einsum("ij,ij->i", disp, disp).max())) if len(disp) else 0.0
        self._drift += 2.0 * largest * (1.0 + 1e-9) + 1e-12

    def __call__(self, pos: npt.NDArray[np.float64]) -> Neighbours:
        """The neighbour sets at positions ``pos`` (N, 3)."""
        n = pos.shape[0]
        if self.max_neig is None or n <= 1:
            return select_neighbours(pos, self.r, self.max_neig)
        radius = np.inf if self.r is None else float(self.r)
        if self._n != n:
            self._start(pos)
        if self._direct_steps > 0:
            return self._direct(pos, radius)
        expired = np.nonzero(self._drift - self._drift_at_select >= self._margin)[0]
        if expired.size:
            rebuilds = self.rebuilds
            self._reselect(pos, expired, radius)
            renewed = self._renewed if self.rebuilds > rebuilds else 0
            self._churn = 0.8 * self._churn + 0.2 * renewed / n
            if self._churn > CHURN_LIMIT:
                self._direct_steps = DIRECT_STEPS
        dist = _member_distances(pos, self._idx, self._count)
        return Neighbours(self._idx, dist, self._count)

    def _direct(self, pos: npt.NDArray[np.float64], radius: float) -> Neighbours:
        """While lists would be renewed every step anyway: a plain tree query of k + 1."""
        self._direct_steps -= 1
        nbrs = select_neighbours(pos, self.r, self.max_neig)
        if self._direct_steps == 0:  # try reusing lists again
            self._churn = 0.0
            self._idx[:] = nbrs.idx
            self._count[:] = nbrs.count
            self._margin[:] = -1.0
            self._rebuild(pos)
        return nbrs

    def _start(self, pos: npt.NDArray[np.float64]) -> None:
        n = pos.shape[0]
        self._n = n
        self._k = min(self.max_neig or 0, n - 1)
        self._m = min(self.candidates, n - 1)
        self._idx = np.full((n, self._k), -1, np.int64)
        self._count = np.zeros(n, np.int64)
        self._margin = np.full(n, -1.0)  # everything expired
        self._drift_at_select = np.zeros(n)
        self._cand = np.zeros((n, self._m), np.int64)
        self._mark = np.zeros(n, np.bool_)
        self._far = np.zeros(n)
        self._drift_at_cand = np.zeros(n)
        self._churn = 0.0
        self._direct_steps = 0
        self._rebuild(pos)

    def _rebuild(
        self, pos: npt.NDArray[np.float64], rows: npt.NDArray[np.int64] | None = None
    ) -> None:
        """New candidate lists (the nearest ``m`` others, by index) for ``rows`` (all: None)."""
        n, m = pos.shape[0], self._m
        if m >= n - 1:
            self._cand = _all_others(n)
            self._far[:] = np.inf
            self._drift_at_cand[:] = self._drift
            self.rebuilds += 1
            return
        rows = np.arange(n) if rows is None else rows
        self._renewed = len(rows)
        dist, idx = cKDTree(pos).query(pos[rows], k=m + 2)
        own = idx == rows[:, None]
        order = np.argsort(own, axis=1, kind="stable")[:, : m + 1]
        idx = np.take_along_axis(idx, order, axis=1)
        dist = np.take_along_axis(dist, order, axis=1)
        self._cand[rows] = np.sort(idx[:, :m], axis=1)
        self._far[rows] = dist[:, m]  # the nearest agent left out
        self._drift_at_cand[rows] = self._drift
        self.rebuilds += 1

    def _reselect(
        self, pos: npt.NDArray[np.float64], rows: npt.NDArray[np.intp], radius: float
    ) -> None:
        far = self._far - (self._drift - self._drift_at_cand)
        rows = rows.astype(np.int64)
        margin, slack = _select_rows(
            pos, self._cand, rows, far, self._k, radius, self._idx, self._count, self._mark
        )
        if (slack <= 0).any():
            # candidate lists no longer suffice for some rows: renew those, and the ones
            # about to run out, so that trees are built rarely
            soon = slack <= RENEW_AHEAD * max(self._drift - self._last_drift, 1e-9)
            stale = rows[soon]
            self._rebuild(pos, stale)
            far = self._far - (self._drift - self._drift_at_cand)
            margin[soon], _ = _select_rows(
                pos, self._cand, stale, far, self._k, radius, self._idx, self._count, self._mark
            )
        self._margin[rows] = margin
        self._drift_at_select[rows] = self._drift
        self.reselected += len(rows)
        self._last_drift = self._drift


def _all_others(n: int) -> npt.NDArray[np.int64]:
    """(n, n - 1) every other agent's index, in index order."""
    grid = np.broadcast_to(np.arange(n - 1), (n, n - 1))
    return (grid + (grid >= np.arange(n)[:, None])).astype(np.int64)


@numba.njit(cache=True)
def _select_rows(
    pos: npt.NDArray[np.float64],
    cand: npt.NDArray[np.int64],
    rows: npt.NDArray[np.int64],
    far: npt.NDArray[np.float64],
    k: int,
    radius: float,
    idx: npt.NDArray[np.int64],
    count: npt.NDArray[np.int64],
    mark: npt.NDArray[np.bool_],
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]:
    """Check, and where needed select again, the sets of ``rows``, in place.

    A row's set is its k nearest candidates within ``radius`` (strict), ties by index
    (candidates come in index order). A row whose current set is still exactly that set keeps
    it (its order may then differ from nearest-first); the others are selected anew. Returns
    per row the margin, the drift the set can absorb (see NeighbourFinder; <= 0 means check
    again next step), and the slack of its candidates: positive when no non-candidate (at least
    ``far`` away) can be a member. ``mark`` is an all-False (N,) scratch array.
    """
    m = cand.shape[1]
    margins = np.empty(rows.shape[0])
    slack = np.empty(rows.shape[0])
    best_d = np.empty(k)
    best_j = np.empty(k, np.int64)
    dists = np.empty(m)
    for t in range(rows.shape[0]):
        i = rows[t]
        for q in range(m):
            j = cand[i, q]
            dx = pos[j, 0] - pos[i, 0]
            dy = pos[j, 1] - pos[i, 1]
            dz = pos[j, 2] - pos[i, 2]
            dists[q] = np.sqrt(dx * dx + dy * dy + dz * dz)
        # 1. is the current set still the right one?
        c = count[i]
        for p in range(c):
            mark[idx[i, p]] = True
        found = 0
        farthest = 0.0
        nearest_out = far[i]  # for the margin: coincident agents count as 0
        nearest_rival = far[i]  # for validity: the nearest non-member that could join
        for q in range(m):
            d = dists[q]
            if mark[cand[i, q]]:
                found += 1
                farthest = max(farthest, d)
                if d == 0.0:
                    farthest = radius  # a member became coincident: invalid
            elif d == 0.0:
                nearest_out = 0.0
            else:
                nearest_out = min(nearest_out, d)
                nearest_rival = min(nearest_rival, d)
        for p in range(c):
            mark[idx[i, p]] = False
        if c == k:
            valid = found == c and farthest < radius and farthest < nearest_rival
        else:
            valid = found == c and farthest < radius and nearest_rival >= radius
        if not valid:
            # 2. select anew: insertion keeping (distance, index) order
            c = 0
            nearest_out = far[i]
            for q in range(m):
                j = cand[i, q]
                d = dists[q]
                if d == 0.0:  # coincident: not a neighbour now, may become one next step
                    nearest_out = 0.0
                    continue
                if not d < radius or (c == k and d >= best_d[k - 1]):
                    nearest_out = min(nearest_out, d)
                    continue
                if c == k:
                    nearest_out = min(nearest_out, best_d[k - 1])
                p = c if c < k else k - 1
                while p > 0 and best_d[p - 1] > d:
                    best_d[p] = best_d[p - 1]
                    best_j[p] = best_j[p - 1]
                    p -= 1
                best_d[p] = d
                best_j[p] = j
                if c < k:
                    c += 1
            for p in range(k):
                idx[i, p] = best_j[p] if p < c else -1
            count[i] = c
            farthest = best_d[c - 1] if c > 0 else 0.0
        if c == k:
            margins[t] = min(0.5 * (nearest_out - farthest), radius - farthest)
            slack[t] = far[i] - farthest
        else:
            margins[t] = min(radius - farthest, nearest_out - radius)
            slack[t] = far[i] - radius if far[i] >= radius else -1.0
    return margins, slack


@numba.njit(cache=True)
def _member_distances(
    pos: npt.NDArray[np.float64], idx: npt.NDArray[np.int64], count: npt.NDArray[np.int64]
) -> npt.NDArray[np.float64]:
    """(N, k) current distance to each member (inf on padding)."""
    n, k = idx.shape
    out = np.full((n, k), np.inf)
    for i in range(n):
        for p in range(count[i]):
            j = idx[i, p]
            dx = pos[j, 0] - pos[i, 0]
            dy = pos[j, 1] - pos[i, 1]
            dz = pos[j, 2] - pos[i, 2]
            out[i, p] = np.sqrt(dx * dx + dy * dy + dz * dz)
    return out


def close_pairs(nbrs: Neighbours, threshold: float) -> tuple[int, npt.NDArray[np.bool_]]:
    """Unordered neighbour pairs closer than ``threshold`` [m], and (N,) agents in one."""
    return _close_pairs(nbrs.idx, nbrs.dist, nbrs.count, threshold)


@numba.njit(cache=True)
def _close_pairs(
    idx: npt.NDArray[np.int64],
    dist: npt.NDArray[np.float64],
    count: npt.NDArray[np.int64],
    threshold: float,
) -> tuple[int, npt.NDArray[np.bool_]]:
    n = idx.shape[0]
    flagged = np.zeros(n, np.bool_)
    pairs = 0
    for i in range(n):
        for p in range(count[i]):
            if not dist[i, p] < threshold:
                continue
            j = idx[i, p]
            flagged[i] = True
            flagged[j] = True
            if j > i:
                pairs += 1
                continue
            mutual = False  # j < i: counted from j's side if j lists i as close
            for q in range(count[j]):
                if idx[j, q] == i and dist[j, q] < threshold:
                    mutual = True
            if not mutual:
                pairs += 1
    return pairs, flagged
