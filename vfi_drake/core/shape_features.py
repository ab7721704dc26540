"""Feature distances between boxes and capsules: the smooth pieces of a non-smooth distance.

The distance between two polytopes (or capsules: a segment swept by a ball) is the minimum of
a finite set of *feature* distances, each of which is a smooth function of the two poses:

- every **vertex** of A against the solid B (and every vertex of B against A): the distance
  from a point to a convex set, C¹ with a Lipschitz gradient outside the set;
- every **edge** of A against every edge of B where the closest points are interior to both
  edges and the edges are not parallel (a crossing): there ``d = n̂ᵀ(p_A − p_B)`` with
  ``n̂ ∥ e_A × e_B``, smooth.

The closest pair of two separated convex polytopes is realised by one of them (a face–face or
edge–face contact's closest region is a polygon whose corners are vertices or edge crossings),
and each feature distance is ≥ the true distance (its points belong to the shapes), so
``d(A, B) = min over the features`` exactly. SceneGraph reports one witness pair per geometry
pair — one feature, the current minimum — and the distance has a kink wherever the minimum
switches from one feature to another (a box edge rocking on a face). A VFI row on that single
witness lets the next feature dip below ``d_safe`` in every control period; rows on all the
features near the minimum do not (``scene_collision``'s ``feature_rows``, docs/collisions.md).

A shape is described by its *core* (a box, a segment along the local z axis, or a point) swept
by a ball of ``radius``: a box is a box core of radius 0, a capsule a segment core, a sphere a
point core. All functions are plain numpy and vectorised over the points or edge pairs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

_PARALLEL_SIN = 1e-6  # |e_A × e_B| / (|e_A||e_B|) below this: parallel edges, no crossing feature
_INTERIOR = 1e-9  # an edge parameter within this of 0 or 1 is an end point, covered by the vertex features


_SHAPE_NAME = {"box": "box", "segment": "capsule", "point": "sphere"}


@dataclass(frozen=True)
class ConvexCore:
    """A convex shape in its geometry frame G: a core (box, z-segment or point) ⊕ a ball.

    ``half``: box half-extents, or ``(0, 0, half_length)`` for a segment, zeros for a point;
    ``vertices`` (V, 3) and ``edges`` (E, 2, 3) of the core, in G.
    """

    kind: Literal["box", "segment", "point"]
    half: np.ndarray
    radius: float
    vertices: np.ndarray
    edges: np.ndarray

    @property
    def name(self) -> str:
        return _SHAPE_NAME[self.kind]


def box_core(size) -> ConvexCore:
    """A box of full side lengths ``size`` (x, y, z), centred on G."""
    half = 0.5 * np.asarray(size, dtype=float).reshape(3)
    if np.any(~np.isfinite(half)) or np.any(half <= 0.0):
        raise ValueError(f"box size = {list(np.asarray(size, float).ravel())}: must be three positive numbers")
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    vertices = signs * half
    # Edges join vertices differing in exactly one sign: 12 of them.
    edges = [(vertices[i], vertices[j]) for i in range(8) for j in range(i + 1, 8)
             if np.count_nonzero(signs[i] != signs[j]) == 1]
    return ConvexCore("box", half, 0.0, vertices, np.array(edges))


def capsule_core(radius: float, length: float) -> ConvexCore:
    """A capsule along G's z axis: the segment z ∈ [−length/2, length/2] swept by ``radius``."""
    if not (np.isfinite(radius) and radius > 0.0 and np.isfinite(length) and length >= 0.0):
        raise ValueError(f"capsule radius = {radius}, length = {length}: need radius > 0 and length ≥ 0")
    hl = 0.5 * float(length)
    ends = np.array([[0.0, 0.0, -hl], [0.0, 0.0, hl]])
    return ConvexCore("segment", np.array([0.0, 0.0, hl]), float(radius), ends, ends[None, :, :])


def sphere_core(radius: float) -> ConvexCore:
    """A sphere centred on G: a point swept by ``radius``."""
    if not (np.isfinite(radius) and radius > 0.0):
        raise ValueError(f"sphere radius = {radius}: must be > 0")
    return ConvexCore("point", np.zeros(3), float(radius), np.zeros((1, 3)), np.zeros((0, 2, 3)))


def point_core_distance(core: ConvexCore, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed distance from points ``p`` (N, 3, in G) to the shape (core ⊕ ball).

    Returns ``(d, n, c)``: ``d`` (N,) the distance (negative inside), ``n`` (N, 3) the unit
    gradient of ``d`` with respect to ``p``, ``c`` (N, 3) the closest point of the core, so the
    closest surface point is ``c + radius·n``. Outside the core the gradient is
    ``(p − c)/‖p − c‖``; inside a box core it is the normal of the nearest face.
    """
    p = np.atleast_2d(np.asarray(p, dtype=float))
    c = np.clip(p, -core.half, core.half)
    r = p - c
    dist = np.linalg.norm(r, axis=1)
    outside = dist > 1e-12
    n = np.zeros_like(p)
    n[outside] = r[outside] / dist[outside, None]
    d = dist.copy()
    inside = ~outside
    if np.any(inside):
        if core.kind == "box":
            # Penetration depth to the nearest face, its outward normal.
            gap = core.half - np.abs(p[inside])
            axis = np.argmin(gap, axis=1)
            rows = np.arange(len(axis))
            d[inside] = -gap[rows, axis]
            ni = np.zeros((len(axis), 3))
            ni[rows, axis] = np.where(p[inside][rows, axis] >= 0.0, 1.0, -1.0)
            n[inside] = ni
        else:
            # On the segment or point itself: any direction is a gradient; take G's x.
            n[inside] = np.array([1.0, 0.0, 0.0])
    return d - core.radius, n, c


def segment_segment(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Closest points of segments ``a0–a1`` and ``b0–b1`` (each (N, 3)), vectorised.

    Returns ``(d, s, t, pa, pb)``: the distance, the parameters ``s, t ∈ [0, 1]`` and the closest
    points ``pa = a0 + s (a1 − a0)``, ``pb = b0 + t (b1 − b0)``. Parallel (or degenerate)
    segments get one valid closest pair.
    """
    a0, a1, b0, b1 = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (a0, a1, b0, b1))
    u, w, r = a1 - a0, b1 - b0, a0 - b0
    a = np.einsum("ij,ij->i", u, u)
    e = np.einsum("ij,ij->i", w, w)
    b = np.einsum("ij,ij->i", u, w)
    c = np.einsum("ij,ij->i", u, r)
    f = np.einsum("ij,ij->i", w, r)
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > 1e-18 * np.maximum(a * e, 1e-300), (b * f - c * e) / denom, 0.0)
        s = np.clip(s, 0.0, 1.0)
        t = np.where(e > 0.0, (b * s + f) / e, 0.0)
        # t outside [0, 1]: clamp it and recompute s for the clamped t.
        t_c = np.clip(t, 0.0, 1.0)
        s = np.where(t != t_c, np.clip(np.where(a > 0.0, (b * t_c - c) / a, 0.0), 0.0, 1.0), s)
    t = t_c
    pa = a0 + s[:, None] * u
    pb = b0 + t[:, None] * w
    return np.linalg.norm(pa - pb, axis=1), s, t, pa, pb


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product (np.cross's axis handling costs more than the product here)."""
    return np.stack((a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), axis=1)


@dataclass
class Features:
    """Feature distances of one shape pair, in world coordinates (k features).

    ``d`` (k,) distances (radii subtracted), ``n`` (k, 3) unit normals from B towards A,
    ``p_A``/``p_B`` (k, 3) points of the cores of A and B on the feature's normal line (fixed in
    their bodies for the Jacobian), ``ids`` (k,) integer feature identifiers, stable while the
    feature exists (:meth:`label` spells one out).
    """

    d: np.ndarray
    n: np.ndarray
    p_A: np.ndarray
    p_B: np.ndarray
    ids: np.ndarray
    core_A: ConvexCore
    core_B: ConvexCore

    def __len__(self) -> int:
        return len(self.d)

    def label(self, j: int) -> str:
        """E.g. ``vertex 3 of box A`` or ``edge 1 of box A × edge 7 of box B``."""
        i = int(self.ids[j])
        VA, VB, EB = len(self.core_A.vertices), len(self.core_B.vertices), len(self.core_B.edges)
        if i < VA:
            return f"vertex {i} of {self.core_A.name} A"
        if i < VA + VB:
            return f"vertex {i - VA} of {self.core_B.name} B"
        ia, ib = divmod(i - VA - VB, EB)
        return f"edge {ia} of {self.core_A.name} A × edge {ib} of {self.core_B.name} B"


def _vertices_against(core_v: ConvexCore, R_v: np.ndarray, o_v: np.ndarray,
                      core_s: ConvexCore, R_s: np.ndarray, o_s: np.ndarray):
    """Vertices of ``core_v`` (pose R_v, o_v) against the solid ``core_s``: world d, n (from s
    to v), vertex points, core points."""
    v_W = core_v.vertices @ R_v.T + o_v
    d, n_S, c_S = point_core_distance(core_s, (v_W - o_s) @ R_s)
    return d - core_v.radius, n_S @ R_s.T, v_W, c_S @ R_s.T + o_s


_EDGE_PAIRS: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}


def _edge_pairs(EA: int, EB: int) -> tuple[np.ndarray, np.ndarray]:
    if (EA, EB) not in _EDGE_PAIRS:
        ia, ib = np.meshgrid(np.arange(EA), np.arange(EB), indexing="ij")
        _EDGE_PAIRS[EA, EB] = (ia.ravel(), ib.ravel())
    return _EDGE_PAIRS[EA, EB]


def _point_segment_distance(p: np.ndarray, e: np.ndarray) -> np.ndarray:
    """Distance from the point ``p`` (3,) to each segment of ``e`` (E, 2, 3)."""
    u = e[:, 1] - e[:, 0]
    w = p - e[:, 0]
    t = np.clip(np.einsum("ij,ij->i", w, u) / np.maximum(np.einsum("ij,ij->i", u, u), 1e-300), 0.0, 1.0)
    return np.linalg.norm(w - t[:, None] * u, axis=1)


def pair_features(core_A: ConvexCore, X_WA: np.ndarray, core_B: ConvexCore, X_WB: np.ndarray,
                  max_distance: float = np.inf, ids: np.ndarray | None = None) -> Features:
    """All feature distances of the pair (module docstring) up to ``max_distance``, or only the
    features ``ids`` (as returned in :attr:`Features.ids`) that still exist.

    ``X_WA``, ``X_WB``: 4×4 poses of the geometry frames in the world.
    """
    RA, oA = X_WA[:3, :3], X_WA[:3, 3]
    RB, oB = X_WB[:3, :3], X_WB[:3, 3]
    dA, nA, vA, cB = _vertices_against(core_A, RA, oA, core_B, RB, oB)  # n from B to A's vertex
    dB, nB, vB, cA = _vertices_against(core_B, RB, oB, core_A, RA, oA)  # n from A to B's vertex
    VA, VB = len(dA), len(dB)
    ds, ns, pAs, pBs, idl = [dA, dB], [nA, -nB], [vA, cA], [cB, vB], [np.arange(VA + VB)]
    EA, EB = len(core_A.edges), len(core_B.edges)
    if EA and EB:
        eA = core_A.edges @ RA.T + oA  # (EA, 2, 3)
        eB = core_B.edges @ RB.T + oB
        if ids is not None:
            pair = np.asarray(ids)[np.asarray(ids) >= VA + VB] - VA - VB
            ia, ib = pair // EB, pair % EB
        else:
            ia, ib = _edge_pairs(EA, EB)
            if np.isfinite(max_distance):
                # An edge farther than max_distance from the other shape's bounding ball has no
                # feature within range: drop it before the pairwise solve.
                near_A = _point_segment_distance(oB, eA) - _bounding_radius(core_B) - core_A.radius < max_distance
                near_B = _point_segment_distance(oA, eB) - _bounding_radius(core_A) - core_B.radius < max_distance
                keep = near_A[ia] & near_B[ib]
                ia, ib = ia[keep], ib[keep]
        if len(ia):
            a0, a1, b0, b1 = eA[ia, 0], eA[ia, 1], eB[ib, 0], eB[ib, 1]
            dist, s, t, pa, pb = segment_segment(a0, a1, b0, b1)
            ua, ub = a1 - a0, b1 - b0
            sin = np.linalg.norm(_cross(ua, ub), axis=1) / np.maximum(
                np.linalg.norm(ua, axis=1) * np.linalg.norm(ub, axis=1), 1e-300)
            keep = ((s > _INTERIOR) & (s < 1 - _INTERIOR) & (t > _INTERIOR) & (t < 1 - _INTERIOR)
                    & (sin > _PARALLEL_SIN) & (dist > 1e-12) & (dist - core_A.radius - core_B.radius < max_distance))
            if np.any(keep):
                ds.append(dist[keep] - core_A.radius - core_B.radius)
                ns.append((pa[keep] - pb[keep]) / dist[keep, None])
                pAs.append(pa[keep])
                pBs.append(pb[keep])
                idl.append(VA + VB + ia[keep] * EB + ib[keep])
    d = np.concatenate(ds)
    ids_all = np.concatenate(idl)
    sel = d < max_distance
    if ids is not None:
        sel &= np.isin(ids_all, ids)
    return Features(d[sel], np.concatenate(ns)[sel], np.concatenate(pAs)[sel], np.concatenate(pBs)[sel],
                    ids_all[sel], core_A, core_B)


def _bounding_radius(core: ConvexCore) -> float:
    return float(np.linalg.norm(core.half)) + core.radius


__all__ = ["ConvexCore", "box_core", "capsule_core", "sphere_core", "point_core_distance", "segment_segment",
           "Features", "pair_features"]
