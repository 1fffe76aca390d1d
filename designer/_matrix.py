"""One validator for matrix arguments, modelled on python-control's ``_ssmatrix``."""

from __future__ import annotations

import sympy as sp

from platoon_smo.common.errors import ModelError

__all__ = ["as_matrix"]


def as_matrix(name: str, value, rows: int | None = None, cols: int | None = None) -> sp.Matrix:
    """Return ``value`` as an immutable sympy Matrix, checking its shape.

    Raises
    ------
    ModelError
        ``"A must be (6, 6); got shape (5, 6)"`` style messages.
    """
    try:
        M = sp.ImmutableMatrix(value)
    except Exception as exc:  # sympy raises a zoo of types here
        raise ModelError(f"{name} must be a matrix; got {type(value).__name__}: {exc}") from exc
    want = (rows if rows is not None else M.rows, cols if cols is not None else M.cols)
    if M.shape != want:
        raise ModelError(f"{name} must be {want}; got shape {M.shape}")
    return M
