"""Compiled elementwise loops (numba, ``@njit(cache=True)``) of the controllers' per-step path:
each replaces a few numpy calls (~0.5–1.5 µs each on the small arrays of a step) by one call of
the same IEEE operations, element by element in numpy's order, so the values are the same
(no fused multiply-adds: numba does not contract without ``fastmath``; ``tests/test_step_kernels.py``
checks each against its numpy expression). Matrix products stay numpy's (BLAS). Also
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


_warm_up()  # compiled (or loaded from numba's cache) at import, not in a step

__all__ = ["acceleration_box", "active", "active_rows", "all_finite", "is_finite", "take_columns"]
