"""Feature distances between convex shapes: the smooth pieces of a non-smooth distance.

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

A shape is described by its *core* swept by a ball of ``radius``: a box is a box core of
radius 0, a capsule a segment core (along the local z axis), a sphere a point core, a convex
mesh a *polytope* core (its hull's vertices, edges and triangles). A cylinder has no finite feature
set — its rims are circles, and against a flat face the closest point runs round them, jumping
from one rim to the other as it tilts through parallel — so it is described by the prism on the
circumscribed regular polygon of its cross-section, with enough sides that the prism lies at
most ``excess`` (0.1 mm) outside it: the prism contains the cylinder, so a distance kept by its
features is kept by the cylinder, and every prism feature is smooth. All functions are plain
numpy and vectorised over the points or edge pairs.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Literal

import numpy as np

from vfi_drake.core.closest_points import closest_on_triangle_pairs, closest_on_triangles, segment_segment

_PARALLEL_SIN = 1e-6  # |e_A × e_B| / (|e_A||e_B|) below this: parallel edges, no crossing feature
_INTERIOR = 1e-9  # an edge parameter within this of 0 or 1 is an end point, covered by the vertex features


#: How far a cylinder's circumscribed prism may lie outside the cylinder (m).
CYLINDER_EXCESS = 5e-4
_MAX_PRISM_SIDES = 256


@dataclass(frozen=True)
class ConvexCore:
    """A convex shape in its geometry frame G: a core (box, z-segment, point or polytope) ⊕ a ball.

    ``half``: box half-extents, ``(0, 0, half_length)`` for a segment, zeros for a point, the
    vertices' bounding half-extents for a polytope; ``vertices`` (V, 3) and ``edges`` (E, 2, 3)
    of the core, in G; for a polytope ``triangles`` (T, 3, 3) of its boundary and
    ``planes`` (F, 4) ``[n, b]`` with outward unit ``n`` (inside: ``n·p ≤ b`` for all).
    ``excess``: how far the core's surface may lie outside the true shape (a cylinder's prism);
    ``name``: the shape's name in feature labels; ``edge_index`` (E, 2): each edge's vertices;
    ``triangle_face`` (T,): the face (row of ``planes``) each triangle lies in; ``face_edges``
    (F, K, 4): per face, the in-plane inward normals ``m`` and offsets ``o`` of its K boundary
    edges (padded with rows that always hold), a point x of the face's plane lying in the face
    iff ``m·x ≥ o`` for all of them.
    """

    kind: Literal["box", "segment", "point", "polytope"]
    half: np.ndarray
    radius: float
    vertices: np.ndarray
    edges: np.ndarray
    name: str = ""
    triangles: np.ndarray | None = None
    planes: np.ndarray | None = None
    excess: float = 0.0
    edge_index: np.ndarray | None = None
    triangle_face: np.ndarray | None = None
    face_edges: np.ndarray | None = None

    @functools.cached_property
    def bounding_radius(self) -> float:
        """Radius of a ball about G's origin containing the shape."""
        if self.kind == "polytope":
            return float(np.linalg.norm(self.vertices, axis=1).max()) + self.radius
        return float(np.linalg.norm(self.half)) + self.radius

    @functools.cached_property
    def vertex_ball(self) -> tuple[np.ndarray, float]:
        """``(c, r)``: the centre of the core's vertices' bounding box and their largest
        distance from it — a ball holding the core (its own ball not included)."""
        c = 0.5 * (self.vertices.min(axis=0) + self.vertices.max(axis=0))
        return c, float(np.sqrt(np.max(np.einsum("ij,ij->i", self.vertices - c, self.vertices - c))))

    @functools.cached_property
    def rims(self) -> tuple[np.ndarray, np.ndarray]:
        """``face_edges`` split into contiguous in-plane normals (F, K, 3) and offsets (F, K)."""
        return np.ascontiguousarray(self.face_edges[:, :, :3]), np.ascontiguousarray(self.face_edges[:, :, 3])

    @functools.cached_property
    def edge_lengths(self) -> np.ndarray:
        """(E,) lengths of the core's edges."""
        return np.linalg.norm(self.edges[:, 1] - self.edges[:, 0], axis=1)


def box_core(size) -> ConvexCore:
    """A box of full side lengths ``size`` (x, y, z), centred on G."""
    half = 0.5 * np.asarray(size, dtype=float).reshape(3)
    if np.any(~np.isfinite(half)) or np.any(half <= 0.0):
        raise ValueError(f"box size = {list(np.asarray(size, float).ravel())}: must be three positive numbers")
    signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
    vertices = signs * half
    # Edges join vertices differing in exactly one sign: 12 of them.
    index = np.array([(i, j) for i in range(8) for j in range(i + 1, 8) if np.count_nonzero(signs[i] != signs[j]) == 1])
    return ConvexCore("box", half, 0.0, vertices, vertices[index], "box", edge_index=index)


def capsule_core(radius: float, length: float) -> ConvexCore:
    """A capsule along G's z axis: the segment z ∈ [−length/2, length/2] swept by ``radius``."""
    if not (np.isfinite(radius) and radius > 0.0 and np.isfinite(length) and length >= 0.0):
        raise ValueError(f"capsule radius = {radius}, length = {length}: need radius > 0 and length ≥ 0")
    hl = 0.5 * float(length)
    ends = np.array([[0.0, 0.0, -hl], [0.0, 0.0, hl]])
    return ConvexCore("segment", np.array([0.0, 0.0, hl]), float(radius), ends, ends[None, :, :], "capsule",
                      edge_index=np.array([[0, 1]]))


def sphere_core(radius: float) -> ConvexCore:
    """A sphere centred on G: a point swept by ``radius``."""
    if not (np.isfinite(radius) and radius > 0.0):
        raise ValueError(f"sphere radius = {radius}: must be > 0")
    return ConvexCore("point", np.zeros(3), float(radius), np.zeros((1, 3)), np.zeros((0, 2, 3)), "sphere")


def polytope_core(vertices, faces, name: str = "convex", excess: float = 0.0) -> ConvexCore:
    """The convex polytope with ``vertices`` (V, 3) and ``faces`` (lists of vertex indices, each
    a convex planar polygon, counter-clockwise seen from outside): the hull of a convex mesh."""
    V = np.asarray(vertices, dtype=float).reshape(-1, 3)
    if len(V) < 4 or not np.all(np.isfinite(V)):
        raise ValueError(f"polytope: need ≥ 4 finite vertices, got {len(V)}")
    centre = V.mean(axis=0)
    tris, planes, edges, tri_face, face_edges = [], [], set(), [], []
    for face in faces:
        f = [int(i) for i in face]
        if len(f) < 3:
            raise ValueError(f"polytope face {f}: needs ≥ 3 vertices")
        n = np.zeros(3)
        for k in range(1, len(f) - 1):
            n += np.cross(V[f[k]] - V[f[0]], V[f[k + 1]] - V[f[0]])
        n /= np.linalg.norm(n)
        b = float(n @ V[f[0]])
        if n @ centre > b:  # faces given clockwise: flip to outward
            n, b = -n, -b
        planes.append([*n, b])
        tris += [(V[f[0]], V[f[k]], V[f[k + 1]]) for k in range(1, len(f) - 1)]
        tri_face += [len(planes) - 1] * (len(f) - 2)
        mid = V[f].mean(axis=0)
        rims = []
        for k in range(len(f)):
            a, b = V[f[k]], V[f[(k + 1) % len(f)]]
            m = np.cross(n, b - a)
            m /= np.linalg.norm(m)
            if m @ (mid - a) < 0.0:
                m = -m
            rims.append([*m, float(m @ a)])
        face_edges.append(rims)
        edges |= {tuple(sorted((f[k], f[(k + 1) % len(f)]))) for k in range(len(f))}
    index = np.array(sorted(edges))
    half = np.abs(V).max(axis=0)
    K = max(len(r) for r in face_edges)
    rims = np.tile(np.array([0.0, 0.0, 0.0, -1.0]), (len(face_edges), K, 1))  # padding: 0 ≥ −1
    for i, r in enumerate(face_edges):
        rims[i, :len(r)] = r
    return ConvexCore("polytope", half, 0.0, V, V[index], name, np.array(tris), np.array(planes), float(excess), index,
                      np.array(tri_face), rims)


def cylinder_core(radius: float, length: float, excess: float = CYLINDER_EXCESS) -> ConvexCore:
    """A cylinder along G's z axis (``radius``, ``length``, centred) as the prism on its
    circumscribed regular polygon with the fewest sides that keep it within ``excess`` of the
    cylinder (module docstring)."""
    if not (np.isfinite(radius) and radius > 0.0 and np.isfinite(length) and length > 0.0):
        raise ValueError(f"cylinder radius = {radius}, length = {length}: need both > 0")
    # The circumscribed N-gon's corners lie r/cos(π/N) from the axis.
    sides = int(np.clip(np.ceil(np.pi / np.arccos(radius / (radius + excess))), 8, _MAX_PRISM_SIDES))
    R = radius / np.cos(np.pi / sides)
    a = 2.0 * np.pi * (np.arange(sides) + 0.5) / sides
    ring = np.stack([R * np.cos(a), R * np.sin(a)], axis=1)
    hl = 0.5 * float(length)
    V = np.vstack([np.column_stack([ring, np.full(sides, -hl)]), np.column_stack([ring, np.full(sides, hl)])])
    bottom, top = list(range(sides)), list(range(sides, 2 * sides))
    faces = [bottom[::-1], top] + [[i, (i + 1) % sides, sides + (i + 1) % sides, sides + i] for i in range(sides)]
    return polytope_core(V, faces, "cylinder", excess=float(R - radius))


def point_core_distance(core: ConvexCore, p: np.ndarray, max_distance: float = np.inf, offsets=None
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Signed distance from points ``p`` (N, 3, in G) to the shape (core ⊕ ball).

    Returns ``(d, n, c)``: ``d`` (N,) the distance (negative inside), ``n`` (N, 3) the unit
    gradient of ``d`` with respect to ``p``, ``c`` (N, 3) the closest point of the core, so the
    closest surface point is ``c + radius·n``. Outside the core the gradient is
    ``(p − c)/‖p − c‖``; inside a box core it is the normal of the nearest face.
    A polytope's points provably farther than ``max_distance`` get only a lower bound
    ``d ≥ max_distance`` (their farthest face plane), ``n`` that plane's normal and ``c`` the
    point's projection on it: the exact closest point is never needed there. A polytope's
    ``offsets`` ``(on_planes (N, F), on_vertices (N, V))`` are added to each point's face-plane
    distances and squared vertex distances: −inf and +inf leave a face or vertex out (a core
    made of several polytopes, each point measured against one, :mod:`vfi_drake.core.shape_batch`).
    """
    p = np.atleast_2d(np.asarray(p, dtype=float))
    if core.kind == "polytope":
        return _point_polytope_distance(core, p, max_distance, offsets)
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


# Slack (m) on the face tests of the polytope distance below: rounding must not drop the face
# that holds the closest point.
_FACE_SLACK = 1e-9


def _point_polytope_distance(core: ConvexCore, p: np.ndarray, max_distance: float = np.inf, offsets=None):
    """:func:`point_core_distance` for a polytope core: outside, the closest point over its
    boundary triangles; inside, the depth below the nearest face plane (the core point is the
    point itself, as for a box).

    Outside, the largest face-plane distance ``s_max`` bounds the distance from below (the
    polytope lies in every face's half-space) and the nearest vertex ``u`` from above. The
    closest point lies on a face the point sees (``s_f > 0``: ``p − c`` is in the normal cone
    at ``c``) and a triangle is no closer than its plane, so only the triangles with
    ``0 < s_f ≤ u`` can hold it: the others are skipped, exactly. And where the projection of the
    point on the plane of ``s_max`` lies in that face, it is a point of the polytope at the lower
    bound's distance: the closest point, with no triangle search."""
    planes = core.planes
    s = p @ planes[:, :3].T - planes[:, 3]  # (N, F) signed plane distances
    if offsets is not None:
        s += offsets[0]
    f = np.argmax(s, axis=1)
    rows = np.arange(len(p))
    s_max = s[rows, f]
    inside = s_max <= 0.0
    d = s_max.copy()
    n = planes[f, :3].copy()
    c = p - s_max[:, None] * n
    c[inside] = p[inside]
    exact = np.flatnonzero(~inside & (s_max - core.radius < max_distance))
    if len(exact):
        m, o = core.rims
        fe = f[exact]
        on_face = np.all(np.einsum("nkj,nj->nk", m[fe], c[exact]) >= o[fe], axis=1)
        exact = exact[~on_face]
    if len(exact):
        po = p[exact]
        V = core.vertices
        diff = po[:, None, :] - V[None, :, :]
        d2 = np.einsum("nvk,nvk->nv", diff, diff)
        upper = np.sqrt(np.min(d2 if offsets is None else d2 + offsets[1][exact], axis=1))
        s_t = s[exact][:, core.triangle_face]  # (Ne, T)
        k, t = np.nonzero((s_t > -_FACE_SLACK) & (s_t <= upper[:, None] + _FACE_SLACK))
        T = core.triangles
        cp = closest_on_triangle_pairs(po[k], T[t, 0], T[t, 1], T[t, 2])
        r = po[k] - cp
        dist2 = np.einsum("ij,ij->i", r, r)
        # The closest candidate of each point (the first triangle among equals).
        order = np.lexsort((dist2, k))
        first = order[np.flatnonzero(np.concatenate(([True], k[order][1:] != k[order][:-1])))]
        best = cp[first]
        r = po - best
        dist = np.linalg.norm(r, axis=1)
        d[exact] = dist
        n[exact] = r / np.maximum(dist, 1e-300)[:, None]
        c[exact] = best
    return d - core.radius, n, c


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product (np.cross's axis handling costs more than the product here)."""
    return np.stack((a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1], a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2],
                     a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]), axis=1)


def crossing(a0, a1, b0, b1, dist, s, t) -> np.ndarray:
    """Which closest-point pairs of the segments ``a0–a1``, ``b0–b1`` (with their
    :func:`segment_segment` results) are edge-crossing features: interior to both edges, the
    edges not parallel, the segments apart."""
    ua, ub = a1 - a0, b1 - b0
    cr = _cross(ua, ub)
    # sin² of the edges' angle against the threshold's square (no square roots).
    sin2 = np.einsum("ij,ij->i", cr, cr) / np.maximum(np.einsum("ij,ij->i", ua, ua) * np.einsum("ij,ij->i", ub, ub),
                                                      1e-300)
    return ((s > _INTERIOR) & (s < 1 - _INTERIOR) & (t > _INTERIOR) & (t < 1 - _INTERIOR)
            & (sin2 > _PARALLEL_SIN**2) & (dist > 1e-12))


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
                      core_s: ConvexCore, R_s: np.ndarray, o_s: np.ndarray, max_distance: float = np.inf,
                      which: np.ndarray | None = None):
    """Vertices of ``core_v`` (pose R_v, o_v; only those indexed by ``which`` if given) against
    the solid ``core_s``: world d, n (from s to v), vertex points, core points; beyond
    ``max_distance``, d is a lower bound (:func:`point_core_distance`)."""
    V = core_v.vertices if which is None else core_v.vertices[which]
    if not len(V):
        empty = np.zeros((0, 3))
        return np.zeros(0), empty, empty, empty
    v_W = V @ R_v.T + o_v
    d, n_S, c_S = point_core_distance(core_s, (v_W - o_s) @ R_s, max_distance + core_v.radius)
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


def _edge_lower_bound(core: ConvexCore, d_vertices: np.ndarray) -> np.ndarray:
    """A lower bound of each edge's feature distances from its end vertices' (module docstring)."""
    if core.edge_index is None:
        return np.full(len(core.edges), -np.inf)
    return 0.5 * (d_vertices[core.edge_index[:, 0]] + d_vertices[core.edge_index[:, 1]] - core.edge_lengths)


def pair_features(core_A: ConvexCore, X_WA: np.ndarray, core_B: ConvexCore, X_WB: np.ndarray,
                  max_distance: float = np.inf, ids: np.ndarray | None = None, candidates: bool = False) -> Features:
    """All feature distances of the pair (module docstring) up to ``max_distance``, or only the
    features ``ids`` (as returned in :attr:`Features.ids`) that still exist
    (:func:`vfi_drake.core.shape_batch.features_at` does the latter at several poses at once).

    ``X_WA``, ``X_WB``: 4×4 poses of the geometry frames in the world. ``candidates``: also
    every edge pair whose segments come within ``max_distance``, crossing or not (their ``d`` is
    the segment distance, ``n`` meaningless): every feature that can exist within
    ``max_distance − δ`` after the shapes move by δ relative to each other
    (:mod:`vfi_drake.core.shape_cache`).
    """
    RA, oA = X_WA[:3, :3], X_WA[:3, 3]
    RB, oB = X_WB[:3, :3], X_WB[:3, 3]
    VA, VB = len(core_A.vertices), len(core_B.vertices)
    if ids is None:
        which_A = which_B = None
        id_vertices = np.arange(VA + VB)
    else:
        ids = np.unique(ids)  # sorted: A's vertices, B's, then the edge pairs
        nA, nV = np.searchsorted(ids, (VA, VA + VB))
        which_A, which_B = ids[:nA], ids[nA:nV] - VA
        id_vertices = ids[:nV]
    # n from B to A's vertex, and from A to B's vertex.
    dA, nA, vA, cB = _vertices_against(core_A, RA, oA, core_B, RB, oB, max_distance, which_A)
    dB, nB, vB, cA = _vertices_against(core_B, RB, oB, core_A, RA, oA, max_distance, which_B)
    ds, ns, pAs, pBs, idl = [dA, dB], [nA, -nB], [vA, cA], [cB, vB], [id_vertices]
    EA, EB = len(core_A.edges), len(core_B.edges)
    if EA and EB:
        if ids is None and np.isfinite(max_distance):
            # Distances are 1-Lipschitz: along an edge of length L whose ends are d₀ and d₁
            # away, no point is closer than (d₀ + d₁ − L)/2 — the cheapest test, first. Then an
            # edge farther than max_distance from the other shape's bounding ball has no feature
            # within range. Only the edges left are placed in the world.
            near_A = np.flatnonzero(_edge_lower_bound(core_A, dA) < max_distance)
            near_B = np.flatnonzero(_edge_lower_bound(core_B, dB) < max_distance)
            eA = core_A.edges[near_A] @ RA.T + oA  # (nA, 2, 3)
            eB = core_B.edges[near_B] @ RB.T + oB
            kA = np.flatnonzero(_point_segment_distance(oB, eA) - core_B.bounding_radius - core_A.radius < max_distance)
            kB = np.flatnonzero(_point_segment_distance(oA, eB) - core_A.bounding_radius - core_B.radius < max_distance)
            near_A, eA = near_A[kA], eA[kA]
            near_B, eB = near_B[kB], eB[kB]
            # The pairs of near edges only, in the order of the full grid (A's edge major), and of
            # those only the pairs whose edges' bounding balls (about the midpoints, radius half
            # the length) come within range.
            la, lb = np.meshgrid(np.arange(len(near_A)), np.arange(len(near_B)), indexing="ij")
            la, lb = la.ravel(), lb.ravel()
            mA, mB = 0.5 * (eA[:, 0] + eA[:, 1]), 0.5 * (eB[:, 0] + eB[:, 1])
            hA = 0.5 * core_A.edge_lengths[near_A] + core_A.radius
            hB = 0.5 * core_B.edge_lengths[near_B] + core_B.radius
            gap = mA[la] - mB[lb]
            keep = np.sqrt(np.einsum("ij,ij->i", gap, gap)) - hA[la] - hB[lb] < max_distance
            la, lb = la[keep], lb[keep]
            ia, ib = near_A[la], near_B[lb]
        elif ids is not None:
            # Only the edges of the wanted crossings, placed in the world.
            pair = ids[nV:] - VA - VB
            ia, ib = pair // EB, pair % EB
            eA = core_A.edges[ia] @ RA.T + oA
            eB = core_B.edges[ib] @ RB.T + oB
            la = lb = np.arange(len(ia))
        else:
            eA = core_A.edges @ RA.T + oA  # (EA, 2, 3)
            eB = core_B.edges @ RB.T + oB
            ia, ib = la, lb = _edge_pairs(EA, EB)
        if len(ia):
            a0, a1, b0, b1 = eA[la, 0], eA[la, 1], eB[lb, 0], eB[lb, 1]
            dist, s, t, pa, pb = segment_segment(a0, a1, b0, b1)
            keep = dist - core_A.radius - core_B.radius < max_distance
            if not candidates:
                keep &= crossing(a0, a1, b0, b1, dist, s, t)
            if np.any(keep):
                ds.append(dist[keep] - core_A.radius - core_B.radius)
                ns.append((pa[keep] - pb[keep]) / np.maximum(dist[keep, None], 1e-300))
                pAs.append(pa[keep])
                pBs.append(pb[keep])
                idl.append(VA + VB + ia[keep] * EB + ib[keep])
    d = np.concatenate(ds)
    ids_all = np.concatenate(idl)
    sel = d < max_distance  # with ids, every feature evaluated is one of them
    return Features(d[sel], np.concatenate(ns)[sel], np.concatenate(pAs)[sel], np.concatenate(pBs)[sel],
                    ids_all[sel], core_A, core_B)


__all__ = ["ConvexCore", "box_core", "capsule_core", "sphere_core", "polytope_core", "cylinder_core",
           "CYLINDER_EXCESS", "point_core_distance", "closest_on_triangles", "closest_on_triangle_pairs",
           "segment_segment", "Features", "pair_features", "crossing"]
