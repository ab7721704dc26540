"""The compiled kernel of the scene-collision feature rows' point rates: ``n̂ᵀ(v_pA − v_pB)`` of
pairs of world points fixed in their bodies, from the bodies' twists
(:meth:`vfi_drake.constraints.scene_geometry.SceneKinematics.direct_point_rates`), one loop
(numba, ``@njit(cache=True)``).

A point ``p`` of a body with angular velocity ``ω``, origin ``o`` and origin velocity ``v_o``
moves at ``v_p = v_o + ω × (p − o)``. The arithmetic is that of the numpy version it replaced
(``v_o[j] + cross(ω[j], p − o[j])`` then ``einsum("mk,mk->m", n, v_A − v_B)``): each cross
component ``a_j b_k − a_k b_j`` and the dot product summed in einsum's order, so the rates are
bit-identical to it (``tests/test_rate_kernel.py``).
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit


@njit(cache=True)
def point_rates_kernel(W, V_o, O, j, P, n):
    """``rate (m,)``: ``n[e]ᵀ(v(j[e], P[e]) − v(j[m+e], P[m+e]))`` with ``v(b, p) = V_o[b] + W[b] ×
    (p − O[b])`` (``W``, ``V_o``, ``O``: (bodies, 3) angular velocities, origin velocities and
    origins in the world; ``j`` (2m,) body rows, A's points then B's; ``P`` (2m, 3); ``n`` (m, 3))."""
    m = n.shape[0]
    out = np.empty(m)
    for e in range(m):
        a, b = j[e], j[m + e]
        ra0, ra1, ra2 = P[e, 0] - O[a, 0], P[e, 1] - O[a, 1], P[e, 2] - O[a, 2]
        rb0, rb1, rb2 = P[m + e, 0] - O[b, 0], P[m + e, 1] - O[b, 1], P[m + e, 2] - O[b, 2]
        wa0, wa1, wa2 = W[a, 0], W[a, 1], W[a, 2]
        wb0, wb1, wb2 = W[b, 0], W[b, 1], W[b, 2]
        va0 = V_o[a, 0] + (wa1 * ra2 - wa2 * ra1)
        va1 = V_o[a, 1] + (wa2 * ra0 - wa0 * ra2)
        va2 = V_o[a, 2] + (wa0 * ra1 - wa1 * ra0)
        vb0 = V_o[b, 0] + (wb1 * rb2 - wb2 * rb1)
        vb1 = V_o[b, 1] + (wb2 * rb0 - wb0 * rb2)
        vb2 = V_o[b, 2] + (wb0 * rb1 - wb1 * rb0)
        # numpy's einsum sums a 3-vector's products as (x0 + x2) + x1 (its paired loop).
        out[e] = (n[e, 0] * (va0 - vb0) + n[e, 2] * (va2 - vb2)) + n[e, 1] * (va1 - vb1)
    return out


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernel with the argument types its callers give
    it; returns the seconds it took (0 when this process has it already)."""
    if point_rates_kernel.signatures:
        return 0.0
    t0 = time.perf_counter()
    z = np.zeros((1, 3))
    point_rates_kernel(z, z, z, np.zeros(2, dtype=np.intp), np.zeros((2, 3)), z)
    return time.perf_counter() - t0


__all__ = ["point_rates_kernel", "warm_up"]
