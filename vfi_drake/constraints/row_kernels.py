"""Compiled loops (numba, ``@njit(cache=True)``) of :func:`~vfi_drake.constraints.base.assemble_rows`
for a :class:`~vfi_drake.constraints.base.RowSpec`'s rows: ``A = σ J`` and the rows' measures
(``D``, ``√max(D, 0)`` or ``arccos(clip(1 − D/2, −1, 1))`` per ``measure_kind``), each the numpy
expression's IEEE operations element by element in its order (no fused multiply-adds: numba does
not contract without ``fastmath``). The arccos itself stays numpy's (its SIMD arccos and libm's
``acos`` differ in the last bit): :func:`signed_rows` gives its clipped arguments, one
``np.arccos`` call takes them, :func:`fill_measures` puts them in place.
``tests/test_row_kernels.py`` checks both against the numpy expressions bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: ``RowSpec.measure_kind`` codes (base.MEASURE_*), repeated here for the kernels.
_SQRT, _ANGLE = 1, 2


@njit(cache=True)
def _minimum(x, y):
    # np.minimum: NaN if either is NaN, else the smaller; on ties (0.0 and −0.0) the second,
    # as numpy's SIMD loops give (step_kernels checks the same rule).
    if x != x:
        return x
    if y != y:
        return y
    return x if x < y else y


@njit(cache=True)
def _maximum(x, y):
    if x != x:
        return x
    if y != y:
        return y
    return x if x > y else y


@njit(cache=True)
def signed_rows(sign, J, D, kinds, n_angle):
    """``(sign[:, None] * J, x)``: the rows' matrix (C order) and, for the angle rows in order,
    ``x = np.minimum(np.maximum(1.0 − 0.5·D, −1.0), 1.0)`` (``n_angle`` of them)."""
    r, n = J.shape
    A = np.empty((r, n))
    x = np.empty(n_angle)
    k = 0
    for i in range(r):
        s = sign[i]
        for j in range(n):
            A[i, j] = s * J[i, j]
        if kinds[i] == _ANGLE:
            x[k] = _minimum(_maximum(1.0 - 0.5 * D[i], -1.0), 1.0)
            k += 1
    return A, x


@njit(cache=True)
def fill_measures(D, kinds, angles):
    """Per row: ``D``, ``np.sqrt(np.maximum(D, 0.0))`` (squared distances) or the next of
    ``angles`` (``np.arccos`` of :func:`signed_rows`' arguments, angle rows in order)."""
    out = np.empty(D.shape[0])
    k = 0
    for i in range(D.shape[0]):
        kind = kinds[i]
        if kind == _ANGLE:
            out[i] = angles[k]
            k += 1
        elif kind == _SQRT:
            out[i] = math.sqrt(_maximum(D[i], 0.0))
        else:
            out[i] = D[i]
    return out


def _warm_up() -> None:
    D = np.zeros(3)
    kinds = np.array([0, 1, 2])
    A, x = signed_rows(np.ones(3), np.zeros((3, 2)), D, kinds, 1)
    fill_measures(D, kinds, np.arccos(x))


_warm_up()  # compiled (or loaded from numba's cache) at import, not in a step

__all__ = ["fill_measures", "signed_rows"]
