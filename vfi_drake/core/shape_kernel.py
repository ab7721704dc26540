"""The compiled kernel of :func:`vfi_drake.core.shape_batch.features_at`: known features of a
shape pair at several poses, one loop over the features (numba, ``@njit(cache=True)``).

At the few dozen features of a pair the numpy version's cost was its number of array calls
(a hundred or so per pair and step, each a few microseconds), not their size; the same
arithmetic written as scalar loops and compiled costs a few microseconds in all
(``benchmarks/README.md`` has the measurement). The formulas are those of
:mod:`vfi_drake.core.shape_features` and :mod:`vfi_drake.core.closest_points`, term by term:
the vertex–solid distance (:func:`~vfi_drake.core.shape_features.point_core_distance`: a box,
segment or point core clipped; a polytope by its face planes, the face test, then the
triangles that can hold the closest point), the edge crossings (Ericson's segment–segment
closest points and :func:`~vfi_drake.core.shape_features.crossing`). It agrees with the numpy
reference to rounding (``tests/test_shape_kernel.py``: 1e-12 at random poses).

The first call compiles the kernel (a few seconds; numba caches the machine code beside this
file, so later processes load it): :func:`vfi_drake.core.shape_batch.warm_up` does it on purpose
and returns the time.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from vfi_drake.core.shape_features import ConvexCore

_KINDS = {"box": 0, "segment": 1, "point": 2, "polytope": 3}
_PARALLEL_SIN = 1e-6  # as shape_features: below it, parallel edges
_INTERIOR = 1e-9  # as shape_features: an edge parameter this close to 0 or 1 is an end point
_FACE_SLACK = 1e-9  # as shape_features: slack on the polytope's face tests


@njit(cache=True)
def _fmax(a, b):
    """``max(a, b)`` of two floats (the builtin's generic typing costs compile time)."""
    return a if a > b else b


@njit(cache=True)
def _clip(x, lo, hi):
    """``np.clip`` of one float."""
    return lo if x < lo else (hi if x > hi else x)


@njit(cache=True)
def _closest_on_triangle(x, a, b, c, out):
    """Ericson's closest point of triangle ``(a, b, c)`` to ``x`` into ``out`` (closest_points)."""
    ab0, ab1, ab2 = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    ac0, ac1, ac2 = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    d1 = ab0 * (x[0] - a[0]) + ab1 * (x[1] - a[1]) + ab2 * (x[2] - a[2])
    d2 = ac0 * (x[0] - a[0]) + ac1 * (x[1] - a[1]) + ac2 * (x[2] - a[2])
    if d1 <= 0.0 and d2 <= 0.0:
        out[0], out[1], out[2] = a[0], a[1], a[2]
        return
    d3 = ab0 * (x[0] - b[0]) + ab1 * (x[1] - b[1]) + ab2 * (x[2] - b[2])
    d4 = ac0 * (x[0] - b[0]) + ac1 * (x[1] - b[1]) + ac2 * (x[2] - b[2])
    if d3 >= 0.0 and d4 <= d3:
        out[0], out[1], out[2] = b[0], b[1], b[2]
        return
    vc = d1 * d4 - d3 * d2
    if vc <= 0.0 and d1 >= 0.0 and d3 <= 0.0:
        t = d1 / (d1 - d3)
        out[0], out[1], out[2] = a[0] + t * ab0, a[1] + t * ab1, a[2] + t * ab2
        return
    d5 = ab0 * (x[0] - c[0]) + ab1 * (x[1] - c[1]) + ab2 * (x[2] - c[2])
    d6 = ac0 * (x[0] - c[0]) + ac1 * (x[1] - c[1]) + ac2 * (x[2] - c[2])
    if d6 >= 0.0 and d5 <= d6:
        out[0], out[1], out[2] = c[0], c[1], c[2]
        return
    vb = d5 * d2 - d1 * d6
    if vb <= 0.0 and d2 >= 0.0 and d6 <= 0.0:
        t = d2 / (d2 - d6)
        out[0], out[1], out[2] = a[0] + t * ac0, a[1] + t * ac1, a[2] + t * ac2
        return
    va = d3 * d6 - d5 * d4
    if va <= 0.0 and d4 - d3 >= 0.0 and d5 - d6 >= 0.0:
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        out[0], out[1], out[2] = b[0] + t * (c[0] - b[0]), b[1] + t * (c[1] - b[1]), b[2] + t * (c[2] - b[2])
        return
    denom = va + vb + vc
    v, w = vb / denom, vc / denom
    out[0], out[1], out[2] = a[0] + v * ab0 + w * ac0, a[1] + v * ab1 + w * ac1, a[2] + v * ab2 + w * ac2


@njit(cache=True)
def _point_core(kind, half, radius, planes, rim_m, rim_o, tri, tri_face, verts, x, far, n, c, s, cp):
    """Signed distance of the point ``x`` (core frame) to the shape, ``n`` its gradient and ``c``
    the core point (point_core_distance; ``far``: beyond it a polytope's distance may be the
    face-plane lower bound). ``s`` (F,) and ``cp`` (3,) are scratch."""
    if kind == 3:
        F = planes.shape[0]
        f = 0
        for j in range(F):
            s[j] = x[0] * planes[j, 0] + x[1] * planes[j, 1] + x[2] * planes[j, 2] - planes[j, 3]
            if s[j] > s[f]:
                f = j
        s_max = s[f]
        n[0], n[1], n[2] = planes[f, 0], planes[f, 1], planes[f, 2]
        if s_max <= 0.0:
            c[0], c[1], c[2] = x[0], x[1], x[2]
            return s_max - radius
        for k in range(3):
            c[k] = x[k] - s_max * n[k]
        if not s_max - radius < far:
            return s_max - radius
        on_face = True
        for k in range(rim_m.shape[1]):
            if not (rim_m[f, k, 0] * c[0] + rim_m[f, k, 1] * c[1] + rim_m[f, k, 2] * c[2] >= rim_o[f, k]):
                on_face = False
                break
        if on_face:
            return s_max - radius
        upper2 = math.inf
        for v in range(verts.shape[0]):
            e0, e1, e2 = x[0] - verts[v, 0], x[1] - verts[v, 1], x[2] - verts[v, 2]
            dd = e0 * e0 + e1 * e1 + e2 * e2
            if dd < upper2:
                upper2 = dd
        upper = math.sqrt(upper2)
        best2 = math.inf
        for t in range(tri.shape[0]):
            st = s[tri_face[t]]
            if st > -_FACE_SLACK and st <= upper + _FACE_SLACK:
                _closest_on_triangle(x, tri[t, 0], tri[t, 1], tri[t, 2], cp)
                r0, r1, r2 = x[0] - cp[0], x[1] - cp[1], x[2] - cp[2]
                dd = r0 * r0 + r1 * r1 + r2 * r2
                if dd < best2:
                    best2 = dd
                    c[0], c[1], c[2] = cp[0], cp[1], cp[2]
        r0, r1, r2 = x[0] - c[0], x[1] - c[1], x[2] - c[2]
        dist = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
        q = _fmax(dist, 1e-300)
        n[0], n[1], n[2] = r0 / q, r1 / q, r2 / q
        return dist - radius
    for k in range(3):
        c[k] = _clip(x[k], -half[k], half[k])
    r0, r1, r2 = x[0] - c[0], x[1] - c[1], x[2] - c[2]
    dist = math.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
    if dist > 1e-12:
        n[0], n[1], n[2] = r0 / dist, r1 / dist, r2 / dist
        return dist - radius
    n[0], n[1], n[2] = 0.0, 0.0, 0.0
    if kind == 0:
        axis = 0
        for k in range(1, 3):
            if half[k] - abs(x[k]) < half[axis] - abs(x[axis]):
                axis = k
        n[axis] = 1.0 if x[axis] >= 0.0 else -1.0
        return -(half[axis] - abs(x[axis])) - radius
    n[0] = 1.0
    return dist - radius


@njit(cache=True)
def _place(R, o, p, out):
    """``out = R p + o``."""
    for j in range(3):
        out[j] = R[j, 0] * p[0] + R[j, 1] * p[1] + R[j, 2] * p[2] + o[j]


@njit(cache=True)
def _vertex_feature(R_v, o_v, vert, r_v, R_s, o_s, kind, half, radius, planes, rim_m, rim_o, tri, tri_face,
                    verts, far, n_out, pv_out, ps_out, x, nS, cS, s, cp):
    """A vertex of one shape (pose ``R_v, o_v``, ball ``r_v``) against the other's solid: the
    distance, the normal from the solid to the vertex, the vertex and the solid's core point."""
    _place(R_v, o_v, vert, pv_out)
    for j in range(3):
        x[j] = ((pv_out[0] - o_s[0]) * R_s[0, j] + (pv_out[1] - o_s[1]) * R_s[1, j]
                + (pv_out[2] - o_s[2]) * R_s[2, j])
    d = _point_core(kind, half, radius, planes, rim_m, rim_o, tri, tri_face, verts, x, far + r_v, nS, cS, s, cp)
    for j in range(3):
        n_out[j] = R_s[j, 0] * nS[0] + R_s[j, 1] * nS[1] + R_s[j, 2] * nS[2]
    _place(R_s, o_s, cS, ps_out)
    return d - r_v


@njit(cache=True)
def feature_kernel(XA, XB, md, ids, kA, halfA, radA, planesA, rimmA, rimoA, triA, tfA, vertsA, edgesA,
                   kB, halfB, radB, planesB, rimmB, rimoB, triB, tfB, vertsB, edgesB):
    """The features ``ids`` (sorted: A's vertices, B's, then edge pairs ``ia·E_B + ib``) at the
    P pose pairs ``XA``, ``XB`` (P, 4, 4) that exist there within ``md`` (P,): per pose k the
    first ``count[k]`` entries of ``d`` (P, m), ``n`` (P, m, 3) from B to A, ``pA``, ``pB``
    (P, m, 3) and ``out_ids`` (P, m), in the order of ``ids``."""
    P, m = XA.shape[0], ids.shape[0]
    VA, VB, EB = vertsA.shape[0], vertsB.shape[0], edgesB.shape[0]
    d = np.empty((P, m))
    n = np.zeros((P, m, 3))
    pA = np.zeros((P, m, 3))
    pB = np.zeros((P, m, 3))
    out_ids = np.zeros((P, m), dtype=np.int64)
    count = np.zeros(P, dtype=np.int64)
    keep = np.zeros((P, m), dtype=np.bool_)
    x, nS, cS, cp = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    s = np.empty(planesA.shape[0] + planesB.shape[0] + 1)
    a0, a1, b0, b1 = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    RAk, RBk, oAk, oBk = np.empty((3, 3)), np.empty((3, 3)), np.empty(3), np.empty(3)
    for k in range(P):
        far = md[k]
        for a in range(3):  # this pose's rotations and origins, as C-ordered scratch arrays
            oAk[a], oBk[a] = XA[k, a, 3], XB[k, a, 3]
            for b in range(3):
                RAk[a, b], RBk[a, b] = XA[k, a, b], XB[k, a, b]
        w = 0
        for j in range(m):
            i = ids[j]
            if i < VA + VB:
                # One call site for both sides' vertices (half the compiled code): a vertex of
                # A against B, or of B against A with the normal turned to point from B to A.
                if i < VA:
                    Rv, ov, vert, rv, Rs, os_, pv, ps, sign = RAk, oAk, vertsA[i], radA, RBk, oBk, pA[k, j], pB[k, j], 1.0
                    ks, hs, rs, pls, rms, ros, trs, tfs, vss = kB, halfB, radB, planesB, rimmB, rimoB, triB, tfB, vertsB
                else:
                    Rv, ov, vert, rv, Rs, os_, pv, ps, sign = (RBk, oBk, vertsB[i - VA], radB, RAk, oAk, pB[k, j],
                                                               pA[k, j], -1.0)
                    ks, hs, rs, pls, rms, ros, trs, tfs, vss = kA, halfA, radA, planesA, rimmA, rimoA, triA, tfA, vertsA
                d[k, j] = _vertex_feature(Rv, ov, vert, rv, Rs, os_, ks, hs, rs, pls, rms, ros, trs, tfs, vss, far,
                                          n[k, j], pv, ps, x, nS, cS, s, cp)
                if sign < 0.0:
                    for q in range(3):
                        n[k, j, q] = -n[k, j, q]
                keep[k, j] = d[k, j] < far
            else:
                ia, ib = (i - VA - VB) // EB, (i - VA - VB) % EB
                _place(RAk, oAk, edgesA[ia, 0], a0)
                _place(RAk, oAk, edgesA[ia, 1], a1)
                _place(RBk, oBk, edgesB[ib, 0], b0)
                _place(RBk, oBk, edgesB[ib, 1], b1)
                u0, u1, u2 = a1[0] - a0[0], a1[1] - a0[1], a1[2] - a0[2]
                w0, w1, w2 = b1[0] - b0[0], b1[1] - b0[1], b1[2] - b0[2]
                r0, r1, r2 = a0[0] - b0[0], a0[1] - b0[1], a0[2] - b0[2]
                a = u0 * u0 + u1 * u1 + u2 * u2
                e = w0 * w0 + w1 * w1 + w2 * w2
                b = u0 * w0 + u1 * w1 + u2 * w2
                c = u0 * r0 + u1 * r1 + u2 * r2
                f = w0 * r0 + w1 * r1 + w2 * r2
                denom = a * e - b * b
                sp = (b * f - c * e) / denom if denom > 1e-18 * _fmax(a * e, 1e-300) else 0.0
                sp = _clip(sp, 0.0, 1.0)
                t = (b * sp + f) / e if e > 0.0 else 0.0
                tc = _clip(t, 0.0, 1.0)
                if t != tc:
                    sp = _clip((b * tc - c) / a if a > 0.0 else 0.0, 0.0, 1.0)
                pa0, pa1, pa2 = a0[0] + sp * u0, a0[1] + sp * u1, a0[2] + sp * u2
                pb0, pb1, pb2 = b0[0] + tc * w0, b0[1] + tc * w1, b0[2] + tc * w2
                g0, g1, g2 = pa0 - pb0, pa1 - pb1, pa2 - pb2
                dist = math.sqrt(g0 * g0 + g1 * g1 + g2 * g2)
                d[k, j] = dist - radA - radB
                q = _fmax(dist, 1e-300)
                n[k, j, 0], n[k, j, 1], n[k, j, 2] = g0 / q, g1 / q, g2 / q
                pA[k, j, 0], pA[k, j, 1], pA[k, j, 2] = pa0, pa1, pa2
                pB[k, j, 0], pB[k, j, 1], pB[k, j, 2] = pb0, pb1, pb2
                c0, c1, c2 = u1 * w2 - u2 * w1, u2 * w0 - u0 * w2, u0 * w1 - u1 * w0
                sin2 = (c0 * c0 + c1 * c1 + c2 * c2) / _fmax(a * e, 1e-300)
                keep[k, j] = (sp > _INTERIOR and sp < 1 - _INTERIOR and tc > _INTERIOR and tc < 1 - _INTERIOR
                              and sin2 > _PARALLEL_SIN**2 and dist > 1e-12 and d[k, j] < far)
            if keep[k, j]:  # compact in place: w <= j, so nothing not yet read is overwritten
                d[k, w] = d[k, j]
                for q in range(3):
                    n[k, w, q], pA[k, w, q], pB[k, w, q] = n[k, j, q], pA[k, j, q], pB[k, j, q]
                out_ids[k, w] = i
                w += 1
        count[k] = w
    return d, n, pA, pB, out_ids, count


_PACKED: dict = {}


def packed(core: ConvexCore) -> tuple:
    """The kernel's arguments for one core (cached per core object): kind code, half-extents,
    radius, planes (F, 4), rim normals (F, K, 3) and offsets (F, K), triangles (T, 3, 3), their
    faces (T,), vertices (V, 3) and edges (E, 2, 3); empty arrays where the core has none."""
    hit = _PACKED.get(id(core))
    if hit is not None and hit[0] is core:
        return hit[1]
    poly = core.kind == "polytope"

    def fresh(x, dtype=float):  # a writable C-ordered copy: every core gives the same signature
        return np.array(x, dtype=dtype, order="C")

    out = (_KINDS[core.kind], fresh(core.half), float(core.radius),
           fresh(core.planes if poly else np.zeros((0, 4))),
           fresh(core.rims[0] if poly else np.zeros((0, 1, 3))), fresh(core.rims[1] if poly else np.zeros((0, 1))),
           fresh(core.triangles if poly else np.zeros((0, 3, 3))),
           fresh(core.triangle_face if poly else np.zeros(0), np.int64),
           fresh(core.vertices), fresh(core.edges).reshape(-1, 2, 3))
    _PACKED[id(core)] = (core, out)
    return out


__all__ = ["feature_kernel", "packed"]
