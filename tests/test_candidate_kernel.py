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
