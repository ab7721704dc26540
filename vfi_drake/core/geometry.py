"""Pair distance functions of world coordinates (paper Sec. IV; Marinho et al. T-RO 2019 [17]).

Every VFI distance is written as ``D = g(x)`` of the stacked world coordinates
``x = [x_a, x_b]`` of two primitives:

* Point: ``x = p`` (3,)
* Line:  ``x = (o, l)`` (6,), ``o`` a point on the line, ``l`` its unit direction; the Plücker
  moment ``m = o × l`` (eq. 8) is implied and never needed explicitly.
* Plane: ``x = (o, n)`` (6,), ``o`` a point on the plane, ``n`` its unit normal.

With ``ẋ = J_x v`` and ``ẍ = J_x v̇ + a_x`` from the robot side, any pair then has

    Ḋ = ∇g(x)ᵀ J_x v,        D̈ = ∇g(x)ᵀ J_x v̇ + [∇g(x)ᵀ a_x + ẋᵀ ∇²g(x) ẋ],

so each pair only needs ``g``, its gradient and the Hessian quadratic form ``ẋᵀ∇²g ẋ``
(called *curvature* here). Unit-norm of ``l`` / ``n`` is preserved by rigid motion
(``l̇ = ω × l``), so ``g`` treats them as free 3-vectors: the derivatives of ``g`` along
any rigid motion equal the derivatives of the true distance.

All pair functions are vectorised over ``k`` pairs: ``xa`` is ``(k, da)``, ``xb`` is
``(k, db)``, and they return a :class:`PairDerivatives` with ``value`` (k,), ``gradient``
(k, da+db) w.r.t. ``[xa, xb]`` and, when velocities are given, ``curvature`` (k,).
:func:`value` is a dtype-generic (float / AutoDiffXd object arrays) evaluation of the same
formulas, used to check the derivatives against Drake's AutoDiff.
"""

from __future__ import annotations

from typing import Callable, NamedTuple

import numpy as np

#: ``‖l_a × l_b‖`` below this selects the parallel branch of :func:`line_to_line`. Well above
#: rounding (~1e-16) so the general branch never divides by a near-zero ``‖c‖²`` (its
#: gradient scales like ``1/‖c‖``, here ≤ 1e6 × offset), and well below any angle a
#: controller would care about (1e-6 rad).
PARALLEL_EPS = 1e-6

#: Pair kind -> (dim of x_a, dim of x_b).
PAIR_DIMS: dict[str, tuple[int, int]] = {
    "point_to_point": (3, 3),
    "point_to_line": (3, 6),
    "point_to_plane": (3, 6),
    "line_to_line": (6, 6),
    "line_to_line_angle": (6, 6),
}
PAIR_KINDS: tuple[str, ...] = tuple(PAIR_DIMS)


class PairDerivatives(NamedTuple):
    """``value`` (k,), ``gradient`` (k, da+db) w.r.t. ``[x_a, x_b]``, ``curvature`` (k,) =
    ``ẋᵀ ∇²g ẋ`` (``None`` if no velocities were given)."""

    value: np.ndarray
    gradient: np.ndarray
    curvature: np.ndarray | None


# Levi-Civita symbol flattened so that cross(a, b)_i = Σ_jk ε_ijk a_j b_k is one matmul.
_LEVI_CIVITA_9x3 = np.zeros((9, 3))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    _LEVI_CIVITA_9x3[3 * _j + _k, _i] = 1.0
    _LEVI_CIVITA_9x3[3 * _k + _j, _i] = -1.0


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise ``a × b`` for (n, 3) arrays.

    ``np.cross`` costs ~15 µs per call on small arrays (axis bookkeeping); this costs ~2 µs
    and gives bit-identical results (products by ±1 and sums with 0 are exact). Object
    arrays (AutoDiffXd) and other shapes fall back to ``np.cross``.
    """
    if a.dtype == object or b.dtype == object or a.ndim != 2 or a.shape != b.shape:
        return np.cross(a, b)
    return (a[:, :, None] * b[:, None, :]).reshape(-1, 9) @ _LEVI_CIVITA_9x3


#: Row-wise dot product over the last axis (float arrays). ``np.vecdot`` (numpy ≥ 2) is a single
#: ufunc call, ~3× cheaper than einsum on tiny arrays; older numpy gets the einsum.
vecdot = getattr(np, "vecdot", None) or (lambda a, b: np.einsum("...i,...i->...", a, b))


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if a.dtype == object or b.dtype == object:
        # Elementwise-only so the same code runs on AutoDiffXd object arrays.
        return (a * b).sum(axis=-1)
    return vecdot(a, b)


def _check(kind: str, xa: np.ndarray, xb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    da, db = PAIR_DIMS[kind]
    xa = np.asarray(xa, dtype=float)
    xb = np.asarray(xb, dtype=float)
    if xa.ndim != 2 or xa.shape[1] != da:
        raise ValueError(f"xa must have shape (k, {da}) for {kind}, got {xa.shape}")
    if xb.shape != (xa.shape[0], db):
        raise ValueError(f"xb must have shape ({xa.shape[0]}, {db}) for {kind}, got {xb.shape}")
    return xa, xb


def _velocities(
    kind: str, xa_dot: np.ndarray | None, xb_dot: np.ndarray | None, k: int
) -> tuple[np.ndarray, np.ndarray] | None:
    if xa_dot is None and xb_dot is None:
        return None
    da, db = PAIR_DIMS[kind]
    xa_dot = np.zeros((k, da)) if xa_dot is None else np.asarray(xa_dot, dtype=float)
    xb_dot = np.zeros((k, db)) if xb_dot is None else np.asarray(xb_dot, dtype=float)
    if xa_dot.shape != (k, da):
        raise ValueError(f"xa_dot must have shape ({k}, {da}), got {xa_dot.shape}")
    if xb_dot.shape != (k, db):
        raise ValueError(f"xb_dot must have shape ({k}, {db}), got {xb_dot.shape}")
    return xa_dot, xb_dot


# --------------------------------------------------------------------------- fused kernels
#
# One kernel per pair kind holds the formulas; the public pair functions below and the control
# loop (:class:`vfi_drake.core.distances.DistanceBatch`) both call them. Kernels take the 12-column
# layout ``X = [a0, a1, b0, b1]`` (k, 12) of world 3-vectors — a point fills ``a0``/``b0`` and
# leaves its second block zero, a line/plane is (point, direction/normal) — and the matching
# velocities ``Xd``, and return ``(value (k,), gradient (k, 12), curvature (k,))`` with zero
# gradient entries in unused blocks. The fixed layout lets the batch do the Jacobian and bias
# contractions for all kinds in one shot; inside a kernel, independent cross products are
# stacked into one call because numpy's per-call overhead (~1 µs), not arithmetic, is the cost
# at these sizes. ``Xd = None`` skips the curvature (returned as ``None``): first-order VFIs and
# the velocity-level task need no bias.

Kernel = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


def _k_point_to_point(X: np.ndarray, Xd: np.ndarray | None):
    d = X[:, 0:3] - X[:, 6:9]
    g = 2.0 * d
    z = np.zeros_like(d)
    grad = np.concatenate((g, z, -g, z), axis=1)
    if Xd is None:
        return vecdot(d, d), grad, None
    dd = Xd[:, 0:3] - Xd[:, 6:9]
    return vecdot(d, d), grad, 2.0 * vecdot(dd, dd)


def _k_point_to_plane(X: np.ndarray, Xd: np.ndarray | None):
    n = X[:, 9:12]
    r = X[:, 0:3] - X[:, 6:9]
    grad = np.concatenate((n, np.zeros_like(n), -n, r), axis=1)
    if Xd is None:
        return vecdot(n, r), grad, None
    return vecdot(n, r), grad, 2.0 * vecdot(Xd[:, 9:12], Xd[:, 0:3] - Xd[:, 6:9])


def _k_line_to_line_angle(X: np.ndarray, Xd: np.ndarray | None):
    e = X[:, 3:6] - X[:, 9:12]
    g = 2.0 * e
    z = np.zeros_like(e)
    grad = np.concatenate((z, g, z, -g), axis=1)
    if Xd is None:
        return vecdot(e, e), grad, None
    ed = Xd[:, 3:6] - Xd[:, 9:12]
    return vecdot(e, e), grad, 2.0 * vecdot(ed, ed)


def _cross_norm2(r: np.ndarray, l: np.ndarray, r_dot: np.ndarray, l_dot: np.ndarray):
    """``h = ‖r × l‖²`` with ``∂h/∂r = 2 l × u``, ``∂h/∂l = 2 u × r`` (``u = r × l``) and
    ``ḧ = 2‖u̇‖² + 2uᵀü`` along ``(ṙ, l̇)`` with ``u̇ = ṙ×l + r×l̇``, ``ü = 2 ṙ×l̇``."""
    k = r.shape[0]
    u = cross(r, l)
    if r_dot is None:  # no velocities: value and gradient only
        c = cross(np.concatenate((l, u)), np.concatenate((u, r)))
        return vecdot(u, u), 2.0 * c[:k], 2.0 * c[k:], None
    c = cross(np.concatenate((l, u, r_dot, r, r_dot)), np.concatenate((u, r, l, l_dot, l_dot)))
    u_dot = c[2 * k:3 * k] + c[3 * k:4 * k]
    curv = 2.0 * vecdot(u_dot, u_dot) + 4.0 * vecdot(u, c[4 * k:])
    return vecdot(u, u), 2.0 * c[:k], 2.0 * c[k:2 * k], curv


def _k_point_to_line(X: np.ndarray, Xd: np.ndarray | None):
    r = X[:, 0:3] - X[:, 6:9]
    if Xd is None:
        h, g_r, g_l, curv = _cross_norm2(r, X[:, 9:12], None, None)
    else:
        h, g_r, g_l, curv = _cross_norm2(r, X[:, 9:12], Xd[:, 0:3] - Xd[:, 6:9], Xd[:, 9:12])
    return h, np.concatenate((g_r, np.zeros_like(g_r), -g_r, g_l), axis=1), curv


def _k_line_to_line_general(X: np.ndarray, Xd: np.ndarray | None, c: np.ndarray, M: np.ndarray):
    """``g = s²/M``, ``s = dᵀc``, ``M = ‖c‖²``, ``c = l_a × l_b``; requires ``M ≥ PARALLEL_EPS²``."""
    k = X.shape[0]
    la, lb = X[:, 3:6], X[:, 9:12]
    d = X[:, 6:9] - X[:, 0:3]
    s = vecdot(d, c)
    inv_M = 1.0 / M
    w = 2.0 * s * inv_M
    g_d = w[:, None] * c
    g_c = w[:, None] * d - (w * s * inv_M)[:, None] * c
    if Xd is None:  # no velocities: value and gradient only
        x = cross(np.concatenate((lb, g_c)), np.concatenate((g_c, la)))
        return s * s * inv_M, np.concatenate((-g_d, x[:k], g_d, x[k:]), axis=1), None
    la_dot, lb_dot = Xd[:, 3:6], Xd[:, 9:12]
    d_dot = Xd[:, 6:9] - Xd[:, 0:3]
    # dc = dl_a × l_b + l_a × dl_b  =>  ∂g/∂l_a = l_b × g_c,  ∂g/∂l_b = g_c × l_a.
    x = cross(np.concatenate((lb, g_c, la_dot, la, la_dot)), np.concatenate((g_c, la, lb, lb_dot, lb_dot)))
    grad = np.concatenate((-g_d, x[:k], g_d, x[k:2 * k]), axis=1)
    c_dot = x[2 * k:3 * k] + x[3 * k:4 * k]
    c_ddot = 2.0 * x[4 * k:]  # d̈ = 0 along a straight line in x
    s_dot = vecdot(d_dot, c) + vecdot(d, c_dot)
    s_ddot = 2.0 * vecdot(d_dot, c_dot) + vecdot(d, c_ddot)
    N, N_dot, N_ddot = s * s, 2.0 * s * s_dot, 2.0 * s_dot * s_dot + 2.0 * s * s_ddot
    M_dot = 2.0 * vecdot(c, c_dot)
    M_ddot = 2.0 * vecdot(c_dot, c_dot) + 2.0 * vecdot(c, c_ddot)
    # Second derivative of the quotient N/M.
    curv = inv_M * (N_ddot - inv_M * (2.0 * N_dot * M_dot + N * M_ddot) + 2.0 * N * M_dot**2 * inv_M**2)
    return N * inv_M, grad, curv


def _k_line_to_line_parallel(X: np.ndarray, Xd: np.ndarray | None):
    """``g = ‖(o_b − o_a) × l̄‖²``, ``l̄ = (l_a + σ l_b)/2``, ``σ = sign(l_aᵀl_b)``."""
    la, lb = X[:, 3:6], X[:, 9:12]
    sigma = np.where(vecdot(la, lb) >= 0.0, 1.0, -1.0)[:, None]
    l_bar = 0.5 * (la + sigma * lb)
    if Xd is None:
        h, g_r, g_l, curv = _cross_norm2(X[:, 6:9] - X[:, 0:3], l_bar, None, None)
    else:
        l_bar_dot = 0.5 * (Xd[:, 3:6] + sigma * Xd[:, 9:12])
        h, g_r, g_l, curv = _cross_norm2(X[:, 6:9] - X[:, 0:3], l_bar, Xd[:, 6:9] - Xd[:, 0:3], l_bar_dot)
    return h, np.concatenate((-g_r, 0.5 * g_l, g_r, 0.5 * sigma * g_l), axis=1), curv


def _k_line_to_line(X: np.ndarray, Xd: np.ndarray | None):
    c = cross(X[:, 3:6], X[:, 9:12])
    M = vecdot(c, c)
    parallel = M < PARALLEL_EPS**2
    # Whole-batch fast paths: boolean-mask gathers/scatters cost more than the math here.
    if not parallel.any():
        return _k_line_to_line_general(X, Xd, c, M)
    if parallel.all():
        return _k_line_to_line_parallel(X, Xd)
    k = X.shape[0]
    value, grad, curv = np.empty(k), np.empty((k, 12)), np.empty(k)
    gen = ~parallel
    sub = (lambda m: None) if Xd is None else (lambda m: Xd[m])
    for mask, res in ((gen, _k_line_to_line_general(X[gen], sub(gen), c[gen], M[gen])),
                      (parallel, _k_line_to_line_parallel(X[parallel], sub(parallel)))):
        value[mask], grad[mask] = res[0], res[1]
        if Xd is not None:
            curv[mask] = res[2]
    return value, grad, (None if Xd is None else curv)


def _c_point_to_point(X: np.ndarray, Xd: np.ndarray) -> np.ndarray:
    dd = Xd[:, 0:3] - Xd[:, 6:9]
    return 2.0 * vecdot(dd, dd)


def _c_point_to_plane(X: np.ndarray, Xd: np.ndarray) -> np.ndarray:
    return 2.0 * vecdot(Xd[:, 9:12], Xd[:, 0:3] - Xd[:, 6:9])


def _c_line_to_line_angle(X: np.ndarray, Xd: np.ndarray) -> np.ndarray:
    ed = Xd[:, 3:6] - Xd[:, 9:12]
    return 2.0 * vecdot(ed, ed)


#: Pair kind -> the curvature alone (``kernel(X, Xd)[2]``, the same operations) for the kinds whose
#: curvature needs nothing else of the kernel: what DistanceBatch.curvature_along needs.
CURVATURE_KERNELS: dict[str, Callable[[np.ndarray, np.ndarray], np.ndarray]] = {
    "point_to_point": _c_point_to_point,
    "point_to_plane": _c_point_to_plane,
    "line_to_line_angle": _c_line_to_line_angle,
}

#: Pair kind -> fused kernel on the 12-column layout.
PAIR_KERNELS: dict[str, Kernel] = {
    "point_to_point": _k_point_to_point,
    "point_to_line": _k_point_to_line,
    "point_to_plane": _k_point_to_plane,
    "line_to_line": _k_line_to_line,
    "line_to_line_angle": _k_line_to_line_angle,
}
#: Pair kind -> columns of the 12-layout that hold ``[x_a, x_b]``.
LAYOUT_COLUMNS: dict[str, np.ndarray] = {
    kind: np.r_[0:da, 6:6 + db] for kind, (da, db) in PAIR_DIMS.items()
}


def _run_kernel(kind: str, xa, xb, xa_dot, xb_dot) -> PairDerivatives:
    xa, xb = _check(kind, xa, xb)
    k = xa.shape[0]
    vel = _velocities(kind, xa_dot, xb_dot, k)
    cols = LAYOUT_COLUMNS[kind]
    X = np.zeros((k, 12))
    X[:, cols] = np.concatenate((xa, xb), axis=1)
    Xd = np.zeros((k, 12))
    if vel is not None:
        Xd[:, cols] = np.concatenate(vel, axis=1)
    val, grad, curv = PAIR_KERNELS[kind](X, Xd)
    return PairDerivatives(val, grad[:, cols], None if vel is None else curv)


def point_to_point(
    xa: np.ndarray, xb: np.ndarray, xa_dot: np.ndarray | None = None, xb_dot: np.ndarray | None = None
) -> PairDerivatives:
    """Squared point–point distance ``g = ‖p_a − p_b‖²`` ([17]).

    ``∇g = [2(p_a−p_b), −2(p_a−p_b)]``, ``ẋᵀ∇²g ẋ = 2‖ṗ_a − ṗ_b‖²``.
    """
    return _run_kernel("point_to_point", xa, xb, xa_dot, xb_dot)


def point_to_line(
    xa: np.ndarray, xb: np.ndarray, xa_dot: np.ndarray | None = None, xb_dot: np.ndarray | None = None
) -> PairDerivatives:
    """Squared point–line distance ``g = ‖(p − o) × l‖² = ‖p × l − m‖²`` ([17]).

    ``xa = p``, ``xb = (o, l)``. With ``u = (p−o) × l``: ``∂g/∂p = −∂g/∂o = 2 l × u``,
    ``∂g/∂l = 2 u × (p − o)``.
    """
    return _run_kernel("point_to_line", xa, xb, xa_dot, xb_dot)


def point_to_plane(
    xa: np.ndarray, xb: np.ndarray, xa_dot: np.ndarray | None = None, xb_dot: np.ndarray | None = None
) -> PairDerivatives:
    """Signed point–plane distance ``g = nᵀ(p − o)``, positive on the normal's side ([17]).

    ``xa = p``, ``xb = (o, n)``. ``∇g = [n, −n, p − o]``, ``ẋᵀ∇²g ẋ = 2 ṅᵀ(ṗ − ȯ)``.
    """
    return _run_kernel("point_to_plane", xa, xb, xa_dot, xb_dot)


def line_to_line(
    xa: np.ndarray, xb: np.ndarray, xa_dot: np.ndarray | None = None, xb_dot: np.ndarray | None = None
) -> PairDerivatives:
    """Squared distance between two infinite lines ([17]; the paper's line–static-line, eq. 13).

    General branch (``‖c‖ ≥ PARALLEL_EPS``, ``c = l_a × l_b``, ``d = o_b − o_a``):
    ``g = s²/M`` with ``s = dᵀc``, ``M = ‖c‖²``.

    Parallel branch (``‖c‖ < PARALLEL_EPS``): ``g = ‖d × l̄‖²`` with the symmetrised direction
    ``l̄ = (l_a + σ l_b)/2``, ``σ = sign(l_aᵀl_b)``; at exact (anti)parallelism this is the
    usual ``‖(o_b − o_a) × l_a‖²`` and it keeps ``g`` symmetric under swapping the lines.

    **Discontinuity:** the distance between infinite lines is discontinuous at parallelism
    (the common perpendicular jumps to infinity along the lines), so ``g`` jumps between the
    two branches at ``‖c‖ = PARALLEL_EPS``; near-parallel lines at an offset can have any
    general-branch distance between 0 and the parallel offset. Callers needing continuity
    (torso–arm, eq. 13) should fall back to point–line (see :func:`line_to_line_closest_parameters`).
    Both branches are finite for exactly parallel and antiparallel input.
    """
    return _run_kernel("line_to_line", xa, xb, xa_dot, xb_dot)


def line_to_line_angle(
    xa: np.ndarray, xb: np.ndarray, xa_dot: np.ndarray | None = None, xb_dot: np.ndarray | None = None
) -> PairDerivatives:
    """Line–line angle distance ``g = ‖l_a − l_b‖² = 2 − 2cos φ`` (paper eq. 9).

    Gradient (eq. 10): ``∂g/∂l_a = −∂g/∂l_b = 2(l_a − l_b)``; the points do not enter.
    Hessian: ``2I`` blocks, so ``ẋᵀ∇²g ẋ = 2‖l̇_a − l̇_b‖²``. No ``arccos``: smooth at
    ``φ = 0`` and ``φ = π`` (the singularity the paper removes, Sec. IV-B).
    """
    return _run_kernel("line_to_line_angle", xa, xb, xa_dot, xb_dot)


def line_to_line_closest_parameters(xa: np.ndarray, xb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Parameters ``(s, t)`` (each (k,)) of the closest points ``o_a + s l_a``, ``o_b + t l_b``.

    Needed for the torso–arm fallback (eq. 13): if the forearm's closest point leaves the
    forearm segment, switch to point–line. Solves the 2×2 normal equations with
    ``w = o_a − o_b``, ``b = l_aᵀl_b``, ``δ = l_aᵀw``, ``ε = l_bᵀw``, ``A = ‖l_a‖²``,
    ``C = ‖l_b‖²``: ``s = (bε − Cδ)/(AC − b²)``, ``t = (Aε − bδ)/(AC − b²)``. For
    (near-)parallel lines (the same ``PARALLEL_EPS`` test as :func:`line_to_line`) every
    ``s`` is optimal; we return ``s = 0`` and ``t = ε/C`` (the foot of ``o_a`` on line b).
    """
    xa, xb = _check("line_to_line", xa, xb)
    oa, la, ob, lb = xa[:, :3], xa[:, 3:], xb[:, :3], xb[:, 3:]
    w = oa - ob
    b = _dot(la, lb)
    delta = _dot(la, w)
    eps_ = _dot(lb, w)
    A = _dot(la, la)
    C = _dot(lb, lb)
    c = cross(la, lb)
    parallel = _dot(c, c) < PARALLEL_EPS**2
    # Lagrange's identity: AC − b² = ‖c‖² exactly, so reuse it as the (safe) denominator.
    den = np.where(parallel, 1.0, A * C - b * b)
    s = np.where(parallel, 0.0, (b * eps_ - C * delta) / den)
    t = np.where(parallel, eps_ / C, (A * eps_ - b * delta) / den)
    return s, t


PAIR_FUNCTIONS: dict[str, Callable[..., PairDerivatives]] = {
    "point_to_point": point_to_point,
    "point_to_line": point_to_line,
    "point_to_plane": point_to_plane,
    "line_to_line": line_to_line,
    "line_to_line_angle": line_to_line_angle,
}


def value(kind: str, xa: np.ndarray, xb: np.ndarray) -> np.ndarray:
    """``g(x)`` for ``kind`` on arrays of shape ``(..., da)``, ``(..., db)`` of any dtype that
    supports arithmetic — float, or object arrays of ``AutoDiffXd`` for derivative checks.

    Same formulas and branch rule as the pair functions (written with elementwise operations
    only so that AutoDiff propagates through them).
    """
    if kind not in PAIR_DIMS:
        raise ValueError(f"kind must be one of {PAIR_KINDS}, got {kind!r}")
    xa = np.asarray(xa)
    xb = np.asarray(xb)
    if kind == "point_to_point":
        d = xa - xb
        return _dot(d, d)
    if kind == "point_to_line":
        u = cross(xa - xb[..., :3], xb[..., 3:])
        return _dot(u, u)
    if kind == "point_to_plane":
        return _dot(xb[..., 3:], xa - xb[..., :3])
    if kind == "line_to_line_angle":
        e = xa[..., 3:] - xb[..., 3:]
        return _dot(e, e)
    oa, la, ob, lb = xa[..., :3], xa[..., 3:], xb[..., :3], xb[..., 3:]
    d = ob - oa
    c = cross(la, lb)
    M = _dot(c, c)
    parallel = np.asarray(M < PARALLEL_EPS**2, dtype=bool)
    s = _dot(d, c)
    general = s * s / np.where(parallel, 1.0, M)
    sigma = np.where(np.asarray(_dot(la, lb) >= 0.0, dtype=bool), 1.0, -1.0)[..., None]
    u = cross(d, 0.5 * (la + sigma * lb))
    return np.where(parallel, _dot(u, u), general)


def hessian(kind: str, xa: np.ndarray, xb: np.ndarray) -> np.ndarray:
    """Full Hessian ``∇²g`` (k, n, n), n = da+db, recovered from the curvature quadratic form by
    polarisation ``H_ij = (Q(e_i + e_j) − Q(e_i) − Q(e_j))/2`` — no separate Hessian formulas
    to keep in sync. Meant for tests and analysis, not the control loop (O(n²) evaluations).
    """
    xa, xb = _check(kind, xa, xb)
    da, db = PAIR_DIMS[kind]
    n = da + db
    k = xa.shape[0]
    eye = np.eye(n)
    # All unit and pairwise-sum directions in one vectorised call.
    ii, jj = np.triu_indices(n)
    dirs = eye[ii] + eye[jj]  # (m, n); diagonal entries become 2 e_i
    m = dirs.shape[0]
    fn = PAIR_FUNCTIONS[kind]
    q = fn(
        np.repeat(xa, m, axis=0),
        np.repeat(xb, m, axis=0),
        np.tile(dirs[:, :da], (k, 1)),
        np.tile(dirs[:, da:], (k, 1)),
    ).curvature.reshape(k, m)
    diag_mask = ii == jj
    H = np.empty((k, n, n))
    diag = q[:, diag_mask] / 4.0  # Q(2 e_i) = 4 H_ii
    H[:, np.arange(n), np.arange(n)] = diag
    off = ~diag_mask
    vals = (q[:, off] - diag[:, ii[off]] - diag[:, jj[off]]) / 2.0
    H[:, ii[off], jj[off]] = vals
    H[:, jj[off], ii[off]] = vals
    return H


__all__ = [
    "CURVATURE_KERNELS",
    "LAYOUT_COLUMNS",
    "PAIR_DIMS",
    "PAIR_FUNCTIONS",
    "PAIR_KERNELS",
    "PAIR_KINDS",
    "PARALLEL_EPS",
    "PairDerivatives",
    "cross",
    "hessian",
    "line_to_line",
    "line_to_line_angle",
    "line_to_line_closest_parameters",
    "point_to_line",
    "point_to_plane",
    "point_to_point",
    "value",
    "vecdot",
]
