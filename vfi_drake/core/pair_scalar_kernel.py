"""The plain-float pair kernels of :mod:`vfi_drake.core.pair_scalar`, compiled (numba,
``@njit(cache=True)``), for :class:`~vfi_drake.core.distances.DistanceBatch`'s group of small kinds.

One call evaluates every row of the group: ``(values (k,), gradients (k, 12), curvatures (k,))``
from the rows ``X`` (k, 12) and their velocities ``Xd``, row ``i`` of kind ``codes[i]``
(:data:`KIND_CODES`). The arithmetic is :mod:`~vfi_drake.core.pair_scalar`'s, operation by
operation in the same order (IEEE double, no fused multiply-adds: numba's default), so the results
are those kernels' bit for bit (``tests/test_pair_scalar_kernel.py`` checks it on random rows,
the parallel branch of line–line included). The Python kernels cost ~3 µs a simple pair and
~4–6 µs a line pair in the interpreter; this call costs ~2.4 µs for the paper's three
torso–arm pairs (11.7 µs before, thread CPU at load 2).

:func:`batch_step_kernel` is :meth:`DistanceBatch.evaluate
<vfi_drake.core.distances.DistanceBatch.evaluate>`'s whole step for one group of small kinds:
:func:`vector_motion_kernel`, the group and :func:`distance_rows_kernel` (which live here for it:
numba's cache follows a kernel's own file) in one call into the caller's arrays, the same loops
(``tests/test_batch_step_kernel.py``: bit for bit).

The first call compiles the kernel (a few seconds without numba's cache beside this file).
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from vfi_drake.core.geometry import PARALLEL_EPS

#: Pair kind -> the kernel's code for it.
KIND_CODES: dict[str, int] = {"point_to_point": 0, "point_to_line": 1, "point_to_plane": 2, "line_to_line": 3,
                              "line_to_line_angle": 4}

_PARALLEL_EPS2 = PARALLEL_EPS**2


@njit(cache=True)
def _cross_norm2(out_g, i, r0, r1, r2, l0, l1, l2, rd0, rd1, rd2, ld0, ld1, ld2, with_rates, gr_at, gl_at, gr_sign):
    """pair_scalar._cross_norm2: writes ``gr_sign·∂h/∂r`` at ``gr_at`` (and ``−`` that at
    ``gr_at + 6``) and ``∂h/∂l`` at ``gl_at`` of row ``i``; returns ``(h, ḧ)``."""
    u0, u1, u2 = r1 * l2 - r2 * l1, r2 * l0 - r0 * l2, r0 * l1 - r1 * l0
    lu0, lu1, lu2 = l1 * u2 - l2 * u1, l2 * u0 - l0 * u2, l0 * u1 - l1 * u0
    ur0, ur1, ur2 = u1 * r2 - u2 * r1, u2 * r0 - u0 * r2, u0 * r1 - u1 * r0
    h = u0 * u0 + u1 * u1 + u2 * u2
    out_g[i, gl_at], out_g[i, gl_at + 1], out_g[i, gl_at + 2] = 2.0 * ur0, 2.0 * ur1, 2.0 * ur2
    g0, g1, g2 = 2.0 * lu0, 2.0 * lu1, 2.0 * lu2
    if gr_sign < 0.0:
        g0, g1, g2 = -g0, -g1, -g2
    out_g[i, gr_at], out_g[i, gr_at + 1], out_g[i, gr_at + 2] = g0, g1, g2
    out_g[i, gr_at + 6], out_g[i, gr_at + 7], out_g[i, gr_at + 8] = -g0, -g1, -g2
    if not with_rates:
        return h, 0.0
    a0, a1, a2 = rd1 * l2 - rd2 * l1, rd2 * l0 - rd0 * l2, rd0 * l1 - rd1 * l0
    b0, b1, b2 = r1 * ld2 - r2 * ld1, r2 * ld0 - r0 * ld2, r0 * ld1 - r1 * ld0
    c0, c1, c2 = rd1 * ld2 - rd2 * ld1, rd2 * ld0 - rd0 * ld2, rd0 * ld1 - rd1 * ld0
    w0, w1, w2 = a0 + b0, a1 + b1, a2 + b2
    return h, 2.0 * (w0 * w0 + w1 * w1 + w2 * w2) + 4.0 * (u0 * c0 + u1 * c1 + u2 * c2)


@njit(cache=True)
def _l2l_general(g, i, x, xd, with_rates, c0, c1, c2, M):
    la0, la1, la2, lb0, lb1, lb2 = x[3], x[4], x[5], x[9], x[10], x[11]
    d0, d1, d2 = x[6] - x[0], x[7] - x[1], x[8] - x[2]
    s = d0 * c0 + d1 * c1 + d2 * c2
    inv_M = 1.0 / M
    w = 2.0 * s * inv_M
    gd0, gd1, gd2 = w * c0, w * c1, w * c2
    t = w * s * inv_M
    gc0, gc1, gc2 = w * d0 - t * c0, w * d1 - t * c1, w * d2 - t * c2
    g[i, 0], g[i, 1], g[i, 2] = -gd0, -gd1, -gd2
    g[i, 3], g[i, 4], g[i, 5] = lb1 * gc2 - lb2 * gc1, lb2 * gc0 - lb0 * gc2, lb0 * gc1 - lb1 * gc0
    g[i, 6], g[i, 7], g[i, 8] = gd0, gd1, gd2
    g[i, 9], g[i, 10], g[i, 11] = gc1 * la2 - gc2 * la1, gc2 * la0 - gc0 * la2, gc0 * la1 - gc1 * la0
    if not with_rates:
        return s * s * inv_M, 0.0
    lad0, lad1, lad2, lbd0, lbd1, lbd2 = xd[3], xd[4], xd[5], xd[9], xd[10], xd[11]
    e0, e1, e2 = xd[6] - xd[0], xd[7] - xd[1], xd[8] - xd[2]
    p0, p1, p2 = lad1 * lb2 - lad2 * lb1, lad2 * lb0 - lad0 * lb2, lad0 * lb1 - lad1 * lb0
    q0, q1, q2 = la1 * lbd2 - la2 * lbd1, la2 * lbd0 - la0 * lbd2, la0 * lbd1 - la1 * lbd0
    r0, r1, r2 = lad1 * lbd2 - lad2 * lbd1, lad2 * lbd0 - lad0 * lbd2, lad0 * lbd1 - lad1 * lbd0
    cd0, cd1, cd2 = p0 + q0, p1 + q1, p2 + q2
    cdd0, cdd1, cdd2 = 2.0 * r0, 2.0 * r1, 2.0 * r2
    s_dot = (e0 * c0 + e1 * c1 + e2 * c2) + (d0 * cd0 + d1 * cd1 + d2 * cd2)
    s_ddot = 2.0 * (e0 * cd0 + e1 * cd1 + e2 * cd2) + (d0 * cdd0 + d1 * cdd1 + d2 * cdd2)
    N, N_dot, N_ddot = s * s, 2.0 * s * s_dot, 2.0 * s_dot * s_dot + 2.0 * s * s_ddot
    M_dot = 2.0 * (c0 * cd0 + c1 * cd1 + c2 * cd2)
    M_ddot = 2.0 * (cd0 * cd0 + cd1 * cd1 + cd2 * cd2) + 2.0 * (c0 * cdd0 + c1 * cdd1 + c2 * cdd2)
    curv = inv_M * (N_ddot - inv_M * (2.0 * N_dot * M_dot + N * M_ddot) + 2.0 * N * (M_dot * M_dot) * (inv_M * inv_M))
    return N * inv_M, curv


@njit(cache=True)
def _l2l_parallel(g, i, x, xd, with_rates):
    la0, la1, la2, lb0, lb1, lb2 = x[3], x[4], x[5], x[9], x[10], x[11]
    sigma = 1.0 if la0 * lb0 + la1 * lb1 + la2 * lb2 >= 0.0 else -1.0
    m0, m1, m2 = 0.5 * (la0 + sigma * lb0), 0.5 * (la1 + sigma * lb1), 0.5 * (la2 + sigma * lb2)
    r0, r1, r2 = x[6] - x[0], x[7] - x[1], x[8] - x[2]
    rd0 = rd1 = rd2 = md0 = md1 = md2 = 0.0
    if with_rates:
        md0, md1, md2 = 0.5 * (xd[3] + sigma * xd[9]), 0.5 * (xd[4] + sigma * xd[10]), 0.5 * (xd[5] + sigma * xd[11])
        rd0, rd1, rd2 = xd[6] - xd[0], xd[7] - xd[1], xd[8] - xd[2]
    # ∂h/∂r lands at 0 (negated) and 6; ∂h/∂l at 3, then halved and mirrored onto 9.
    h, curv = _cross_norm2(g, i, r0, r1, r2, m0, m1, m2, rd0, rd1, rd2, md0, md1, md2, with_rates, 0, 3, -1.0)
    h0, h1, h2 = 0.5 * g[i, 3], 0.5 * g[i, 4], 0.5 * g[i, 5]
    g[i, 3], g[i, 4], g[i, 5] = h0, h1, h2
    g[i, 9], g[i, 10], g[i, 11] = sigma * h0, sigma * h1, sigma * h2
    return h, curv


@njit(cache=True)
def scalar_group_kernel(codes, X, Xd, with_rates):
    """``(values, gradients, curvatures)`` of the rows ``X`` (and ``Xd`` with ``with_rates``;
    curvatures are 0 without), row ``i`` of kind ``codes[i]`` (:data:`KIND_CODES`)."""
    k = X.shape[0]
    values = np.zeros(k)
    g = np.zeros((k, 12))
    curv = np.zeros(k)
    _scalar_group_into(codes, X, Xd, with_rates, values, g, curv)
    return values, g, curv


@njit(cache=True)
def _scalar_group_into(codes, X, Xd, with_rates, values, g, curv):
    """:func:`scalar_group_kernel` into zeroed ``values`` (k,), ``g`` (k, 12), ``curv`` (k,)."""
    k = X.shape[0]
    for i in range(k):
        x = X[i]
        xd = Xd[i] if with_rates else X[i]
        code = codes[i]
        if code == 0:  # point–point
            d0, d1, d2 = x[0] - x[6], x[1] - x[7], x[2] - x[8]
            g0, g1, g2 = 2.0 * d0, 2.0 * d1, 2.0 * d2
            g[i, 0], g[i, 1], g[i, 2], g[i, 6], g[i, 7], g[i, 8] = g0, g1, g2, -g0, -g1, -g2
            values[i] = d0 * d0 + d1 * d1 + d2 * d2
            if with_rates:
                e0, e1, e2 = xd[0] - xd[6], xd[1] - xd[7], xd[2] - xd[8]
                curv[i] = 2.0 * (e0 * e0 + e1 * e1 + e2 * e2)
        elif code == 1:  # point–line
            r0, r1, r2 = x[0] - x[6], x[1] - x[7], x[2] - x[8]
            rd0 = rd1 = rd2 = 0.0
            if with_rates:
                rd0, rd1, rd2 = xd[0] - xd[6], xd[1] - xd[7], xd[2] - xd[8]
            values[i], curv[i] = _cross_norm2(g, i, r0, r1, r2, x[9], x[10], x[11], rd0, rd1, rd2, xd[9], xd[10],
                                              xd[11], with_rates, 0, 9, 1.0)
        elif code == 2:  # point–plane
            n0, n1, n2 = x[9], x[10], x[11]
            r0, r1, r2 = x[0] - x[6], x[1] - x[7], x[2] - x[8]
            g[i, 0], g[i, 1], g[i, 2], g[i, 6], g[i, 7], g[i, 8] = n0, n1, n2, -n0, -n1, -n2
            g[i, 9], g[i, 10], g[i, 11] = r0, r1, r2
            values[i] = n0 * r0 + n1 * r1 + n2 * r2
            if with_rates:
                e0, e1, e2 = xd[0] - xd[6], xd[1] - xd[7], xd[2] - xd[8]
                curv[i] = 2.0 * (xd[9] * e0 + xd[10] * e1 + xd[11] * e2)
        elif code == 3:  # line–line
            la0, la1, la2, lb0, lb1, lb2 = x[3], x[4], x[5], x[9], x[10], x[11]
            c0, c1, c2 = la1 * lb2 - la2 * lb1, la2 * lb0 - la0 * lb2, la0 * lb1 - la1 * lb0
            M = c0 * c0 + c1 * c1 + c2 * c2
            if M < _PARALLEL_EPS2:
                values[i], curv[i] = _l2l_parallel(g, i, x, xd, with_rates)
            else:
                values[i], curv[i] = _l2l_general(g, i, x, xd, with_rates, c0, c1, c2, M)
        else:  # angle
            e0, e1, e2 = x[3] - x[9], x[4] - x[10], x[5] - x[11]
            g0, g1, g2 = 2.0 * e0, 2.0 * e1, 2.0 * e2
            g[i, 3], g[i, 4], g[i, 5], g[i, 9], g[i, 10], g[i, 11] = g0, g1, g2, -g0, -g1, -g2
            values[i] = e0 * e0 + e1 * e1 + e2 * e2
            if with_rates:
                f0, f1, f2 = xd[3] - xd[9], xd[4] - xd[10], xd[5] - xd[11]
                curv[i] = 2.0 * (f0 * f0 + f1 * f1 + f2 * f2)


@njit(cache=True)
def curvature_rows_kernel(js, X, grad, blk_slot, blk_point, P, VO, A, codes):
    """``uᵀ∇²D u`` of the kernel-order pairs ``js`` (:meth:`DistanceBatch.curvature_at
    <vfi_drake.core.distances.DistanceBatch.curvature_at>`): per vector block ``b`` of a pair on a
    moving body (``blk_slot[j, b] ≥ 0``; a point if ``blk_point[j, b]``) its rate ``ẋ = v_B + ω × r``
    and bias ``a = a_B + α × r + ω × (ω × r)`` (directions: no ``v_B``, ``a_B``) from the body's
    origin ``P`` and its ``VO = [ω; v_O]`` (``v_B = v_O + ω × p``) and ``A = [α; a_B]`` rows, then
    ``∇g·a`` plus the kind's curvature (``codes``: :data:`~vfi_drake.core.pair_scalar_kernel.KIND_CODES`)
    at ``(x, ẋ)`` — the plain-float loop that ran in Python, in its order. It lives
    in this file because it calls :func:`scalar_group_kernel`: numba's cache of a kernel follows its
    own file only (``tests/test_architecture.py``)."""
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


@njit(cache=True)
def vector_motion_kernel(R, p, V, A, omega, slots, r_B, pt, rates):
    """``(x, ẋ, a)`` (each (n, 3); ``ẋ`` and ``a`` (0, 3) without ``rates``) of the ``n`` vectors
    ``r_B[i]`` fixed in body slots ``slots[i]`` (``pt[i]`` 1 for a point, 0 for a direction), from
    the slots' ``R`` (3, 3), ``p``, ``V = [ω; v_B]``, ``A = [α; a_B]`` and ``ω``."""
    n = slots.shape[0]
    x = np.empty((n, 3))
    if not rates:
        _vector_motion_into(R, p, V, A, omega, slots, r_B, pt, False, x, x, x, np.empty((0, 9, 4)))
        return x, np.empty((0, 3)), np.empty((0, 3))
    xd = np.empty((n, 3))
    a = np.empty((n, 3))
    _vector_motion_into(R, p, V, A, omega, slots, r_B, pt, True, x, xd, a, np.empty((R.shape[0], 9, 4)))
    return x, xd, a


@njit(cache=True)
def _vector_motion_into(R, p, V, A, omega, slots, r_B, pt, rates, x, xd, a, T):
    """:func:`vector_motion_kernel` into ``x``, ``ẋ``, ``a`` (n, 3), with the scratch ``T``
    (slots, 9, 4) (``ẋ``, ``a`` and ``T`` untouched without ``rates``)."""
    m1 = R.shape[0]
    n = slots.shape[0]
    if not rates:
        for i in range(n):
            s = slots[i]
            q0, q1, q2, h = r_B[i, 0], r_B[i, 1], r_B[i, 2], pt[i]
            for row in range(3):
                x[i, row] = R[s, row, 0] * q0 + R[s, row, 1] * q1 + R[s, row, 2] * q2 + p[s, row] * h
        return
    # Per slot the 9×4 matrix T = [[R, p], [[ω]×R, v_B], [([α]× + [ω]×²)R, a_B]].
    Wx = np.empty((3, 3))
    S = np.empty((3, 3))
    for b in range(m1):
        o0, o1, o2 = omega[b, 0], omega[b, 1], omega[b, 2]
        a0, a1, a2 = A[b, 0], A[b, 1], A[b, 2]
        Wx[0, 0], Wx[0, 1], Wx[0, 2] = 0.0, -o2, o1
        Wx[1, 0], Wx[1, 1], Wx[1, 2] = o2, 0.0, -o0
        Wx[2, 0], Wx[2, 1], Wx[2, 2] = -o1, o0, 0.0
        for i in range(3):
            for j in range(3):
                S[i, j] = Wx[i, 0] * Wx[0, j] + Wx[i, 1] * Wx[1, j] + Wx[i, 2] * Wx[2, j]
        S[0, 1] += -a2
        S[0, 2] += a1
        S[1, 0] += a2
        S[1, 2] += -a0
        S[2, 0] += -a1
        S[2, 1] += a0
        for i in range(3):
            for j in range(3):
                T[b, i, j] = R[b, i, j]
                T[b, 3 + i, j] = Wx[i, 0] * R[b, 0, j] + Wx[i, 1] * R[b, 1, j] + Wx[i, 2] * R[b, 2, j]
                T[b, 6 + i, j] = S[i, 0] * R[b, 0, j] + S[i, 1] * R[b, 1, j] + S[i, 2] * R[b, 2, j]
            T[b, i, 3] = p[b, i]
            T[b, 3 + i, 3] = V[b, 3 + i]
            T[b, 6 + i, 3] = A[b, 3 + i]
    for i in range(n):
        s = slots[i]
        q0, q1, q2, h = r_B[i, 0], r_B[i, 1], r_B[i, 2], pt[i]
        for row in range(3):
            x[i, row] = T[s, row, 0] * q0 + T[s, row, 1] * q1 + T[s, row, 2] * q2 + T[s, row, 3] * h
            xd[i, row] = T[s, 3 + row, 0] * q0 + T[s, 3 + row, 1] * q1 + T[s, 3 + row, 2] * q2 + T[s, 3 + row, 3] * h
            a[i, row] = T[s, 6 + row, 0] * q0 + T[s, 6 + row, 1] * q1 + T[s, 6 + row, 2] * q2 + T[s, 6 + row, 3] * h


@njit(cache=True)
def distance_rows_kernel(x, grad, a, curv, slots, pt, J_origin, world, dest, with_bias):
    """``(jacobians (k, nv), biases (k,))`` of ``k`` pairs of four vectors each (vector ``4j + b``
    of pair ``j``: coordinates ``x`` (4k, 3), gradient ``grad[j, 3b:3b+3]``, acceleration ``a``
    (4k, 3), body slot ``slots``, ``pt`` 1 for a point): ``J_D = Σ_b [x × g; δ_point g]·J_origin[slot]``
    (the gradient as a wrench on the body's velocity field at the world origin; vectors on the
    ``world`` slot add nothing) and ``bias = ∇g·a + curv[j]`` (``with_bias``; else 0), written to
    row ``dest[j]``."""
    k = grad.shape[0]
    jac = np.zeros((k, J_origin.shape[2]))
    biases = np.zeros(k)
    _distance_rows_into(x, grad, a, curv, slots, pt, J_origin, world, dest, with_bias, jac, biases)
    return jac, biases


@njit(cache=True)
def _distance_rows_into(x, grad, a, curv, slots, pt, J_origin, world, dest, with_bias, jac, biases):
    """:func:`distance_rows_kernel` into zeroed ``jac`` (k, nv) and ``biases`` (k,)."""
    k = grad.shape[0]
    nv = J_origin.shape[2]
    for j in range(k):
        d = dest[j]
        for b in range(4):
            i = 4 * j + b
            s = slots[i]
            if s == world:
                continue
            g0, g1, g2 = grad[j, 3 * b], grad[j, 3 * b + 1], grad[j, 3 * b + 2]
            x0, x1, x2 = x[i, 0], x[i, 1], x[i, 2]
            h = pt[i]
            w0, w1, w2 = x1 * g2 - x2 * g1, x2 * g0 - x0 * g2, x0 * g1 - x1 * g0
            w3, w4, w5 = h * g0, h * g1, h * g2
            for c in range(nv):
                jac[d, c] += (w0 * J_origin[s, 0, c] + w1 * J_origin[s, 1, c] + w2 * J_origin[s, 2, c]
                              + w3 * J_origin[s, 3, c] + w4 * J_origin[s, 4, c] + w5 * J_origin[s, 5, c])
        if with_bias:
            acc = 0.0
            for b in range(4):
                i = 4 * j + b
                acc += grad[j, 3 * b] * a[i, 0] + grad[j, 3 * b + 1] * a[i, 1] + grad[j, 3 * b + 2] * a[i, 2]
            biases[d] = acc + curv[j]


@njit(cache=True)
def batch_step_kernel(R, p, V, A, omega, slots, r_B, pt, codes, J_origin, world, dest, with_bias,
                      X, grad, values, jac, biases, T, Xd, a, curv):
    """:meth:`DistanceBatch.evaluate <vfi_drake.core.distances.DistanceBatch.evaluate>` for one
    group of small kinds, in one call: :func:`vector_motion_kernel` into ``X`` (k, 12) (and the
    rates ``Xd`` (k, 12), accelerations ``a`` (4k, 3) with ``with_bias``), :func:`scalar_group_kernel`
    into ``values``, ``grad`` and ``curv``, then :func:`distance_rows_kernel` into ``jac`` and
    ``biases`` — the same loops in the same order, so the same bits. ``T`` (slots, 9, 4), ``Xd``,
    ``a`` and ``curv`` are scratch; every output is overwritten."""
    k = X.shape[0]
    n = slots.shape[0]
    x = X.reshape((n, 3))
    xd = Xd.reshape((n, 3))
    _vector_motion_into(R, p, V, A, omega, slots, r_B, pt, with_bias, x, xd, a, T)
    values[:] = 0.0
    grad[:] = 0.0
    curv[:] = 0.0
    if with_bias:
        _scalar_group_into(codes, X, Xd, True, values, grad, curv)
    else:
        _scalar_group_into(codes, X, X, False, values, grad, curv)
    jac[:] = 0.0
    biases[:] = 0.0
    if with_bias:
        _distance_rows_into(x, grad, a, curv, slots, pt, J_origin, world, dest, True, jac, biases)
    else:
        _distance_rows_into(x, grad, x, curv, slots, pt, J_origin, world, dest, False, jac, biases)
    return k


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernel with the argument types its callers give
    it; returns the seconds it took."""
    t0 = time.perf_counter()
    X = np.zeros((5, 12))
    X[:, 3], X[:, 9] = 1.0, 1.0
    scalar_group_kernel(np.arange(5, dtype=np.intp), X, X, True)
    index = np.zeros(1, dtype=np.intp)
    curvature_rows_kernel(index, np.zeros((1, 12)), np.zeros((1, 12)), np.full((1, 4), -1, dtype=np.intp),
                          np.zeros((1, 4), dtype=np.bool_), np.zeros((1, 3)), np.zeros((1, 6)), np.zeros((1, 6)), index)
    none, z3, z12 = np.zeros(0, dtype=np.intp), np.zeros((0, 3)), np.zeros((0, 12))
    for with_bias in (True, False):
        batch_step_kernel(np.zeros((1, 3, 3)), np.zeros((1, 3)), np.zeros((1, 6)), np.zeros((1, 6)), np.zeros((1, 3)),
                          none, z3, np.zeros(0), none, np.zeros((1, 6, 2)), 0, none, with_bias, z12, z12.copy(),
                          np.zeros(0), np.zeros((0, 2)), np.zeros(0), np.zeros((1, 9, 4)), z12.copy(), z3.copy(),
                          np.zeros(0))
    return time.perf_counter() - t0


__all__ = ["KIND_CODES", "batch_step_kernel", "curvature_rows_kernel", "distance_rows_kernel", "scalar_group_kernel",
           "vector_motion_kernel", "warm_up"]
