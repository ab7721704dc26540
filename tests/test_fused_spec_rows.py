"""The fused spec-row loop (constraints/row_kernels.py via base.assemble_spec_rows) against
base.assemble_rows on gathered copies: every RowBlock field bit for bit, on random distances,
Jacobians, velocities, gains, orders, periods, sides and measure kinds (braking rows included)."""

import numpy as np
import pytest

from vfi_drake.constraints.base import (MEASURE_ANGLE, MEASURE_SQRT, MEASURE_VALUE, RowSpec, StepState,
                                        assemble_rows, assemble_spec_rows)
from vfi_drake.core.vfi import VfiGains, vfi_rhs

FIELDS = ("A", "b", "rate", "D", "measure", "limit", "keep_in", "D_safe")


def _case(rng, order, braking, dt):
    k, r, n = int(rng.integers(1, 30)), int(rng.integers(1, 20)), int(rng.integers(1, 35))
    values = rng.standard_normal(k) * rng.choice([0.01, 1.0, 3.0])
    values[rng.random(k) < 0.1] = 0.0
    jac = rng.standard_normal((k, n))
    jac[rng.random(k) < 0.1] = 0.0
    biases = rng.standard_normal(k) * rng.choice([0.1, 10.0, 1e3])
    idx = rng.integers(0, k, r).astype(np.intp)
    kinds = rng.choice([MEASURE_VALUE, MEASURE_SQRT, MEASURE_ANGLE], r)
    keep_in = rng.random(r) < 0.4
    D_safe = rng.standard_normal(r) * 0.5
    spec = RowSpec([f"row{i}" for i in range(r)], D_safe, keep_in, np.abs(D_safe), kinds)
    eta1 = float(rng.uniform(0.5, 5.0))
    gains = VfiGains(eta=float(rng.uniform(0.0, 2.0)), eta1=eta1, eta2=float(rng.uniform(0.01, 0.24)) * eta1**2,
                     braking=braking)
    v = rng.standard_normal(n) * rng.choice([0.01, 1.0, 50.0])
    step = StepState(0.0, np.zeros(n), v, order, gains, None, dt)
    return values, jac, biases, idx, spec, step


def _check_b0(b0, want, spec, step):
    # First order: the rows' right-hand sides without the discrete-time correction, as vfi_rhs.
    if step.order != 1:
        assert b0.shape == (0,)
        return
    ref = vfi_rhs(1, spec.keep_in, want.D - spec.D_safe, step.gains, dt=step.dt)
    assert ref.tobytes() == b0.tobytes()


def _old(values, jac, biases, idx, spec, step):
    J = jac.take(idx, axis=0)
    return assemble_rows(values[idx], J, None if biases is None else biases[idx], step, names=spec.names,
                         D_safe=spec.D_safe, keep_in=spec.keep_in, sign=spec.sign, limit=spec.limit, spec=spec)


@pytest.mark.parametrize("order,braking,dt,with_biases", [(1, True, 0.0, False), (1, True, 0.0, True),
                                                          (1, True, 0.02, True), (1, False, 0.004, True),
                                                          (2, True, 0.0, True), (2, False, 0.0, True),
                                                          (2, True, 0.01, True)])
def test_fused_rows_equal_assemble_rows(order, braking, dt, with_biases):
    rng = np.random.default_rng([order, braking, int(dt * 1000), with_biases])
    braked = 0
    for _ in range(300):
        values, jac, biases, idx, spec, step = _case(rng, order, braking, dt)
        if not with_biases:
            biases = None
        want = _old(values, jac, biases, idx, spec, step)
        fused = assemble_spec_rows(values, jac.take(idx, axis=0), biases, idx, step, spec, spec.names)
        assert fused is not None
        got, b0 = fused
        _check_b0(b0, want, spec, step)
        for f in FIELDS:
            a, b = getattr(want, f), getattr(got, f)
            assert a.dtype == b.dtype and a.shape == b.shape, f
            assert a.tobytes() == b.tobytes(), f  # bit for bit, signs of zeros included
        assert got.names == want.names and got.moving is False
        if order == 2 and braking:
            sigma = np.where(spec.keep_in, -1.0, 1.0)
            gap, closing = sigma * (want.D - spec.D_safe), sigma * want.rate
            braked += int(np.any((gap > 0.0) & (closing < step.gains.fast_root * gap)))
    if order == 2 and braking:
        assert braked > 30  # the braking bound's rows were exercised


def test_fused_rows_of_a_slice_view():
    # A fixed segment's rows: a view of the batch's Jacobians and an index range.
    rng = np.random.default_rng(7)
    values, jac, biases, _, _, step = _case(rng, 2, True, 0.0)
    k = len(values)
    sl = slice(k // 3, k)
    r = sl.stop - sl.start
    spec = RowSpec([f"r{i}" for i in range(r)], np.full(r, 0.1), np.arange(r) % 2 == 0, np.full(r, 0.3),
                   np.arange(r) % 3)
    idx = np.arange(sl.start, sl.stop)
    got, _ = assemble_spec_rows(values, jac[sl], biases, idx, step, spec, spec.names)
    want = assemble_rows(values[sl], jac[sl], biases[sl], step, names=spec.names, D_safe=spec.D_safe,
                         keep_in=spec.keep_in, sign=spec.sign, limit=spec.limit, spec=spec)
    for f in FIELDS:
        assert getattr(want, f).tobytes() == getattr(got, f).tobytes(), f


def test_layouts_the_loop_does_not_take():
    rng = np.random.default_rng(3)
    values, jac, biases, idx, spec, step = _case(rng, 2, True, 0.0)
    J = jac.take(idx, axis=0)
    r = len(idx)
    strided = np.repeat(J, 2, axis=1)[:, ::2]  # the same rows, not C-contiguous
    assert not strided.flags.c_contiguous and np.array_equal(strided, J)
    assert assemble_spec_rows(values, strided, biases, idx, step, spec, spec.names) is None
    assert assemble_spec_rows(values, J[:r - 1], biases, idx, step, spec, spec.names) is None  # rows ≠ spec's
    assert assemble_spec_rows(values, J, None, idx, step, spec, spec.names) is None  # second order without drifts
    assert assemble_spec_rows(values.astype(np.float32), J, biases, idx, step, spec, spec.names) is None
    bad = StepState(0.0, step.q, step.v, 3, step.gains, None, 0.0)
    assert assemble_spec_rows(values, J, biases, idx, bad, spec, spec.names) is None


def test_one_spec_across_orders_gains_and_periods():
    # The spec keeps the step's packed scalars between calls: a change of order, gains or period
    # must give the new rows, a gains object changed in place included.
    rng = np.random.default_rng(11)
    values, jac, biases, idx, spec, _ = _case(rng, 2, True, 0.0)
    J = jac.take(idx, axis=0)
    gains = VfiGains(eta=0.5, eta1=2.0, eta2=0.5)
    for i in range(40):
        order, dt = ((1, 0.0), (1, 0.02), (2, 0.0))[i % 3]
        if i % 5 == 0:
            gains.eta, gains.eta1, gains.braking = float(rng.uniform(0, 2)), float(rng.uniform(1.5, 4)), bool(i % 2)
        step = StepState(0.0, np.zeros(J.shape[1]), rng.standard_normal(J.shape[1]) * 10.0, order, gains, None, dt)
        want = _old(values, jac, biases, idx, spec, step)
        got, b0 = assemble_spec_rows(values, J, biases, idx, step, spec, spec.names)
        _check_b0(b0, want, spec, step)
        for f in FIELDS:
            assert getattr(want, f).tobytes() == getattr(got, f).tobytes(), (i, f)
