"""Known features of a shape pair at several poses in one call.

:func:`features_at` is :func:`~vfi_drake.core.shape_features.pair_features` with ``ids`` — the
features a :class:`~vfi_drake.core.shape_cache.FeatureCache` kept as candidates — evaluated at P
pose pairs at once: the nominal and the finite-difference shifted query of the scene's feature
rows share one call. At the few dozen features of a pair the cost of the numpy version was the
number of its array calls, not their size (``benchmarks/README.md``), so the evaluation is one
compiled loop over the features (:mod:`vfi_drake.core.shape_kernel`); the numpy version it
replaced is the tests' reference (``tests/shape_batch_reference.py``).
"""

from __future__ import annotations

import time

import numpy as np

from vfi_drake.core.shape_features import ConvexCore, Features, box_core, capsule_core, cylinder_core, sphere_core
from vfi_drake.core.candidate_kernel import edge_candidates_kernel, relative_motion_kernel
from vfi_drake.core.shape_kernel import feature_kernel, packed

#: How much wider (m) :func:`candidate_ids` searches than asked: rounding never drops a feature
#: the numpy search keeps.
CANDIDATE_SLACK = 1e-9


def features_at(core_A: ConvexCore, X_WA: np.ndarray, core_B: ConvexCore, X_WB: np.ndarray, ids: np.ndarray,
                max_distance, ids_sorted: bool = False) -> list[Features]:
    """:func:`~vfi_drake.core.shape_features.pair_features` with ``ids`` at P pose pairs at
    once (``X_WA``, ``X_WB``: (P, 4, 4); ``max_distance``: one per pose or one for all): per
    pose, the features ``ids`` that exist there within its ``max_distance``, in increasing id
    order. ``ids_sorted``: ``ids`` is already a sorted array without repeats. One call of the
    compiled kernel (:mod:`vfi_drake.core.shape_kernel`)."""
    def c(x, dtype=float):  # C-ordered and writable: one compiled signature
        f = x.flags if type(x) is np.ndarray and x.dtype == dtype else None
        return x if f is not None and f.c_contiguous and f.writeable else np.require(x, dtype, ("C", "W"))

    X_WA, X_WB = c(np.asarray(X_WA, float).reshape(-1, 4, 4)), c(np.asarray(X_WB, float).reshape(-1, 4, 4))
    P = len(X_WA)
    md = np.empty(P)
    md[:] = max_distance
    if not ids_sorted:
        ids = np.unique(np.asarray(ids, dtype=np.intp))  # sorted: A's vertices, B's, then the edge pairs
    d, n, pA, pB, out_ids, count = feature_kernel(X_WA, X_WB, md, c(ids, dtype=np.int64), *packed(core_A),
                                                  *packed(core_B))
    return [Features(d[k, :m], n[k, :m], pA[k, :m], pB[k, :m], out_ids[k, :m], core_A, core_B)
            for k, m in enumerate(count.tolist())]


def kernel_features(core_A: ConvexCore, X_WA: np.ndarray, core_B: ConvexCore, X_WB: np.ndarray, ids: np.ndarray,
                    md: np.ndarray) -> tuple:
    """:func:`features_at`'s kernel call as it returns, without the :class:`Features` objects:
    ``(d, n, p_A, p_B, ids, count)``, per pose k (of P) the first ``count[k]`` entries of
    ``d[k]``, ``n[k]``, ... (the same numbers). ``X_WA``, ``X_WB`` (P, 4, 4) and ``md`` (P,) C-ordered,
    writable float arrays; ``ids`` sorted, without repeats (int64, as :func:`candidate_ids`
    returns them)."""
    if not (type(ids) is np.ndarray and ids.dtype == np.int64 and ids.flags.c_contiguous and ids.flags.writeable):
        ids = np.require(ids, np.int64, ("C", "W"))
    return feature_kernel(X_WA, X_WB, md, ids, *packed(core_A), *packed(core_B))


def candidate_ids(core_A: ConvexCore, X_WA: np.ndarray, core_B: ConvexCore, X_WB: np.ndarray,
                  max_distance: float) -> np.ndarray:
    """The ids (sorted) of :func:`~vfi_drake.core.shape_features.pair_features` with
    ``candidates=True`` within ``max_distance`` (finite), or a few more: the vertices within it
    (the compiled feature kernel) and the edge pairs whose segments come that close
    (:mod:`vfi_drake.core.candidate_kernel`), both searched ``CANDIDATE_SLACK`` wider."""
    pa, pb = packed(core_A), packed(core_B)
    VA, VB = len(pa[8]), len(pb[8])
    far = float(max_distance) + CANDIDATE_SLACK
    XA = np.require(np.asarray(X_WA, float).reshape(4, 4), float, ("C", "W"))
    XB = np.require(np.asarray(X_WB, float).reshape(4, 4), float, ("C", "W"))
    md = np.full(1, far)
    *_, out_ids, count = feature_kernel(XA[None], XB[None], md, np.arange(VA + VB, dtype=np.int64), *pa, *pb)
    vertices = out_ids[0, :count[0]]
    if not (len(pa[9]) and len(pb[9])):
        return vertices.copy()
    edges = edge_candidates_kernel(XA, XB, pa[9], pb[9], pa[2], pb[2], float(core_A.bounding_radius),
                                   float(core_B.bounding_radius), far, VA + VB)
    return np.concatenate((vertices, edges))


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernel through :func:`features_at`, which gives it
    its one signature; returns the seconds it took (0 when this process has it already: every
    scene-collision constraint built calls this)."""
    if feature_kernel.signatures and edge_candidates_kernel.signatures and relative_motion_kernel.signatures:
        return 0.0
    t0 = time.perf_counter()
    cores = (box_core([0.1, 0.2, 0.3]), cylinder_core(0.05, 0.2), capsule_core(0.02, 0.1), sphere_core(0.03))
    X_B = np.eye(4)
    X_B[:3, 3] = 0.1
    for a in cores[:2]:
        for b in cores:
            ids = np.arange(len(a.vertices) + len(b.vertices) + len(a.edges) * len(b.edges))
            features_at(a, np.stack([np.eye(4)] * 2), b, np.stack([X_B] * 2), ids, [0.1, np.inf], ids_sorted=True)
            candidate_ids(a, np.eye(4), b, X_B, 0.1)
    relative_motion_kernel(np.eye(4), X_B, np.eye(3), np.zeros(3), np.zeros(3), 0.1, True)  # FeatureCache's test
    return time.perf_counter() - t0


__all__ = ["features_at", "kernel_features", "candidate_ids", "CANDIDATE_SLACK", "warm_up"]
