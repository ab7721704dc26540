"""The compiled copy of :meth:`~vfi_drake.core.kinematics.FrameKinematics.copy_from` (numba,
``@njit(cache=True)``): one loop over the bodies instead of a dozen numpy calls (~1-3 µs each) on
arrays of a dozen bodies. :func:`attached_bodies_kernel` writes, per body ``i`` fixed in the source's
slot ``s = slots[i]`` at the offset ``(R_off[i], p_off[i])``, ``R = R_s R_off``, ``p = p_s + R_s p_off``
and ``J_origin = J_origin_s`` (the velocity field of one rigid body is the same everywhere). The
sums run left to right, as numpy's matmul of 3×3 blocks does up to rounding; an identity offset
copies ``R_s`` and ``p_s`` exactly (products with 1 and 0). ``tests/test_scene_shared_kinematics.py``
checks it against numpy and against Drake.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit


@njit(cache=True)
def attached_bodies_kernel(src_R, src_p, src_J, slots, R_off, p_off, R, p, J_origin):
    """In place, for the ``m = len(slots)`` first slots of ``R`` (·, 3, 3), ``p`` (·, 3) and
    ``J_origin`` (·, 6, nv): the poses and velocity fields of bodies fixed in the source's bodies
    (module docstring)."""
    nv = src_J.shape[2]
    for i in range(slots.shape[0]):
        s = slots[i]
        for a in range(3):
            for b in range(3):
                R[i, a, b] = src_R[s, a, 0] * R_off[i, 0, b] + src_R[s, a, 1] * R_off[i, 1, b] + \
                    src_R[s, a, 2] * R_off[i, 2, b]
            p[i, a] = src_p[s, a] + (src_R[s, a, 0] * p_off[i, 0] + src_R[s, a, 1] * p_off[i, 1] +
                                     src_R[s, a, 2] * p_off[i, 2])
        for r in range(6):
            for c in range(nv):
                J_origin[i, r, c] = src_J[s, r, c]


_WARM = [False]


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernel with its callers' argument types, once a
    process; returns the seconds it took."""
    t0 = time.perf_counter()
    if _WARM[0]:
        return 0.0
    R, p, J = np.tile(np.eye(3), (2, 1, 1)), np.zeros((2, 3)), np.zeros((2, 6, 2))
    attached_bodies_kernel(R, p, J, np.zeros(1, dtype=np.intp), np.eye(3)[None].copy(), np.zeros((1, 3)), R.copy(),
                           p.copy(), J.copy())
    _WARM[0] = True
    return time.perf_counter() - t0


__all__ = ["attached_bodies_kernel", "warm_up"]
