"""The BLAS-free floating point of platoon_smo.common.portable: a fixed order of IEEE operations, close to LAPACK's."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg

from platoon_smo.common.portable import exp, expm, mm, mv, zoh


def test_mm_is_the_sum_over_the_inner_index_in_increasing_order():
    """Each entry is ((a_i0 b_0j + a_i1 b_1j) + a_i2 b_2j) + ..., bit for bit (Python floats are IEEE doubles)."""
    rng = np.random.default_rng(3)
    A, B = rng.standard_normal((5, 7)), rng.standard_normal((7, 4))
    want = np.zeros((5, 4))
    for i in range(5):
        for j in range(4):
            acc = 0.0
            for k in range(7):
                acc = acc + float(A[i, k]) * float(B[k, j])
            want[i, j] = acc
    assert np.array_equal(mm(A, B), want)
    assert np.allclose(mm(A, B), A @ B, rtol=1e-14, atol=1e-14)


def test_mv_of_two_vectors_is_their_dot_product():
    rng = np.random.default_rng(4)
    a, b = rng.standard_normal(37), rng.standard_normal(37)
    assert mv(a, b).shape == ()
    assert abs(float(mv(a, b)) - float(a @ b)) <= 1e-13
    with pytest.raises(ValueError, match="do not align"):
        mv(a, b[:3])


def test_zoh_matches_scipy_and_is_exact_on_an_integrator_chain():
    A = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -2.5]])
    B = np.array([[0.0], [0.0], [2.5]])
    Ad, Bd = zoh(A, B, 0.1)
    M = np.zeros((4, 4))
    M[:3, :3], M[:3, 3:] = A, B
    E = scipy.linalg.expm(M * 0.1)
    assert np.allclose(Ad, E[:3, :3], rtol=0, atol=1e-15) and np.allclose(Bd, E[:3, 3:], rtol=0, atol=1e-15)
    Ad, Bd = zoh(np.zeros((2, 2)), np.eye(2), 0.25)  # integrators: Ad = I, Bd = dt I exactly
    assert np.array_equal(Ad, np.eye(2)) and np.array_equal(Bd, 0.25 * np.eye(2))
    assert np.array_equal(zoh(A, B, 0.1)[0], expm(np.block([[A, B], [np.zeros((1, 4))]]) * 0.1)[:3, :3])
    with pytest.raises(ValueError, match="do not align"):
        zoh(np.zeros((2, 2)), np.zeros((3, 1)), 0.1)


@pytest.mark.parametrize("x", [-40.0, -1.5, -1e-3, 0.0, 0.7, 3.0])
def test_exp_is_within_one_ulp_of_the_libm_and_keeps_the_shape(x):
    got = float(exp(x))
    assert abs(got - math.exp(x)) <= math.ulp(math.exp(x))
    assert exp(np.full((2, 3), x)).shape == (2, 3)
    assert np.all(exp(np.full((2, 3), x)) == got)
