"""Compiled elementwise loops (numba, ``@njit(cache=True)``) of the controllers' per-step path:
each replaces a few numpy calls (~0.5–1.5 µs each on the small arrays of a step) by one call of
the same IEEE operations, element by element in numpy's order, so the values are the same
(no fused multiply-adds: numba does not contract without ``fastmath``; ``tests/test_step_kernels.py``
checks each against its numpy expression). Matrix products stay numpy's (BLAS), except in
:func:`torque_objective` and :func:`velocity_objective`, whose sums run left to right (numpy's to rounding). Also
:func:`take_columns`, numpy's own column selection without fancy indexing's cost.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def all_finite(x):
    """``np.isfinite(x).all()`` of a 1-D array."""
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return False
    return True


@njit(cache=True)
def active_rows(slack, b):
    """``slack <= 1e-6 * (1.0 + np.abs(b))``: the rows a command meets with equality."""
    out = np.empty(slack.shape[0], dtype=np.bool_)
    for i in range(slack.shape[0]):
        out[i] = slack[i] <= 1e-6 * (1.0 + abs(b[i]))
    return out


@njit(cache=True)
def _minimum(x, y):
    # np.minimum: NaN if either is NaN, else the smaller; on ties (0.0 and −0.0) the second,
    # as numpy's SIMD loops give.
    if x != x:
        return x
    if y != y:
        return y
    return x if x < y else y


@njit(cache=True)
def _maximum(x, y):
    if x != x:
        return x
    if y != y:
        return y
    return x if x > y else y


@njit(cache=True)
def acceleration_box(speed, vc, step):
    """``ub = np.minimum(speed, vc + step)``, ``lb = np.minimum(np.maximum(-speed, vc − step), ub)``:
    the velocity controller's first box (the servos' speed limit and ``±step`` around the last
    command)."""
    n = speed.shape[0]
    lb, ub = np.empty(n), np.empty(n)
    for i in range(n):
        u = _minimum(speed[i], vc[i] + step)
        ub[i] = u
        lb[i] = _minimum(_maximum(-speed[i], vc[i] - step), u)
    return lb, ub


@njit(cache=True)
def torque_objective(J_full, v, a_unc, cols, unc, x_err, drift, A_full, b, kd, kp, k, g_gain, reg, vc):
    """The torque controller's QP data of a step with a fixed target (eqs. 2, 3) in one loop:
    ``x_rate = J v``, ``J_task = J[:, cols]``, ``β = k_d x_rate + J̇v + k_p x̃ + J[:, unc] q̈_h``,
    the rows ``A = A_full[:, cols]`` (C order), ``b − A_full[:, unc] q̈_h``, eq. (3)'s box
    ``k(∓g − q̇_c)`` with ``g = ‖x_rate‖ + g_gain‖x̃‖``, ``H = 2(J_taskᵀJ_task + reg)`` and
    ``f = 2 J_taskᵀ β``. Returns ``(J_task, x_rate, beta, A, b, lb, ub, H, f)``."""
    m, nv = J_full.shape
    nc, nh = cols.shape[0], unc.shape[0]
    x_rate, beta = np.empty(m), np.empty(m)
    J_task = np.empty((m, nc))
    rate2, err2 = 0.0, 0.0
    for i in range(m):
        s = 0.0
        for j in range(nv):
            s += J_full[i, j] * v[j]
        held = 0.0
        for j in range(nh):
            held += J_full[i, unc[j]] * a_unc[j]
        x_rate[i] = s
        beta[i] = kd * s + drift[i] + kp * x_err[i] + held
        rate2 += s * s
        err2 += x_err[i] * x_err[i]
        for j in range(nc):
            J_task[i, j] = J_full[i, cols[j]]
    r = A_full.shape[0]
    A, b_out = np.empty((r, nc)), np.empty(r)
    for i in range(r):
        held = 0.0
        for j in range(nh):
            held += A_full[i, unc[j]] * a_unc[j]
        b_out[i] = b[i] - held
        for j in range(nc):
            A[i, j] = A_full[i, cols[j]]
    g = math.sqrt(rate2) + g_gain * math.sqrt(err2)
    lb, ub = np.empty(nc), np.empty(nc)
    H, f = np.empty((nc, nc)), np.empty(nc)
    for a in range(nc):
        lb[a] = k * (-g - vc[a])
        ub[a] = k * (g - vc[a])
        fa = 0.0
        for i in range(m):
            fa += J_task[i, a] * beta[i]
        f[a] = 2.0 * fa
        for c in range(nc):
            h = 0.0
            for i in range(m):
                h += J_task[i, a] * J_task[i, c]
            H[a, c] = 2.0 * (h + reg[a, c])
    return J_task, x_rate, beta, A, b_out, lb, ub, H, f


@njit(cache=True)
def velocity_objective(J_full, v, cols, x_err, A_full, eta, reg):
    """The velocity controller's QP data of a step with a fixed target (eq. 1) in one loop:
    ``J_task = J[:, cols]``, ``x_rate = J v``, ``c = η x̃``, the rows ``A = A_full[:, cols]`` (C
    order), ``H = 2(J_taskᵀJ_task + reg)`` and ``f = 2η J_taskᵀ x̃``. Returns
    ``(J_task, x_rate, c, A, H, f)``."""
    m, nv = J_full.shape
    nc = cols.shape[0]
    J_task, x_rate, c = np.empty((m, nc)), np.empty(m), np.empty(m)
    for i in range(m):
        s = 0.0
        for j in range(nv):
            s += J_full[i, j] * v[j]
        x_rate[i] = s
        c[i] = eta * x_err[i]
        for j in range(nc):
            J_task[i, j] = J_full[i, cols[j]]
    r = A_full.shape[0]
    A = np.empty((r, nc))
    for i in range(r):
        for j in range(nc):
            A[i, j] = A_full[i, cols[j]]
    H, f = np.empty((nc, nc)), np.empty(nc)
    for a in range(nc):
        fa = 0.0
        for i in range(m):
            fa += J_task[i, a] * x_err[i]
        f[a] = 2.0 * eta * fa
        for b in range(nc):
            h = 0.0
            for i in range(m):
                h += J_task[i, a] * J_task[i, b]
            H[a, b] = 2.0 * (h + reg[a, b])
    return J_task, x_rate, c, A, H, f


_F64 = np.dtype(np.float64)


def _plain(x) -> bool:
    return type(x) is np.ndarray and x.dtype == _F64 and x.ndim == 1 and x.flags.c_contiguous


def is_finite(x) -> bool:
    """``bool(np.isfinite(x).all())``; compiled for a 1-D contiguous float64 ndarray."""
    return all_finite(x) if _plain(x) else bool(np.isfinite(x).all())


def active(slack, b):
    """``slack <= 1e-6 * (1.0 + np.abs(b))``; compiled for 1-D contiguous float64 ndarrays."""
    return active_rows(slack, b) if (_plain(slack) and _plain(b)) else slack <= 1e-6 * (1.0 + np.abs(b))


def take_columns(M, cols):
    """``M[:, cols]`` (``cols`` an integer array): the same values in the same memory layout
    (Fortran order, as numpy's fancy indexing gives it for a C-contiguous ``M``), without the
    fancy-indexing machinery (~1 µs) for a 2-D C-contiguous ndarray."""
    if type(M) is np.ndarray and M.ndim == 2 and M.flags.c_contiguous:
        return M.T.take(cols, axis=0).T
    return M[:, cols]


def _warm_up() -> None:
    z = np.zeros(1)
    all_finite(z)
    ro = z.copy()
    ro.flags.writeable = False
    all_finite(ro)  # a port's value may come read-only
    active_rows(z, z)
    acceleration_box(z, z, 0.1)
    i, M = np.zeros(1, dtype=np.intp), np.zeros((1, 1))
    torque_objective(M, z, z, i, i, z, z, M, z, 1.0, 1.0, 1.0, 0.0, M, z)
    velocity_objective(M, z, i, z, M, 1.0, M)


_warm_up()  # compiled (or loaded from numba's cache) at import, not in a step

__all__ = ["acceleration_box", "active", "active_rows", "all_finite", "is_finite", "take_columns", "torque_objective",
           "velocity_objective"]
