"""The pair kernels of :mod:`vfi_drake.core.geometry` in plain-float arithmetic, for small groups.

:class:`~vfi_drake.core.distances.DistanceBatch` groups its pairs by kind; a group of one or two
pairs (the paper's torso–arm pairs, for example) costs numpy ~1 µs of call overhead per array
operation and next to nothing in arithmetic, so a kernel of ~30 array operations costs tens of
microseconds. The functions here take one pair's 12-column row ``X = [a0, a1, b0, b1]`` (and its
velocities ``Xd``) as Python floats and return ``(value, gradient (12 floats), curvature)``:
the same formulas in the same operation order as the vectorised kernels; they agree to rounding
(numpy's dot products may fuse multiply-adds: a few ulp, ``tests/test_geometry.py`` compares
them on random input, the parallel branch of line–line included).

:func:`scalar_group` evaluates a group of pairs through them and returns the arrays the
vectorised kernels return; :func:`scalar_rows` does the same for pairs of several kinds at once
(the batch evaluates all its small groups in one such call).

:func:`quadratic_kernel` is the other way round, for large groups: one vectorised kernel for the
rows of several kinds whose distance is a product of two linear selections of the row (planes,
angles, point–point), bit for bit what their own kernels give.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

from vfi_drake.core.geometry import PARALLEL_EPS, Kernel, vecdot

_PARALLEL_EPS2 = PARALLEL_EPS**2


def _p2p(x, xd):
    d0, d1, d2 = x[0] - x[6], x[1] - x[7], x[2] - x[8]
    g0, g1, g2 = 2.0 * d0, 2.0 * d1, 2.0 * d2
    grad = [g0, g1, g2, 0.0, 0.0, 0.0, -g0, -g1, -g2, 0.0, 0.0, 0.0]
    value = d0 * d0 + d1 * d1 + d2 * d2
    if xd is None:
        return value, grad, None
    e0, e1, e2 = xd[0] - xd[6], xd[1] - xd[7], xd[2] - xd[8]
    return value, grad, 2.0 * (e0 * e0 + e1 * e1 + e2 * e2)


def _p2plane(x, xd):
    n0, n1, n2 = x[9], x[10], x[11]
    r0, r1, r2 = x[0] - x[6], x[1] - x[7], x[2] - x[8]
    grad = [n0, n1, n2, 0.0, 0.0, 0.0, -n0, -n1, -n2, r0, r1, r2]
    value = n0 * r0 + n1 * r1 + n2 * r2
    if xd is None:
        return value, grad, None
    e0, e1, e2 = xd[0] - xd[6], xd[1] - xd[7], xd[2] - xd[8]
    return value, grad, 2.0 * (xd[9] * e0 + xd[10] * e1 + xd[11] * e2)


def _angle(x, xd):
    e0, e1, e2 = x[3] - x[9], x[4] - x[10], x[5] - x[11]
    g0, g1, g2 = 2.0 * e0, 2.0 * e1, 2.0 * e2
    grad = [0.0, 0.0, 0.0, g0, g1, g2, 0.0, 0.0, 0.0, -g0, -g1, -g2]
    value = e0 * e0 + e1 * e1 + e2 * e2
    if xd is None:
        return value, grad, None
    f0, f1, f2 = xd[3] - xd[9], xd[4] - xd[10], xd[5] - xd[11]
    return value, grad, 2.0 * (f0 * f0 + f1 * f1 + f2 * f2)


def _cross(a0, a1, a2, b0, b1, b2):
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


def _cross_norm2(r, l, rd, ld):
    """geometry._cross_norm2 on 3-tuples: ``(h, ∂h/∂r, ∂h/∂l, ḧ)``."""
    u = _cross(*r, *l)
    lu = _cross(*l, *u)
    ur = _cross(*u, *r)
    h = u[0] * u[0] + u[1] * u[1] + u[2] * u[2]
    g_r = (2.0 * lu[0], 2.0 * lu[1], 2.0 * lu[2])
    g_l = (2.0 * ur[0], 2.0 * ur[1], 2.0 * ur[2])
    if rd is None:
        return h, g_r, g_l, None
    a = _cross(*rd, *l)
    b = _cross(*r, *ld)
    c = _cross(*rd, *ld)
    w0, w1, w2 = a[0] + b[0], a[1] + b[1], a[2] + b[2]
    curv = 2.0 * (w0 * w0 + w1 * w1 + w2 * w2) + 4.0 * (u[0] * c[0] + u[1] * c[1] + u[2] * c[2])
    return h, g_r, g_l, curv


def _p2l(x, xd):
    r = (x[0] - x[6], x[1] - x[7], x[2] - x[8])
    l = (x[9], x[10], x[11])
    if xd is None:
        h, g_r, g_l, curv = _cross_norm2(r, l, None, None)
    else:
        h, g_r, g_l, curv = _cross_norm2(r, l, (xd[0] - xd[6], xd[1] - xd[7], xd[2] - xd[8]), (xd[9], xd[10], xd[11]))
    return h, [*g_r, 0.0, 0.0, 0.0, -g_r[0], -g_r[1], -g_r[2], *g_l], curv


def _l2l_general(x, xd, c, M):
    la0, la1, la2, lb0, lb1, lb2 = x[3], x[4], x[5], x[9], x[10], x[11]
    c0, c1, c2 = c
    d0, d1, d2 = x[6] - x[0], x[7] - x[1], x[8] - x[2]
    s = d0 * c0 + d1 * c1 + d2 * c2
    inv_M = 1.0 / M
    w = 2.0 * s * inv_M
    gd0, gd1, gd2 = w * c0, w * c1, w * c2
    t = w * s * inv_M
    gc0, gc1, gc2 = w * d0 - t * c0, w * d1 - t * c1, w * d2 - t * c2
    xa = _cross(lb0, lb1, lb2, gc0, gc1, gc2)
    xb = _cross(gc0, gc1, gc2, la0, la1, la2)
    grad = [-gd0, -gd1, -gd2, *xa, gd0, gd1, gd2, *xb]
    if xd is None:
        return s * s * inv_M, grad, None
    lad, lbd = (xd[3], xd[4], xd[5]), (xd[9], xd[10], xd[11])
    e0, e1, e2 = xd[6] - xd[0], xd[7] - xd[1], xd[8] - xd[2]
    p = _cross(*lad, lb0, lb1, lb2)
    q = _cross(la0, la1, la2, *lbd)
    r = _cross(*lad, *lbd)
    cd0, cd1, cd2 = p[0] + q[0], p[1] + q[1], p[2] + q[2]
    cdd0, cdd1, cdd2 = 2.0 * r[0], 2.0 * r[1], 2.0 * r[2]
    s_dot = (e0 * c0 + e1 * c1 + e2 * c2) + (d0 * cd0 + d1 * cd1 + d2 * cd2)
    s_ddot = 2.0 * (e0 * cd0 + e1 * cd1 + e2 * cd2) + (d0 * cdd0 + d1 * cdd1 + d2 * cdd2)
    N, N_dot, N_ddot = s * s, 2.0 * s * s_dot, 2.0 * s_dot * s_dot + 2.0 * s * s_ddot
    M_dot = 2.0 * (c0 * cd0 + c1 * cd1 + c2 * cd2)
    M_ddot = 2.0 * (cd0 * cd0 + cd1 * cd1 + cd2 * cd2) + 2.0 * (c0 * cdd0 + c1 * cdd1 + c2 * cdd2)
    curv = inv_M * (N_ddot - inv_M * (2.0 * N_dot * M_dot + N * M_ddot) + 2.0 * N * (M_dot * M_dot) * (inv_M * inv_M))
    return N * inv_M, grad, curv


def _l2l_parallel(x, xd):
    la, lb = (x[3], x[4], x[5]), (x[9], x[10], x[11])
    sigma = 1.0 if la[0] * lb[0] + la[1] * lb[1] + la[2] * lb[2] >= 0.0 else -1.0
    l_bar = (0.5 * (la[0] + sigma * lb[0]), 0.5 * (la[1] + sigma * lb[1]), 0.5 * (la[2] + sigma * lb[2]))
    r = (x[6] - x[0], x[7] - x[1], x[8] - x[2])
    if xd is None:
        h, g_r, g_l, curv = _cross_norm2(r, l_bar, None, None)
    else:
        l_bar_dot = (0.5 * (xd[3] + sigma * xd[9]), 0.5 * (xd[4] + sigma * xd[10]), 0.5 * (xd[5] + sigma * xd[11]))
        h, g_r, g_l, curv = _cross_norm2(r, l_bar, (xd[6] - xd[0], xd[7] - xd[1], xd[8] - xd[2]), l_bar_dot)
    half = (0.5 * g_l[0], 0.5 * g_l[1], 0.5 * g_l[2])
    return h, [-g_r[0], -g_r[1], -g_r[2], *half, *g_r, sigma * half[0], sigma * half[1], sigma * half[2]], curv


def _l2l(x, xd):
    c = _cross(x[3], x[4], x[5], x[9], x[10], x[11])
    M = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
    if M < _PARALLEL_EPS2:
        return _l2l_parallel(x, xd)
    return _l2l_general(x, xd, c, M)


#: Pair kind -> one-pair plain-float kernel ``(x, xd) -> (value, gradient, curvature)``.
SCALAR_KERNELS: dict[str, Callable] = {
    "point_to_point": _p2p,
    "point_to_line": _p2l,
    "point_to_plane": _p2plane,
    "line_to_line": _l2l,
    "line_to_line_angle": _angle,
}


#: Largest group of a kind that :class:`~vfi_drake.core.distances.DistanceBatch` evaluates
#: here rather than with the vectorised kernel (measured crossovers: the plain-float loop costs
#: ~3 µs a simple pair and ~6–10 µs a line pair, the vectorised kernels 15–25 µs and 60–120 µs
#: a call whatever k is, at these sizes).
SCALAR_MAX_PAIRS: dict[str, int] = {
    "point_to_point": 2,
    "point_to_line": 6,
    "point_to_plane": 3,
    "line_to_line": 8,
    "line_to_line_angle": 3,
}


def scalar_group(kind: str, X: np.ndarray, Xd: np.ndarray | None):
    """A vectorised kernel's result ``(value (k,), gradient (k, 12), curvature (k,) | None)`` for
    the rows ``X`` (k, 12) (and ``Xd``) of one kind, computed pair by pair in plain floats."""
    return scalar_rows((SCALAR_KERNELS[kind],) * len(X), X, Xd)


def scalar_rows(kernels: tuple[Callable, ...], X: np.ndarray, Xd: np.ndarray | None):
    """:func:`scalar_group` for rows of mixed kinds: row ``i`` of ``X`` (and ``Xd``) through
    ``kernels[i]`` (a :data:`SCALAR_KERNELS` entry)."""
    rows = X.tolist()
    if Xd is None:
        out = [fn(x, None) for fn, x in zip(kernels, rows)]
        return np.array([o[0] for o in out]), np.array([o[1] for o in out]), None
    out = [fn(x, xd) for fn, x, xd in zip(kernels, rows, Xd.tolist())]
    return np.array([o[0] for o in out]), np.array([o[1] for o in out]), np.array([o[2] for o in out])


#: Kinds whose value is ``P·Q`` for two linear selections ``P, Q`` of the 12-column row and
#: whose gradient is linear in it: :func:`quadratic_kernel` evaluates rows of several at once.
QUADRATIC_KINDS: tuple[str, ...] = ("point_to_point", "point_to_plane", "line_to_line_angle")


def _quadratic_selection(kind: str) -> np.ndarray:
    """``S`` (12, 18) with ``X @ S = [P, Q, ∇g]`` for one row of ``kind`` (blocks a0, a1, b0, b1):
    point–point ``P = Q = a0 − b0``, ``∇g = (2P, 0, −2P, 0)``; point–plane ``P = b1`` (n),
    ``Q = a0 − b0``, ``∇g = (n, 0, −n, Q)``; angle ``P = Q = a1 − b1``, ``∇g = (0, 2P, 0, −2P)``."""
    S = np.zeros((12, 18))
    eye = np.eye(3)

    def put(out: int, block: int, coef: float) -> None:
        S[3 * block:3 * block + 3, out:out + 3] += coef * eye

    if kind == "point_to_point":
        terms = [(0, 0, 1), (0, 2, -1), (3, 0, 1), (3, 2, -1), (6, 0, 2), (6, 2, -2), (12, 0, -2), (12, 2, 2)]
    elif kind == "point_to_plane":
        terms = [(0, 3, 1), (3, 0, 1), (3, 2, -1), (6, 3, 1), (12, 3, -1), (15, 0, 1), (15, 2, -1)]
    elif kind == "line_to_line_angle":
        terms = [(0, 1, 1), (0, 3, -1), (3, 1, 1), (3, 3, -1), (9, 1, 2), (9, 3, -2), (15, 1, -2), (15, 3, 2)]
    else:
        raise ValueError(f"{kind!r} is not one of {QUADRATIC_KINDS}")
    for out, block, coef in terms:
        put(out, block, coef)
    return S


def quadratic_kernel(kinds) -> tuple[Kernel, Callable[[np.ndarray, np.ndarray], np.ndarray]]:
    """One kernel, and its curvature alone, for rows of the :data:`QUADRATIC_KINDS` (row ``i`` of
    kind ``kinds[i]``): ``value = P·Q``, ``∇g`` and ``ẋᵀ∇²g ẋ = 2 Ṗ·Q̇``, two batched products
    with ±1/±2 selections instead of one set of array operations per kind. Every entry of a
    selection product has at most two non-zero terms, each exact (±1, ±2), so the results are
    the kinds' own kernels' bit for bit (up to the sign of a zero)."""
    S = np.array([_quadratic_selection(kind) for kind in kinds])
    S_pq = np.ascontiguousarray(S[:, :, :6])

    def curvature(X: np.ndarray, Xd: np.ndarray) -> np.ndarray:
        Yd = (Xd[:, None, :] @ S_pq)[:, 0]
        return 2.0 * vecdot(Yd[:, 0:3], Yd[:, 3:6])

    def kernel(X: np.ndarray, Xd: np.ndarray | None):
        Y = (X[:, None, :] @ S)[:, 0]
        return vecdot(Y[:, 0:3], Y[:, 3:6]), Y[:, 6:], (None if Xd is None else curvature(X, Xd))

    return kernel, curvature


__all__ = ["QUADRATIC_KINDS", "SCALAR_KERNELS", "SCALAR_MAX_PAIRS", "quadratic_kernel", "scalar_group", "scalar_rows"]
