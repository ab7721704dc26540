"""The controllers' compiled per-step loops (vfi_drake.control.step_kernels) give their numpy
expressions' values exactly, NaN, ±inf and signed zeros included; torque_objective and
velocity_objective, whose sums run left to right, give them to rounding."""

from __future__ import annotations

import numpy as np
import pytest

from vfi_drake.control.step_kernels import (acceleration_box, active, active_rows, all_finite, is_finite, take_columns,
                                           torque_objective, velocity_objective)

SPECIAL = np.array([0.0, -0.0, 1e-300, -1e-300, 1.0, -1.0, 1e300, np.inf, -np.inf, np.nan, 1e-6, -1e-6])


def _samples(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=n) * 10.0 ** rng.integers(-8, 3, size=n)
    pick = rng.random(n) < 0.3
    x[pick] = rng.choice(SPECIAL, size=int(pick.sum()))
    return x


def _same(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and bool(
        np.array_equal(a, b, equal_nan=True) and np.array_equal(np.signbit(a), np.signbit(b)))


@pytest.mark.parametrize("seed", range(20))
def test_all_finite_is_numpys(seed: int) -> None:
    for n in (0, 1, 3, 9, 30):
        x = _samples(n, seed * 7 + n)
        assert all_finite(x) == bool(np.isfinite(x).all())
        assert is_finite(x) == bool(np.isfinite(x).all())
        finite = np.nan_to_num(x, nan=0.0, posinf=1.0, neginf=-1.0)
        assert all_finite(finite) and is_finite(finite)
    ro = np.array([1.0, np.nan])
    ro.flags.writeable = False
    assert not all_finite(ro)
    assert is_finite(np.ones((2, 3))) and not is_finite(np.array([[1.0], [np.inf]]))  # numpy's path


@pytest.mark.parametrize("seed", range(20))
def test_active_rows_is_numpys(seed: int) -> None:
    for n in (0, 1, 15, 40):
        slack, b = _samples(n, seed), _samples(n, seed + 100)
        slack[: n // 3] = 1e-6 * (1.0 + np.abs(b[: n // 3]))  # on the threshold
        expected = slack <= 1e-6 * (1.0 + np.abs(b))
        assert _same(active_rows(slack, b), expected)
        assert _same(active(slack, b), expected)
        assert _same(active(slack[::-1], b[::-1]), expected[::-1])  # numpy's path (not contiguous)


@pytest.mark.parametrize("seed", range(20))
def test_acceleration_box_is_numpys(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for n in (0, 1, 9, 25):
        speed = np.abs(_samples(n, seed + 200))
        vc = _samples(n, seed + 300)
        for step in (0.0, 1.0, float(rng.random()), np.inf):
            lb, ub = acceleration_box(speed, vc, step)
            with np.errstate(invalid="ignore"):  # inf − inf among the samples
                ub_np = np.minimum(speed, vc + step)
                lb_np = np.minimum(np.maximum(-speed, vc - step), ub_np)
            assert _same(ub, ub_np) and _same(lb, lb_np), (speed, vc, step)


@pytest.mark.parametrize("shape", [(15, 15), (1, 15), (0, 15), (3, 7), (40, 15)])
def test_take_columns_is_fancy_indexing_values_and_layout(shape) -> None:
    rng = np.random.default_rng(sum(shape))
    M = rng.normal(size=shape)
    for cols in (np.array([0, 1, 2, 3, 4]), np.array([5, 6, 2]), np.arange(shape[1]), np.zeros(0, int)):
        a, b = M[:, cols], take_columns(M, cols)
        assert a.shape == b.shape and a.strides == b.strides and np.array_equal(a, b)
        assert a.flags.c_contiguous == b.flags.c_contiguous and a.flags.f_contiguous == b.flags.f_contiguous
    F = np.asfortranarray(M)
    assert np.array_equal(take_columns(F, np.array([1, 0])), F[:, [1, 0]])  # numpy's own path


@pytest.mark.parametrize("seed", range(20))
def test_torque_objective_is_the_numpy_expressions(seed: int) -> None:
    """The torque controller's fixed-target QP data (eqs. 2, 3) as its numpy expressions give
    them, to rounding: held joints moved to b, the box about the current velocity, H and f."""
    rng = np.random.default_rng(seed)
    nv = 15
    for m, rows, nc in ((1, 15, 9), (3, 0, 9), (6, 40, 15), (2, 7, 4)):
        cols = np.sort(rng.choice(nv, nc, replace=False)).astype(int)
        unc = np.array([i for i in range(nv) if i not in set(cols)], dtype=int)
        J, A_full = rng.normal(size=(m, nv)), rng.normal(size=(rows, nv))
        v, a_unc = rng.normal(size=nv), rng.normal(size=len(unc))
        x_err, drift, b = rng.normal(size=m), rng.normal(size=m), rng.normal(size=rows)
        kd, kp, k, g_gain = rng.uniform(0.1, 50.0, 4)
        reg = rng.uniform(1e-4, 1e-1) ** 2 * np.eye(nc)
        vc = v[cols]
        got = torque_objective(J, v, a_unc, cols, unc, x_err, drift, A_full, b, kd, kp, k, g_gain, reg, vc)
        x_rate = J @ v
        beta = kd * x_rate + drift + kp * x_err + J[:, unc] @ a_unc
        g = np.sqrt(x_rate @ x_rate) + g_gain * np.sqrt(x_err @ x_err)
        J_task = J[:, cols]
        want = (J_task, x_rate, beta, A_full[:, cols], b - A_full[:, unc] @ a_unc, k * (-g - vc), k * (g - vc),
                2.0 * (J_task.T @ J_task + reg), 2.0 * J_task.T @ beta)
        for name, a, w in zip(("J_task", "x_rate", "beta", "A", "b", "lb", "ub", "H", "f"), got, want):
            assert a.shape == w.shape, name
            np.testing.assert_allclose(a, w, rtol=1e-12, atol=1e-12 * (1.0 + np.max(np.abs(w), initial=0.0)), err_msg=name)
        assert got[3].flags.c_contiguous  # daqp reads the rows in C order without a copy


@pytest.mark.parametrize("seed", range(20))
def test_velocity_objective_is_the_numpy_expressions(seed: int) -> None:
    """The velocity controller's fixed-target QP data (eq. 1) as its numpy expressions give them,
    to rounding."""
    rng = np.random.default_rng(seed)
    nv = 15
    for m, rows, nc in ((1, 15, 9), (3, 0, 9), (6, 40, 15), (2, 7, 4)):
        cols = np.sort(rng.choice(nv, nc, replace=False)).astype(int)
        J, A_full = rng.normal(size=(m, nv)), rng.normal(size=(rows, nv))
        v, x_err = rng.normal(size=nv), rng.normal(size=m)
        eta = float(rng.uniform(0.1, 50.0))
        reg = rng.uniform(1e-4, 1e-1) ** 2 * np.eye(nc)
        got = velocity_objective(J, v, cols, x_err, A_full, eta, reg)
        J_task = J[:, cols]
        want = (J_task, J @ v, eta * x_err, A_full[:, cols], 2.0 * (J_task.T @ J_task + reg),
                2.0 * eta * J_task.T @ x_err)
        for name, a, w in zip(("J_task", "x_rate", "c", "A", "H", "f"), got, want):
            assert a.shape == w.shape, name
            np.testing.assert_allclose(a, w, rtol=1e-12, atol=1e-12 * (1.0 + np.max(np.abs(w), initial=0.0)), err_msg=name)
        assert got[3].flags.c_contiguous
