"""The checks every array passes before Embree sees it, and the row-wise arithmetic they share.

embreex does not check its inputs (short arrays crash the process; NaN origins, zero directions
and out-of-range indices come back "clear" without a word: :mod:`cvcts_eval.reference.embree`),
so every array handed to the reference is read here as float64, checked for shape and finite
values, and only then cast to float32. Each refusal is one :class:`ArrayValidationError` with
source ``<embree>`` and the argument's name as its key.
"""

from __future__ import annotations

import numpy as np

from ..errors import ArrayValidationError

__all__ = ["SOURCE", "invalid", "as_float64", "as_rows_of_three", "first_bad_row",
           "finite_rows", "max_abs_rows", "row_norms", "unit_directions", "to_float32"]

#: The source every validation error of the reference names.
SOURCE = "<embree>"


def invalid(key: str, reason: str) -> ArrayValidationError:
    """The error for argument ``key`` of the reference, for ``reason``."""
    return ArrayValidationError(SOURCE, key, reason)


def as_float64(a, key: str) -> np.ndarray:
    """``a`` as a float64 array (real, integer or bool input; anything else is refused)."""
    try:
        out = np.asarray(a)
    except Exception as exc:  # ragged lists and the like
        raise invalid(key, f"cannot be read as an array: {exc}") from None
    if out.dtype == object or not (np.issubdtype(out.dtype, np.floating)
                                   or np.issubdtype(out.dtype, np.integer)
                                   or out.dtype == np.bool_):
        raise invalid(key, f"expected a numeric array, got dtype {out.dtype}")
    return out.astype(np.float64, copy=False)


def as_rows_of_three(a, key: str) -> np.ndarray:
    """``a`` as an (n, 3) float64 array (points or directions, one a row)."""
    out = as_float64(a, key)
    if out.ndim != 2 or out.shape[1] != 3:
        raise invalid(key, f"expected shape (n, 3), got {out.shape}")
    return out


def first_bad_row(mask: np.ndarray) -> int:
    """The index of the first row of ``mask`` with any True in it."""
    return int(np.argmax(mask.reshape(len(mask), -1).any(axis=1)))


def finite_rows(a: np.ndarray) -> np.ndarray:
    """(n,) bool: rows of (n, 3) ``a`` with all three finite (column-wise: fast for short rows)."""
    return np.isfinite(a[:, 0]) & np.isfinite(a[:, 1]) & np.isfinite(a[:, 2])


def max_abs_rows(a: np.ndarray) -> np.ndarray:
    """(n,): the largest absolute component of each row of (n, 3) ``a``."""
    return np.maximum(np.maximum(np.abs(a[:, 0]), np.abs(a[:, 1])), np.abs(a[:, 2]))


def row_norms(a: np.ndarray) -> np.ndarray:
    """(n,): the Euclidean length of each row of (n, 3) ``a``."""
    return np.sqrt(a[:, 0] * a[:, 0] + a[:, 1] * a[:, 1] + a[:, 2] * a[:, 2])


def unit_directions(d: np.ndarray, key: str) -> np.ndarray:
    """Normalise (n, 3) float64 directions, refusing non-finite and zero ones."""
    bad = ~finite_rows(d)
    if bad.any():
        raise invalid(key, f"{int(bad.sum())} directions are not finite (first: row "
                           f"{first_bad_row(bad)})")
    scale = max_abs_rows(d)  # scale first: no overflow for huge components
    zero = scale == 0.0
    if zero.any():
        raise invalid(key, f"{int(zero.sum())} directions are zero (first: row "
                           f"{first_bad_row(zero)})")
    d = d / scale[:, None]
    return d / row_norms(d)[:, None]


def to_float32(a: np.ndarray, key: str) -> np.ndarray:
    """A float32 C-contiguous copy of recentred ``a``, refused where it overflows float32."""
    with np.errstate(over="ignore"):
        out = np.ascontiguousarray(a, dtype=np.float32)
    if not np.isfinite(out).all():
        raise invalid(key, "overflows float32 after recentring (coordinates beyond ~3.4e38)")
    return out
