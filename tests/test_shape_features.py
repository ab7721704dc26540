"""Feature distances (vfi_drake/core/shape_features.py) against SceneGraph and brute force."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.geometry import (Box, Capsule, FramePoseVector, GeometryFrame, GeometryInstance, ProximityProperties,
                              SceneGraph, Sphere)
from pydrake.math import RigidTransform, RotationMatrix

from vfi_drake.core.shape_features import (box_core, capsule_core, pair_features, point_core_distance, segment_segment,
                                      sphere_core)


class _TwoShapes:
    """A SceneGraph with two posable frames, one shape each: the distance oracle."""

    def __init__(self, shape_a, shape_b):
        self.sg = SceneGraph()
        self.src = self.sg.RegisterSource("test")
        self.frames = []
        for i, shape in enumerate((shape_a, shape_b)):
            f = self.sg.RegisterFrame(self.src, GeometryFrame(f"f{i}"))
            g = self.sg.RegisterGeometry(self.src, f, GeometryInstance(RigidTransform(), shape, f"g{i}"))
            self.sg.AssignRole(self.src, g, ProximityProperties())
            self.frames.append(f)
        self.ctx = self.sg.CreateDefaultContext()

    def distance(self, X_A: RigidTransform, X_B: RigidTransform) -> float:
        poses = FramePoseVector()
        poses.set_value(self.frames[0], X_A)
        poses.set_value(self.frames[1], X_B)
        self.sg.get_source_pose_port(self.src).FixValue(self.ctx, poses)
        qo = self.sg.get_query_output_port().Eval(self.ctx)
        (pair,) = qo.ComputeSignedDistancePairwiseClosestPoints(np.inf)
        return pair.distance


def _random_pose(rng, spread=0.08) -> RigidTransform:
    q = rng.normal(size=4)
    return RigidTransform(RotationMatrix(_quat(q / np.linalg.norm(q))), rng.uniform(-spread, spread, 3))


def _quat(q):
    from pydrake.common.eigen_geometry import Quaternion
    return Quaternion(q)


SHAPES = {
    "box": (lambda: Box(0.05, 0.03, 0.08), lambda: box_core([0.05, 0.03, 0.08])),
    "box2": (lambda: Box(0.10, 0.06, 0.02), lambda: box_core([0.10, 0.06, 0.02])),
    "capsule": (lambda: Capsule(0.015, 0.09), lambda: capsule_core(0.015, 0.09)),
    "sphere": (lambda: Sphere(0.02), lambda: sphere_core(0.02)),
}


@pytest.mark.parametrize("a,b", [("box", "box2"), ("box", "box"), ("box", "capsule"), ("capsule", "box2"),
                                 ("capsule", "capsule"), ("sphere", "box"), ("capsule", "sphere")])
def test_min_over_features_is_scenegraph_distance(a, b):
    rng = np.random.default_rng(7)
    oracle = _TwoShapes(SHAPES[a][0](), SHAPES[b][0]())
    core_a, core_b = SHAPES[a][1](), SHAPES[b][1]()
    checked, errors = 0, []
    for _ in range(300):
        X_A, X_B = _random_pose(rng), _random_pose(rng)
        d_sg = oracle.distance(X_A, X_B)
        if d_sg <= 1e-4:
            continue  # features describe separated shapes
        f = pair_features(core_a, X_A.GetAsMatrix4(), core_b, X_B.GetAsMatrix4())
        errors.append(f.d.min() - d_sg)
        # The reported points lie on the feature's normal line, d apart along n (radii included).
        gap = np.einsum("ij,ij->i", f.p_A - f.p_B, f.n) - core_a.radius - core_b.radius
        np.testing.assert_allclose(gap, f.d, atol=1e-12)
        np.testing.assert_allclose(np.linalg.norm(f.n, axis=1), 1.0, atol=1e-12)
        checked += 1
    assert checked > 100
    errors = np.array(errors)
    # SceneGraph's box/capsule distances (iterative, FCL) can come out too large by up to ~1e-4 m
    # — the features are exact (test_features_are_exact_against_brute_force) — never too small.
    assert errors.max() <= 1e-9
    assert errors.min() >= -1e-4
    assert np.median(np.abs(errors)) < 1e-6


def _surface_samples(core, X, m=24):
    """Points densely covering the shape's core (the distance to B is taken to the core ⊕ ball)."""
    g = np.linspace(-1.0, 1.0, m)
    if core.kind == "box":
        P = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) * core.half
        on_surface = np.isclose(np.abs(P / core.half).max(axis=1), 1.0)
        P = P[on_surface]
    elif core.kind == "segment":
        P = np.outer(np.linspace(-1, 1, 40 * m), core.half)
    else:
        P = np.zeros((1, 3))
    return P @ X[:3, :3].T + X[:3, 3]


@pytest.mark.parametrize("a,b", [("box", "box2"), ("capsule", "box2"), ("capsule", "capsule")])
def test_features_are_exact_against_brute_force(a, b):
    # Brute force: the distance from dense samples of A's core to the shape B (exact point
    # queries), minus A's radius — an upper bound converging to the true distance.
    rng = np.random.default_rng(11)
    core_a, core_b = SHAPES[a][1](), SHAPES[b][1]()
    checked = 0
    for _ in range(15):
        X_A, X_B = _random_pose(rng).GetAsMatrix4(), _random_pose(rng).GetAsMatrix4()
        f = pair_features(core_a, X_A, core_b, X_B)
        P = _surface_samples(core_a, X_A)
        d, _, _ = point_core_distance(core_b, (P - X_B[:3, 3]) @ X_B[:3, :3])
        brute = d.min() - core_a.radius
        if brute <= 1e-4:
            continue  # overlapping: the features describe separated shapes only
        checked += 1
        assert f.d.min() <= brute + 1e-12
        assert f.d.min() == pytest.approx(brute, abs=3e-3 * 0.1)
    assert checked >= 8


def test_feature_distance_gradient_matches_finite_differences():
    # Each feature is smooth: d along a rigid motion of A changes at rate nᵀ(v of p_A − v of p_B).
    rng = np.random.default_rng(3)
    core_a, core_b = box_core([0.05, 0.03, 0.08]), box_core([0.10, 0.06, 0.02])
    checked = 0
    for _ in range(200):
        X_A, X_B = _random_pose(rng, 0.1), _random_pose(rng, 0.1)
        f0 = pair_features(core_a, X_A.GetAsMatrix4(), core_b, X_B.GetAsMatrix4())
        w, v = rng.normal(size=3), rng.normal(size=3) * 0.1
        h = 1e-7
        dR = _expm(w * h)
        X_A1 = RigidTransform(RotationMatrix(dR @ X_A.rotation().matrix()), X_A.translation() + v * h)
        f1 = pair_features(core_a, X_A1.GetAsMatrix4(), core_b, X_B.GetAsMatrix4())
        if len(f1) != len(f0) or list(f1.ids) != list(f0.ids):
            continue
        # Velocity of A's point p: v + w × (p − o_A) (rotation about A's origin).
        vel = v + np.cross(w, f0.p_A - X_A.translation())
        rate = np.einsum("ij,ij->i", f0.n, vel)
        np.testing.assert_allclose((f1.d - f0.d) / h, rate, atol=2e-5)
        checked += 1
    assert checked > 150


def _expm(w):
    th = np.linalg.norm(w)
    K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    if th < 1e-12:
        return np.eye(3) + K
    return np.eye(3) + np.sin(th) / th * K + (1 - np.cos(th)) / th**2 * K @ K


def test_point_box_distance_inside_and_outside():
    core = box_core([0.2, 0.4, 0.6])
    d, n, c = point_core_distance(core, np.array([[0.3, 0.0, 0.0], [0.2, 0.3, 0.0], [0.05, 0.0, 0.0]]))
    np.testing.assert_allclose(d, [0.2, np.hypot(0.1, 0.1), -0.05])
    np.testing.assert_allclose(n[0], [1, 0, 0])
    np.testing.assert_allclose(n[1], [np.sqrt(0.5), np.sqrt(0.5), 0])
    np.testing.assert_allclose(n[2], [1, 0, 0])
    np.testing.assert_allclose(c[1], [0.1, 0.2, 0.0])


def test_segment_segment_against_brute_force():
    rng = np.random.default_rng(0)
    a0, a1, b0, b1 = (rng.normal(size=(200, 3)) for _ in range(4))
    a1[:20] = a0[:20] + 2.0 * (b1[:20] - b0[:20])  # parallel pairs
    b1[20:25] = b0[20:25]  # degenerate segment
    d, s, t, pa, pb = segment_segment(a0, a1, b0, b1)
    grid = np.linspace(0, 1, 401)
    for i in range(0, 200, 7):
        P = a0[i] + grid[:, None] * (a1[i] - a0[i])
        Q = b0[i] + grid[:, None] * (b1[i] - b0[i])
        brute = np.min(np.linalg.norm(P[:, None] - Q[None], axis=2))
        assert d[i] <= brute + 1e-12
        assert d[i] == pytest.approx(brute, abs=5e-3 * max(1.0, np.linalg.norm(a1[i] - a0[i])))
    np.testing.assert_allclose(np.linalg.norm(pa - pb, axis=1), d)
    assert np.all((s >= 0) & (s <= 1) & (t >= 0) & (t <= 1))


@pytest.mark.parametrize("bad", [lambda: box_core([0.1, 0.0, 0.1]), lambda: box_core([0.1, np.nan, 0.1]),
                                 lambda: capsule_core(0.0, 0.1), lambda: sphere_core(-1.0)])
def test_bad_shapes_are_rejected(bad):
    with pytest.raises(ValueError, match="must|need"):
        bad()


def test_range_pruning_and_id_subsets_give_the_same_features():
    rng = np.random.default_rng(2)
    core_a, core_b = box_core([0.05, 0.03, 0.08]), capsule_core(0.015, 0.09)
    for _ in range(50):
        X_A, X_B = _random_pose(rng).GetAsMatrix4(), _random_pose(rng).GetAsMatrix4()
        full = pair_features(core_a, X_A, core_a, X_B)
        for other in (core_a, core_b):
            full = pair_features(core_a, X_A, other, X_B)
            near = pair_features(core_a, X_A, other, X_B, max_distance=0.03)
            expect = full.d < 0.03
            np.testing.assert_array_equal(near.ids, full.ids[expect])
            np.testing.assert_allclose(near.d, full.d[expect])
            if len(near):
                sub = pair_features(core_a, X_A, other, X_B, ids=near.ids[::2])
                np.testing.assert_array_equal(sub.ids, near.ids[::2])
                np.testing.assert_allclose(sub.p_A, near.p_A[::2])
