"""Feature distances (vfi_drake/core/shape_features.py) against SceneGraph and brute force."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.geometry import (Box, Capsule, Convex, Cylinder, FramePoseVector, GeometryFrame, GeometryInstance,
                              ProximityProperties, SceneGraph, Sphere)
from pydrake.math import RigidTransform, RotationMatrix

from test_scene_obstacles import write_convex_obj
from vfi_drake.constraints.scene_geometry import convex_core
from vfi_drake.core.shape_features import (CYLINDER_EXCESS, box_core, capsule_core, closest_on_triangles, cylinder_core,
                                           pair_features, point_core_distance, polytope_core, segment_segment, sphere_core)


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


def random_pose(rng, spread=0.08) -> RigidTransform:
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
        X_A, X_B = random_pose(rng), random_pose(rng)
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
        X_A, X_B = random_pose(rng).GetAsMatrix4(), random_pose(rng).GetAsMatrix4()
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
        X_A, X_B = random_pose(rng, 0.1), random_pose(rng, 0.1)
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
        X_A, X_B = random_pose(rng).GetAsMatrix4(), random_pose(rng).GetAsMatrix4()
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


# --------------------------------------------------------------------------- cylinders, convex meshes


def _cylinder_distance(r: float, length: float, p_G: np.ndarray) -> np.ndarray:
    """Exact distance from points (in the cylinder's frame) to a solid cylinder (outside only)."""
    rho = np.hypot(p_G[:, 0], p_G[:, 1])
    return np.hypot(np.maximum(rho - r, 0.0), np.maximum(np.abs(p_G[:, 2]) - 0.5 * length, 0.0))


@pytest.mark.parametrize("r, length", [(0.025, 0.08), (0.01, 0.3), (0.3, 0.05)])
def test_a_cylinder_is_its_circumscribed_prism_within_the_excess(r, length):
    """The prism contains the cylinder and lies at most ``excess`` ≤ CYLINDER_EXCESS outside it:
    the distance from any point outside is at most that much smaller than the cylinder's."""
    core = cylinder_core(r, length)
    assert 0.0 < core.excess <= CYLINDER_EXCESS
    rng = np.random.default_rng(4)
    P = rng.normal(size=(1500, 3)) * np.array([2 * r, 2 * r, length])
    exact = _cylinder_distance(r, length, P)
    P, exact = P[exact > 1e-6], exact[exact > 1e-6]
    d, n, c = point_core_distance(core, P)
    outside = d > 0
    assert np.all(d <= exact + 1e-12) and np.all(d >= exact - core.excess - 1e-12)
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0)
    np.testing.assert_allclose(np.linalg.norm(P[outside] - c[outside], axis=1), d[outside], atol=1e-12)
    # The prism's corners are on the circle of radius r + excess.
    assert np.hypot(core.vertices[:, 0], core.vertices[:, 1]).max() == pytest.approx(r + core.excess)
    if r == 0.025:  # the cup (docs/collisions.md): 16 sides
        assert len(core.vertices) == 32


def test_closest_points_on_triangles_against_brute_force():
    rng = np.random.default_rng(5)
    A, B, C = (rng.normal(size=(30, 3)) for _ in range(3))
    P = rng.normal(size=(20, 3)) * 2
    cp = closest_on_triangles(P, A, B, C)
    u, v = np.meshgrid(np.linspace(0, 1, 201), np.linspace(0, 1, 201))
    keep = (u + v) <= 1
    u, v = u[keep], v[keep]
    for t in range(0, 30, 3):
        S = A[t] + u[:, None] * (B[t] - A[t]) + v[:, None] * (C[t] - A[t])
        for i in range(0, 20, 4):
            brute = np.linalg.norm(S - P[i], axis=1).min()
            mine = np.linalg.norm(cp[i, t] - P[i])
            assert mine <= brute + 1e-12 and mine == pytest.approx(brute, abs=2e-2 * np.linalg.norm(B[t] - A[t]))


def test_point_polytope_distance_inside_and_outside():
    # The unit cube as a polytope: the box core's closed form is the reference.
    V = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    faces = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    cube, box = polytope_core(V, faces), box_core([1.0, 1.0, 1.0])
    assert len(cube.edges) == 12 and len(cube.triangles) == 12
    P = np.random.default_rng(6).uniform(-1.5, 1.5, size=(500, 3))
    for got, want in zip(point_core_distance(cube, P), point_core_distance(box, P)):
        np.testing.assert_allclose(got, want, atol=1e-12)
    with pytest.raises(ValueError, match="≥ 4 finite vertices"):
        polytope_core(V[:3], [[0, 1, 2]])


def _core_obj(core, path) -> str:
    """A polytope core (a cylinder's prism) as an OBJ mesh, for SceneGraph to measure as a Convex."""
    index = {tuple(v): i + 1 for i, v in enumerate(core.vertices)}
    lines = [f"v {float(x)!r} {float(y)!r} {float(z)!r}" for x, y, z in core.vertices]
    lines += ["f " + " ".join(str(index[tuple(v)]) for v in tri) for tri in core.triangles]
    path.write_text("\n".join(lines) + "\n")
    return str(path)


@pytest.mark.parametrize("a,b", [("cylinder", "box2"), ("cylinder", "cylinder"), ("capsule", "cylinder"),
                                 ("convex", "box2"), ("convex", "capsule"), ("cylinder", "convex"), ("sphere", "cylinder")])
def test_cylinder_and_convex_features_are_the_distance_of_their_cores(a, b, tmp_path):
    """The min over the features is the distance between the cores — a cylinder's prism
    measured by SceneGraph as a Convex mesh — and lies within the prism's excess below
    SceneGraph's distance to the cylinder itself wherever that one is accurate."""
    obj = write_convex_obj(tmp_path / "rock.obj", (0.04, 0.02, 0.03))
    prism = cylinder_core(0.025, 0.08)
    prism_obj = _core_obj(prism, tmp_path / "prism.obj")
    shapes = dict(SHAPES)
    shapes["cylinder"] = (lambda: Cylinder(0.025, 0.08), lambda: prism)
    shapes["convex"] = (lambda: Convex(obj), lambda: convex_core(Convex(obj)))
    as_core = {"cylinder": lambda: Convex(prism_obj)}
    core_a, core_b = shapes[a][1](), shapes[b][1]()
    oracle = _TwoShapes(as_core.get(a, shapes[a][0])(), as_core.get(b, shapes[b][0])())
    true_shapes = _TwoShapes(shapes[a][0](), shapes[b][0]())
    rng = np.random.default_rng(12)
    errors, to_cylinder = [], []
    for _ in range(200):
        X_A, X_B = random_pose(rng), random_pose(rng)
        d_core = oracle.distance(X_A, X_B)
        if d_core <= 1e-3:
            continue
        f = pair_features(core_a, X_A.GetAsMatrix4(), core_b, X_B.GetAsMatrix4())
        errors.append(f.d.min() - d_core)
        to_cylinder.append(f.d.min() - true_shapes.distance(X_A, X_B))
    errors, to_cylinder = np.array(errors), np.array(to_cylinder)
    assert len(errors) > 80
    # SceneGraph's GJK stops early at times (too large by up to ~0.5 mm), never too small.
    assert errors.max() <= 1e-9 and np.median(np.abs(errors)) < 1e-6 and errors.min() >= -1e-3
    excess = core_a.excess + core_b.excess
    assert to_cylinder.max() <= 1e-9 and np.mean(to_cylinder >= -excess - 1e-4) > 0.9


def _brute_polytope_distance(core, P):
    """The un-culled reference: the closest point over every boundary triangle (outside)."""
    T = core.triangles
    cp = closest_on_triangles(P, T[:, 0], T[:, 1], T[:, 2])
    dist2 = np.einsum("ntk,ntk->nt", P[:, None, :] - cp, P[:, None, :] - cp)
    best = cp[np.arange(len(P)), np.argmin(dist2, axis=1)]
    return np.linalg.norm(P - best, axis=1), best


def polytope_cores(tmp_path):
    import glob
    from pathlib import Path

    rng = np.random.default_rng(21)
    cores = [cylinder_core(0.025, 0.08), convex_core(Convex(write_convex_obj(tmp_path / "rock.obj", (0.04, 0.02, 0.03))))]
    meshes = sorted(glob.glob(str(Path(__file__).parent.parent / "models" / "meshes" / "*respondable*.obj")))
    cores += [convex_core(Convex(m)) for m in meshes[:: max(1, len(meshes) // 4)]]
    # A random hull: many small faces, coplanar-free.
    from scipy.spatial import ConvexHull
    pts = rng.normal(size=(60, 3)) * np.array([0.03, 0.05, 0.02])
    hull = ConvexHull(pts)
    index = {int(v): i for i, v in enumerate(hull.vertices)}
    cores.append(polytope_core(pts[hull.vertices], [[index[int(v)] for v in f] for f in hull.simplices]))
    return rng, cores


def test_culled_polytope_distance_is_the_unculled_one(tmp_path):
    """The face cull (only triangles of faces the point sees, no farther than its nearest
    vertex) gives the closest point over every triangle, and ``max_distance`` only replaces
    distances beyond it by a lower bound that is itself beyond it."""
    rng, cores = polytope_cores(tmp_path)
    assert len(cores) >= 4
    for core in cores:
        scale = np.abs(core.vertices).max()
        P = rng.normal(size=(600, 3)) * scale * 1.5
        d, n, c = point_core_distance(core, P)
        s = P @ core.planes[:, :3].T - core.planes[:, 3]
        out = s.max(axis=1) > 0.0
        assert out.sum() > 100
        ref, best = _brute_polytope_distance(core, P[out])
        np.testing.assert_allclose(d[out], ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(c[out], best, rtol=0, atol=1e-12)
        np.testing.assert_allclose(n[out], (P[out] - best) / ref[:, None], rtol=0, atol=1e-9)
        limit = float(np.median(ref))
        db, nb, cb = point_core_distance(core, P, max_distance=limit)
        near = d < limit
        np.testing.assert_array_equal(db[near], d[near])
        np.testing.assert_array_equal(cb[near], c[near])
        assert np.all(db[~near] >= limit) and np.all(db[~near] <= d[~near] + 1e-12)


def test_pair_features_with_polytopes_are_range_and_id_exact(tmp_path):
    """Range pruning and id subsets on polytope pairs give the features of the full evaluation."""
    rng, cores = polytope_cores(tmp_path)
    box = box_core([0.05, 0.03, 0.08])
    for core in cores:
        for other in (core, box, capsule_core(0.015, 0.09)):
            for _ in range(15):
                X_A, X_B = random_pose(rng).GetAsMatrix4(), random_pose(rng).GetAsMatrix4()
                full = pair_features(core, X_A, other, X_B)
                near = pair_features(core, X_A, other, X_B, max_distance=0.02)
                expect = full.d < 0.02
                np.testing.assert_array_equal(near.ids, full.ids[expect])
                np.testing.assert_allclose(near.d, full.d[expect], rtol=0, atol=1e-12)
                np.testing.assert_allclose(near.p_B, full.p_B[expect], rtol=0, atol=1e-12)
                if len(near):
                    sub = pair_features(core, X_A, other, X_B, ids=near.ids[::2])
                    np.testing.assert_array_equal(sub.ids, near.ids[::2])
                    np.testing.assert_allclose(sub.d, near.d[::2], rtol=0, atol=1e-12)
                    np.testing.assert_allclose(sub.p_A, near.p_A[::2], rtol=0, atol=1e-12)


def test_feature_cache_along_a_motion_is_the_full_search(tmp_path):
    """The cached candidates (shape_cache) give, at every pose of a slow random motion, exactly
    the features of the full search, and the shifted query of the same batch the features of a
    separate evaluation at the shifted poses (those that still exist there); the cache is reused (hits) and re-searched when the
    motion bound runs out (misses)."""
    from vfi_drake.core.shape_cache import FeatureCache, motion_bound, relative_pose
    from vfi_drake.core.shape_batch import features_at

    rng, cores = polytope_cores(tmp_path)
    box, capsule = box_core([0.05, 0.03, 0.08]), capsule_core(0.015, 0.09)
    zone = 0.02
    for core_a, core_b in [(cores[1], cores[2]), (cores[-1], box), (capsule, cores[0]), (box, capsule)]:
        cache = FeatureCache(margin=2e-3)
        X_B = np.eye(4)
        # Start A just outside B, then drift and turn it slowly (well under 1 mm per step).
        X_A = random_pose(rng, spread=0.0).GetAsMatrix4()
        X_A[:3, 3] = [core_a.bounding_radius + core_b.bounding_radius + 0.01, 0.0, 0.0]
        for _ in range(8):  # slide it in along x until its closest feature is ~5 mm away
            X_A[0, 3] -= pair_features(core_a, X_A, core_b, X_B).d.min() - 0.005
        w, u = rng.normal(size=3) * 5e-4, rng.normal(size=3) * 5e-5
        seen = 0
        for step in range(60):
            R = RotationMatrix(RollPitchYaw_from(w * step)).matrix() @ X_A[:3, :3]
            X = np.eye(4)
            X[:3, :3], X[:3, 3] = R, X_A[:3, 3] + u * step - np.array([1e-4, 0.0, 0.0]) * step
            X1 = X.copy()
            X1[:3, 3] += 1e-5
            full = pair_features(core_a, X, core_b, X_B, zone)
            got, shifted = cache.pair_features("pair", core_a, X, core_b, X_B, zone, (X1, X_B))
            np.testing.assert_array_equal(got.ids, full.ids)
            np.testing.assert_allclose(got.d, full.d, rtol=0, atol=1e-12)
            np.testing.assert_allclose(got.p_A, full.p_A, rtol=0, atol=1e-12)
            np.testing.assert_allclose(got.n, full.n, rtol=0, atol=1e-12)
            alone = pair_features(core_a, X1, core_b, X_B, ids=got.ids)  # those that still exist there
            at = np.searchsorted(shifted.ids, alone.ids)
            np.testing.assert_array_equal(shifted.ids[at], alone.ids)
            np.testing.assert_allclose(shifted.d[at], alone.d, rtol=0, atol=1e-12)
            np.testing.assert_allclose(shifted.p_B[at], alone.p_B, rtol=0, atol=1e-12)
            (two,) = features_at(core_a, X[None], core_b, X_B[None], got.ids, zone)
            np.testing.assert_array_equal(two.ids, got.ids)
            seen += len(full)
        assert seen > 0 and cache.hits > cache.misses >= 1
    pose0 = relative_pose(np.eye(4), np.eye(4))
    X = np.eye(4)
    X[:3, 3] = [1e-3, 0.0, 0.0]
    assert motion_bound(box, pose0, relative_pose(X, np.eye(4))) == pytest.approx(1e-3, abs=1e-6)
    # The bound holds, and is nearly tight, for rotations and translations of every size.
    ratios = []
    for core in (box, capsule, cores[1], cores[-1]):
        for _ in range(300):
            R0 = random_pose(rng).rotation().matrix()
            p0 = rng.normal(size=3) * 0.1
            spin = random_pose(rng, spread=0.0).rotation().ToAngleAxis()
            R1 = RotationMatrix(type(spin)(spin.angle() * 10 ** rng.uniform(-7, 0), spin.axis())).matrix() @ R0
            p1 = p0 + rng.normal(size=3) * 10 ** rng.uniform(-7, -1)
            moved = np.linalg.norm(core.vertices @ (R1 - R0).T + p1 - p0, axis=1).max()
            ratios.append(moved / motion_bound(core, (R0, p0), (R1, p1)))
    assert max(ratios) <= 1.0 and np.median(ratios) > 0.5
    with pytest.raises(ValueError, match="finite"):
        FeatureCache().pair_features("k", box, X, box, np.eye(4), np.inf)


def RollPitchYaw_from(rpy):
    from pydrake.math import RollPitchYaw
    return RollPitchYaw(rpy)
