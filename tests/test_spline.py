"""Natural cubic spline matrices against scipy's CubicSpline(bc_type='natural')."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.interpolate import CubicSpline

from ecu.planning.spline import (
    derivative_systems,
    natural_spline_matrices,
    second_derivative_bands,
    second_derivative_system,
)

# knot count and spacing (the uneven-knot test scales its random intervals by it)
KNOTS = {"data": st.data(), "n": st.integers(3, 60), "spacing": st.floats(0.05, 20.0)}


@settings(max_examples=60, deadline=None)
@given(**KNOTS)
def test_matches_scipy_natural_spline(data, n, spacing):
    y = data.draw(arrays(float, n, elements=st.floats(-100, 100)))
    s = np.arange(n) * spacing
    ref = CubicSpline(s, y, bc_type="natural")
    mats = natural_spline_matrices(n, spacing)
    scale = 1.0 + np.max(np.abs(y))
    np.testing.assert_allclose(mats.G @ y, ref(s, 1), atol=1e-9 * scale / spacing)
    np.testing.assert_allclose(mats.H @ y, ref(s, 2), atol=1e-9 * scale / spacing**2)


def test_paper_parametrisation_and_eq_a12():
    """spacing 1 = derivatives w.r.t. t in [0, 1]; rows of H equal 6 J y - 2 P D (eq. A12)."""
    n = 12
    rng = np.random.default_rng(3)
    y = rng.normal(size=n)
    mats = natural_spline_matrices(n)
    D = mats.G @ y
    paper_rows = 6.0 * (y[1:] - y[:-1]) - 2.0 * (2.0 * D[:-1] + D[1:])
    np.testing.assert_allclose(mats.H[:-1] @ y, paper_rows, atol=1e-12)
    assert abs((mats.H @ y)[0]) < 1e-12 and abs((mats.H @ y)[-1]) < 1e-12  # natural ends
    # spacing scales derivatives by 1/Δs and 1/Δs²
    m2 = natural_spline_matrices(n, 2.5)
    np.testing.assert_allclose(m2.G, mats.G / 2.5, atol=1e-12)
    np.testing.assert_allclose(m2.H, mats.H / 2.5**2, atol=1e-12)


def test_exact_for_polynomials_it_can_represent():
    """A straight line is reproduced exactly (natural BC is consistent with y'' = 0)."""
    n, h = 30, 0.7
    s = np.arange(n) * h
    y = 3.0 - 0.4 * s
    mats = natural_spline_matrices(n, h)
    np.testing.assert_allclose(mats.G @ y, -0.4, atol=1e-12)
    np.testing.assert_allclose(mats.H @ y, 0.0, atol=1e-12)


def test_sparse_systems_define_the_dense_matrices():
    n, h = 25, 1.5
    sysm = derivative_systems(n, h)
    mats = natural_spline_matrices(n, h)
    for m in (sysm.M, sysm.N1, sysm.T, sysm.R):
        assert m.shape == (n, n) and m.nnz <= 3 * n
    np.testing.assert_allclose(sysm.M @ mats.G, sysm.N1.toarray(), atol=1e-12)
    np.testing.assert_allclose(sysm.T @ mats.H, sysm.R.toarray(), atol=1e-10)


def test_cached_and_read_only():
    a = natural_spline_matrices(40, 1.0)
    assert a is natural_spline_matrices(40, 1.0)
    with pytest.raises(ValueError):
        a.H[0, 0] = 1.0


@pytest.mark.parametrize(("n", "h"), [(2, 1.0), (10, 0.0), (10, -1.0), (10, float("nan"))])
def test_bad_arguments(n, h):
    with pytest.raises(ValueError):
        natural_spline_matrices(n, h)


@settings(max_examples=60, deadline=None)
@given(**KNOTS)
def test_uneven_knots_match_scipy_natural_spline(data, n, spacing):
    """T m = R y on uneven knots gives scipy's natural-spline second derivatives."""
    h = spacing * data.draw(arrays(float, n - 1, elements=st.floats(0.2, 5.0)))
    y = data.draw(arrays(float, n, elements=st.floats(-100, 100)))
    s = np.concatenate(([0.0], np.cumsum(h)))
    T, R = second_derivative_system(h)
    m = np.linalg.solve(T.toarray(), R @ y)
    ref = CubicSpline(s, y, bc_type="natural")(s, 2)
    tol = 1e-8 * (1.0 + np.max(np.abs(y))) / np.min(h) ** 2
    np.testing.assert_allclose(m, ref, atol=tol)


def test_uneven_system_reduces_to_the_uniform_one_with_a_fixed_pattern():
    n, h = 17, 0.75
    T, R = second_derivative_system(np.full(n - 1, h))
    # eq. A12's rows written out: natural ends m_0 = m_n = 0, interior [1 4 1] and 6/h² [1 -2 1]
    T_a12, R_a12 = np.zeros((n, n)), np.zeros((n, n))
    T_a12[0, 0] = T_a12[-1, -1] = 1.0
    for i in range(1, n - 1):
        T_a12[i, i - 1 : i + 2] = (1.0, 4.0, 1.0)
        R_a12[i, i - 1 : i + 2] = np.array([1.0, -2.0, 1.0]) * 6.0 / h**2
    np.testing.assert_allclose(T.toarray(), T_a12, rtol=0, atol=1e-12)
    np.testing.assert_allclose(R.toarray(), R_a12, rtol=0, atol=1e-12)
    sysm = derivative_systems(n, h)
    assert abs(T - sysm.T).max() == 0.0 and abs(R - sysm.R).max() == 0.0
    T2, R2 = second_derivative_system(np.random.default_rng(0).uniform(0.1, 3.0, n - 1))
    for a, b in ((T, T2), (R, R2)):  # same sparsity pattern: values can be swapped in place
        assert np.array_equal(a.indptr, b.indptr) and np.array_equal(a.indices, b.indices)
    t, r = second_derivative_bands(np.full(n - 1, h))
    assert t.shape == r.shape == (3, n) and t[0, -1] == t[2, -1] == 0.0


@pytest.mark.parametrize("h", [[1.0], [1.0, 0.0], [1.0, -1.0], [1.0, float("inf")]])
def test_uneven_bad_intervals(h):
    with pytest.raises(ValueError):
        second_derivative_bands(np.asarray(h))
