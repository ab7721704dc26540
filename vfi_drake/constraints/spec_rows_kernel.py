"""One compiled loop (numba, ``@njit(cache=True)``) for a spec segment's plain VFI rows: the
gathered distances ``D`` and drifts of the rows' pairs (read through their batch indices), the
right-hand sides ``b`` of :func:`~vfi_drake.core.vfi.vfi_rhs` (eqs. 5–7: first order with the
discrete-time correction, second order with the braking bound), ``A = σ J`` and the measures
(``D``, ``√max(D, 0)``; the angle rows' clipped ``arccos`` arguments, for one ``np.arccos`` by the
caller). :func:`~vfi_drake.constraints.base.assemble_spec_rows` calls it.

Every value is the numpy expression's IEEE operations element by element in its order (no fused
multiply-adds: numba does not contract without ``fastmath``); the arithmetic of
``core/rhs_kernel.py``, ``vfi._braking`` and ``row_kernels.py`` is repeated here because a cached
kernel may not call another module's compiled function. ``Ḋ = J v`` stays numpy's product
(OpenBLAS's gemv sums in an order a loop does not reproduce). ``tests/test_fused_spec_rows.py``
checks the rows against :func:`~vfi_drake.constraints.base.assemble_rows` bit for bit.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

#: ``RowSpec.measure_kind`` codes (base.MEASURE_*), repeated here for the kernel.
_SQRT, _ANGLE = 1, 2


@njit(cache=True)
def _minimum(x, y):
    # np.minimum: NaN if either is NaN, else the smaller; on ties (0.0 and −0.0) the second.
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
def fused_spec_rows(values, biases, J, rate, idx, D_safe, keep_in, sign, kinds, n_angle, order, eta, eta1, eta2,
                    fast_root, braking, half_dt, with_bias):
    """``(A, b, D, measure, x)`` of the rows whose pairs are ``idx`` in the batch (``values``,
    ``biases``: the batch's; ``J``, ``rate``: the rows' gathered Jacobians and ``J v``).
    ``measure`` holds the angle rows' places unfilled: ``x`` are their ``arccos`` arguments, in
    order. ``biases`` is read only when ``order == 2`` or ``with_bias``."""
    r, n = J.shape
    A = np.empty((r, n))
    b = np.empty(r)
    D = np.empty(r)
    measure = np.empty(r)
    x = np.empty(n_angle)
    use_bias = order == 2 or with_bias
    k = 0
    for i in range(r):
        p = idx[i]
        d = values[p]
        D[i] = d
        s = sign[i]
        for j in range(n):
            A[i, j] = s * J[i, j]
        bias = biases[p] if use_bias else 0.0
        b[i] = _rhs(order, keep_in[i], d - D_safe[i], rate[i], bias, eta, eta1, eta2, fast_root, braking, half_dt,
                    with_bias)
        kind = kinds[i]
        if kind == _ANGLE:
            x[k] = _minimum(_maximum(1.0 - 0.5 * d, -1.0), 1.0)
            k += 1
            measure[i] = 0.0
        elif kind == _SQRT:
            measure[i] = math.sqrt(_maximum(d, 0.0))
        else:
            measure[i] = d
    return A, b, D, measure, x


def _warm_up() -> None:
    z = np.zeros(3)
    args = (z, z, np.zeros((3, 2)), z, np.arange(3), z, np.zeros(3, dtype=np.bool_), np.ones(3), np.array([0, 1, 2]), 1)
    fused_spec_rows(*args, 1, 1.0, 1.0, 1.0, -1.0, True, 0.0, False)
    fused_spec_rows(*args, 2, 1.0, 1.0, 1.0, -1.0, True, 0.0, False)


_warm_up()  # compiled (or loaded from numba's cache) at import, not in a step

__all__ = ["fused_spec_rows"]
