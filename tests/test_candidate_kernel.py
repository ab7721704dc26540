"""The compiled candidate search of a FeatureCache miss (shape_batch.candidate_ids over
core/candidate_kernel.py) against the numpy search it replaced (pair_features with
candidates=True): a superset at random poses, near contact and apart, so the cache gives the
same features."""

import numpy as np
from test_shape_features import polytope_cores, random_pose

from vfi_drake.core.shape_batch import candidate_ids
from vfi_drake.core.shape_features import box_core, capsule_core, cylinder_core, pair_features, sphere_core


def test_candidate_ids_are_a_superset_of_the_numpy_search(tmp_path):
    rng, cores = polytope_cores(tmp_path)
    shapes = list(cores) + [box_core([0.05, 0.03, 0.08]), capsule_core(0.015, 0.09), cylinder_core(0.03, 0.1),
                            sphere_core(0.02)]
    extra = total = 0
    for trial in range(120):
        a, b = (shapes[i] for i in rng.choice(len(shapes), 2))
        X_A, X_B = random_pose(rng).GetAsMatrix4(), random_pose(rng).GetAsMatrix4()
        for md in (0.004, 0.012, 0.05):
            ref = np.unique(pair_features(a, X_A, b, X_B, md, candidates=True).ids)
            got = candidate_ids(a, X_A, b, X_B, md)
            assert np.all(np.diff(got) > 0), "sorted, no repeats"
            assert np.isin(ref, got).all(), (trial, md, np.setdiff1d(ref, got))
            extra += len(np.setdiff1d(got, ref))
            total += len(ref)
    assert total > 0
    assert extra <= 0.01 * total + 5  # a superset by rounding only, not a blanket one


def test_relative_motion_kernel_is_relative_pose_and_motion_bound():
    """FeatureCache's compiled validity test against relative_pose and motion_bound (1e-12)."""
    from vfi_drake.core.candidate_kernel import relative_motion_kernel
    from vfi_drake.core.shape_cache import motion_bound, relative_pose

    rng = np.random.default_rng(5)
    core = box_core([0.05, 0.03, 0.08])
    c, r = core.vertex_ball
    for _ in range(200):
        X_A, X_B = random_pose(rng).GetAsMatrix4(), random_pose(rng).GetAsMatrix4()
        Y_A = random_pose(rng, spread=0.01).GetAsMatrix4() @ X_A
        R0, p0 = relative_pose(X_A, X_B)
        R, p, moved = relative_motion_kernel(Y_A, X_B, R0, p0, c, float(r), True)
        R1, p1 = relative_pose(Y_A, X_B)
        np.testing.assert_allclose(R, R1, rtol=0, atol=1e-12)
        np.testing.assert_allclose(p, p1, rtol=0, atol=1e-12)
        assert abs(moved - motion_bound(core, (R0, p0), (R1, p1))) < 1e-12
        assert relative_motion_kernel(Y_A, X_B, R0, p0, c, float(r), False)[2] == np.inf


def _world(R_B, p_B, R_G, p_G):
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R_B @ R_G, R_B @ p_G + p_B
    return X


def test_pair_cull_kernel_leaves_out_exactly_the_pairs_the_motion_bound_rules_out():
    """The scene query's cull (pair_cull_kernel) against the bound written out in numpy: a pair is
    left out iff both its last two readings, each its distance minus how far the moving
    geometry's ball can have moved relative to the other geometry since, exceed the threshold;
    pairs without a ball or without two readings are asked, and a pair asked has its latest
    reading moved back and its current relative pose kept."""
    from vfi_drake.core.candidate_kernel import pair_cull_kernel
    from vfi_drake.core.shape_cache import relative_pose

    rng = np.random.default_rng(3)
    cores = [box_core([0.05, 0.03, 0.08]), capsule_core(0.015, 0.09), cylinder_core(0.03, 0.1), sphere_core(0.02)]
    G, m = len(cores), 3
    g_slot = np.array([0, 1, 2, 1], dtype=np.int64)
    g_R = np.array([random_pose(rng).rotation().matrix() for _ in range(G)])
    g_p = rng.uniform(-0.05, 0.05, (G, 3))
    ball_c = np.array([c.vertex_ball[0] for c in cores])
    ball_r = np.array([c.vertex_ball[1] + c.radius for c in cores])
    ball_r[3] = -1.0  # no ball: always asked
    mg = np.array([0, 1, 2, 3, 0, -1], dtype=np.int64)
    fg = np.array([1, 2, 0, 0, 2, 1], dtype=np.int64)
    S = len(mg)
    bounded = [s for s in range(S) if s not in (3, 5)]
    R0, p0, d0 = np.zeros((S, 2, 3, 3)), np.zeros((S, 2, 3)), np.zeros((S, 2))
    valid = np.zeros((S, 2), dtype=bool)
    out = np.zeros(S, dtype=np.int64)

    def poses():
        X = [random_pose(rng) for _ in range(m)]
        return (np.array([x.rotation().matrix() for x in X] + [np.eye(3)]),
                np.array([x.translation() for x in X] + [np.zeros(3)]))

    def rel(s, R, p):
        a, f = mg[s], fg[s]
        return relative_pose(_world(R[g_slot[a]], p[g_slot[a]], g_R[a], g_p[a]),
                             _world(R[g_slot[f]], p[g_slot[f]], g_R[f], g_p[f]))

    # Two readings at two poses: every pair is asked both times (no two readings yet).
    for reading in range(2):
        R, p = poses()
        assert pair_cull_kernel(mg, fg, g_slot, g_R, g_p, R, p, ball_c, ball_r, R0, p0, d0, valid, 0.05, out) == S
        assert out.tolist() == list(range(S)) and not valid[:, 0].any()
        for s in bounded:
            Rr, pr = rel(s, R, p)
            np.testing.assert_allclose(R0[s, 0], Rr, rtol=0, atol=1e-12)
            np.testing.assert_allclose(p0[s, 0], pr, rtol=0, atol=1e-12)
        valid[:, 0] = True
    assert valid[bounded].all()
    checked = 0
    for trial in range(200):
        valid[:] = True
        R0_, p0_ = R0.copy(), p0.copy()
        moved = [random_pose(rng, spread=0.01) for _ in range(m)]
        R1 = np.array([Y.rotation().matrix() @ R[i] for i, Y in enumerate(moved)] + [np.eye(3)])
        p1 = np.array([Y.rotation().matrix() @ p[i] + Y.translation() for i, Y in enumerate(moved)] + [np.zeros(3)])
        delta = np.zeros((S, 2))
        for s in bounded:
            Rr, pr = rel(s, R1, p1)
            a = mg[s]
            for k in range(2):
                spin = np.sqrt(max(3.0 - np.sum(R0_[s, k] * Rr), 0.0) + 1e-12)
                delta[s, k] = np.linalg.norm((Rr - R0_[s, k]) @ ball_c[a] + pr - p0_[s, k]) + spin * ball_r[a]
        thr = 0.05
        d0[:] = thr + delta + rng.choice([-1e-6, 1e-6], (S, 2))
        d0_ = d0.copy()
        k = pair_cull_kernel(mg, fg, g_slot, g_R, g_p, R1, p1, ball_c, ball_r, R0, p0, d0, valid, thr, out)
        expect = [s for s in range(S) if s not in bounded or not (d0_[s] - delta[s] > thr).all()]
        assert out[:k].tolist() == expect
        checked += 0 < len(expect) < S
        for s in range(S):
            if s in expect:
                assert not valid[s, 0]
            if s in expect and s in bounded:  # asked: latest reading moved back, current pose kept
                Rr, pr = rel(s, R1, p1)
                np.testing.assert_allclose(R0[s, 0], Rr, rtol=0, atol=1e-12)
                np.testing.assert_allclose(p0[s, 0], pr, rtol=0, atol=1e-12)
                assert np.array_equal(R0[s, 1], R0_[s, 0]) and np.array_equal(p0[s, 1], p0_[s, 0])
                assert d0[s, 1] == d0_[s, 0] and valid[s, 1]
            elif s not in expect:
                assert np.array_equal(R0[s], R0_[s]) and np.array_equal(p0[s], p0_[s]) and valid[s].all()
        R0[:], p0[:] = R0_, p0_  # the next trial moves from the same readings
    assert checked > 20
