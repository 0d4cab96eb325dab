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
"""Candidates kept per agent between two rebuilds of the neighbour lists."""


class NeighbourFinder:
    """Exact neighbour sets at every step, reusing candidate lists between steps.

    Every agent keeps its ``CANDIDATES`` nearest agents (from a k-d tree) as candidates; each
    step computes exact distances to the candidates only and selects from them. This stays
    exact while, for every agent, no other agent can have come closer than its current
    selection threshold: a non-candidate was at least ``far_i`` away at the rebuild, and no pair
    closes faster than twice the largest speed. Agents whose guarantee fails get new candidates
    from a fresh tree. The result equals :func:`select_neighbours` (a test checks it).

    Args:
        r, max_neig: the neighbour rule (see :func:`select_neighbours`).
        candidates: candidate list length (>= max_neig).
    """

    def __init__(self, r: float | None, max_neig: int | None, *, candidates: int = CANDIDATES):
        self.r = r
        self.max_neig = max_neig
        self.candidates = candidates
        self._cand: npt.NDArray[np.int64] | None = None
        self._far = np.zeros(0)
        self._drift_at_build = np.zeros(0)
        self._drift = 0.0
        self.rebuilds = 0

    def set_rule(self, r: float | None, max_neig: int | None) -> None:
        """Change the rule (live parameter change); candidates are rebuilt at the next call."""
        if (r, max_neig) != (self.r, self.max_neig):
            self.r, self.max_neig = r, max_neig
            self._cand = None

    def advance(self, max_speed: float, dt: float) -> None:
        """Account for one step in which no agent moved faster than ``max_speed`` [m/s]."""
        self._drift += 2.0 * max_speed * dt * (1.0 + 1e-12) + 1e-12

    def __call__(self, pos: npt.NDArray[np.float64]) -> Neighbours:
        """The neighbour sets at positions ``pos`` (N, 3)."""
        n = pos.shape[0]
        k = n - 1 if self.max_neig is None else min(self.max_neig, n - 1)
        if k <= 0 or self.max_neig is None or self.candidates >= n - 1:
            return select_neighbours(pos, self.r, self.max_neig)
        radius = np.inf if self.r is None else float(self.r)
        if self._cand is None or self._cand.shape[0] != n:
            self._rebuild(pos, np.arange(n))
        assert self._cand is not None
        idx, dist, count, threshold = _select_from_candidates(pos, self._cand, k, radius)
        bad = np.nonzero(threshold >= self._far - (self._drift - self._drift_at_build))[0]
        if bad.size:
            self._rebuild(pos, bad)
            idx, dist, count, threshold = _select_from_candidates(pos, self._cand, k, radius)
        return Neighbours(idx, dist, count)

    def _rebuild(self, pos: npt.NDArray[np.float64], agents: npt.NDArray[np.intp]) -> None:
        n = pos.shape[0]
        if self._cand is None or self._cand.shape[0] != n:
            self._cand = np.zeros((n, self.candidates), np.int64)
            self._far = np.zeros(n)
            self._drift_at_build = np.zeros(n)
        tree = cKDTree(pos)
        dist, idx = tree.query(pos[agents], k=self.candidates + 2)
        # drop each agent itself; keep the nearest `candidates` others, sorted by index
        own = idx == agents[:, None]
        order = np.argsort(own, axis=1, kind="stable")[:, : self.candidates + 1]
        idx = np.take_along_axis(idx, order, axis=1)
        dist = np.take_along_axis(dist, order, axis=1)
        self._cand[agents] = np.sort(idx[:, : self.candidates], axis=1)
        self._far[agents] = dist[:, self.candidates]  # nearest agent left out
        self._drift_at_build[agents] = self._drift
        self.rebuilds += 1


@numba.njit(cache=True)
def _select_from_candidates(
    pos: npt.NDArray[np.float64], cand: npt.NDArray[np.int64], k: int, radius: float
) -> tuple[
    npt.NDArray[np.int64], npt.NDArray[np.float64], npt.NDArray[np.int64], npt.NDArray[np.float64]
]:
    """The k nearest candidates within ``radius`` (strict), ties by index, and each agent's
    threshold: the k-th distance if k were found, else the radius."""
    n, m = cand.shape
    idx = np.full((n, k), -1, np.int64)
    dist = np.full((n, k), np.inf)
    count = np.zeros(n, np.int64)
    threshold = np.empty(n)
    for i in range(n):
        c = 0
        for q in range(m):
            j = cand[i, q]
            dx = pos[j, 0] - pos[i, 0]
            dy = pos[j, 1] - pos[i, 1]
            dz = pos[j, 2] - pos[i, 2]
            d = np.sqrt(dx * dx + dy * dy + dz * dz)
            if d == 0.0 or not d < radius:
                continue
            if c == k and d >= dist[i, k - 1]:
                continue
            # insertion keeping (distance, index) order; candidates come in index order
            p = c if c < k else k - 1
            while p > 0 and dist[i, p - 1] > d:
                if p < k:
                    dist[i, p] = dist[i, p - 1]
                    idx[i, p] = idx[i, p - 1]
                p -= 1
            dist[i, p] = d
            idx[i, p] = j
            if c < k:
                c += 1
        count[i] = c
        threshold[i] = dist[i, k - 1] if c == k else radius
    return idx, dist, count, threshold
