"""The compiled kernel of the scene-collision rows' point Jacobians: ``J[j] = Σ n̂ᵀ J_p`` and
``bias[j] = Σ n̂ᵀ a_p`` over the entries of each row, a point ``p`` fixed in its body
(:meth:`vfi_drake.constraints.scene_geometry.SceneKinematics.normal_rows`), one loop (numba,
``@njit(cache=True)``).

Per entry, with ``r = R p_B`` the point's offset from its body's origin in the world, the body's
spatial Jacobian ``[J_ω; J_v]`` at its origin, bias acceleration ``[α; a_B]`` and angular
velocity ``ω``: ``J_p = J_v − [r]× J_ω`` and ``a_p = a_B + α × r + ω × (ω × r)``, the same
arithmetic as :meth:`~vfi_drake.core.kinematics.FrameKinematics.vector_states` (there as the
batched product ``[−[r]× | I]·[J_ω; J_v]``). The numpy version it replaced (a dozen array calls
per step on a dozen points) is the tests' reference (``tests/test_row_kernel.py``, 1e-12).
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

#: A bias array for calls without bias (any shape the kernel accepts).
NO_BIAS = np.zeros((1, 6))


@njit(cache=True)
def normal_rows_kernel(rows, slots, p_B, n, R, J, A, omega, k, with_bias):
    """``(J (k, nv), bias (k,))`` over the entries ``(rows[e], body slot slots[e], point p_B[e] in
    that body, world direction n[e])`` from the bodies' rotations ``R`` (slots, 3, 3), origin
    Jacobians ``J`` (slots, 6, nv), bias accelerations ``A`` (slots, 6) and angular velocities
    ``omega`` (slots, 3); ``bias`` stays 0 without ``with_bias``."""
    out = np.zeros((k, J.shape[2]))
    bias = np.zeros(k)
    for e in range(rows.shape[0]):
        _entry(out, bias, rows[e], slots[e], p_B[e, 0], p_B[e, 1], p_B[e, 2], n[e, 0], n[e, 1], n[e, 2], R, J, A,
               omega, with_bias)
    return out, bias


@njit(cache=True)
def _entry(out, bias, j, s, x0, x1, x2, n0, n1, n2, R, J, A, omega, with_bias):
    """Adds the entry of the point ``(x0, x1, x2)`` of body ``s`` along ``(n0, n1, n2)`` to row ``j``."""
    r0 = R[s, 0, 0] * x0 + R[s, 0, 1] * x1 + R[s, 0, 2] * x2
    r1 = R[s, 1, 0] * x0 + R[s, 1, 1] * x1 + R[s, 1, 2] * x2
    r2 = R[s, 2, 0] * x0 + R[s, 2, 1] * x1 + R[s, 2, 2] * x2
    for c in range(J.shape[2]):
        w0, w1, w2 = J[s, 0, c], J[s, 1, c], J[s, 2, c]
        out[j, c] += (n0 * ((r2 * w1 - r1 * w2) + J[s, 3, c]) + n1 * ((r0 * w2 - r2 * w0) + J[s, 4, c])
                      + n2 * ((r1 * w0 - r0 * w1) + J[s, 5, c]))
    if with_bias:
        o0, o1, o2 = omega[s, 0], omega[s, 1], omega[s, 2]
        # ω × r, then ω × (ω × r)
        u0, u1, u2 = o1 * r2 - o2 * r1, o2 * r0 - o0 * r2, o0 * r1 - o1 * r0
        q0, q1, q2 = o1 * u2 - o2 * u1, o2 * u0 - o0 * u2, o0 * u1 - o1 * u0
        al0, al1, al2 = A[s, 0], A[s, 1], A[s, 2]
        a0 = (r2 * al1 - r1 * al2) + A[s, 3] + q0
        a1 = (r0 * al2 - r2 * al0) + A[s, 4] + q1
        a2 = (r1 * al0 - r0 * al1) + A[s, 5] + q2
        bias[j] += n0 * a0 + n1 * a1 + n2 * a2


@njit(cache=True)
def witness_rows_kernel(g, p_G, n, g_slot, g_R, g_p, R, J, A, omega, with_bias):
    """The rows of SceneGraph's witness pairs: pair ``j``'s A point ``p_G[j]`` and B point
    ``p_G[m + j]`` (m pairs) in their geometries' frames, geometries ``g[j]``, ``g[m + j]``
    (``g_slot``, ``g_R``, ``g_p``: each geometry's body slot and pose in it; ``g < 0``: a
    moving obstacle's point, left out), the normal ``n[j]`` from B to A: ``J[j] = n̂ᵀ(J_A − J_B)``
    and ``bias[j] = n̂ᵀ(a_A − a_B)`` (:func:`normal_rows_kernel` on the points in their bodies)."""
    m = n.shape[0]
    out = np.zeros((m, J.shape[2]))
    bias = np.zeros(m)
    for e in range(2 * m):
        gi = g[e]
        if gi < 0:
            continue
        j = e % m
        sign = 1.0 if e < m else -1.0
        y0, y1, y2 = p_G[e, 0], p_G[e, 1], p_G[e, 2]
        x0 = g_R[gi, 0, 0] * y0 + g_R[gi, 0, 1] * y1 + g_R[gi, 0, 2] * y2 + g_p[gi, 0]
        x1 = g_R[gi, 1, 0] * y0 + g_R[gi, 1, 1] * y1 + g_R[gi, 1, 2] * y2 + g_p[gi, 1]
        x2 = g_R[gi, 2, 0] * y0 + g_R[gi, 2, 1] * y1 + g_R[gi, 2, 2] * y2 + g_p[gi, 2]
        _entry(out, bias, j, g_slot[gi], x0, x1, x2, sign * n[j, 0], sign * n[j, 1], sign * n[j, 2], R, J, A, omega,
               with_bias)
    return out, bias


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernel with the argument types its callers give
    it; returns the seconds it took."""
    t0 = time.perf_counter()
    index = np.zeros(1, dtype=np.int64)
    R, J, A, omega = np.tile(np.eye(3), (2, 1, 1)), np.zeros((2, 6, 3)), np.zeros((2, 6)), np.zeros((2, 3))
    normal_rows_kernel(index, index, np.zeros((1, 3)), np.zeros((1, 3)), R, J, A, omega, 1, True)
    witness_rows_kernel(np.zeros(2, dtype=np.int64), np.zeros((2, 3)), np.zeros((1, 3)), index,
                        np.tile(np.eye(3), (1, 1, 1)), np.zeros((1, 3)), R, J, A, omega, True)
    return time.perf_counter() - t0


__all__ = ["normal_rows_kernel", "witness_rows_kernel", "NO_BIAS", "warm_up"]
