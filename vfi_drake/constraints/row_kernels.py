"""Compiled loops (numba, ``@njit(cache=True)``) of :func:`~vfi_drake.constraints.base.assemble_rows`
for a :class:`~vfi_drake.constraints.base.RowSpec`'s rows: ``A = σ J`` and the rows' measures
(``D``, ``√max(D, 0)`` or ``arccos(clip(1 − D/2, −1, 1))`` per ``measure_kind``), each the numpy
expression's IEEE operations element by element in its order (no fused multiply-adds: numba does
not contract without ``fastmath``). The arccos itself stays numpy's (its SIMD arccos and libm's
``acos`` differ in the last bit): :func:`signed_rows` gives its clipped arguments, one
``np.arccos`` call takes them, :func:`fill_measures` puts them in place.
``tests/test_row_kernels.py`` checks both against the numpy expressions bit for bit.

The fused loop of a spec segment's plain VFI rows (:func:`fused_spec_rows`, called by
:func:`~vfi_drake.constraints.base.assemble_spec_rows`) lives here too: the gathered distances
``D`` and drifts of the rows' pairs (read through their batch indices), the right-hand sides ``b``
of :func:`~vfi_drake.core.vfi.vfi_rhs` (eqs. 5-7: first order with the discrete-time correction,
second order with the braking bound), ``A = sigma J``, the measures and, for first order, the
right-hand sides without the correction. The arithmetic of ``core/rhs_kernel.py`` and
``vfi._braking`` is repeated here because a cached kernel may not call another module's compiled
function. ``J v`` stays numpy's product (OpenBLAS's gemv sums in an order a loop does not
reproduce). ``tests/test_fused_spec_rows.py`` checks the rows against
:func:`~vfi_drake.constraints.base.assemble_rows` bit for bit.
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



@njit(cache=True)
def _rhs(order, keep_in, Dt, rate, bias, eta, eta1, eta2, fast_root, braking, half_dt, with_bias):
    """One row's ``b`` (vfi_rhs without ζ): ``r`` as in ``rhs_kernel``, lowered to the braking
    bound where it applies (``vfi._braking``), then ``−r`` keep in, ``r`` keep out."""
    if order == 1:
        r = eta * Dt
        if with_bias:
            c = half_dt * bias
            if keep_in:
                corr = c if (c >= 0.0 or c != c) else 0.0  # np.maximum(c, 0.0)
            else:
                corr = c if (c <= 0.0 or c != c) else 0.0  # np.minimum(c, 0.0)
            r = r + corr
    else:
        r = eta1 * rate + eta2 * Dt + bias
        if braking:
            sigma = -1.0 if keep_in else 1.0
            gap = sigma * Dt
            closing = sigma * rate
            if gap > 0.0 and closing < fast_root * gap:
                need = closing * closing / (2.0 * gap)
                r = sigma * _minimum(sigma * r, sigma * bias - need)
    return -r if keep_in else r


@njit(cache=True)
def fused_spec_rows(values, biases, J, rate, idx, rows, params):
    """``(A, b, D, measure, x, b0)`` of the rows whose pairs are ``idx`` in the batch (``values``,
    ``biases``: the batch's; ``J``, ``rate``: the rows' gathered Jacobians and ``J v``).
    ``rows``: per row ``(D_safe, keep_in, σ, measure_kind)`` (:func:`pack_rows`); ``params``:
    :func:`pack_params`. ``measure`` holds the angle rows' places unfilled: ``x`` are their
    ``arccos`` arguments, in order. ``biases`` is read only for second order or with the
    discrete-time correction. ``b0``: first order, the right-hand sides without the correction
    (``vfi_rhs`` without drifts: the curvature re-check's), else empty."""
    order, eta, eta1, eta2 = int(params[0]), params[1], params[2], params[3]
    fast_root, braking, half_dt, with_bias = params[4], params[5] != 0.0, params[6], params[7] != 0.0
    r, n = J.shape
    A = np.empty((r, n))
    b = np.empty(r)
    D = np.empty(r)
    measure = np.empty(r)
    x = np.empty(int(params[8]))
    b0 = np.empty(r if order == 1 else 0)
    use_bias = order == 2 or with_bias
    k = 0
    for i in range(r):
        p = idx[i]
        d = values[p]
        D[i] = d
        s = rows[i, 2]
        for j in range(n):
            A[i, j] = s * J[i, j]
        bias = biases[p] if use_bias else 0.0
        keep_in = rows[i, 1] != 0.0
        Dt = d - rows[i, 0]
        b[i] = _rhs(order, keep_in, Dt, rate[i], bias, eta, eta1, eta2, fast_root, braking, half_dt, with_bias)
        if order == 1:
            r0 = eta * Dt
            b0[i] = -r0 if keep_in else r0
        kind = int(rows[i, 3])
        if kind == _ANGLE:
            x[k] = _minimum(_maximum(1.0 - 0.5 * d, -1.0), 1.0)
            k += 1
            measure[i] = 0.0
        elif kind == _SQRT:
            measure[i] = math.sqrt(_maximum(d, 0.0))
        else:
            measure[i] = d
    return A, b, D, measure, x, b0


def pack_rows(D_safe, keep_in, sign, kinds):
    """A spec's per-row data as :func:`fused_spec_rows` reads it: (r, 4) floats (exact copies)."""
    return np.ascontiguousarray(np.column_stack([D_safe, keep_in, sign, kinds]), dtype=np.float64)


def pack_params(order, gains, dt, with_bias, n_angle):
    """The step's scalars as :func:`fused_spec_rows` reads them (exact: small integers, flags,
    the gains and ``½dt`` as floats)."""
    return np.array([order, gains.eta, gains.eta1, gains.eta2, gains.fast_root if gains.braking else 0.0,
                     bool(gains.braking), 0.5 * dt, bool(with_bias), n_angle], dtype=np.float64)


def _warm_up() -> None:
    D = np.zeros(3)
    kinds = np.array([0, 1, 2])
    A, x = signed_rows(np.ones(3), np.zeros((3, 2)), D, kinds, 1)
    fill_measures(D, kinds, np.arccos(x))
    z = np.zeros(3)
    fused_spec_rows(z, z, np.zeros((3, 2)), z, np.arange(3), pack_rows(z, z, z, np.arange(3)),
                    np.array([2.0, 1.0, 1.5, 0.3, -1.0, 1.0, 0.0, 0.0, 1.0]))


_warm_up()  # compiled (or loaded from numba's cache) at import, not in a step

__all__ = ["fill_measures", "fused_spec_rows", "pack_params", "pack_rows", "signed_rows"]
