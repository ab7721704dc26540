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
