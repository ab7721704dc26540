"""The compiled loops of assemble_rows (vfi_drake.constraints.row_kernels) give numpy's bits."""

import numpy as np

from vfi_drake.constraints.base import (MEASURE_ANGLE, MEASURE_SQRT, MEASURE_VALUE, RowSpec, StepState,
                                        assemble_rows)
from vfi_drake.constraints.row_kernels import fill_measures, signed_rows
from vfi_drake.core.vfi import VfiGains


def _distances(rng, n):
    D = rng.uniform(-0.5, 4.5, n)
    special = [0.0, -0.0, np.nan, 4.0, 2.0, -1e-300, np.inf, -np.inf]
    D[rng.integers(0, n, 2 * len(special))] = rng.choice(special, 2 * len(special))
    return D


def _numpy_measure(D, kinds):
    out = np.array(D, dtype=float)
    sq, an = np.flatnonzero(kinds == MEASURE_SQRT), np.flatnonzero(kinds == MEASURE_ANGLE)
    out[sq] = np.sqrt(np.maximum(D[sq], 0.0))
    out[an] = np.arccos(np.minimum(np.maximum(1.0 - 0.5 * D[an], -1.0), 1.0))
    return out


def test_kernels_give_numpys_bits():
    rng = np.random.default_rng(7)
    with np.errstate(invalid="ignore"):
        for n in (1, 3, 9, 15, 40, 200):
            for _ in range(20):
                D = _distances(rng, n)
                kinds = rng.integers(0, 3, n)
                sign = rng.choice([1.0, -1.0], n)
                J = rng.normal(size=(n, 7))
                J[rng.integers(0, n), rng.integers(0, 7)] = -0.0
                A, x = signed_rows(sign, J, D, kinds, int(np.sum(kinds == MEASURE_ANGLE)))
                assert A.flags.c_contiguous
                assert A.tobytes() == (sign[:, None] * J).tobytes()
                got = fill_measures(D, kinds, np.arccos(x))
                assert got.tobytes() == _numpy_measure(D, kinds).tobytes()


def test_assemble_rows_compiled_equals_numpy_path():
    """The compiled path (C-contiguous rows) against numpy's (the same rows as a strided view)."""
    rng = np.random.default_rng(3)
    kinds = np.array([MEASURE_ANGLE, MEASURE_VALUE, MEASURE_VALUE, MEASURE_ANGLE, MEASURE_SQRT, MEASURE_ANGLE])
    n = len(kinds)
    spec = RowSpec([f"r{i}" for i in range(n)], rng.uniform(0.1, 0.5, n), rng.random(n) < 0.5,
                   rng.uniform(0.1, 0.5, n), kinds)
    for all_angle in (False, True):
        if all_angle:
            spec = RowSpec(spec.names, spec.D_safe, spec.keep_in, spec.limit, np.full(n, MEASURE_ANGLE))
        for _ in range(20):
            D = rng.uniform(0.0, 4.0, n)
            J = rng.normal(size=(n, 5))
            v = rng.normal(size=5)
            step = StepState(0.0, np.zeros(5), v, 1, VfiGains(), None, 0.01)
            bias = rng.normal(size=n)
            fast = spec.rows(D, J, bias, step)
            wide = np.zeros((n, 10))
            wide[:, ::2] = J
            slow = spec.rows(D, wide[:, ::2], bias, step)  # not C-contiguous: numpy's path
            for field in ("A", "b", "measure"):  # (J v: BLAS, its order follows the layout)
                assert getattr(fast, field).tobytes() == getattr(slow, field).tobytes(), field
            assert fast.measure.tobytes() == spec.measure(D).tobytes()
            other = assemble_rows(D, J, bias, step, names=spec.names, D_safe=spec.D_safe, keep_in=spec.keep_in,
                                  limit=spec.limit)
            assert other.A.tobytes() == fast.A.tobytes() and other.measure is D
