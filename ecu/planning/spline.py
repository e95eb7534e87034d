"""Natural cubic spline derivative matrices (paper Appendix 1, eqs. A1-A13).

For knots y_0..y_n on a uniform grid, the natural cubic spline (zero second derivative at both
ends, eq. A9) has first derivatives D = G y (eq. A11) and second derivatives at the knots
m = H y (eq. A12). With ``spacing_m`` = 1 the derivatives are with respect to the per-interval
parameter t ∈ [0, 1] exactly as in the paper; with spacing Δs they are with respect to s
(d/ds = (1/Δs) d/dt).

G and H are dense (the inverse of a tridiagonal matrix is dense), so optimisation problems
should not use them as such: :func:`derivative_systems` gives the sparse tridiagonal relations
M D = 3 N y and T m = R y that define them, so that D and m can be kept as auxiliary QP
variables with constant sparse equality constraints (what the planners do). Both forms are
exact; the dense ones are cached per (n, spacing) and returned read-only.

On knots that are not evenly spaced (a planned path's arc lengths), the same second-derivative
relation holds row by row with the local intervals: :func:`second_derivative_system` gives it,
scaled so that it equals :func:`derivative_systems`' T and R when the intervals are equal.

Note on eq. A12: the paper evaluates Y_i''(0) for the n intervals; here H has one row per knot
(n + 1 rows), whose first and last rows are zero by the natural boundary condition. Row i < n
equals the paper's row i.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.sparse as sp

__all__ = [
    "SplineMatrices",
    "SplineSystems",
    "derivative_systems",
    "natural_spline_matrices",
    "second_derivative_bands",
    "second_derivative_system",
    "tridiagonal",
]


@dataclass(frozen=True)
class SplineMatrices:
    """Dense G (first derivative) and H (second derivative) at the n + 1 knots."""

    G: np.ndarray
    H: np.ndarray
    spacing_m: float


@dataclass(frozen=True)
class SplineSystems:
    """Sparse tridiagonal systems M D = N1 y (first derivative) and T m = R y (second).

    ``N1`` already contains the factor 3/Δs of eq. A10, ``R`` the factor 6/Δs², so
    G = M⁻¹ N1 and H = T⁻¹ R.
    """

    M: sp.csc_matrix
    N1: sp.csc_matrix
    T: sp.csc_matrix
    R: sp.csc_matrix


def _check(n_points: int, spacing_m: float) -> None:
    if int(n_points) != n_points or n_points < 3:
        raise ValueError(f"a natural spline needs at least 3 knots, got {n_points!r}")
    if not (np.isfinite(spacing_m) and spacing_m > 0):
        raise ValueError(f"knot spacing must be finite and > 0, got {spacing_m!r}")


def derivative_systems(n_points: int, spacing_m: float = 1.0) -> SplineSystems:
    """Tridiagonal systems of eqs. A10 and A12 for ``n_points`` = n + 1 uniform knots."""
    _check(n_points, spacing_m)
    k = int(n_points)
    h = float(spacing_m)
    # eq. A10: rows [2 1], [1 4 1] ..., [1 2];  right side 3 (y1-y0), 3 (y_{i+1} - y_{i-1}), ...
    main = np.full(k, 4.0)
    main[[0, -1]] = 2.0
    # scipy-stubs: a list of 1-D arrays (the diagonals) is valid input but matches no overload
    M = sp.diags([np.ones(k - 1), main, np.ones(k - 1)], [-1, 0, 1], format="csc")  # type: ignore[call-overload]
    sub = -np.ones(k - 1)
    sup = np.ones(k - 1)
    diag = np.zeros(k)
    diag[0], diag[-1] = -1.0, 1.0
    N1 = sp.diags([sub, diag, sup], [-1, 0, 1], format="csc") * (3.0 / h)  # type: ignore[call-overload]
    # second derivatives (eq. A12 with the natural ends m_0 = m_n = 0 of A9): the uneven-knot
    # relation with equal intervals, the same rows
    T, R = second_derivative_system(np.full(k - 1, h))
    for m in (M, N1):
        m.eliminate_zeros()
    return SplineSystems(M=M, N1=N1, T=T, R=R)


@lru_cache(maxsize=32)
def _dense(n_points: int, spacing_m: float) -> SplineMatrices:
    sysm = derivative_systems(n_points, spacing_m)
    G = np.linalg.solve(sysm.M.toarray(), sysm.N1.toarray())  # eq. A11: G = 3 M⁻¹ N
    H = np.linalg.solve(sysm.T.toarray(), sysm.R.toarray())  # eq. A12: H = 6 (J - P M⁻¹ N)
    G.setflags(write=False)
    H.setflags(write=False)
    return SplineMatrices(G=G, H=H, spacing_m=spacing_m)


def natural_spline_matrices(n_points: int, spacing_m: float = 1.0) -> SplineMatrices:
    """Dense G and H (eq. A13) for ``n_points`` uniform knots ``spacing_m`` apart (cached)."""
    _check(n_points, spacing_m)
    return _dense(int(n_points), float(spacing_m))


def second_derivative_bands(intervals_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bands of T m = R y for the natural spline on knots ``intervals_m`` apart (n + 1 knots).

    Interior row i of the textbook relation, h_{i-1} m_{i-1} + 2 (h_{i-1} + h_i) m_i +
    h_i m_{i+1} = 6 ((y_{i+1} - y_i) / h_i - (y_i - y_{i-1}) / h_{i-1}), divided by the mean
    interval (h_{i-1} + h_i) / 2 so that equal intervals Δs give eq. A12's rows [1 4 1] and
    6 / Δs² [1 -2 1]; the end rows are m_0 = m_n = 0 (eq. A9). Returns ``(t, r)``, each of
    shape (3, n + 1): lower, main and upper band in ``scipy.sparse.diags`` order (the lower
    band's element j is entry (j + 1, j), the upper band's is (j, j + 1); the last element of
    each off-diagonal band is padding, always 0).
    """
    h = np.asarray(intervals_m, dtype=float)
    if h.ndim != 1 or h.size < 2:
        raise ValueError(f"a natural spline needs at least 3 knots, got {h.size + 1}")
    if not (np.all(np.isfinite(h)) and np.all(h > 0)):
        raise ValueError("knot intervals must be finite and > 0")
    k = h.size + 1
    lo_h, up_h = h[:-1], h[1:]  # h_{i-1}, h_i for the interior rows i = 1 .. n - 1
    mean = 0.5 * (lo_h + up_h)
    t = np.zeros((3, k))
    r = np.zeros((3, k))
    t[1, [0, -1]] = 1.0
    t[1, 1:-1] = 4.0
    t[0, : k - 2] = lo_h / mean  # entry (i, i - 1) sits at lower-band index i - 1
    t[2, 1 : k - 1] = up_h / mean  # entry (i, i + 1) sits at upper-band index i
    r[0, : k - 2] = 6.0 / (mean * lo_h)
    r[1, 1:-1] = -6.0 / mean * (1.0 / lo_h + 1.0 / up_h)
    r[2, 1 : k - 1] = 6.0 / (mean * up_h)
    return t, r


def second_derivative_system(intervals_m: np.ndarray) -> tuple[sp.csc_matrix, sp.csc_matrix]:
    """Sparse (T, R) of :func:`second_derivative_bands`; m = T⁻¹ R y is y'' at the knots.

    The sparsity pattern depends only on the knot count (interior rows tridiagonal, T's end
    rows the identity, R's end rows empty), so a solver set up with one set of intervals can
    take another's values in place.
    """
    t, r = second_derivative_bands(intervals_m)
    return tridiagonal(t), tridiagonal(r)


def tridiagonal(bands: np.ndarray) -> sp.csc_matrix:
    """CSC matrix (sorted, structural zeros dropped) from (3, n) bands in diags' layout."""
    n = bands.shape[1]
    m = sp.diags([bands[0, :-1], bands[1], bands[2, :-1]], [-1, 0, 1], shape=(n, n), format="csc")
    m.eliminate_zeros()
    m.sort_indices()
    return m
