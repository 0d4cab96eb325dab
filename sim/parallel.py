"""Threads of the compiled swarm kernels.

The per-agent kernels (both laws, the neighbour finder's row update and its grid search, the
quadcopter swarm's step) share the agents out among numba's threads: ``prange`` over agents,
or over at most ``CHUNKS`` contiguous chunks where a loop needs scratch arrays (one set per
chunk). Agents are independent in these loops (each writes only its own rows), so results are
bit-identical for any number of threads.

Threads: ``NUMBA_NUM_THREADS`` (default: every core) or :func:`set_threads`, which applies to
the calling thread only (numba's setting is per thread). They need a thread-safe numba
threading layer, OpenMP (Debian's ``libgomp1``) or TBB; without one ``PARALLEL`` is False and
the kernels run serially, rather than on numba's workqueue layer, which aborts when two
threads launch kernels at once (a live session and a REST run in one server).

BLAS: OpenBLAS's threads keep spinning for a while after each call and then fight the
kernels' threads for the cores (at 128 agents, a dense λ2 each simulated second made every
step four times slower on 2 cores). The metrics therefore call BLAS inside
:func:`one_blas_thread`.
"""

from __future__ import annotations

import importlib
from contextlib import AbstractContextManager

import numba
from threadpoolctl import ThreadpoolController

CHUNKS = 16
"""Most chunks of one parallel loop (more than threads, so that uneven rows balance out)."""

MIN_CHUNK = 64
"""Fewest agents per chunk (smaller loops run as one chunk)."""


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


def set_threads(n: int) -> int:
    """Run this thread's kernels on ``n`` threads (1 to the cores numba saw); returns the
    number now in use (1 without a thread-safe layer)."""
    if n < 1:
        raise ValueError(f"threads: must be >= 1, got {n}")
    if not PARALLEL:
        return 1
    numba.set_num_threads(min(n, numba.config.NUMBA_NUM_THREADS))
    return numba.get_num_threads()


def threads() -> int:
    """The threads this thread's kernels use."""
    return numba.get_num_threads() if PARALLEL else 1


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
