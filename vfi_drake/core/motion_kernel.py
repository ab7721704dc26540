"""The compiled per-step kinematics of :class:`~vfi_drake.core.kinematics.FrameKinematics` and
:class:`~vfi_drake.core.distances.DistanceBatch` (numba, ``@njit(cache=True)``): the arithmetic
that follows the Drake calls of a step, one loop each instead of two dozen numpy calls (~1-3 µs
each) on arrays of a dozen bodies and a few dozen vectors.

* :func:`body_update_kernel`: :meth:`FrameKinematics.update`'s bodies' ``R``, ``p``, the masked
  branch Jacobians ``J_origin`` and the velocities ``ω``, ``V = [ω; v_O + ω × p]``;
* :func:`body_origins_kernel`: the world origin in the branch sources' frames (their Drake
  Jacobians' reference points);
* :func:`origin_velocity_kernel`: those velocities alone, at another ``v`` (``motion_along``);
* :func:`body_jacobian_kernel`: the bodies' Jacobians at their origins (``FrameKinematics.J``);
* :func:`body_rows_kernel`: ``FrameKinematics.body_motion``'s velocity and acceleration rows;
* :func:`twist_bias_kernel`, :func:`twist_rows_kernel`: the bodies' bias accelerations from their
  joints' twists (``J_origin``'s columns), no Drake call (``FrameKinematics``' twist bias);
* (re-exported from :mod:`vfi_drake.core.pair_scalar_kernel`, where they live beside the fused step
  kernel that runs them) :func:`vector_motion_kernel`: :meth:`FrameKinematics.vector_motion`, per body the 9×4 matrix
  ``T_B = [[R, p], [[ω]×R, v_B], [([α]× + [ω]×²)R, a_B]]`` and per vector ``T_B [r_B; δ_point]``;
* :func:`distance_rows_kernel`: :meth:`DistanceBatch.evaluate`'s Jacobians
  ``J_D = Σ_vectors [x × g; δ_point g]·J_origin[slot]`` and biases ``∇g·a + curvature``.

The operations are the numpy versions' in the same order, except that every sum runs left to right
without fused multiply-adds (numba's default; numpy's matmul may go through BLAS), so they agree to
rounding: ``tests/test_motion_kernel.py`` checks each kernel against the numpy version it replaced
(1e-12) at random states.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

# Moved beside the fused step kernel that runs them (numba's cache follows a kernel's own file);
# re-exported here for FrameKinematics and the tests.
from vfi_drake.core.pair_scalar_kernel import distance_rows_kernel, vector_motion_kernel


@njit(cache=True)
def body_update_kernel(X, src_T, source_of, mask, v, R, p, J_origin, omega, V):
    """In place, for the ``m`` bodies of the poses ``X`` (m, 3, 4): ``R[:m]``, ``p[:m]``,
    ``J_origin[b] = src_T[source_of[b]].T * mask[b]`` (``src_T`` the branch Jacobians at the world
    origin, transposed (sources, nv, 6): Drake's are column-major, so their transposes are C-ordered
    views; ``mask`` (m, nv) the body's joints), then every slot's (the world's included) ``ω`` and
    ``V`` at ``v`` (:func:`origin_velocity_kernel`)."""
    m = X.shape[0]
    nv = v.shape[0]
    for b in range(m):
        for i in range(3):
            for j in range(3):
                R[b, i, j] = X[b, i, j]
            p[b, i] = X[b, i, 3]
        s = source_of[b]
        for c in range(nv):
            for r in range(6):
                J_origin[b, r, c] = src_T[s, c, r] * mask[b, c]
    origin_velocity_kernel(J_origin, v, p, omega, V)


@njit(cache=True)
def body_origins_kernel(X, bodies):
    """``−R_iᵀ p_i`` (len(bodies), 3): the world origin in the frames of the bodies ``bodies`` of the
    poses ``X`` (m, 3, 4), summed in numpy's order (bit for bit its ``-(R.T @ p)``)."""
    out = np.empty((bodies.shape[0], 3))
    for k in range(bodies.shape[0]):
        i = bodies[k]
        for j in range(3):
            out[k, j] = -(X[i, 0, j] * X[i, 0, 3] + X[i, 1, j] * X[i, 1, 3] + X[i, 2, j] * X[i, 2, 3])
    return out


@njit(cache=True)
def origin_velocity_kernel(J_origin, v, p, omega, V):
    """In place: ``VO = J_origin v`` per slot, ``ω = VO[:3]`` and ``V = [ω; VO[3:] + ω × p]``."""
    nv = v.shape[0]
    for b in range(J_origin.shape[0]):
        w0 = 0.0
        w1 = 0.0
        w2 = 0.0
        u0 = 0.0
        u1 = 0.0
        u2 = 0.0
        for c in range(nv):
            vc = v[c]
            w0 += J_origin[b, 0, c] * vc
            w1 += J_origin[b, 1, c] * vc
            w2 += J_origin[b, 2, c] * vc
            u0 += J_origin[b, 3, c] * vc
            u1 += J_origin[b, 4, c] * vc
            u2 += J_origin[b, 5, c] * vc
        p0, p1, p2 = p[b, 0], p[b, 1], p[b, 2]
        omega[b, 0], omega[b, 1], omega[b, 2] = w0, w1, w2
        V[b, 0], V[b, 1], V[b, 2] = w0, w1, w2
        V[b, 3] = u0 + (w1 * p2 - w2 * p1)
        V[b, 4] = u1 + (w2 * p0 - w0 * p2)
        V[b, 5] = u2 + (w0 * p1 - w1 * p0)


@njit(cache=True)
def body_rows_kernel(J_origin, v, slots, A):
    """``(VO, A_out)`` (each (slots of J_origin, 6), zero but on the rows ``slots``): the velocity
    fields at the world origin ``J_origin[s] v`` and the bias accelerations ``A`` (len(slots), 6)
    of the bodies ``slots`` (``FrameKinematics.body_motion``)."""
    m1 = J_origin.shape[0]
    VO = np.zeros((m1, 6))
    A_out = np.zeros((m1, 6))
    for e in range(slots.shape[0]):
        s = slots[e]
        _velocity_field_row(J_origin, s, v, VO)
        for r in range(6):
            A_out[s, r] = A[e, r]
    return VO, A_out


@njit(cache=True)
def _velocity_field_row(J_origin, s, v, VO):
    """``VO[s] = J_origin[s] v``, the body's velocity field at the world origin."""
    for r in range(6):
        acc = 0.0
        for c in range(v.shape[0]):
            acc += J_origin[s, r, c] * v[c]
        VO[s, r] = acc


@njit(cache=True)
def body_jacobian_kernel(J_origin, p):
    """Every slot's spatial Jacobian of its body's origin (slots, 6, nv): ``[J_ω; J_v^O − [p]× J_ω]``
    from the Jacobians at the world origin ``J_origin`` and the origins ``p``."""
    m1, nv = J_origin.shape[0], J_origin.shape[2]
    out = np.empty((m1, 6, nv))
    for b in range(m1):
        p0, p1, p2 = p[b, 0], p[b, 1], p[b, 2]
        for c in range(nv):
            w0, w1, w2 = J_origin[b, 0, c], J_origin[b, 1, c], J_origin[b, 2, c]
            out[b, 0, c], out[b, 1, c], out[b, 2, c] = w0, w1, w2
            out[b, 3, c] = J_origin[b, 3, c] - (p1 * w2 - p2 * w1)
            out[b, 4, c] = J_origin[b, 4, c] - (p2 * w0 - p0 * w2)
            out[b, 5, c] = J_origin[b, 5, c] - (p0 * w1 - p1 * w0)
    return out


@njit(cache=True)
def _twist_bias_row(J_origin, b, v, p, A, row):
    """``A[row] = [α; a_Bo]`` of slot ``b`` at ``v`` (``v̇ = 0``) from its joints' twists: with
    1-DOF joints whose twists ``S_j`` (``J_origin[b]``'s columns, at the world origin) are fixed in
    their parent bodies and numbered parent first, ``Ṡ_j = V_<j ×ₘ S_j`` (``V_<j = Σ_{k<j} S_k v_k``,
    the parent's twist; ``S_j ×ₘ S_j = 0``), so the spatial acceleration at the world origin is
    ``Σ_j (V_<j ×ₘ S_j) v_j`` (``[ω; u] ×ₘ [w; s] = [ω × w; u × w + ω × s]``). The body origin's
    acceleration is then ``a_Bo = a_O + α × p + ω × v_Bo``, ``v_Bo = u + ω × p``. A zero column (a
    joint that does not move the body) adds nothing."""
    nv = v.shape[0]
    W0 = W1 = W2 = 0.0
    U0 = U1 = U2 = 0.0
    a0 = a1 = a2 = 0.0
    l0 = l1 = l2 = 0.0
    for c in range(nv):
        u = v[c]
        w0, w1, w2 = J_origin[b, 0, c], J_origin[b, 1, c], J_origin[b, 2, c]
        s0, s1, s2 = J_origin[b, 3, c], J_origin[b, 4, c], J_origin[b, 5, c]
        a0 += (W1 * w2 - W2 * w1) * u
        a1 += (W2 * w0 - W0 * w2) * u
        a2 += (W0 * w1 - W1 * w0) * u
        l0 += ((U1 * w2 - U2 * w1) + (W1 * s2 - W2 * s1)) * u
        l1 += ((U2 * w0 - U0 * w2) + (W2 * s0 - W0 * s2)) * u
        l2 += ((U0 * w1 - U1 * w0) + (W0 * s1 - W1 * s0)) * u
        W0 += w0 * u
        W1 += w1 * u
        W2 += w2 * u
        U0 += s0 * u
        U1 += s1 * u
        U2 += s2 * u
    p0, p1, p2 = p[b, 0], p[b, 1], p[b, 2]
    v0 = U0 + (W1 * p2 - W2 * p1)
    v1 = U1 + (W2 * p0 - W0 * p2)
    v2 = U2 + (W0 * p1 - W1 * p0)
    A[row, 0], A[row, 1], A[row, 2] = a0, a1, a2
    A[row, 3] = l0 + (a1 * p2 - a2 * p1) + (W1 * v2 - W2 * v1)
    A[row, 4] = l1 + (a2 * p0 - a0 * p2) + (W2 * v0 - W0 * v2)
    A[row, 5] = l2 + (a0 * p1 - a1 * p0) + (W0 * v1 - W1 * v0)


@njit(cache=True)
def twist_bias_kernel(J_origin, v, p, count, A):
    """In place: ``A[b]`` for the slots ``b < count`` (the moving bodies), :func:`_twist_bias_row`."""
    for b in range(count):
        _twist_bias_row(J_origin, b, v, p, A, b)


@njit(cache=True)
def twist_rows_kernel(J_origin, v, p, slots):
    """:func:`body_rows_kernel` with the bias accelerations of the bodies ``slots`` from their
    twists (:func:`_twist_bias_row`) instead of Drake's."""
    m1 = J_origin.shape[0]
    VO = np.zeros((m1, 6))
    A_out = np.zeros((m1, 6))
    for e in range(slots.shape[0]):
        s = slots[e]
        _velocity_field_row(J_origin, s, v, VO)
        _twist_bias_row(J_origin, s, v, p, A_out, s)
    return VO, A_out


_WARM = [False]


def warm_up() -> float:
    """Compile (or load from numba's cache) the kernels with the argument types their callers give
    them, once a process (every FrameKinematics built calls it); returns the seconds it took."""
    t0 = time.perf_counter()
    if _WARM[0]:
        return 0.0
    m, nv, n = 1, 2, 4
    R = np.tile(np.eye(3), (m + 1, 1, 1))
    p, omega = np.zeros((m + 1, 3)), np.zeros((m + 1, 3))
    V, A, J = np.zeros((m + 1, 6)), np.zeros((m + 1, 6)), np.zeros((m + 1, 6, nv))
    slots = np.zeros(n, dtype=np.intp)
    body_update_kernel(np.zeros((m, 3, 4)), np.zeros((1, nv, 6)), np.zeros(m, dtype=np.intp), np.zeros((m, nv)),
                       np.zeros(nv), R, p, J, omega, V)
    origin_velocity_kernel(J, np.zeros(nv), p, omega, V)
    body_jacobian_kernel(J, p)
    body_origins_kernel(np.zeros((m, 3, 4)), np.zeros(m, dtype=np.intp))
    body_rows_kernel(J, np.zeros(nv), np.zeros(1, dtype=np.intp), np.zeros((1, 6)))
    twist_bias_kernel(J, np.zeros(nv), p, m, A)
    twist_rows_kernel(J, np.zeros(nv), p, np.zeros(1, dtype=np.intp))
    r_B, pt = np.zeros((n, 3)), np.zeros(n)
    for rates in (True, False):
        vector_motion_kernel(R, p, V, A, omega, slots, r_B, pt, rates)
    for with_bias in (True, False):
        distance_rows_kernel(np.zeros((n, 3)), np.zeros((1, 12)), np.zeros((n, 3)), np.zeros(1), slots, pt, J, m,
                             np.zeros(1, dtype=np.intp), with_bias)
    _WARM[0] = True
    return time.perf_counter() - t0


__all__ = ["body_jacobian_kernel", "body_origins_kernel", "body_rows_kernel", "body_update_kernel", "distance_rows_kernel",
           "origin_velocity_kernel", "twist_bias_kernel", "twist_rows_kernel", "vector_motion_kernel", "warm_up"]
