"""The numpy reference of :func:`vfi_drake.core.shape_batch.features_at` (its implementation until the
compiled kernel of :mod:`vfi_drake.core.shape_kernel` replaced it): known features of a shape pair
at several poses in one batch of array operations.

:func:`features_at` is :func:`~vfi_drake.core.shape_features.pair_features` with ``ids`` — the
features a :class:`~vfi_drake.core.shape_cache.FeatureCache` kept as candidates — evaluated at P
pose pairs at once: the nominal and the finite-difference shifted query of the scene's feature
rows share every array operation. At the few dozen features of a pair the cost is the number of
numpy calls, not their size, so the batch also measures the vertices of A against B and those of
B against A as one set of points against one *merged* polytope (both hulls' faces and vertices,
each point offset to see only the other shape's: ``point_core_distance``'s ``offsets``) when
both shapes are polytopes.
"""

from __future__ import annotations

import numpy as np

from vfi_drake.core.shape_features import ConvexCore, Features, crossing, point_core_distance, segment_segment

_MERGED: dict = {}
_GROUPS = np.array([0, 1], dtype=np.intp)


def _merged(core_A: ConvexCore, core_B: ConvexCore):
    """The polytope of B's and A's faces, vertices and triangles (in that order; each in its own
    frame) and the offsets that leave a point of group 0 (A's vertices) only B's, of group 1
    only A's (cached per pair of cores)."""
    key = (id(core_A), id(core_B))
    hit = _MERGED.get(key)
    if hit is not None and hit[0] is core_A and hit[1] is core_B:
        return hit[2]
    FB, FA = len(core_B.planes), len(core_A.planes)
    VB, VA = len(core_B.vertices), len(core_A.vertices)
    K = max(core_A.face_edges.shape[1], core_B.face_edges.shape[1])

    def rims(core):
        pad = np.tile(np.array([0.0, 0.0, 0.0, -1.0]), (len(core.face_edges), K - core.face_edges.shape[1], 1))
        return np.concatenate([core.face_edges, pad], axis=1)

    merged = ConvexCore("polytope", np.maximum(core_A.half, core_B.half), 0.0,
                        np.vstack([core_B.vertices, core_A.vertices]), np.zeros((0, 2, 3)), "merged",
                        np.concatenate([core_B.triangles, core_A.triangles]),
                        np.vstack([core_B.planes, core_A.planes]), 0.0, None,
                        np.concatenate([core_B.triangle_face, core_A.triangle_face + FB]),
                        np.concatenate([rims(core_B), rims(core_A)]))
    on_planes = np.zeros((2, FB + FA))
    on_planes[0, FB:] = on_planes[1, :FB] = -np.inf
    on_vertices = np.zeros((2, VB + VA))
    on_vertices[0, VB:] = on_vertices[1, :VB] = np.inf
    _MERGED[key] = (core_A, core_B, (merged, on_planes, on_vertices))
    return merged, on_planes, on_vertices


def _both_against(core_A, which_A, RA, oA, core_B, which_B, RB, oB, max_distance):
    """Vertices ``which_A`` of polytope A against B and ``which_B`` of B against A at P poses, as
    one merged point query: ``(d, n, v, c)`` of each side, (P, m) or (P, m, 3), as
    :func:`_wanted_against`'s."""
    merged, on_planes, on_vertices = _merged(core_A, core_B)
    P, mA, mB = len(RA), len(which_A), len(which_B)
    vA = core_A.vertices[which_A] @ RA.transpose(0, 2, 1) + oA[:, None, :]  # (P, mA, 3)
    vB = core_B.vertices[which_B] @ RB.transpose(0, 2, 1) + oB[:, None, :]
    # Each side in the other's frame: A's points of every pose, then B's.
    p = np.concatenate([((vA - oB[:, None, :]) @ RB).reshape(-1, 3), ((vB - oA[:, None, :]) @ RA).reshape(-1, 3)])
    group = np.repeat(_GROUPS, (P * mA, P * mB))
    d, n_S, c_S = point_core_distance(merged, p, max_distance, (on_planes[group], on_vertices[group]))
    k = P * mA
    RBt, RAt = RB.transpose(0, 2, 1), RA.transpose(0, 2, 1)
    return ((d[:k].reshape(P, mA), n_S[:k].reshape(P, mA, 3) @ RBt, vA, c_S[:k].reshape(P, mA, 3) @ RBt + oB[:, None, :]),
            (d[k:].reshape(P, mB), n_S[k:].reshape(P, mB, 3) @ RAt, vB, c_S[k:].reshape(P, mB, 3) @ RAt + oA[:, None, :]))


def _wanted_against(core_v: ConvexCore, which: np.ndarray, R_v: np.ndarray, o_v: np.ndarray,
                    core_s: ConvexCore, R_s: np.ndarray, o_s: np.ndarray, max_distance: float):
    """The vertices ``which`` of ``core_v`` against the solid ``core_s`` at P poses at once
    (``R_*`` (P, 3, 3), ``o_*`` (P, 3)): world d (P, m), n (from s to v), vertex points and core
    points (P, m, 3); beyond ``max_distance``, d is a lower bound."""
    P, V = len(R_v), core_v.vertices[which]
    v_W = V @ R_v.transpose(0, 2, 1) + o_v[:, None, :]  # (P, m, 3)
    if not len(V):
        return np.zeros((P, 0)), v_W, v_W, v_W
    d, n_S, c_S = point_core_distance(core_s, ((v_W - o_s[:, None, :]) @ R_s).reshape(-1, 3),
                                      max_distance + core_v.radius)
    Rt = R_s.transpose(0, 2, 1)
    return ((d - core_v.radius).reshape(P, -1), n_S.reshape(P, -1, 3) @ Rt, v_W,
            c_S.reshape(P, -1, 3) @ Rt + o_s[:, None, :])


def features_at(core_A: ConvexCore, X_WA: np.ndarray, core_B: ConvexCore, X_WB: np.ndarray, ids: np.ndarray,
                max_distance, ids_sorted: bool = False) -> list[Features]:
    """:func:`~vfi_drake.core.shape_features.pair_features` with ``ids`` at P pose pairs at
    once (``X_WA``, ``X_WB``: (P, 4, 4); ``max_distance``: one per pose or one for all): per
    pose, the features ``ids`` that exist there within its ``max_distance``, in increasing id
    order. ``ids_sorted``: ``ids`` is already a sorted array without repeats."""
    X_WA, X_WB = np.asarray(X_WA, float).reshape(-1, 4, 4), np.asarray(X_WB, float).reshape(-1, 4, 4)
    P = len(X_WA)
    md = np.broadcast_to(np.asarray(max_distance, float), (P,))
    RA, oA, RB, oB = X_WA[:, :3, :3], X_WA[:, :3, 3], X_WB[:, :3, :3], X_WB[:, :3, 3]
    VA, VB, EB = len(core_A.vertices), len(core_B.vertices), len(core_B.edges)
    if not ids_sorted:
        ids = np.unique(np.asarray(ids, dtype=np.intp))  # sorted: A's vertices, B's, then the edge pairs
    nA, nV = np.searchsorted(ids, (VA, VA + VB))
    far = float(md.max())
    # n from B to A's vertex, and from A to B's vertex.
    if core_A.kind == core_B.kind == "polytope" and 0 < nA < nV:
        (dA, nA_W, vA, cB), (dB, nB_W, vB, cA) = _both_against(core_A, ids[:nA], RA, oA, core_B, ids[nA:nV] - VA,
                                                               RB, oB, far)
    else:
        dA, nA_W, vA, cB = _wanted_against(core_A, ids[:nA], RA, oA, core_B, RB, oB, far)
        dB, nB_W, vB, cA = _wanted_against(core_B, ids[nA:nV] - VA, RB, oB, core_A, RA, oA, far)
    d = np.concatenate([dA, dB], axis=1)
    n, pA, pB = (np.concatenate(x, axis=1) for x in ((nA_W, -nB_W), (vA, cA), (cB, vB)))
    out_ids = np.broadcast_to(ids[:nV], (P, nV))
    sel = d < md[:, None]
    if nV < len(ids):
        pair = ids[nV:] - VA - VB
        ia, ib = pair // EB, pair % EB
        eA = (core_A.edges[ia][None] @ RA.transpose(0, 2, 1)[:, None] + oA[:, None, None]).reshape(-1, 2, 3)
        eB = (core_B.edges[ib][None] @ RB.transpose(0, 2, 1)[:, None] + oB[:, None, None]).reshape(-1, 2, 3)
        a0, a1, b0, b1 = eA[:, 0], eA[:, 1], eB[:, 0], eB[:, 1]
        dist, s, t, pa, pb = segment_segment(a0, a1, b0, b1)
        de = (dist - core_A.radius - core_B.radius).reshape(P, -1)
        keep = crossing(a0, a1, b0, b1, dist, s, t).reshape(P, -1) & (de < md[:, None])
        ne = (pa - pb) / np.maximum(dist, 1e-300)[:, None]
        d = np.concatenate([d, de], axis=1)
        n, pA, pB = (np.concatenate([x, y.reshape(P, -1, 3)], axis=1) for x, y in ((n, ne), (pA, pa), (pB, pb)))
        out_ids = np.concatenate([out_ids, np.broadcast_to(ids[nV:], (P, len(pair)))], axis=1)
        sel = np.concatenate([sel, keep], axis=1)
    return [Features(d[k][sel[k]], n[k][sel[k]], pA[k][sel[k]], pB[k][sel[k]], out_ids[k][sel[k]], core_A, core_B)
            for k in range(P)]


__all__ = ["features_at"]
