"""The feature rows' fused kernel (vfi_drake/core/feature_row_kernel.py) against the two calls it
replaced in FeatureRows.terms, SceneKinematics.to_body (an einsum) then normal_rows
(row_kernel.normal_rows_kernel on A's points along n and B's along -n): the same rows bit for bit."""

import numpy as np

from vfi_drake.core.feature_row_kernel import feature_rows_kernel
from vfi_drake.core.row_kernel import NO_BIAS, normal_rows_kernel


def _reference(s_A, s_B, p_A, p_B, n, R, p, J):
    k = len(n)
    slots = np.concatenate([s_A, s_B])
    p_W = np.concatenate([p_A, p_B])
    p_body = np.einsum("mji,mj->mi", R[slots], p_W - p[slots])
    rows = np.concatenate([np.arange(k), np.arange(k)])
    omega = np.zeros((len(R), 3))
    out, _ = normal_rows_kernel(rows.astype(np.int64), slots.astype(np.int64), np.ascontiguousarray(p_body),
                                np.ascontiguousarray(np.concatenate([n, -n])), R, J, NO_BIAS, omega, k, False)
    return out


def test_feature_rows_kernel_is_to_body_then_normal_rows_bit_for_bit():
    rng = np.random.default_rng(8)
    checked = 0
    for trial in range(300):
        bodies, nv, k = int(rng.integers(1, 8)), int(rng.integers(1, 16)), int(rng.integers(0, 20))
        q, _ = np.linalg.qr(rng.normal(size=(bodies, 3, 3)))
        R = np.ascontiguousarray(q)
        p = rng.normal(scale=0.3, size=(bodies, 3))
        J = rng.normal(size=(bodies, 6, nv))
        s_A = rng.integers(0, bodies, k).astype(np.intp)
        s_B = rng.integers(0, bodies, k).astype(np.intp)
        p_A, p_B = rng.normal(scale=0.3, size=(k, 3)), rng.normal(scale=0.3, size=(k, 3))
        n = rng.normal(size=(k, 3))
        n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
        got = feature_rows_kernel(s_A, s_B, p_A, p_B, n, R, p, J)
        ref = _reference(s_A, s_B, p_A, p_B, n, R, p, J)
        assert got.shape == (k, nv)
        assert np.array_equal(got, ref), trial
        checked += k > 0
    assert checked > 200


def test_feature_drift_kernel_is_two_point_rate_calls_and_numpys_difference_bit_for_bit():
    # FeatureRows.terms' drift before the fused kernel: point_rates_kernel at q (every feature)
    # and at q + h v (the moved ones), then drift[moved] = (rate1 - rate0[moved]) / h.
    from vfi_drake.core.feature_row_kernel import feature_drift_kernel
    from vfi_drake.core.rate_kernel import point_rates_kernel

    rng = np.random.default_rng(11)
    checked = 0
    for trial in range(300):
        nb, k = int(rng.integers(1, 8)), int(rng.integers(0, 12))
        O0, O1 = rng.normal(scale=0.3, size=(nb, 3)), rng.normal(scale=0.3, size=(nb, 3))
        V0, V1 = rng.normal(size=(nb, 6)), rng.normal(size=(nb, 6))
        jA = rng.integers(0, nb, k).astype(np.intp)
        jB = rng.integers(0, nb, k).astype(np.intp)
        pA, pB, n = (rng.normal(scale=0.3, size=(k, 3)) for _ in range(3))
        moved = np.flatnonzero(rng.random(k) < 0.7).astype(np.intp)
        m = len(moved)
        p1A, p1B, n1 = (rng.normal(scale=0.3, size=(m, 3)) for _ in range(3))
        h = float(rng.uniform(1e-4, 1e-2))
        got = feature_drift_kernel(O0, V0, O1, V1, jA, jB, pA, pB, n, moved, p1A, p1B, n1, h)
        ref = np.zeros(k)
        if m:
            c = np.ascontiguousarray
            rate0 = point_rates_kernel(c(V0[:, :3]), c(V0[:, 3:]), O0, np.concatenate([jA, jB]),
                                       np.concatenate([pA, pB]), n)
            rate1 = point_rates_kernel(c(V1[:, :3]), c(V1[:, 3:]), O1, np.concatenate([jA[moved], jB[moved]]),
                                       np.concatenate([p1A, p1B]), n1)
            ref[moved] = (rate1 - rate0[moved]) / h
        assert np.array_equal(got, ref), trial
        checked += m > 0
    assert checked > 200
