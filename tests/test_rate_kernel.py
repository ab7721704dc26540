"""The compiled point-rate kernel (vfi_drake.core.rate_kernel) against the numpy arithmetic it
replaced in ``SceneKinematics.direct_point_rates``: bit-identical rates."""

import numpy as np

from vfi_drake.constraints.scene_geometry import SceneKinematics
from vfi_drake.core.geometry import cross
from vfi_drake.core.rate_kernel import point_rates_kernel


def _reference(pose, twist, bodies_A, p_A, bodies_B, p_B, n):
    keys = list(twist)
    row = {b: j for j, b in enumerate(keys)}
    W = np.array([twist[b][0] for b in keys]).reshape(-1, 3)
    V_o = np.array([twist[b][1] for b in keys]).reshape(-1, 3)
    O = np.array([pose[b][:3, 3] for b in keys]).reshape(-1, 3)
    m = len(bodies_A)
    j = np.array([row[b] for b in bodies_A] + [row[b] for b in bodies_B], dtype=np.intp)
    v = V_o[j] + cross(W[j], np.concatenate((np.reshape(p_A, (-1, 3)), np.reshape(p_B, (-1, 3)))) - O[j])
    return np.einsum("mk,mk->m", n, v[:m] - v[m:])


def test_direct_point_rates_bit_identical_to_numpy_reference() -> None:
    rng = np.random.default_rng(16)
    for trial in range(300):
        nb, m = int(rng.integers(1, 6)), int(rng.integers(1, 20))
        keys = [int(k) for k in rng.choice(40, nb, replace=False)]
        scale = 10.0 ** rng.uniform(-3, 1)
        pose, twist = {}, {}
        for k in keys:
            X = np.eye(4)
            X[:3, 3] = rng.normal(size=3) * scale
            pose[k] = X
            twist[k] = (rng.normal(size=3), rng.normal(size=3) * scale)
        bA = [keys[i] for i in rng.integers(0, nb, m)]
        bB = [keys[i] for i in rng.integers(0, nb, m)]
        pA, pB = rng.normal(size=(m, 3)) * scale, rng.normal(size=(m, 3)) * scale
        n = rng.normal(size=(m, 3))
        n /= np.linalg.norm(n, axis=1)[:, None]
        got = SceneKinematics.direct_point_rates(pose, twist, bA, pA, bB, pB, n)
        ref = _reference(pose, twist, bA, pA, bB, pB, n)
        assert got.shape == ref.shape == (m,)
        assert np.array_equal(got, ref), (trial, np.max(np.abs(got - ref)))


def test_point_rates_kernel_rigid_motion() -> None:
    """A point's velocity on a spinning body: ω × r plus the origin's velocity, along n."""
    W = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 0.0]])
    V_o = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    O = np.zeros((2, 3))
    P = np.array([[1.0, 0.0, 0.0], [5.0, 5.0, 5.0]])
    n = np.array([[0.0, 1.0, 0.0]])
    # v_A = (1, 0, 0) + (0, 0, 2) × (1, 0, 0) = (1, 2, 0); B at rest: n̂ᵀ v_A = 2.
    assert point_rates_kernel(W, V_o, O, np.array([0, 1], dtype=np.intp), P, n)[0] == 2.0
