"""The right-hand sides of :func:`vfi_drake.core.vfi.vfi_rhs` in one compiled loop (numba,
``@njit(cache=True)``) for the common case: 1-D float rows, no obstacle-motion term, and (second
order) no row where the braking bound applies. The same elementwise operations in the same order
as the numpy expression (IEEE double, no fused multiply-adds: numba's default), so the same bits
(``tests/test_vfi.py`` compares them on random rows); the paper's 15 rows: vfi_rhs 3.2 µs with
its checks instead of 6.9 µs for the numpy expression's 6–10 array calls (thread CPU, load ~3). :func:`~vfi_drake.core.vfi.vfi_rhs` falls back to numpy
for every other case, the braking rows included.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit


@njit(cache=True)
def first_order_rhs(keep_in, D_tilde, eta, bias, half_dt, with_bias):
    """``where(keep_in, −r, r)``, ``r = η D̃ (+ where(keep_in, max(c, 0), min(c, 0)))``, ``c = ½dt·bias``."""
    n = D_tilde.shape[0]
    out = np.empty(n)
    for i in range(n):
        r = eta * D_tilde[i]
        if with_bias:
            c = half_dt * bias[i]
            if keep_in[i]:
                corr = c if (c >= 0.0 or c != c) else 0.0  # np.maximum(c, 0.0)
            else:
                corr = c if (c <= 0.0 or c != c) else 0.0  # np.minimum(c, 0.0)
            r = r + corr
        out[i] = -r if keep_in[i] else r
    return out


@njit(cache=True)
def second_order_rhs(keep_in, D_tilde, rate, drift, eta1, eta2, fast_root, braking):
    """``(where(keep_in, −r, r), braking_applies)`` with ``r = η₁ Ḋ + η₂ D̃ + drift``;
    ``braking_applies``: some row is in the braking bound's region (the caller then uses numpy)."""
    n = D_tilde.shape[0]
    out = np.empty(n)
    applies = False
    for i in range(n):
        r = eta1 * rate[i] + eta2 * D_tilde[i] + drift[i]
        if braking:
            sigma = -1.0 if keep_in[i] else 1.0
            gap = sigma * D_tilde[i]
            closing = sigma * rate[i]
            if gap > 0.0 and closing < fast_root * gap:
                applies = True
        out[i] = -r if keep_in[i] else r
    return out, applies


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernels with the argument types their caller gives
    them; returns the seconds it took."""
    t0 = time.perf_counter()
    k, x = np.zeros(1, dtype=np.bool_), np.zeros(1)
    first_order_rhs(k, x, 1.0, x, 0.01, True)
    second_order_rhs(k, x, x, x, 1.0, 1.0, -1.0, True)
    return time.perf_counter() - t0


__all__ = ["first_order_rhs", "second_order_rhs", "warm_up"]
