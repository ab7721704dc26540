"""The compiled feature kernel (vfi_drake/core/shape_kernel.py, behind shape_batch.features_at)
against its numpy reference (tests/shape_batch_reference.py, the implementation it replaced) and
the single-pose numpy pair_features, at random poses of every kind of core pair."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from shape_batch_reference import features_at as reference_features_at
from test_shape_features import polytope_cores, random_pose
from vfi_drake.core.shape_batch import features_at, warm_up
from vfi_drake.core.shape_features import box_core, capsule_core, pair_features, sphere_core

TOL = 1e-12


def _cores(tmp_path):
    rng, polytopes = polytope_cores(tmp_path)
    simple = [box_core([0.05, 0.03, 0.08]), box_core([0.10, 0.06, 0.02]), capsule_core(0.015, 0.09),
              sphere_core(0.02)]
    return rng, simple, polytopes


def _close_poses(rng, core_a, core_b, n, spread=0.02):
    """``n`` random pose pairs ``(X_A, X_B)`` with A within a few centimetres of B."""
    out = []
    for _ in range(n):
        X_B = random_pose(rng).GetAsMatrix4()
        X_A = random_pose(rng).GetAsMatrix4()
        direction = rng.normal(size=3)
        direction /= np.linalg.norm(direction)
        X_A[:3, 3] = X_B[:3, 3] + direction * (0.6 * (core_a.bounding_radius + core_b.bounding_radius)
                                                + rng.uniform(-spread, spread))
        out.append((X_A, X_B))
    return out


def _assert_same(got, want):
    """Same ids; distances and points to 1e-12; normals to 1e-12 where the features are 1 mm
    apart or more, and below that to 1e-12 · (1 mm / distance): a unit normal
    ``(p_A − p_B)/‖p_A − p_B‖`` amplifies the points' rounding by one over their distance."""
    np.testing.assert_array_equal(got.ids, want.ids)
    for name in ("d", "p_A", "p_B"):
        np.testing.assert_allclose(getattr(got, name), getattr(want, name), rtol=0, atol=TOL, err_msg=name)
    weight = np.minimum(np.abs(want.d) / 1e-3, 1.0)[:, None]
    np.testing.assert_allclose(got.n * weight, want.n * weight, rtol=0, atol=TOL, err_msg="n")


def test_compiled_kernel_is_the_numpy_reference_at_random_poses(tmp_path):
    """At random poses of box, capsule, sphere, cylinder-prism and convex-hull pairs, two poses per
    call with their own ranges (as the scene's nominal and shifted queries), the kernel gives the
    same features as the numpy batch it replaced and as pair_features pose by pose: the same ids,
    distances, normals and points to 1e-12."""
    rng, simple, polytopes = _cores(tmp_path)
    pairs = [(a, b) for a in simple[:3] + polytopes[:3] for b in simple + polytopes[:3] if not (a is b)]
    pairs = [p for p in pairs if not (p[0].kind == "point" and p[1].kind == "point")]
    checked = 0
    for core_a, core_b in pairs:
        everything = np.arange(len(core_a.vertices) + len(core_b.vertices)
                               + len(core_a.edges) * len(core_b.edges))
        for X_A, X_B in _close_poses(rng, core_a, core_b, 6):
            X_A1, X_B1 = X_A.copy(), X_B.copy()
            X_A1[:3, 3] += rng.normal(size=3) * 1e-4
            # A random subset of the features, as a cache's candidates.
            ids = np.sort(rng.choice(everything, size=min(len(everything), 80), replace=False))
            for ranges in ([0.03, np.inf], [np.inf, 0.01]):
                XA, XB = np.stack([X_A, X_A1]), np.stack([X_B, X_B1])
                got = features_at(core_a, XA, core_b, XB, ids, ranges, ids_sorted=True)
                want = reference_features_at(core_a, XA, core_b, XB, ids, ranges, ids_sorted=True)
                for k in range(2):
                    _assert_same(got[k], want[k])
                    _assert_same(got[k], pair_features(core_a, (XA[k]), core_b, XB[k], ranges[k], ids))
                    checked += len(got[k])
    assert checked > 1000


def test_kernel_on_the_features_of_a_full_search(tmp_path):
    """The ids of a full search (every vertex and every crossing within range), evaluated again by
    the kernel at the same pose, are those features to 1e-12, also for the corners of a box inside
    another (negative distances)."""
    rng, simple, polytopes = _cores(tmp_path)
    for core_a, core_b in [(simple[0], simple[1]), (polytopes[0], polytopes[1]), (simple[2], polytopes[2]),
                           (polytopes[1], simple[3])]:
        for X_A, X_B in _close_poses(rng, core_a, core_b, 5, spread=0.05):
            for zone in (0.02, np.inf):
                full = pair_features(core_a, X_A, core_b, X_B, zone)
                (got,) = features_at(core_a, X_A[None], core_b, X_B[None], full.ids, zone)
                _assert_same(got, full)
    # Overlapping: a small box with its corners inside A.
    X = RigidTransform(RotationMatrix(), [0.001, 0.002, 0.0]).GetAsMatrix4()
    small = box_core([0.01, 0.01, 0.01])
    full = pair_features(simple[0], np.eye(4), small, X)
    (got,) = features_at(simple[0], np.eye(4)[None], small, X[None], full.ids, np.inf)
    assert (got.d < 0).any()
    _assert_same(got, full)


def test_warm_up_compiles_or_loads_the_kernel():
    """warm_up returns the seconds it took (compile, or load from numba's cache) and leaves the
    kernel callable."""
    seconds = warm_up()
    assert np.isfinite(seconds) and seconds >= 0.0
    with pytest.raises(ValueError):
        features_at(box_core([0.1, 0.1, 0.1]), np.eye(4)[None], box_core([0.1, 0.1, 0.1]), np.eye(4)[None],
                    np.array([0, 1]), [0.1, 0.2, 0.3])
