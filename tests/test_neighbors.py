"""Neighbour selection (spec §5): the rules, the tree path, and candidate-list reuse."""

import numpy as np
import pytest

from sim.neighbors import DENSE_MAX_AGENTS, NeighbourFinder, select_neighbours


def brute_force(pos, r, max_neig, inclusive=False):
    """Per-agent reference: candidates j != i, d != 0, within r, nearest first (stable)."""
    n = len(pos)
    out = []
    for i in range(n):
        d = np.linalg.norm(pos - pos[i], axis=1)
        ok = [
            j for j in range(n) if j != i and d[j] != 0 and (d[j] <= r if inclusive else d[j] < r)
        ]
        ok.sort(key=lambda j: (d[j], j))
        out.append(ok[:max_neig] if max_neig is not None else ok)
    return out


def as_lists(nbrs):
    return [list(row[:c]) for row, c in zip(nbrs.idx, nbrs.count, strict=True)]


def test_metric_and_topological_rules_on_a_line():
    pos = np.array([[0.0, 0, 0], [1, 0, 0], [3, 0, 0], [6, 0, 0], [6, 0, 0]])
    nbrs = select_neighbours(pos, 3.0, 2)
    # agent 0: 1 (1 m) and 2 (3 m, excluded by strict < r) -> [1]
    # agents 3 and 4 coincide and ignore each other; 2 sees 1 (2 m), 3 and 4 (3 m, excluded)
    # inclusive: agent 2 keeps 1, then the first of the 3 m ties by index (0)
    assert as_lists(nbrs) == [[1], [0, 2], [1], [], []]
    assert as_lists(select_neighbours(pos, 3.0, 2, inclusive=True)) == [
        [1, 2],
        [0, 2],
        [1, 0],
        [2],
        [2],
    ]
    assert nbrs.dist[0, 0] == 1.0 and np.isinf(nbrs.dist[0, 1])


@pytest.mark.parametrize("n", [1, 2, 30, DENSE_MAX_AGENTS + 50])
@pytest.mark.parametrize(("r", "nn"), [(150.0, 10), (8.0, 4), (None, 3), (20.0, None)])
def test_matches_brute_force(n, r, nn):
    rng = np.random.default_rng(n)
    pos = rng.uniform(0, 40, (n, 3))
    nbrs = select_neighbours(pos, r, nn)
    assert as_lists(nbrs) == brute_force(pos, np.inf if r is None else r, nn)


def test_tree_path_skips_coincident_agents():
    rng = np.random.default_rng(1)
    pos = rng.uniform(0, 50, (DENSE_MAX_AGENTS + 10, 3))
    pos[5] = pos[6] = pos[7]
    assert as_lists(select_neighbours(pos, 30.0, 5)) == brute_force(pos, 30.0, 5)


@pytest.mark.parametrize(("r", "nn"), [(150.0, 10), (6.0, 10), (None, 4)])
def test_candidate_reuse_is_exact_along_a_random_flight(r, nn):
    rng = np.random.default_rng(3)
    n = 300
    pos = rng.uniform(0, 60, (n, 3))
    finder = NeighbourFinder(r, nn, candidates=16)
    dt = 0.01
    for _ in range(120):
        vel = rng.normal(0, 4, (n, 3))
        got = finder(pos)
        want = select_neighbours(pos, r, nn)
        np.testing.assert_array_equal(got.count, want.count)
        assert [set(row) for row in got.idx] == [set(row) for row in want.idx]
        np.testing.assert_allclose(np.sort(got.dist, axis=1), want.dist, rtol=1e-12)
        new = pos + dt * (vel + [5.0, 0, 0])  # a common drift: relative motion matters
        finder.advance(pos, new)
        pos = new
    assert finder.rebuilds >= 2  # candidate lists were rebuilt along the way


def test_finder_on_small_swarms_uses_everyone():
    pos = np.random.default_rng(0).uniform(0, 10, (20, 3))
    finder = NeighbourFinder(150.0, 10)
    np.testing.assert_array_equal(finder(pos).idx, select_neighbours(pos, 150.0, 10).idx)
    assert finder.rebuilds == 1  # the one list of everyone


def test_finder_handles_coincident_agents_that_separate():
    pos = np.array([[0.0, 0, 0], [0, 0, 0], [5, 0, 0], [9, 0, 0]])
    finder = NeighbourFinder(150.0, 1, candidates=2)
    for step in range(5):
        got = finder(pos)
        want = select_neighbours(pos, 150.0, 1)
        assert [set(r) for r in got.idx] == [set(r) for r in want.idx], step
        new = pos.copy()
        new[1, 0] += 2.0  # agent 1 leaves agent 0
        finder.advance(pos, new)
        pos = new
