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

from vfi_drake.core.pair_scalar_kernel import warm_up as warm_up_pair_kernels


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


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernel with the argument types its callers give
    it; returns the seconds it took."""
    t0 = time.perf_counter()
    index = np.zeros(1, dtype=np.intp)
    screen_need_kernel(np.zeros(1), np.zeros((1, 12)), index, index, np.zeros((1, 5)), np.zeros(1), np.zeros(1),
                       1.0, 0.02, 1e-6, 0.5)
    warm_up_pair_kernels()  # the screen's exact curvatures (pair_scalar_kernel.curvature_rows_kernel)
    return time.perf_counter() - t0


__all__ = ["screen_need_kernel", "warm_up"]
