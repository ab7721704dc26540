"""The compiled glue of :meth:`~vfi_drake.constraints.scene_features.FeatureRows.terms` around
the feature kernel (numba, ``@njit(cache=True)``): a control step's feature rows came from two
dozen numpy calls on arrays of a dozen rows (each a few microseconds, more with the caches cold
between steps), now from one call each of

* :func:`body_stack_kernel`: the visited pairs' body poses, stacked (pair, side, state, 4, 4) for
  one matmul with their geometries' poses in the bodies (the matmul stays numpy's: its BLAS
  rounds differently from a plain loop);
* :func:`select_kernel`: of the feature kernel's output (:func:`~vfi_drake.core.shape_kernel.feature_kernel`,
  per pair and state the features that exist there), the ``count`` closest at the first state
  in a stable sort (``list.sort``'s order), their distances, normals, points, ids and body
  slots, and the same features at the second state, matched by id.

Every output value is a copy of an input value (no arithmetic), so the results are those of the
numpy version bit for bit (``tests/test_feature_rows_fused.py``).
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit


@njit(cache=True)
def body_stack_kernel(R, p, ks, S, P):
    """``out[r, side, 0]`` (n, 2, P, 4, 4): the 4×4 pose ``[[R, p], [0, 1]]`` of body slot
    ``ks[2r + side]`` (``R`` (m, 3, 3), ``p`` (m, 3)); with ``P == 2`` also
    ``out[r, side, 1] = S[2r + side]`` (``S`` (2n, 4, 4))."""
    n2 = ks.shape[0]
    out = np.empty((n2 // 2, 2, P, 4, 4))
    for a in range(n2):
        r, side, b = a // 2, a % 2, ks[a]
        for i in range(3):
            for j in range(3):
                out[r, side, 0, i, j] = R[b, i, j]
            out[r, side, 0, i, 3] = p[b, i]
            out[r, side, 0, 3, i] = 0.0
        out[r, side, 0, 3, 3] = 1.0
        if P == 2:
            for i in range(4):
                for j in range(4):
                    out[r, side, 1, i, j] = S[a, i, j]
    return out


@njit(cache=True)
def _find(ids, lo, hi, x):
    """The index of ``x`` in the sorted ``ids[lo:hi]`` (absolute), or -1."""
    end = hi
    while lo < hi:
        mid = (lo + hi) // 2
        if ids[mid] < x:
            lo = mid + 1
        else:
            hi = mid
    return lo if lo < end and ids[lo] == x else -1


@njit(cache=True)
def select_kernel(d, n, pA, pB, ids, cnt, start, count, slotA, slotB, rowA, rowB, shifted):
    """Of the features of S pairs at P states (``d`` (P, M), ``n``, ``pA``, ``pB`` (P, M, 3),
    ``ids`` (P, M): pair s's at state k in columns ``start[s]`` to ``start[s] + cnt[s, k]``, ids
    ascending), the ``count`` closest at state 0 over all pairs, in a stable sort by distance
    of the pairs' features in pair order: their ``d``, ``n``, ``pA``, ``pB``, ``ids``, pair
    ``rank``, body slots ``sA``, ``sB`` and rows ``jA``, ``jB`` (from the per-pair ``slotA``,
    ``slotB``, ``rowA``, ``rowB``); with ``shifted``, ``moved`` (the selected features that exist
    at state 1, by their place in the selection) and their ``p1A``, ``p1B``, ``n1`` there.
    Stacked (fewer arrays to return): ``(d, [n, pA, pB], [ids, rank], [sA, sB, jA, jB], moved,
    [p1A, p1B, n1])``, each row of a stack C-ordered."""
    S = cnt.shape[0]
    total = 0
    for s in range(S):
        total += cnt[s, 0]
    D = np.empty(total)
    col = np.empty(total, dtype=np.int64)
    pair = np.empty(total, dtype=np.int64)
    w = 0
    for s in range(S):
        for j in range(cnt[s, 0]):
            D[w] = d[0, start[s] + j]
            col[w] = start[s] + j
            pair[w] = s
            w += 1
    order = np.argsort(D, kind="mergesort")  # stable
    k = min(count, total)
    dd = np.empty(k)
    F = np.empty((3, k, 3))  # n, pA, pB
    I = np.empty((2, k), dtype=np.int64)  # ids, pair rank
    Sl = np.empty((4, k), dtype=np.intp)  # sA, sB, jA, jB
    moved = np.empty(k if shifted else 0, dtype=np.intp)
    g = np.empty(k, dtype=np.int64)
    nm = 0
    for t in range(k):
        c, s = col[order[t]], pair[order[t]]
        dd[t] = d[0, c]
        for q in range(3):
            F[0, t, q], F[1, t, q], F[2, t, q] = n[0, c, q], pA[0, c, q], pB[0, c, q]
        I[0, t], I[1, t] = ids[0, c], s
        Sl[0, t], Sl[1, t], Sl[2, t], Sl[3, t] = slotA[s], slotB[s], rowA[s], rowB[s]
        if shifted:
            m = _find(ids[1], start[s], start[s] + cnt[s, 1], ids[0, c])
            if m >= 0:
                moved[nm] = t
                g[nm] = m
                nm += 1
    F1 = np.empty((3, nm, 3))  # p1A, p1B, n1
    for e in range(nm):
        for q in range(3):
            F1[0, e, q], F1[1, e, q], F1[2, e, q] = pA[1, g[e], q], pB[1, g[e], q], n[1, g[e], q]
    return dd, F, I, Sl, moved[:nm].copy(), F1


def warm_up() -> float:
    """Compile (or load from numba's cache) both kernels in the signatures
    :meth:`~vfi_drake.constraints.scene_features.FeatureRows.terms` calls them with; the seconds
    it took (0 when this process has them already)."""
    if body_stack_kernel.signatures and select_kernel.signatures:
        return 0.0
    t0 = time.perf_counter()
    R, p, ks = np.zeros((2, 3, 3)), np.zeros((2, 3)), np.zeros(2, dtype=np.int64)
    for P in (1, 2):
        body_stack_kernel(R, p, ks, np.zeros((2 * (P - 1), 4, 4)), P)
        one = np.zeros(1, dtype=np.int64)
        for shifted in (False, True):
            select_kernel(np.zeros((P, 1)), np.zeros((P, 1, 3)), np.zeros((P, 1, 3)), np.zeros((P, 1, 3)),
                          np.zeros((P, 1), dtype=np.int64), np.ones((1, P), dtype=np.int64), one.copy(), 1,
                          one.copy(), one.copy(), one.copy(), one.copy(), shifted)
    return time.perf_counter() - t0


__all__ = ["body_stack_kernel", "select_kernel", "warm_up"]
