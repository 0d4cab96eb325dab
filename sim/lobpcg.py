"""Block LOBPCG for the smallest eigenpairs of a graph Laplacian, compiled (numba).

Knyazev's locally optimal block preconditioned conjugate gradient, as scipy's ``lobpcg`` runs
it for the smallest eigenvalues with the constraint x ⊥ 1 (``largest=False``, ``Y = ones``):
each iteration minimises the Rayleigh quotient over span(X, W, P) (X the current block, W the
preconditioned residuals of the unconverged columns, P the previous search directions), with
columns locked once their residual meets the tolerance. Written as one compiled loop: at 1000
nodes an iteration is a few sparse products and a 9 x 9 eigenproblem, and interpreted
overhead was most of scipy's 0.45 ms per iteration.

The preconditioner is two-level additive, T(r) = d ⊙ r + P_a C⁻¹ P_aᵀ r, with d the
``half_inv_degree`` weights, P_a the indicator of the aggregates ``agg`` and C = F Fᵀ the coarse
matrix given by its dense lower Cholesky factor F (see ``sim.metrics._lobpcg_lambda2``).
The result is checked by the caller (residual and gap of the returned vectors); this module
reports what it found and whether the residuals met the tolerance.
"""

from __future__ import annotations

import numba
import numpy as np
import numpy.typing as npt

Array = npt.NDArray[np.float64]


@numba.njit(cache=True)
def laplacian_lobpcg(
    indptr: npt.NDArray[np.int32],
    indices: npt.NDArray[np.int32],
    data: Array,
    start: Array,
    half_inv_degree: Array,
    agg: npt.NDArray[np.int64],
    coarse_factor: Array,
    tol: float,
    maxiter: int,
) -> tuple[Array, Array, int]:
    """The ``b`` smallest eigenpairs of the CSR matrix (indptr, indices, data) over x ⊥ 1.

    Args:
        indptr, indices, data: the (n, n) symmetric Laplacian in CSR form.
        start: (n, b) start block (any basis; it is projected and orthonormalised).
        half_inv_degree, agg, coarse_factor: the preconditioner (module docstring).
        tol: residual 2-norm below which a column is converged.
        maxiter: iterations at most.

    Returns:
        (values (b,) ascending, vectors (n, b) orthonormal, status): status is the number of
        iterations when every residual met ``tol``, -1 when ``maxiter`` ran out, -2 when the
        basis became numerically dependent (the caller should not trust the block).
    """
    n, b = start.shape
    x = start.copy()
    _project_out_mean(x)
    if not _orthonormalise(x, np.empty((n, 0))):
        return np.zeros(b), x, -2
    ax = _spmm(indptr, indices, data, x)
    values, rotation = _rayleigh_ritz(x, ax)
    x = x @ rotation
    ax = ax @ rotation
    p = np.zeros((n, b))
    ap = np.zeros((n, b))
    have_p = False
    active = np.ones(b, np.bool_)
    for iteration in range(maxiter):
        residual = ax - x * values
        for c in range(b):
            active[c] = active[c] and np.sqrt(np.sum(residual[:, c] ** 2)) > tol
        cols = np.flatnonzero(active)
        if cols.size == 0:
            return values, x, iteration
        w = _precondition(residual[:, cols], half_inv_degree, agg, coarse_factor)
        _project_out_mean(w)
        w -= x @ (x.T @ w)  # keep W orthogonal to X: a better conditioned Gram matrix
        if not _orthonormalise(w, np.empty((n, 0))):
            return values, x, -2
        aw = _spmm(indptr, indices, data, w)
        pa = np.ascontiguousarray(p[:, cols])
        apa = np.ascontiguousarray(ap[:, cols])
        use_p = have_p and _orthonormalise(pa, apa)
        if use_p:
            basis = np.hstack((x, w, pa))
            a_basis = np.hstack((ax, aw, apa))
        else:
            basis = np.hstack((x, w))
            a_basis = np.hstack((ax, aw))
        found, ritz, coeffs = _generalised_ritz(basis, a_basis)
        if not found and use_p:  # dependent directions: this iteration without P
            basis = np.hstack((x, w))
            a_basis = np.hstack((ax, aw))
            found, ritz, coeffs = _generalised_ritz(basis, a_basis)
        if not found:
            return values, x, -2
        values = ritz[:b].copy()
        c_x = np.ascontiguousarray(coeffs[:b, :b])
        c_rest = np.ascontiguousarray(coeffs[b:, :b])
        rest = np.ascontiguousarray(basis[:, b:])
        a_rest = np.ascontiguousarray(a_basis[:, b:])
        p = rest @ c_rest
        ap = a_rest @ c_rest
        have_p = True
        x = x @ c_x + p
        ax = ax @ c_x + ap
    return values, x, -1


@numba.njit(cache=True)
def _spmm(
    indptr: npt.NDArray[np.int32], indices: npt.NDArray[np.int32], data: Array, x: Array
) -> Array:
    """The CSR matrix times the (n, m) block ``x``."""
    n, m = x.shape
    out = np.zeros((n, m))
    for i in range(n):
        for k in range(indptr[i], indptr[i + 1]):
            j = indices[k]
            a = data[k]
            for c in range(m):
                out[i, c] += a * x[j, c]
    return out


@numba.njit(cache=True)
def _project_out_mean(x: Array) -> None:
    """Make every column of ``x`` orthogonal to the ones vector, in place."""
    n = x.shape[0]
    for c in range(x.shape[1]):
        x[:, c] -= np.sum(x[:, c]) / n


@numba.njit(cache=True)
def _precondition(
    r: Array, half_inv_degree: Array, agg: npt.NDArray[np.int64], factor: Array
) -> Array:
    """T(r) = d ⊙ r + P_a C⁻¹ P_aᵀ r for the (n, m) block ``r`` (module docstring)."""
    n, m = r.shape
    n_coarse = factor.shape[0]
    coarse = np.zeros((n_coarse, m))
    for i in range(n):
        for c in range(m):
            coarse[agg[i], c] += r[i, c]
    for c in range(m):  # F Fᵀ z = coarse: forward, then back substitution
        for i in range(n_coarse):
            s = coarse[i, c]
            for k in range(i):
                s -= factor[i, k] * coarse[k, c]
            coarse[i, c] = s / factor[i, i]
        for i in range(n_coarse - 1, -1, -1):
            s = coarse[i, c]
            for k in range(i + 1, n_coarse):
                s -= factor[k, i] * coarse[k, c]
            coarse[i, c] = s / factor[i, i]
    out = np.empty((n, m))
    for i in range(n):
        for c in range(m):
            out[i, c] = half_inv_degree[i] * r[i, c] + coarse[agg[i], c]
    return out


@numba.njit(cache=True)
def _cholesky(g: Array) -> tuple[bool, Array]:
    """(ok, lower factor) of the small symmetric matrix ``g``; ok False if not safely positive
    definite (a pivot at or below 1e-12 of the largest diagonal entry)."""
    m = g.shape[0]
    low = np.zeros((m, m))
    scale = 0.0
    for i in range(m):
        scale = max(scale, g[i, i])
    for j in range(m):
        s = g[j, j]
        for k in range(j):
            s -= low[j, k] ** 2
        if not s > 1e-12 * scale:
            return False, low
        low[j, j] = np.sqrt(s)
        for i in range(j + 1, m):
            s = g[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            low[i, j] = s / low[j, j]
    return True, low


@numba.njit(cache=True)
def _inverse_lower(low: Array) -> Array:
    """The inverse of the small lower-triangular matrix ``low``."""
    m = low.shape[0]
    inv = np.zeros((m, m))
    for c in range(m):
        for i in range(c, m):
            s = 1.0 if i == c else 0.0
            for k in range(c, i):
                s -= low[i, k] * inv[k, c]
            inv[i, c] = s / low[i, i]
    return inv


@numba.njit(cache=True)
def _orthonormalise(x: Array, ax: Array) -> bool:
    """Cholesky QR of the block ``x`` in place (and the same change of basis applied to ``ax``
    when it has columns); False if its columns are numerically dependent."""
    ok, low = _cholesky(x.T @ x)
    if not ok:
        return False
    inv_t = np.ascontiguousarray(_inverse_lower(low).T)
    x[:, :] = x @ inv_t
    if ax.shape[1] == x.shape[1]:
        ax[:, :] = ax @ inv_t
    return True


@numba.njit(cache=True)
def _rayleigh_ritz(x: Array, ax: Array) -> tuple[Array, Array]:
    """Ritz values (ascending) and rotation of the orthonormal block ``x``."""
    g = x.T @ ax
    values, vectors = np.linalg.eigh(0.5 * (g + g.T))
    return values, vectors


@numba.njit(cache=True)
def _generalised_ritz(basis: Array, a_basis: Array) -> tuple[bool, Array, Array]:
    """Ritz values (ascending) and coefficients over a basis that need not be orthonormal:
    G_A c = μ G_B c with G_A = Sᵀ A S, G_B = Sᵀ S; False if G_B is not safely positive."""
    g_a = basis.T @ a_basis
    g_a = 0.5 * (g_a + g_a.T)
    ok, low = _cholesky(basis.T @ basis)
    if not ok:
        return False, np.zeros(0), np.zeros((0, 0))
    inv = _inverse_lower(low)
    reduced = inv @ g_a @ inv.T
    values, vectors = np.linalg.eigh(0.5 * (reduced + reduced.T))
    return True, values, np.ascontiguousarray(inv.T) @ vectors
