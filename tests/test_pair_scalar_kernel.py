"""The compiled small-group kernel gives pair_scalar's plain-float kernels' results bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from vfi_drake.core.pair_scalar import SCALAR_KERNELS, scalar_rows
from vfi_drake.core.pair_scalar_kernel import KIND_CODES, scalar_group_kernel

KINDS = list(KIND_CODES)


@pytest.mark.parametrize("parallel", [False, True])
def test_compiled_group_equals_plain_floats(parallel):
    rng = np.random.default_rng(7 + parallel)
    for _ in range(300):
        kinds = [KINDS[j] for j in rng.integers(0, len(KINDS), rng.integers(1, 7))]
        X, Xd = rng.normal(size=(len(kinds), 12)), rng.normal(size=(len(kinds), 12))
        if parallel:  # line-line rows within PARALLEL_EPS of parallel: the other branch
            for i, kind in enumerate(kinds):
                if kind == "line_to_line":
                    X[i, 9:12] = rng.choice([-1.0, 1.0]) * X[i, 3:6] * (1.0 + 1e-9 * rng.normal())
        codes = np.array([KIND_CODES[k] for k in kinds], dtype=np.intp)
        plain = tuple(SCALAR_KERNELS[k] for k in kinds)
        v0, g0, c0 = scalar_rows(plain, X, Xd)
        v1, g1, c1 = scalar_group_kernel(codes, X, Xd, True)
        assert np.array_equal(v0, v1) and np.array_equal(g0, g1) and np.array_equal(c0, c1), kinds
        v0, g0, c0 = scalar_rows(plain, X, None)
        v1, g1, _ = scalar_group_kernel(codes, X, X, False)
        assert c0 is None and np.array_equal(v0, v1) and np.array_equal(g0, g1), kinds


def test_every_kind_has_a_code():
    assert set(KIND_CODES) == set(SCALAR_KERNELS)
    assert sorted(KIND_CODES.values()) == list(range(len(KIND_CODES)))
