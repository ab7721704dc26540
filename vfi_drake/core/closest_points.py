"""Closest points between primitive pieces of convex cores, vectorised: a point and a triangle
(Ericson, Real-Time Collision Detection §5.1.5) and two segments (§5.1.9). Used by
:mod:`vfi_drake.core.shape_features` for the polytope point distance and the edge features."""

from __future__ import annotations

import numpy as np


def closest_on_triangle_pairs(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest point (M, 3) of triangle ``(a[i], b[i], c[i])`` to ``p[i]`` (all (M, 3)):
    :func:`closest_on_triangles` for given point–triangle pairs."""
    return _closest_on_triangles(p, a, b, c)


def closest_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Closest points (N, T, 3) of the triangles ``(a, b, c)`` (each (T, 3)) to the points ``p``
    (N, 3), by the Voronoi regions of the triangle (Ericson, Real-Time Collision Detection §5.1.5)."""
    return _closest_on_triangles(p[:, None, :], a, b, c)


def _closest_on_triangles(P: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Ericson's closest point on triangles, broadcast over the leading axes of ``P, a, b, c``."""
    def dot(x, y):
        return np.einsum("...k,...k->...", x, y)

    ab, ac = b - a, c - a
    ap, bp, cp = P - a, P - b, P - c
    d1, d2 = dot(ab, ap), dot(ac, ap)
    d3, d4 = dot(ab, bp), dot(ac, bp)
    d5, d6 = dot(ab, cp), dot(ac, cp)
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v_in, w_in = vb / denom, vc / denom
        t_ab = d1 / (d1 - d3)
        t_ac = d2 / (d2 - d6)
        t_bc = (d4 - d3) / ((d4 - d3) + (d5 - d6))
    out = a + v_in[..., None] * ab + w_in[..., None] * ac  # interior
    regions = [
        ((va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0), b + t_bc[..., None] * (c - b)),
        ((vb <= 0) & (d2 >= 0) & (d6 <= 0), a + t_ac[..., None] * ac),
        ((d6 >= 0) & (d5 <= d6), np.broadcast_to(c, out.shape)),
        ((vc <= 0) & (d1 >= 0) & (d3 <= 0), a + t_ab[..., None] * ab),
        ((d3 >= 0) & (d4 <= d3), np.broadcast_to(b, out.shape)),
        ((d1 <= 0) & (d2 <= 0), np.broadcast_to(a, out.shape)),
    ]
    # Later entries take precedence, in Ericson's order of tests (a, b, ab, c, ac, bc, interior).
    for mask, value in regions:
        out = np.where(mask[..., None], value, out)
    return out


def segment_segment(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Closest points of segments ``a0–a1`` and ``b0–b1`` (each (N, 3)), vectorised.

    Returns ``(d, s, t, pa, pb)``: the distance, the parameters ``s, t ∈ [0, 1]`` and the closest
    points ``pa = a0 + s (a1 − a0)``, ``pb = b0 + t (b1 − b0)``. Parallel (or degenerate)
    segments get one valid closest pair.
    """
    if not all(type(x) is np.ndarray and x.ndim == 2 and x.dtype == np.float64 for x in (a0, a1, b0, b1)):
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


__all__ = ["closest_on_triangle_pairs", "closest_on_triangles", "segment_segment"]
