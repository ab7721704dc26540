"""DistanceBatch.evaluate's fused step (pair_scalar_kernel.batch_step_kernel) is the three kernels it
replaced — vector_motion_kernel, scalar_group_kernel, distance_rows_kernel — bit for bit (the
evaluations' own comparison: test_distances.test_every_evaluation_owns_its_arrays)."""

from __future__ import annotations

import numpy as np

from vfi_drake.core.pair_scalar_kernel import (KIND_CODES, batch_step_kernel, distance_rows_kernel,
                                               scalar_group_kernel, vector_motion_kernel)


def _random_rotations(rng, m):
    Q = np.linalg.qr(rng.normal(size=(m, 3, 3)))[0]
    return np.ascontiguousarray(Q)


def test_fused_step_is_the_three_kernels_bit_for_bit():
    rng = np.random.default_rng(11)
    for trial in range(200):
        k, m1, nv = int(rng.integers(1, 25)), int(rng.integers(2, 15)), int(rng.integers(1, 20))
        n, world = 4 * k, m1 - 1
        R = _random_rotations(rng, m1)
        p, omega = rng.normal(size=(m1, 3)), rng.normal(size=(m1, 3)) * 2.0
        V, A = rng.normal(size=(m1, 6)), rng.normal(size=(m1, 6)) * 3.0
        J = rng.normal(size=(m1, 6, nv))
        J[world] = 0.0
        slots = rng.integers(0, m1, n).astype(np.intp)
        r_B = rng.normal(size=(n, 3)) * 0.2
        pt = (rng.random(n) < 0.5).astype(float)
        codes = rng.integers(0, len(KIND_CODES), k).astype(np.intp)
        if trial % 4 == 0:  # line-line rows near parallel: the other branch
            slots[1::4] = slots[3::4]
            r_B[1::4] = r_B[3::4] * (1.0 + 1e-10)
        dest = (np.arange(k) if trial % 2 else rng.permutation(k)).astype(np.intp)
        scratch = (np.full((m1, 9, 4), np.nan), np.full((k, 12), np.nan), np.full((n, 3), np.nan), np.full(k, np.nan))
        for with_bias in (True, False):
            x, xd, a = vector_motion_kernel(R, p, V, A, omega, slots, r_B, pt, with_bias)
            X = x.reshape(k, 12)
            if with_bias:
                values, grad, curv = scalar_group_kernel(codes, X, xd.reshape(k, 12), True)
                jac, biases = distance_rows_kernel(x, grad, a, curv, slots, pt, J, world, dest, True)
            else:
                values, grad, _ = scalar_group_kernel(codes, X, X, False)
                jac, biases = distance_rows_kernel(x, grad, x, np.zeros(1), slots, pt, J, world, dest, False)
            out = (np.full((k, 12), np.nan), np.full((k, 12), np.nan), np.full(k, np.nan), np.full((k, nv), np.nan),
                   np.full(k, np.nan))
            batch_step_kernel(R, p, V, A, omega, slots, r_B, pt, codes, J, world, dest, with_bias, *out, *scratch)
            for want, got in zip((X, grad, values, jac, biases), out):
                assert np.array_equal(want, got), (trial, with_bias)

