"""The LU path of λ2: shift-invert Lanczos on a sparse LU factorisation.

Lanczos runs on the ones-deflated operator P (L + εI)⁻¹ P (P = I − 11ᵀ/N, ε =
``LAMBDA2_SHIFT``), whose largest eigenvalue is 1/(λ2 + ε); L + εI is factorised once by
sparse LU. λ2 is then the Rayleigh quotient of the converged vector, which keeps its relative
accuracy when λ2 ≪ ε would not. Most of the time goes into the factorisation.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
import numpy.typing as npt
import scipy.sparse as sp
from scipy.sparse.linalg import LinearOperator, eigsh, splu

FloatArray = npt.NDArray[np.float64]


class FiedlerStart(Protocol):
    """Where ``lu_lambda2`` finds and leaves its start vector
    (``sim.connectivity.Lambda2Cache`` is one)."""

    fiedler: FloatArray | None


LAMBDA2_SHIFT = 1e-8
"""Shift ε of the sparse solver [Laplacian units]: it factorises L + εI, positive definite."""

LAMBDA2_TOL = 1e-10
"""Relative residual tolerance of the sparse Lanczos iteration (λ2 then agrees with the dense
solver to about 1e-12 relative)."""

LAMBDA2_NCV = 8
"""Lanczos basis size of the sparse solver."""


def lu_lambda2(graph: sp.csr_array, degree: FloatArray, cache: FiedlerStart | None) -> float:
    """λ2 of a connected graph (``degree`` its node degrees) by shift-invert Lanczos, from the
    Fiedler vector of ``cache`` when it has one (updated in place)."""
    n = graph.shape[0]
    shifted = (sp.diags_array(degree + LAMBDA2_SHIFT) - graph).tocsc()
    lu = splu(shifted, permc_spec="MMD_AT_PLUS_A", options={"SymmetricMode": True})

    def apply(x: FloatArray) -> FloatArray:
        y = lu.solve(x.ravel() - x.mean())
        return y - y.mean()

    operator = LinearOperator((n, n), matvec=apply, dtype=np.float64)
    if cache is not None and cache.fiedler is not None and cache.fiedler.shape == (n,):
        start = cache.fiedler
    else:
        start = np.random.default_rng(0).standard_normal(n)
    _, vecs = eigsh(operator, k=1, which="LA", v0=start, ncv=LAMBDA2_NCV, tol=LAMBDA2_TOL)
    vec = vecs[:, 0] - vecs[:, 0].mean()
    vec /= np.linalg.norm(vec)
    if cache is not None:
        cache.fiedler = vec
    return float(vec @ (shifted @ vec) - LAMBDA2_SHIFT)
