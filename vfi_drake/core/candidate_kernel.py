"""The compiled parts of a :class:`~vfi_drake.core.shape_cache.FeatureCache` (numba,
``@njit(cache=True)``): its validity test (:func:`relative_motion_kernel`, the relative pose and
:func:`~vfi_drake.core.shape_cache.motion_bound` in one call) and the edge-pair part of its
search, the edge pairs of two shapes whose segments come within a distance, crossing or not.

The validity test only decides whether the cached candidates are reused; either answer gives
the same features, so it need not round like the numpy functions (it agrees with them to
1e-12, ``tests/test_candidate_kernel.py``).

The numpy search (:func:`~vfi_drake.core.shape_features.pair_features` with ``candidates=True``)
costs about a millisecond on two convex hulls (thousands of edge pairs) at every cache miss;
the candidates only have to contain every feature that can come within range while the cache
entry lives, so any superset of that set gives the same features (each feature is evaluated on
its own, :func:`~vfi_drake.core.shape_batch.features_at`). This loop tests each pair's bounding
balls (about the edges' midpoints, radius half the length plus the core's radius) and then
Ericson's segment–segment distance, the arithmetic of :mod:`vfi_drake.core.shape_kernel`;
the caller widens the distance by a hair so that rounding cannot drop a pair the numpy search
keeps (``tests/test_candidate_kernel.py`` checks the superset).

:func:`pair_cull_kernel` applies the same motion bound to SceneGraph's geometry pairs: which of
them may have come within a distance since their last query (the scene-collision constraint
queries only those, :mod:`vfi_drake.constraints.scene_witness`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def relative_motion_kernel(XA, XB, R0, p0, c, r, has0):
    """``(R, p, δ)``: A's geometry frame in B's (``XA``, ``XB``: 4×4 world poses) and, if
    ``has0``, how far any point of A's core (vertex ball ``c``, ``r``) moved relative to B since
    the relative pose ``(R0, p0)`` (:func:`~vfi_drake.core.shape_cache.motion_bound`; ∞ without)."""
    R = np.empty((3, 3))
    p = np.empty(3)
    for i in range(3):
        for j in range(3):
            R[i, j] = XB[0, i] * XA[0, j] + XB[1, i] * XA[1, j] + XB[2, i] * XA[2, j]
        p[i] = XB[0, i] * (XA[0, 3] - XB[0, 3]) + XB[1, i] * (XA[1, 3] - XB[1, 3]) + XB[2, i] * (XA[2, 3] - XB[2, 3])
    if not has0:
        return R, p, np.inf
    return R, p, _motion_bound(R, p, R0, p0, c, r)


@njit(cache=True)
def _motion_bound(Rr, pr, R0, p0, c, r):
    """δ: how far any point of the ball ``c``, ``r`` moved between the relative poses ``(R0, p0)``
    and ``(Rr, pr)`` (:func:`~vfi_drake.core.shape_cache.motion_bound`)."""
    tr = 0.0
    for i in range(3):
        for j in range(3):
            tr += R0[i, j] * Rr[i, j]
    spin = math.sqrt(max(3.0 - tr, 0.0) + 1e-12)
    mm = 0.0
    for i in range(3):
        mi = ((Rr[i, 0] - R0[i, 0]) * c[0] + (Rr[i, 1] - R0[i, 1]) * c[1] + (Rr[i, 2] - R0[i, 2]) * c[2]
              + pr[i] - p0[i])
        mm += mi * mi
    return math.sqrt(mm) + spin * r


@njit(cache=True)
def edge_candidates_kernel(XA, XB, edgesA, edgesB, radA, radB, ballA, ballB, far, base):
    """Ids ``base + ia·E_B + ib`` (increasing) of the edge pairs of A (pose ``XA`` 4×4, edges
    ``edgesA`` (E_A, 2, 3) in its frame, core radius ``radA``) and B whose segment distance minus
    both radii is below ``far``; ``ballA``, ``ballB``: the radii of balls about the shapes' origins
    holding them (an edge farther than ``far`` from the other's ball has no candidate)."""
    EA, EB = edgesA.shape[0], edgesB.shape[0]
    wA = np.empty((EA, 2, 3))
    wB = np.empty((EB, 2, 3))
    for e in range(EA):
        for s in range(2):
            for j in range(3):
                wA[e, s, j] = (XA[j, 0] * edgesA[e, s, 0] + XA[j, 1] * edgesA[e, s, 1] + XA[j, 2] * edgesA[e, s, 2]
                               + XA[j, 3])
    for e in range(EB):
        for s in range(2):
            for j in range(3):
                wB[e, s, j] = (XB[j, 0] * edgesB[e, s, 0] + XB[j, 1] * edgesB[e, s, 1] + XB[j, 2] * edgesB[e, s, 2]
                               + XB[j, 3])
    mA, mB = np.empty((EA, 3)), np.empty((EB, 3))
    hA, hB = np.empty(EA), np.empty(EB)
    for e in range(EA):
        L = 0.0
        for j in range(3):
            mA[e, j] = 0.5 * (wA[e, 0, j] + wA[e, 1, j])
            L += (wA[e, 1, j] - wA[e, 0, j]) ** 2
        hA[e] = 0.5 * math.sqrt(L) + radA
    for e in range(EB):
        L = 0.0
        for j in range(3):
            mB[e, j] = 0.5 * (wB[e, 0, j] + wB[e, 1, j])
            L += (wB[e, 1, j] - wB[e, 0, j]) ** 2
        hB[e] = 0.5 * math.sqrt(L) + radB
    # Edges whose ball stays ``far`` from the other shape's ball (about its origin) drop out first.
    nearA = np.empty(EA, dtype=np.int64)
    nearB = np.empty(EB, dtype=np.int64)
    kA = kB = 0
    for e in range(EA):
        g0, g1, g2 = mA[e, 0] - XB[0, 3], mA[e, 1] - XB[1, 3], mA[e, 2] - XB[2, 3]
        if math.sqrt(g0 * g0 + g1 * g1 + g2 * g2) - hA[e] - ballB < far:
            nearA[kA] = e
            kA += 1
    for e in range(EB):
        g0, g1, g2 = mB[e, 0] - XA[0, 3], mB[e, 1] - XA[1, 3], mB[e, 2] - XA[2, 3]
        if math.sqrt(g0 * g0 + g1 * g1 + g2 * g2) - hB[e] - ballA < far:
            nearB[kB] = e
            kB += 1
    out = np.empty(kA * kB, dtype=np.int64)
    w = 0
    for xa in range(kA):
        ia = nearA[xa]
        for xb in range(kB):
            ib = nearB[xb]
            g0, g1, g2 = mA[ia, 0] - mB[ib, 0], mA[ia, 1] - mB[ib, 1], mA[ia, 2] - mB[ib, 2]
            if math.sqrt(g0 * g0 + g1 * g1 + g2 * g2) - hA[ia] - hB[ib] >= far:
                continue  # the segments lie in these balls: no closer than their gap
            u0, u1, u2 = wA[ia, 1, 0] - wA[ia, 0, 0], wA[ia, 1, 1] - wA[ia, 0, 1], wA[ia, 1, 2] - wA[ia, 0, 2]
            v0, v1, v2 = wB[ib, 1, 0] - wB[ib, 0, 0], wB[ib, 1, 1] - wB[ib, 0, 1], wB[ib, 1, 2] - wB[ib, 0, 2]
            r0, r1, r2 = wA[ia, 0, 0] - wB[ib, 0, 0], wA[ia, 0, 1] - wB[ib, 0, 1], wA[ia, 0, 2] - wB[ib, 0, 2]
            a = u0 * u0 + u1 * u1 + u2 * u2
            e = v0 * v0 + v1 * v1 + v2 * v2
            b = u0 * v0 + u1 * v1 + u2 * v2
            c = u0 * r0 + u1 * r1 + u2 * r2
            f = v0 * r0 + v1 * r1 + v2 * r2
            denom = a * e - b * b
            sp = (b * f - c * e) / denom if denom > 1e-18 * max(a * e, 1e-300) else 0.0
            sp = min(max(sp, 0.0), 1.0)
            t = (b * sp + f) / e if e > 0.0 else 0.0
            tc = min(max(t, 0.0), 1.0)
            if t != tc:
                sp = min(max((b * tc - c) / a if a > 0.0 else 0.0, 0.0), 1.0)
            d0 = r0 + sp * u0 - tc * v0
            d1 = r1 + sp * u1 - tc * v1
            d2 = r2 + sp * u2 - tc * v2
            if math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) - radA - radB < far:
                out[w] = base + ia * EB + ib
                w += 1
    return out[:w].copy()


@njit(cache=True)
def _reading_bound(Rr, pr, R0, p0, c, r, d0):
    """``d0 − δ``: what a distance of ``d0`` at the relative pose ``(R0, p0)`` still guarantees at
    ``(Rr, pr)`` (δ as in :func:`relative_motion_kernel`, about the ball ``c``, ``r``)."""
    return d0 - _motion_bound(Rr, pr, R0, p0, c, r)


@njit(cache=True)
def pair_cull_kernel(mg, fg, g_slot, g_R, g_p, R, p, ball_c, ball_r, R0, p0, d0, valid, threshold, out):
    """The geometry pairs that may lie within ``threshold`` now: writes their indices
    (increasing) into ``out`` and returns how many.

    Pair ``s`` moves geometry ``mg[s]`` relative to ``fg[s]`` (indices into the per-geometry
    arrays: body slot ``g_slot``, pose in the body ``g_R``, ``g_p``, a ball ``ball_c``,
    ``ball_r`` in its frame holding it, ``ball_r < 0``: none; ``mg < 0``: a geometry without a
    body pose here); ``R``, ``p``: the bodies' world poses. Each pair keeps its last two
    readings ``k = 0`` (the latest), ``1``: with ``valid[s, k]``, it was at distance
    ``d0[s, k]`` at the relative pose ``(R0[s, k], p0[s, k])``. Every distance is 1-Lipschitz in
    the relative motion, so a reading guarantees ``d0 − δ`` now (δ as in
    :func:`relative_motion_kernel`), and the pair is left out when both readings guarantee more
    than ``threshold``: a reading that overstates its distance (a GJK outlier) is not enough.
    Every pair taken has its latest reading moved to ``k = 1`` and its current relative pose
    written into ``R0[s, 0]``, ``p0[s, 0]`` with ``valid[s, 0] = False`` (the caller sets
    ``d0[s, 0]`` and ``valid[s, 0]`` once it has the distance)."""
    k = 0
    # Scratch, allocated once (an allocation per pair would cost more than its arithmetic).
    RA = np.empty((3, 3))
    RF = np.empty((3, 3))
    Rr = np.empty((3, 3))
    pA = np.empty(3)
    pF = np.empty(3)
    pr = np.empty(3)
    for s in range(mg.shape[0]):
        a, f = mg[s], fg[s]
        if a < 0 or f < 0 or ball_r[a] < 0.0:
            valid[s, 0] = valid[s, 1] = False
            out[k] = s
            k += 1
            continue
        ba, bf = g_slot[a], g_slot[f]
        # World poses of both geometries: R_WG = R_WB R_BG, p_WG = R_WB p_BG + p_WB.
        for i in range(3):
            for j in range(3):
                RA[i, j] = R[ba, i, 0] * g_R[a, 0, j] + R[ba, i, 1] * g_R[a, 1, j] + R[ba, i, 2] * g_R[a, 2, j]
                RF[i, j] = R[bf, i, 0] * g_R[f, 0, j] + R[bf, i, 1] * g_R[f, 1, j] + R[bf, i, 2] * g_R[f, 2, j]
            pA[i] = R[ba, i, 0] * g_p[a, 0] + R[ba, i, 1] * g_p[a, 1] + R[ba, i, 2] * g_p[a, 2] + p[ba, i]
            pF[i] = R[bf, i, 0] * g_p[f, 0] + R[bf, i, 1] * g_p[f, 1] + R[bf, i, 2] * g_p[f, 2] + p[bf, i]
        # A's frame in F's: Rr = R_WFᵀ R_WA, pr = R_WFᵀ (p_WA − p_WF).
        for i in range(3):
            for j in range(3):
                Rr[i, j] = RF[0, i] * RA[0, j] + RF[1, i] * RA[1, j] + RF[2, i] * RA[2, j]
            pr[i] = RF[0, i] * (pA[0] - pF[0]) + RF[1, i] * (pA[1] - pF[1]) + RF[2, i] * (pA[2] - pF[2])
        if valid[s, 0] and valid[s, 1]:
            c, r = ball_c[a], ball_r[a]
            if (_reading_bound(Rr, pr, R0[s, 0], p0[s, 0], c, r, d0[s, 0]) > threshold
                    and _reading_bound(Rr, pr, R0[s, 1], p0[s, 1], c, r, d0[s, 1]) > threshold):
                continue
        for i in range(3):
            for j in range(3):
                R0[s, 1, i, j] = R0[s, 0, i, j]
                R0[s, 0, i, j] = Rr[i, j]
            p0[s, 1, i] = p0[s, 0, i]
            p0[s, 0, i] = pr[i]
        d0[s, 1] = d0[s, 0]
        valid[s, 1] = valid[s, 0]
        valid[s, 0] = False
        out[k] = s
        k += 1
    return k


__all__ = ["relative_motion_kernel", "edge_candidates_kernel", "pair_cull_kernel"]
