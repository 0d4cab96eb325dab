"""The LOBPCG path of λ2: preconditioned, warm-started block LOBPCG on the Laplacian."""

from __future__ import annotations

from typing import Protocol

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp

from sim.connectivity.aggregation import aggregates, coarse_matrix, laplacian_csr
from sim.connectivity.lobpcg import laplacian_lobpcg

FloatArray = npt.NDArray[np.float64]


class BlockStart(Protocol):
    """Where ``lobpcg_lambda2`` finds and leaves its start block and the Fiedler vector
    (``sim.connectivity.Lambda2Cache`` is one)."""

    fiedler: FloatArray | None
    block: FloatArray | None


LOBPCG_BLOCK = 3
"""Block size of LOBPCG: λ2 and the next two, so that nearly equal λ2, λ3 converge together."""

LOBPCG_TOL = 1e-7
"""Residual tolerance of LOBPCG relative to the largest degree (the scale of ‖L‖)."""

LOBPCG_MAXITER = 200
"""Iterations of LOBPCG before falling back to the LU path."""

LOBPCG_ROUNDS = 3
"""Solves of LOBPCG (each from the last block, 10 times tighter) before the LU path."""

LOBPCG_SMOOTHING = 0.8
"""Damping ω of the Jacobi sweeps of the LOBPCG preconditioner (weights ω/degree; below 1, so
that each sweep contracts every non-constant vector: the eigenvalues of D⁻¹L lie in [0, 2))."""

LOBPCG_COARSE_MAX = 3000
"""Largest coarse space of the LOBPCG preconditioner (factorised dense; beyond: the LU path)."""

LOBPCG_ACCURACY = 1e-7
"""Accepted a-posteriori estimate of the relative error of λ2 from LOBPCG (else the LU path).
Measured errors are far smaller (about 1e-12 relative at N = 10 000)."""


def lobpcg_lambda2(
    graph: sp.csr_array, degree: FloatArray, cache: BlockStart | None
) -> float | None:
    """λ2 of a connected graph by LOBPCG, or None when it cannot vouch for the result.

    LOBPCG minimises the Rayleigh quotient of L over blocks of ``LOBPCG_BLOCK`` vectors kept
    orthogonal to the ones vector (the eigenvector of λ1 = 0), so its smallest Ritz value ρ is
    an upper bound of λ2 that converges to it. The preconditioner only changes the speed, not
    the limit: a symmetric two-level cycle (a Jacobi sweep of weights ``LOBPCG_SMOOTHING`` /
    degree, the coarse correction P (Pᵀ (L + σI) P)⁻¹ Pᵀ of the residual, a second sweep; see
    :mod:`sim.connectivity.lobpcg`), with P the indicator of aggregates (each node with its
    unaggregated nodes up to two hops away, in index order) and σ = 1e-3 × mean degree (the
    small coarse matrix is factorised by dense Cholesky, up to ``LOBPCG_COARSE_MAX``
    aggregates); the coarse space holds the smooth vectors, among them the Fiedler vector. The
    start block is the previous block from ``cache`` (else its Fiedler vector and fixed
    pseudo-random vectors), so results are reproducible.

    Accepted when the residual r = Lx - ρx of the unit vector x meets ``LOBPCG_TOL`` and the
    estimate ‖r‖²/gap of ρ - λ2 is below ``LOBPCG_ACCURACY`` relative, with gap = the next
    Ritz value minus ρ (an upper bound of λ3 - λ2 while converging; the estimate is the usual
    quadratic error of a Rayleigh quotient, pessimistic by orders of magnitude in practice);
    otherwise it is solved again from its last block with a 10 times tighter tolerance, up to
    ``LOBPCG_ROUNDS`` times, and then (nearly equal λ2, λ3 make the gap tiny) the caller
    uses the LU path.
    ρ is returned as the Rayleigh quotient of x, like the LU path.
    """
    n = graph.shape[0]
    indices = graph.indices.astype(np.int64)
    lap_ptr, lap_idx, lap_data = laplacian_csr(
        graph.indptr.astype(np.int64), indices, graph.data, degree
    )
    lap = sp.csr_array((lap_data, lap_idx, lap_ptr), shape=(n, n))
    agg = aggregates(graph.indptr, indices, n)
    n_coarse = int(agg.max()) + 1
    if n_coarse < LOBPCG_BLOCK + 2 or n_coarse > min(n // 4, LOBPCG_COARSE_MAX):
        return None
    sigma = 1e-3 * float(degree.mean())
    coarse = coarse_matrix(lap_ptr, lap_idx, lap_data, agg, n_coarse)  # Pᵀ L P
    coarse[np.diag_indices(n_coarse)] += sigma * np.bincount(agg, minlength=n_coarse)
    try:
        factor = np.linalg.cholesky(coarse)
    except np.linalg.LinAlgError:
        return None
    smoother = LOBPCG_SMOOTHING / degree
    start = np.random.default_rng(0).standard_normal((n, LOBPCG_BLOCK))
    if cache is not None and cache.block is not None and cache.block.shape == start.shape:
        start = cache.block.copy()
    elif cache is not None and cache.fiedler is not None and cache.fiedler.shape == (n,):
        start[:, 0] = cache.fiedler
    tol = LOBPCG_TOL * float(degree.max())
    csr = (lap.indptr.astype(np.int32), lap.indices.astype(np.int32), lap.data)
    for _ in range(LOBPCG_ROUNDS):  # later rounds: tighter, from the last block
        ritz, vecs, status = laplacian_lobpcg(
            *csr, start, smoother, agg, factor, tol, LOBPCG_MAXITER
        )
        if status == -2:
            return None
        order = np.argsort(ritz)
        start = vecs[:, order]
        vec = vecs[:, order[0]] - vecs[:, order[0]].mean()
        norm = np.linalg.norm(vec)
        if not norm > 0:
            return None
        vec /= norm
        lap_vec = lap @ vec
        rho = float(vec @ lap_vec)
        residual = float(np.linalg.norm(lap_vec - rho * vec))
        gap = float(ritz[order[1]] - rho)
        if not (rho > 0 and residual <= tol and gap > 0):
            return None
        if residual**2 / gap <= LOBPCG_ACCURACY * rho:
            if cache is not None:
                cache.fiedler = vec
                cache.block = start
            return rho
        tol = min(tol, residual) / 10.0
    return None
