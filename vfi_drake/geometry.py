"""Pair distance functions of world coordinates (paper Sec. IV; Marinho et al. T-RO 2019 [17]).

Every VFI distance is written as ``D = g(x)`` of the stacked world coordinates
``x = [x_a, x_b]`` of two primitives (``vfi_math.md`` §2):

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


# np.vecdot (numpy ≥ 2) is a single ufunc call, ~3× cheaper than einsum on tiny arrays.
_vecdot = getattr(np, "vecdot", None) or (lambda a, b: np.einsum("...i,...i->...", a, b))


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    if a.dtype == object or b.dtype == object:
        # Elementwise-only so the same code runs on AutoDiffXd object arrays.
        return (a * b).sum(axis=-1)
    return _vecdot(a, b)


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


def _cross_norm2(
    r: np.ndarray, l: np.ndarray, r_dot: np.ndarray | None, l_dot: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """``h = ‖r × l‖²`` with ``∂h/∂r = 2 l × u``, ``∂h/∂l = 2 u × r`` (``u = r × l``) and
    ``ḧ = 2‖u̇‖² + 2uᵀü`` along ``(ṙ, l̇)`` with ``u̇ = ṙ×l + r×l̇``, ``ü = 2 ṙ×l̇``."""
    u = cross(r, l)
    h = _dot(u, u)
    grad_r = 2.0 * cross(l, u)
    grad_l = 2.0 * cross(u, r)
    curv = None
    if r_dot is not None:
        u_dot = cross(r_dot, l) + cross(r, l_dot)
        curv = 2.0 * _dot(u_dot, u_dot) + 4.0 * _dot(u, cross(r_dot, l_dot))
    return h, grad_r, grad_l, curv


def point_to_point(
    xa: np.ndarray, xb: np.ndarray, xa_dot: np.ndarray | None = None, xb_dot: np.ndarray | None = None
) -> PairDerivatives:
    """Squared point–point distance ``g = ‖p_a − p_b‖²`` ([17]).

    ``∇g = [2(p_a−p_b), −2(p_a−p_b)]``, ``ẋᵀ∇²g ẋ = 2‖ṗ_a − ṗ_b‖²``.
    """
    xa, xb = _check("point_to_point", xa, xb)
    d = xa - xb
    grad = np.concatenate((2.0 * d, -2.0 * d), axis=1)
    vel = _velocities("point_to_point", xa_dot, xb_dot, xa.shape[0])
    curv = None
    if vel is not None:
        d_dot = vel[0] - vel[1]
        curv = 2.0 * _dot(d_dot, d_dot)
    return PairDerivatives(_dot(d, d), grad, curv)


def point_to_line(
    xa: np.ndarray, xb: np.ndarray, xa_dot: np.ndarray | None = None, xb_dot: np.ndarray | None = None
) -> PairDerivatives:
    """Squared point–line distance ``g = ‖(p − o) × l‖² = ‖p × l − m‖²`` ([17]).

    ``xa = p``, ``xb = (o, l)``. With ``u = (p−o) × l``: ``∂g/∂p = −∂g/∂o = 2 l × u``,
    ``∂g/∂l = 2 u × (p − o)``.
    """
    xa, xb = _check("point_to_line", xa, xb)
    vel = _velocities("point_to_line", xa_dot, xb_dot, xa.shape[0])
    r = xa - xb[:, :3]
    r_dot = l_dot = None
    if vel is not None:
        r_dot = vel[0] - vel[1][:, :3]
        l_dot = vel[1][:, 3:]
    h, g_r, g_l, curv = _cross_norm2(r, xb[:, 3:], r_dot, l_dot)
    return PairDerivatives(h, np.concatenate((g_r, -g_r, g_l), axis=1), curv)


def point_to_plane(
    xa: np.ndarray, xb: np.ndarray, xa_dot: np.ndarray | None = None, xb_dot: np.ndarray | None = None
) -> PairDerivatives:
    """Signed point–plane distance ``g = nᵀ(p − o)``, positive on the normal's side ([17]).

    ``xa = p``, ``xb = (o, n)``. ``∇g = [n, −n, p − o]``, ``ẋᵀ∇²g ẋ = 2 ṅᵀ(ṗ − ȯ)``.
    """
    xa, xb = _check("point_to_plane", xa, xb)
    r = xa - xb[:, :3]
    n = xb[:, 3:]
    vel = _velocities("point_to_plane", xa_dot, xb_dot, xa.shape[0])
    curv = None
    if vel is not None:
        curv = 2.0 * _dot(vel[1][:, 3:], vel[0] - vel[1][:, :3])
    return PairDerivatives(_dot(n, r), np.concatenate((n, -n, r), axis=1), curv)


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
    xa, xb = _check("line_to_line", xa, xb)
    vel = _velocities("line_to_line", xa_dot, xb_dot, xa.shape[0])
    c = cross(xa[:, 3:], xb[:, 3:])
    M = _dot(c, c)
    parallel = M < PARALLEL_EPS**2
    # Whole-batch fast paths: boolean-mask gathers/scatters cost more than the math here.
    if not parallel.any():
        return _line_to_line_general(xa, xb, vel, c, M)
    if parallel.all():
        return _line_to_line_parallel(xa, xb, vel)
    k = xa.shape[0]
    value = np.empty(k)
    grad = np.empty((k, 12))
    curv = None if vel is None else np.empty(k)
    for mask, res in (
        (~parallel, _line_to_line_general(
            xa[~parallel], xb[~parallel],
            None if vel is None else (vel[0][~parallel], vel[1][~parallel]),
            c[~parallel], M[~parallel])),
        (parallel, _line_to_line_parallel(
            xa[parallel], xb[parallel],
            None if vel is None else (vel[0][parallel], vel[1][parallel]))),
    ):
        value[mask] = res.value
        grad[mask] = res.gradient
        if curv is not None:
            curv[mask] = res.curvature
    return PairDerivatives(value, grad, curv)


def _line_to_line_general(
    xa: np.ndarray,
    xb: np.ndarray,
    vel: tuple[np.ndarray, np.ndarray] | None,
    c: np.ndarray,
    M: np.ndarray,
) -> PairDerivatives:
    """``g = s²/M``, ``s = dᵀc``, ``M = ‖c‖²``; requires ``M ≥ PARALLEL_EPS²``."""
    oa, la, ob, lb = xa[:, :3], xa[:, 3:], xb[:, :3], xb[:, 3:]
    d = ob - oa
    s = _dot(d, c)
    inv_M = 1.0 / M
    g_d = (2.0 * s * inv_M)[:, None] * c
    g_c = (2.0 * s * inv_M)[:, None] * d - (2.0 * s * s * inv_M * inv_M)[:, None] * c
    # dc = dl_a × l_b + l_a × dl_b  =>  ∂g/∂l_a = l_b × g_c,  ∂g/∂l_b = g_c × l_a.
    grad = np.concatenate((-g_d, cross(lb, g_c), g_d, cross(g_c, la)), axis=1)
    curv = None
    if vel is not None:
        oa_dot, la_dot = vel[0][:, :3], vel[0][:, 3:]
        ob_dot, lb_dot = vel[1][:, :3], vel[1][:, 3:]
        d_dot = ob_dot - oa_dot
        c_dot = cross(la_dot, lb) + cross(la, lb_dot)
        c_ddot = 2.0 * cross(la_dot, lb_dot)  # d̈ = 0 along a straight line in x
        s_dot = _dot(d_dot, c) + _dot(d, c_dot)
        s_ddot = 2.0 * _dot(d_dot, c_dot) + _dot(d, c_ddot)
        N, N_dot, N_ddot = s * s, 2.0 * s * s_dot, 2.0 * s_dot * s_dot + 2.0 * s * s_ddot
        M_dot = 2.0 * _dot(c, c_dot)
        M_ddot = 2.0 * _dot(c_dot, c_dot) + 2.0 * _dot(c, c_ddot)
        # Second derivative of the quotient N/M.
        curv = inv_M * (
            N_ddot - inv_M * (2.0 * N_dot * M_dot + N * M_ddot) + 2.0 * N * M_dot**2 * inv_M**2
        )
    return PairDerivatives(s * s * inv_M, grad, curv)


def _line_to_line_parallel(
    xa: np.ndarray, xb: np.ndarray, vel: tuple[np.ndarray, np.ndarray] | None
) -> PairDerivatives:
    """``g = ‖(o_b − o_a) × l̄‖²``, ``l̄ = (l_a + σ l_b)/2``, ``σ = sign(l_aᵀl_b)``."""
    la, lb = xa[:, 3:], xb[:, 3:]
    sigma = np.where(_dot(la, lb) >= 0.0, 1.0, -1.0)[:, None]
    l_bar = 0.5 * (la + sigma * lb)
    r_dot = l_bar_dot = None
    if vel is not None:
        r_dot = vel[1][:, :3] - vel[0][:, :3]
        l_bar_dot = 0.5 * (vel[0][:, 3:] + sigma * vel[1][:, 3:])
    h, g_r, g_l, curv = _cross_norm2(xb[:, :3] - xa[:, :3], l_bar, r_dot, l_bar_dot)
    grad = np.concatenate((-g_r, 0.5 * g_l, g_r, 0.5 * sigma * g_l), axis=1)
    return PairDerivatives(h, grad, curv)


def line_to_line_angle(
    xa: np.ndarray, xb: np.ndarray, xa_dot: np.ndarray | None = None, xb_dot: np.ndarray | None = None
) -> PairDerivatives:
    """Line–line angle distance ``g = ‖l_a − l_b‖² = 2 − 2cos φ`` (paper eq. 9).

    Gradient (eq. 10): ``∂g/∂l_a = −∂g/∂l_b = 2(l_a − l_b)``; the points do not enter.
    Hessian: ``2I`` blocks, so ``ẋᵀ∇²g ẋ = 2‖l̇_a − l̇_b‖²``. No ``arccos``: smooth at
    ``φ = 0`` and ``φ = π`` (the singularity the paper removes, Sec. IV-B).
    """
    xa, xb = _check("line_to_line_angle", xa, xb)
    e = xa[:, 3:] - xb[:, 3:]
    zeros = np.zeros_like(e)
    grad = np.concatenate((zeros, 2.0 * e, zeros, -2.0 * e), axis=1)
    vel = _velocities("line_to_line_angle", xa_dot, xb_dot, xa.shape[0])
    curv = None
    if vel is not None:
        e_dot = vel[0][:, 3:] - vel[1][:, 3:]
        curv = 2.0 * _dot(e_dot, e_dot)
    return PairDerivatives(_dot(e, e), grad, curv)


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
    "PAIR_DIMS",
    "PAIR_FUNCTIONS",
    "PAIR_KINDS",
    "PARALLEL_EPS",
    "PairDerivatives",
    "hessian",
    "line_to_line",
    "line_to_line_angle",
    "line_to_line_closest_parameters",
    "point_to_line",
    "point_to_plane",
    "point_to_point",
    "value",
]
