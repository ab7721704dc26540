"""The glue between the QP stages (vfi_drake.control.fallback, qp, velocity): one ``A u`` shared
by the solve's check, the curvature screen and the diagnostics, the same arrays and verdicts as
computing it again.
"""

from __future__ import annotations

import numpy as np
import pytest

from vfi_drake.control import fallback as fb
from vfi_drake.control.config import ControllerConfig
from vfi_drake.control.diagnostics import VfiDiagnostics


def _rows_qp(rng, rows: int = 40, n: int = 6, **kw) -> fb.StepQp:
    """A random feasible QP: the task pulls u far out, the rows ``A u ≤ b`` hold it in."""
    A = rng.standard_normal((rows, n))
    b = rng.uniform(0.5, 1.5, rows)
    H = 2.0 * np.eye(n)
    f = -20.0 * rng.standard_normal(n)
    config = ControllerConfig()
    return fb.StepQp(H, f, A, b, [f"r{i}" for i in range(rows)], np.zeros(rows, bool), np.full(n, -3.0),
                     np.full(n, 3.0), config, fb.StepSolvers(n, config.qp), VfiDiagnostics(),
                     speed_limit=np.full(n, 3.0), dt=0.01, **kw)


def test_the_solve_keeps_the_product_its_check_computed():
    qp = _rows_qp(np.random.default_rng(0))
    at = fb.first_qp(qp)
    assert at.solved and at.A is qp.A
    np.testing.assert_array_equal(at.result.Au, qp.A @ at.result.u)


def test_a_screen_that_takes_the_product_gets_the_solves_own():
    seen = []

    def screen(u1, A_u1):
        seen.append((u1, A_u1))
        return fb.CurvatureScreen(np.zeros(len(A_u1)), qp.b.copy(), A_u1)

    qp = _rows_qp(np.random.default_rng(1), curvature_screen=screen, screen_takes_product=True,
                  rows_at_command=lambda u1, h: fb.CurvatureRows(qp.b.copy(), qp.names, qp.A.copy(), qp.names))
    at = fb.first_qp(qp)
    fb.curvature_at_command(qp, at)
    (u1, A_u1), = seen
    assert u1 is at.result.u and A_u1 is at.result.Au
    np.testing.assert_array_equal(A_u1, qp.A @ u1)


def test_the_screens_verdict_is_the_same_with_and_without_the_shared_product():
    # The same screen, once handed the solve's A u₁ and once computing it (A_u1 = None): the
    # same verdict and the same re-check calls, row s set to push some rows past the margin.
    for seed in range(6):
        outcomes = []
        for shared in (True, False):
            rng = np.random.default_rng(seed)
            calls = []
            s_rows = rng.uniform(-1.0, 1.0, 40) * (seed % 3)

            def screen(u1, A_u1=None, s_rows=s_rows):
                return fb.CurvatureScreen(s_rows, qp.b.copy(), A_u1)

            def rows_at_command(u1, h, calls=calls):
                calls.append(h)
                return fb.CurvatureRows(qp.b.copy(), qp.names, qp.A.copy(), qp.names)

            qp = _rows_qp(rng, curvature_screen=screen if shared else (lambda u1, s=screen: s(u1)),
                          screen_takes_product=shared, rows_at_command=rows_at_command)
            at = fb.first_qp(qp)
            out = fb.curvature_at_command(qp, at)
            outcomes.append((out is None, len(calls), at.result.u.tobytes()))
        assert outcomes[0] == outcomes[1]


def test_a_screen_with_non_contiguous_inputs_gets_the_same_verdict():
    rng = np.random.default_rng(3)
    s_rows = rng.uniform(-50.0, 50.0, 80)[::2]  # a strided view

    def screen(u1):
        return fb.CurvatureScreen(s_rows, np.repeat(qp.b, 2)[::2], None)  # b0 strided too

    calls = []
    qp = _rows_qp(rng, curvature_screen=screen,
                  rows_at_command=lambda u1, h: calls.append(h) or fb.CurvatureRows(qp.b.copy(), qp.names,
                                                                                   qp.A.copy(), qp.names))
    at = fb.first_qp(qp)
    fb.curvature_at_command(qp, at)
    A_u1 = qp.A @ at.result.u
    h = 0.5 * qp.dt * s_rows
    expect = bool(np.any(A_u1 + h - qp.b > fb.CURVATURE_SCREEN_FRACTION * qp.config.qp.tolerance
                         * (1.0 + np.abs(qp.b + h))))
    assert len(calls) == int(expect)


def test_curvature_at_does_not_depend_on_the_contexts_velocities_where_biases_come_from_twists():
    # The screen's curvature_at takes the command as an argument: where the bias accelerations
    # come from the joints' twists it needs no velocities in the context (and sets none); a
    # range of pairs gives what the same indices as a list give.
    from chains import chain_pairs, make_chain_plant, random_state

    from vfi_drake.core.distances import DistanceBatch

    plant = make_chain_plant()
    pairs = chain_pairs(plant)
    batch = DistanceBatch(plant, pairs)
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(5)
    for _ in range(5):
        q, v = random_state(plant, rng)
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        batch.evaluate(ctx)
        u = rng.normal(size=plant.num_velocities())
        every = range(len(pairs))
        got = batch.curvature_at(ctx, u, every)
        np.testing.assert_array_equal(got, batch.curvature_at(ctx, u, list(every)))
        # Index arrays key the rows' cache by their bytes: a reordered array in the same buffer,
        # or the same indices in another integer type, give the list's values.
        sub = np.arange(len(pairs))[::-2].copy()
        np.testing.assert_array_equal(batch.curvature_at(ctx, u, sub), got[sub])
        sub[:] = sub[::-1]
        np.testing.assert_array_equal(batch.curvature_at(ctx, u, sub), got[sub])
        np.testing.assert_array_equal(batch.curvature_at(ctx, u, sub.astype(np.int32)), got[sub])
        if batch.kinematics.bias_from_twists:
            np.testing.assert_array_equal(plant.GetVelocities(ctx), v)
        else:
            np.testing.assert_array_equal(plant.GetVelocities(ctx), u)
        np.testing.assert_allclose(got, batch.curvature_along(ctx, u), rtol=1e-12, atol=1e-12 * (1 + np.abs(got).max()))


def test_a_zero_command_passes_the_recheck_whatever_its_screen_says():
    # The task's optimum u = 0 lies inside the rows: the re-check has nothing to do, even when
    # the screen (asked before the command's size is looked at) would send it on.
    for s_row in (0.0, 1e6):
        config = ControllerConfig()
        A, b = np.array([[1.0], [-1.0]]), np.array([1.0, 1.0])
        qp = fb.StepQp(np.array([[2.0]]), np.array([0.0]), A, b, ["a", "b"], np.zeros(2, bool), np.array([-3.0]),
                       np.array([3.0]), config, fb.StepSolvers(1, config.qp), VfiDiagnostics(), dt=0.1,
                       curvature_screen=lambda u1, s=s_row: fb.CurvatureScreen(np.full(2, s), b.copy()),
                       rows_at_command=lambda u1, h: pytest.fail("no re-check of a zero command"))
        at = fb.first_qp(qp)
        assert at.solved and not at.result.u.any()
        assert fb.curvature_at_command(qp, at) is None
