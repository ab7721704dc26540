"""The curvature re-check's screen in one compiled loop (numba, ``@njit(cache=True)``): per row,
:meth:`~vfi_drake.core.distances.DistanceBatch.curvature_bounds`' bound on ``|uᵀ∇²D u|`` and
:func:`~vfi_drake.control.fallback.screen_needs_exact`'s test of whether that bound settles the
row, the same elementwise arithmetic in the same order, for a dozen rows without the ~30 numpy
calls (~1 µs each) of the two.

The screen's verdict does not depend on which rows it evaluates exactly (a row the bound settles
gives the same verdict with its exact curvature or with 0), so a rounding difference in the bound
(the kernel's ``‖d‖²`` is summed left to right, numpy's ``vecdot`` may fuse) cannot change a
command; ``tests/test_distances.py`` checks the kernel against the two numpy functions.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from vfi_drake.core.pair_scalar_kernel import scalar_group_kernel


@njit(cache=True)
def screen_need_kernel(values, X, pairs, rows, C, A_u1, b0, speed_l1, dt, tolerance, fraction):
    """Per row ``i`` (pair ``pairs[i]`` in caller order, ``rows[i]`` its row of the kernel-order
    coordinates ``X``, bound constants ``C[i]``): whether the screen needs its exact curvature."""
    n = pairs.shape[0]
    need = np.empty(n, dtype=np.bool_)
    scale = speed_l1 * speed_l1 * (1.0 + 1e-9)
    for i in range(n):
        v = values[pairs[i]]
        s = np.sqrt(v if (v >= 0.0 or v != v) else 0.0)
        K = C[i, 0] + C[i, 1] * s
        if C[i, 2] != 0.0 or C[i, 3] != 0.0 or C[i, 4] != 0.0:
            j = rows[i]
            d0, d1, d2 = X[j, 0] - X[j, 6], X[j, 1] - X[j, 7], X[j, 2] - X[j, 8]
            r = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
            K = K + r * (C[i, 2] + C[i, 3] * s + C[i, 4] * r)
        bound = K * scale
        hb = 0.5 * dt * bound
        a, b = A_u1[i], b0[i]
        lhs = a + hb - b
        m = abs(b) - hb
        rhs = fraction * tolerance * (1.0 + (m if (m >= 0.0 or m != m) else 0.0)) - 1e-12 * (1.0 + abs(b) + abs(a) + hb)
        need[i] = not (lhs <= rhs)
    return need


@njit(cache=True)
def curvature_rows_kernel(js, X, grad, blk_slot, blk_point, P, VO, A, codes):
    """``uᵀ∇²D u`` of the kernel-order pairs ``js`` (:meth:`DistanceBatch.curvature_at
    <vfi_drake.core.distances.DistanceBatch.curvature_at>`): per vector block ``b`` of a pair on a
    moving body (``blk_slot[j, b] ≥ 0``; a point if ``blk_point[j, b]``) its rate ``ẋ = v_B + ω × r``
    and bias ``a = a_B + α × r + ω × (ω × r)`` (directions: no ``v_B``, ``a_B``) from the body's
    origin ``P`` and its ``VO = [ω; v_O]`` (``v_B = v_O + ω × p``) and ``A = [α; a_B]`` rows, then
    ``∇g·a`` plus the kind's curvature (``codes``: :data:`~vfi_drake.core.pair_scalar_kernel.KIND_CODES`)
    at ``(x, ẋ)`` — the plain-float loop that ran here in Python, in its order."""
    n = js.shape[0]
    Xs = np.empty((n, 12))
    Xd = np.zeros((n, 12))
    ga_all = np.empty(n)
    cs = np.empty(n, dtype=np.intp)
    for i in range(n):
        j = js[i]
        ga = 0.0
        for b in range(4):
            s = blk_slot[j, b]
            if s < 0:
                continue
            o = 3 * b
            p0, p1, p2 = P[s, 0], P[s, 1], P[s, 2]
            w0, w1, w2 = VO[s, 0], VO[s, 1], VO[s, 2]
            al0, al1, al2 = A[s, 0], A[s, 1], A[s, 2]
            point = blk_point[j, b]
            if point:
                r0, r1, r2 = X[j, o] - p0, X[j, o + 1] - p1, X[j, o + 2] - p2
            else:
                r0, r1, r2 = X[j, o], X[j, o + 1], X[j, o + 2]
            e0, e1, e2 = w1 * r2 - w2 * r1, w2 * r0 - w0 * r2, w0 * r1 - w1 * r0
            a0 = (al1 * r2 - al2 * r1) + (w1 * e2 - w2 * e1)
            a1 = (al2 * r0 - al0 * r2) + (w2 * e0 - w0 * e2)
            a2 = (al0 * r1 - al1 * r0) + (w0 * e1 - w1 * e0)
            if point:
                vB0 = VO[s, 3] + (w1 * p2 - w2 * p1)
                vB1 = VO[s, 4] + (w2 * p0 - w0 * p2)
                vB2 = VO[s, 5] + (w0 * p1 - w1 * p0)
                e0, e1, e2 = vB0 + e0, vB1 + e1, vB2 + e2
                a0, a1, a2 = A[s, 3] + a0, A[s, 4] + a1, A[s, 5] + a2
            Xd[i, o], Xd[i, o + 1], Xd[i, o + 2] = e0, e1, e2
            ga += grad[j, o] * a0 + grad[j, o + 1] * a1 + grad[j, o + 2] * a2
        Xs[i] = X[j]
        ga_all[i] = ga
        cs[i] = codes[j]
    _, _, curv = scalar_group_kernel(cs, Xs, Xd, True)
    out = np.empty(n)
    for i in range(n):
        out[i] = ga_all[i] + curv[i]
    return out


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernel with the argument types its callers give
    it; returns the seconds it took."""
    t0 = time.perf_counter()
    index = np.zeros(1, dtype=np.intp)
    screen_need_kernel(np.zeros(1), np.zeros((1, 12)), index, index, np.zeros((1, 5)), np.zeros(1), np.zeros(1),
                       1.0, 0.02, 1e-6, 0.5)
    curvature_rows_kernel(index, np.zeros((1, 12)), np.zeros((1, 12)), np.full((1, 4), -1, dtype=np.intp),
                          np.zeros((1, 4), dtype=np.bool_), np.zeros((1, 3)), np.zeros((1, 6)), np.zeros((1, 6)), index)
    return time.perf_counter() - t0


__all__ = ["curvature_rows_kernel", "screen_need_kernel", "warm_up"]
