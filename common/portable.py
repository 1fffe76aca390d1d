"""Floating point that gives the same bits on every CPU: for the constants that reach generated files.

LAPACK and BLAS (``np.linalg``, ``scipy.linalg``, the ``@`` operator) pick kernels per CPU (OpenBLAS
``DYNAMIC_ARCH``: FMA or not, other blockings and summation orders), and so do numpy's vectorised
transcendental functions; a constant computed with them moves in its last bits from one CPU to another.
Every quantity that is written into the deploy bundle is therefore computed here in one of two ways:

* exactly (sympy Rationals) and rounded to a double once (:func:`to_float`), where it is rational;
* where it is an irrational number of the exact design (a root of a characteristic polynomial, a square root
  of an orthonormal basis), in :data:`DPS`-digit arithmetic (sympy/mpmath) and rounded to a double once
  (:func:`to_float`);
* where it is a numerical bound (matrix exponentials on a grid, Riemann sums, sups), with IEEE-754
  additions, multiplications, divisions and comparisons only, in a fixed order (:func:`mm`, :func:`mv`,
  :func:`expm`).  Each of these is correctly rounded on every CPU, so the bits are the same everywhere;
  the value is an upper bound within about 1e-15 relative of the mathematical one.

None of these call BLAS or LAPACK.
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

__all__ = ["DPS", "mm", "mv", "expm", "zoh", "exp", "to_float", "rational", "rationals", "max_real_root"]

#: decimal digits of the high-precision evaluations (far beyond the 17 of a double: rounding once is exact
#: to within half an ulp, except for a value within 1e-40 of a rounding boundary)
DPS = 40


def mm(A, B) -> np.ndarray:
    """The matrix product A B (leading dimensions broadcast) with a fixed order of IEEE operations, no BLAS.

    >>> mm(np.array([[1.0, 2.0]]), np.array([[3.0], [4.0]])).tolist()
    [[11.0]]
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    k = A.shape[-1]
    if B.shape[-2] != k:
        raise ValueError(f"mm: shapes {A.shape} and {B.shape} do not align")
    shape = np.broadcast_shapes(A.shape[:-2], B.shape[:-2]) + (A.shape[-2], B.shape[-1])
    out = np.zeros(shape)
    term = np.empty(shape)
    for j in range(k):  # out += A[:, j] B[j, :], one rank-1 update at a time (in place: the same operations)
        np.multiply(A[..., :, j:j + 1], B[..., j:j + 1, :], out=term)
        out += term
    return out


def mv(A, x) -> np.ndarray:
    """A x for a vector x (A may carry leading dimensions; a vector A gives the dot product): the products
    summed along the row by numpy's pairwise summation, a fixed order of additions (no BLAS).

    >>> mv(np.array([[1.0, 2.0], [3.0, 4.0]]), np.array([1.0, -1.0])).tolist(), float(mv(np.ones(3), np.ones(3)))
    ([-1.0, -1.0], 3.0)
    """
    A = np.asarray(A, dtype=float)
    x = np.asarray(x, dtype=float)
    if A.shape[-1] != x.shape[0]:
        raise ValueError(f"mv: shapes {A.shape} and {x.shape} do not align")
    return np.ascontiguousarray(A * x).sum(axis=-1)


#: degree of the Taylor polynomial of :func:`expm` (after scaling to norm <= 1/2: truncation below 1e-23)
TAYLOR_DEGREE = 18


@lru_cache(maxsize=4096)
def _expm_cached(shape: tuple[int, int], data: bytes) -> bytes:
    A = np.frombuffer(data, dtype=float).reshape(shape)
    norm = float(np.abs(A).sum(axis=1).max())
    s = max(0, math.frexp(norm / 0.5)[1]) if norm > 0.5 else 0  # ||A / 2^s||_inf <= 1/2
    B = A / float(2 ** s)  # exact: a power of two
    eye = np.eye(shape[0])
    P = eye
    for k in range(TAYLOR_DEGREE, 0, -1):  # Horner: I + B/1 (I + B/2 (I + ...))
        P = eye + mm(B, P) / k
    for _ in range(s):
        P = mm(P, P)
    return P.tobytes()


def expm(A) -> np.ndarray:
    """e^A of a float matrix by scaling and squaring of a Taylor polynomial, in IEEE operations of a fixed order.

    The input is taken exactly as the doubles it holds; the result (relative accuracy about that of scipy's
    expm, 1e-15 times the squarings) is the same on every CPU.

    >>> round(float(expm(np.array([[1.0]]))[0, 0]), 14)   # e, within 2 ulp
    2.71828182845904
    """
    A = np.ascontiguousarray(A, dtype=float) + 0.0  # -0.0 -> 0.0: one cache entry per value
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"expm needs a square matrix; got shape {A.shape}")
    if A.size == 0:
        return np.zeros(A.shape)
    if not np.all(np.isfinite(A)):
        raise ValueError("expm needs a finite matrix")
    return np.frombuffer(_expm_cached(A.shape, A.tobytes()), dtype=float).reshape(A.shape).copy()


def zoh(A, B, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The zero-order-hold discretisation (Ad, Bd) of dx/dt = A x + B u at step ``dt``, from
    :func:`expm` of the augmented matrix: e^{[[A, B], [0, 0]] dt} = [[Ad, Bd], [0, I]] (Van Loan).

    >>> Ad, Bd = zoh(np.array([[0.0]]), np.array([[1.0]]), 0.5)   # integrator: Ad = 1, Bd = dt
    >>> float(Ad[0, 0]), float(Bd[0, 0])
    (1.0, 0.5)
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float)
    n, m = B.shape
    if A.shape != (n, n):
        raise ValueError(f"zoh: shapes {A.shape} and {B.shape} do not align")
    M = np.zeros((n + m, n + m))
    M[:n, :n] = A
    M[:n, n:] = B
    E = expm(M * float(dt))
    return E[:n, :n].copy(), E[:n, n:].copy()


def exp(x) -> np.ndarray:
    """e^x of every entry of a float array (or a number), evaluated at :data:`DPS` digits by mpmath and rounded
    once: the same bits on every CPU, where numpy's and the libm's exp pick an implementation per CPU.

    >>> exp(np.array([0.0, 1.0])).tolist()
    [1.0, 2.718281828459045]
    """
    import mpmath

    a = np.asarray(x, dtype=float)
    with mpmath.workdps(DPS):
        vals = [float(mpmath.exp(mpmath.mpf(float(v)))) for v in a.reshape(-1)]
    return np.array(vals, dtype=float).reshape(a.shape)


def to_float(M) -> np.ndarray:
    """An exact sympy matrix (or a list of exact numbers) as doubles, each entry rounded once.

    Rationals are rounded directly; other exact numbers (sqrt(2), roots of polynomials) are evaluated at
    :data:`DPS` digits first.

    >>> import sympy as sp
    >>> to_float(sp.Matrix([[sp.Rational(1, 3), sp.sqrt(2)]])).tolist()
    [[0.3333333333333333, 1.4142135623730951]]
    """
    import sympy as sp

    def one(x):
        x = sp.sympify(x)
        if x.is_Rational:
            return float(x)
        v = sp.N(x, DPS)
        if not v.is_real:
            re, im = v.as_real_imag()
            if abs(im) > 0:
                raise ValueError(f"to_float: {x} is not real")
            v = re
        return float(v)

    if isinstance(M, sp.MatrixBase):
        return np.array([[one(M[i, j]) for j in range(M.cols)] for i in range(M.rows)], dtype=float).reshape(M.shape)
    return np.array([one(x) for x in M], dtype=float)


def rational(x):
    """A parameter value as an exact Rational: the decimal a person wrote (its shortest repr), not its binary.

    >>> rational(0.05)
    1/20
    """
    import sympy as sp

    return sp.Rational(repr(float(x)))


def rationals(a) -> list:
    """:func:`rational` of every entry of a vector."""
    return [rational(v) for v in np.asarray(a, dtype=float).reshape(-1)]


def max_real_root(poly) -> float:
    """The largest real part of the roots of a polynomial with rational coefficients (a sympy Poly), from
    :data:`DPS`-digit roots of its irreducible factors (square-free, so the root finder converges), as a double.

    >>> import sympy as sp
    >>> x = sp.Symbol("x")
    >>> max_real_root(sp.Poly((x + 1) ** 2 * (x ** 2 + 2 * x + 5), x))
    -1.0
    """
    import sympy as sp

    _, factors = poly.factor_list()
    best = None
    for f, _k in factors:
        if f.degree() <= 0:
            continue
        top = max(sp.re(r) for r in f.nroots(n=DPS, maxsteps=500))
        best = top if best is None or top > best else best
    if best is None:
        raise ValueError(f"max_real_root: {poly} has no roots")
    return float(best)
