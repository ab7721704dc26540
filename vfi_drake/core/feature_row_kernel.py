"""The compiled rows of the scene-collision feature rows: ``J[j] = n̂ᵀ(J_pA − J_pB)`` of feature
``j``'s world points ``p_A`` (fixed in body ``s_A``) and ``p_B`` (in ``s_B``) along its normal,
one loop (numba, ``@njit(cache=True)``).

It is :meth:`~vfi_drake.constraints.scene_geometry.SceneKinematics.to_body` followed by
:meth:`~vfi_drake.constraints.scene_geometry.SceneKinematics.normal_rows` (A's entries with
``n̂``, B's with ``−n̂``, no bias) in one call, term by term: the point in its body,
``x = R_WBᵀ(p − o)`` summed as ``einsum("mji,mj->mi")`` sums it (in index order), then
``r = R_WB x`` and ``J_p = J_v − [r]× J_ω`` as :func:`vfi_drake.core.row_kernel.normal_rows_kernel`
adds it, A before B in each row. The rows are bit-identical to that pair of calls
(``tests/test_feature_row_kernel.py``); a step with feature rows saved about a dozen array calls.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit


@njit(cache=True)
def feature_rows_kernel(s_A, s_B, p_A, p_B, n, R, p, J):
    """``(k, nv)`` rows: per feature ``j``, ``n[j]ᵀ J_{p_A[j]} − n[j]ᵀ J_{p_B[j]}`` with the
    bodies' rotations ``R`` (slots, 3, 3), origins ``p`` (slots, 3) and origin Jacobians ``J``
    (slots, 6, nv); ``s_A``, ``s_B`` (k,) body slots, ``p_A``, ``p_B``, ``n`` (k, 3) world."""
    k = n.shape[0]
    out = np.zeros((k, J.shape[2]))
    for j in range(k):
        for side in range(2):
            if side == 0:
                s, q0, q1, q2 = s_A[j], p_A[j, 0], p_A[j, 1], p_A[j, 2]
                n0, n1, n2 = n[j, 0], n[j, 1], n[j, 2]
            else:
                s, q0, q1, q2 = s_B[j], p_B[j, 0], p_B[j, 1], p_B[j, 2]
                n0, n1, n2 = -n[j, 0], -n[j, 1], -n[j, 2]
            d0, d1, d2 = q0 - p[s, 0], q1 - p[s, 1], q2 - p[s, 2]
            # The point in its body (to_body's einsum, summed in index order).
            x0 = R[s, 0, 0] * d0 + R[s, 1, 0] * d1 + R[s, 2, 0] * d2
            x1 = R[s, 0, 1] * d0 + R[s, 1, 1] * d1 + R[s, 2, 1] * d2
            x2 = R[s, 0, 2] * d0 + R[s, 1, 2] * d1 + R[s, 2, 2] * d2
            # normal_rows_kernel's entry: r = R x, n̂ᵀ(J_v − [r]× J_ω).
            r0 = R[s, 0, 0] * x0 + R[s, 0, 1] * x1 + R[s, 0, 2] * x2
            r1 = R[s, 1, 0] * x0 + R[s, 1, 1] * x1 + R[s, 1, 2] * x2
            r2 = R[s, 2, 0] * x0 + R[s, 2, 1] * x1 + R[s, 2, 2] * x2
            for c in range(J.shape[2]):
                w0, w1, w2 = J[s, 0, c], J[s, 1, c], J[s, 2, c]
                out[j, c] += (n0 * ((r2 * w1 - r1 * w2) + J[s, 3, c]) + n1 * ((r0 * w2 - r2 * w0) + J[s, 4, c])
                              + n2 * ((r1 * w0 - r0 * w1) + J[s, 5, c]))
    return out


@njit(cache=True)
def _point_rate(O, V, a, b, pa0, pa1, pa2, pb0, pb1, pb2, n0, n1, n2):
    """``n̂ᵀ(v_pA − v_pB)``, ``v_p = v_o + ω × (p − o)`` of bodies ``a``, ``b`` (origins ``O``,
    twists ``V = [ω; v_o]``): :func:`vfi_drake.core.rate_kernel.point_rates_kernel`'s arithmetic."""
    ra0, ra1, ra2 = pa0 - O[a, 0], pa1 - O[a, 1], pa2 - O[a, 2]
    rb0, rb1, rb2 = pb0 - O[b, 0], pb1 - O[b, 1], pb2 - O[b, 2]
    wa0, wa1, wa2 = V[a, 0], V[a, 1], V[a, 2]
    wb0, wb1, wb2 = V[b, 0], V[b, 1], V[b, 2]
    va0 = V[a, 3] + (wa1 * ra2 - wa2 * ra1)
    va1 = V[a, 4] + (wa2 * ra0 - wa0 * ra2)
    va2 = V[a, 5] + (wa0 * ra1 - wa1 * ra0)
    vb0 = V[b, 3] + (wb1 * rb2 - wb2 * rb1)
    vb1 = V[b, 4] + (wb2 * rb0 - wb0 * rb2)
    vb2 = V[b, 5] + (wb0 * rb1 - wb1 * rb0)
    # numpy's einsum sums a 3-vector's products as (x0 + x2) + x1 (its paired loop).
    return (n0 * (va0 - vb0) + n2 * (va2 - vb2)) + n1 * (va1 - vb1)


@njit(cache=True)
def feature_drift_kernel(O0, V0, O1, V1, jA, jB, pA, pB, n, moved, p1A, p1B, n1, h):
    """``drift (k,)``: the finite difference ``(rate₁ − rate₀)/h`` of the features ``moved[e]``
    (0 for the others), ``rate₀`` of feature ``j``'s points ``pA[j]``, ``pB[j]`` and normal
    ``n[j]`` at q (bodies ``jA[j]``, ``jB[j]`` with origins ``O0`` and twists ``V0``
    (bodies, 6) ``[ω; v_o]``), ``rate₁`` of ``p1A[e]``, ``p1B[e]``, ``n1[e]`` at q + h v (the same
    bodies' ``O1``, ``V1``). Each rate is ``point_rates_kernel``'s arithmetic, so the drift is
    bit-identical to two ``direct_point_rates`` and numpy's difference."""
    k = n.shape[0]
    out = np.zeros(k)
    for e in range(moved.shape[0]):
        j = moved[e]
        a, b = jA[j], jB[j]
        r0 = _point_rate(O0, V0, a, b, pA[j, 0], pA[j, 1], pA[j, 2], pB[j, 0], pB[j, 1], pB[j, 2],
                         n[j, 0], n[j, 1], n[j, 2])
        r1 = _point_rate(O1, V1, a, b, p1A[e, 0], p1A[e, 1], p1A[e, 2], p1B[e, 0], p1B[e, 1], p1B[e, 2],
                         n1[e, 0], n1[e, 1], n1[e, 2])
        out[j] = (r1 - r0) / h
    return out


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernels with the argument types their caller
    gives them; returns the seconds it took (0 when this process has them already)."""
    if feature_rows_kernel.signatures and feature_drift_kernel.signatures:
        return 0.0
    t0 = time.perf_counter()
    s = np.zeros(1, dtype=np.intp)
    z = np.zeros((1, 3))
    feature_rows_kernel(s, s, z, z, z, np.zeros((1, 3, 3)), z, np.zeros((1, 6, 2)))
    V = np.zeros((1, 6))
    feature_drift_kernel(z, V, z, V, s, s, z, z, z, s, z, z, z, 1.0)
    return time.perf_counter() - t0


__all__ = ["feature_rows_kernel", "feature_drift_kernel", "warm_up"]
