"""The fallback policy (vfi_drake.control.fallback) stage by stage, on small hand-made QPs.

No controller and no LeafSystem: each test writes ``min ½uᵀHu + fᵀu s.t. A u ≤ b, lb ≤ u ≤ ub``
by hand, with callbacks standing in for the controller where a stage needs new rows.
"""

from __future__ import annotations

import numpy as np
import pytest

from vfi_drake.control import fallback as fb
from vfi_drake.control.config import ControllerConfig
from vfi_drake.control.diagnostics import VfiDiagnostics
from vfi_drake.control.qp import QpConfig
from vfi_drake.core.vfi import VfiGains


def step_qp(H, f, A, b, names, moving=None, lb=None, ub=None, config=None, **kw) -> fb.StepQp:
    A = np.atleast_2d(np.asarray(A, float))
    H = np.atleast_2d(np.asarray(H, float))
    config = config or ControllerConfig()
    moving = np.zeros(len(names), bool) if moving is None else np.asarray(moving, bool)
    box = {k: (None if v is None else np.asarray(v, float)) for k, v in (("lb", lb), ("ub", ub))}
    return fb.StepQp(H, np.asarray(f, float), A, np.asarray(b, float), list(names), moving, box["lb"], box["ub"],
                     config, fb.StepSolvers(H.shape[0], config.qp), VfiDiagnostics(), **kw)


# One joint, the task wants u = 2 (½·2u² − 4u); "low" asks u ≥ 1, "high" u ≤ 0.5: never both.
H1, F1 = [[2.0]], [-4.0]
LOW = ([-1.0], -1.0)
HIGH = ([1.0], 0.5)


def conflicting(**kw) -> fb.StepQp:
    return step_qp(H1, F1, [LOW[0], HIGH[0]], [LOW[1], HIGH[1]], ["low", "high"], **kw)


# ---------------------------------------------------------------- the QP proper


def test_a_feasible_qp_passes_through_every_stage_untouched():
    qp = step_qp(H1, F1, [HIGH[0]], [HIGH[1]], ["high"], lb=[-1.0], ub=[1.0], speed_limit=np.array([3.0]))
    for stages in (fb.VELOCITY_STAGES, fb.TORQUE_STAGES):
        qp.diag = VfiDiagnostics()
        at = fb.run_stages(stages, qp)
        assert at.solved and at.u is None and at.reported is None
        assert at.command[0] == pytest.approx(0.5, abs=1e-6)
        assert qp.diag.solver_status == "SolutionFound" and qp.diag.unsatisfied == []
        assert not qp.diag.eq3_relaxed and not qp.diag.moving_softened


def test_velocity_drops_the_acceleration_box_before_anything_else():
    # "low" (u ≥ 1) lies outside the acceleration box |u| ≤ 0.5 but inside the speed limit 3.
    qp = step_qp(H1, F1, [LOW[0]], [LOW[1]], ["low"], lb=[-0.5], ub=[0.5], speed_limit=np.array([3.0]))
    first = fb.first_qp(qp)
    assert not first.solved
    at = fb.without_acceleration_box(qp, first)
    assert at.solved and at.command[0] == pytest.approx(2.0, abs=1e-6)
    np.testing.assert_array_equal(at.lb, [-3.0])
    np.testing.assert_array_equal(at.ub, [3.0])
    assert fb.without_acceleration_box(qp, at) is None  # only after a failure
    # The unconstrained baseline has no retry.
    assert fb.without_acceleration_box(step_qp(H1, F1, [LOW[0]], [LOW[1]], ["low"], lb=[-0.5], ub=[0.5],
                                               constrained=False), first) is None


def test_torque_relaxes_eq3_box_to_the_acceleration_limit():
    qp = step_qp(H1, [0.0], [LOW[0]], [LOW[1]], ["low"], lb=[-0.1], ub=[0.1], qd=np.array([0.2]))
    at = fb.run_stages(fb.TORQUE_STAGES, qp)
    assert at.solved and at.command[0] == pytest.approx(1.0, abs=1e-6)
    np.testing.assert_array_equal(at.ub, [qp.config.max_joint_acceleration])
    assert qp.diag.eq3_relaxed and qp.diag.unsatisfied == []
    assert qp.diag.solver_status.startswith("SolutionFound (eq. 3 box relaxed after ")
    # relax_eq3_on_infeasible: false — the box stands, the row is named and the step damps.
    strict = step_qp(H1, [0.0], [LOW[0]], [LOW[1]], ["low"], lb=[-0.1], ub=[0.1], qd=np.array([0.2]),
                     config=ControllerConfig(relax_eq3_on_infeasible=False, k=10.0))
    at = fb.run_stages(fb.TORQUE_STAGES, strict)
    assert not at.solved and not strict.diag.eq3_relaxed
    assert strict.diag.unsatisfied == ["low"]
    assert at.command[0] == pytest.approx(-10.0 * 0.2)


def test_relaxed_eq3_box_that_still_fails_names_the_rows_and_damps():
    qp = conflicting(lb=[-0.1], ub=[0.1], qd=np.array([0.3]), config=ControllerConfig(k=4.0))
    at = fb.run_stages(fb.TORQUE_STAGES, qp)
    assert not at.solved and at.u is not None
    assert not qp.diag.eq3_relaxed and "(eq. 3 box relaxed after " in qp.diag.solver_status
    assert set(qp.diag.unsatisfied) == {"low", "high"}
    np.testing.assert_array_equal(at.command, -4.0 * np.array([0.3]))


# ---------------------------------------------------------------- final fallbacks


def test_conflicting_static_rows_stop_the_velocity_step():
    qp = conflicting(lb=[-3.0], ub=[3.0], speed_limit=np.array([3.0]))
    at = fb.run_stages(fb.VELOCITY_STAGES, qp)
    assert not at.solved and not qp.diag.moving_softened
    np.testing.assert_array_equal(at.command, [0.0])
    assert set(qp.diag.unsatisfied) == {"low", "high"}


def test_unconstrained_baseline_failing_solve_falls_back_without_retries():
    # No rows, but a box that the first stage cannot meet (lb > ub): only the last resort is left.
    qp = step_qp(H1, F1, np.zeros((0, 1)), np.zeros(0), [], lb=[1.0], ub=[0.0], constrained=False)
    at = fb.run_stages(fb.VELOCITY_STAGES, qp)
    assert not at.solved
    np.testing.assert_array_equal(at.command, [0.0])
    assert qp.diag.unsatisfied == []


def test_run_stages_needs_a_first_stage():
    with pytest.raises(ValueError, match="first stage"):
        fb.run_stages([], conflicting())


# ---------------------------------------------------------------- moving rows softened


@pytest.mark.parametrize("level", ["velocity", "torque"])
def test_only_the_moving_rows_are_softened(level):
    # "high" (u ≤ 0.5) is a moving obstacle's row, "low" (u ≥ 1) a static one.
    cfg = ControllerConfig(softened_static_gain_scale=1.0)
    qp = conflicting(moving=[False, True], lb=[-3.0], ub=[3.0], speed_limit=np.array([3.0]), qd=np.array([0.0]),
                     config=cfg)
    at = fb.run_stages(fb.VELOCITY_STAGES if level == "velocity" else fb.TORQUE_STAGES, qp)
    assert not at.solved  # still a fallback
    assert qp.diag.moving_softened and "moving rows softened after" in qp.diag.solver_status
    assert at.command[0] == pytest.approx(1.0, abs=1e-5)  # the static row holds, as close to "high" as it allows
    assert qp.diag.unsatisfied == ["high"]
    # Switched off, or without moving rows: the last resort.
    for off in (conflicting(moving=[False, True], lb=[-3.0], ub=[3.0], speed_limit=np.array([3.0]),
                            qd=np.array([0.0]), config=ControllerConfig(soften_moving_on_infeasible=False)),
                conflicting(lb=[-3.0], ub=[3.0], speed_limit=np.array([3.0]), qd=np.array([0.0]))):
        at = fb.run_stages(fb.VELOCITY_STAGES if level == "velocity" else fb.TORQUE_STAGES, off)
        assert not off.diag.moving_softened and at.command[0] == 0.0


def test_torque_softening_runs_the_static_rows_at_faster_gains():
    cfg = ControllerConfig(vfi=VfiGains(eta1=1.5, eta2=0.3), softened_static_gain_scale=2.0)
    seen = []

    def static_rows_at(gains):
        seen.append(gains)
        # The faster static row lets u reach 0.8 instead of 1 (u ≥ 0.8); the moving row is as it was.
        return np.array([[-1.0], [1.0]]), np.array([-0.8, 0.5])

    qp = conflicting(moving=[False, True], lb=[-0.1], ub=[0.1], qd=np.array([0.0]), config=cfg,
                     static_rows_at=static_rows_at)
    at = fb.run_stages(fb.TORQUE_STAGES, qp)
    assert len(seen) == 1 and seen[0].eta1 == pytest.approx(3.0) and seen[0].eta2 == pytest.approx(1.2)
    assert not at.solved and qp.diag.moving_softened
    assert at.command[0] == pytest.approx(0.8, abs=1e-5)
    A, b = at.reported  # the diagnostics report the rows the command was solved against
    np.testing.assert_array_equal(b, [-0.8, 0.5])
    assert qp.diag.unsatisfied == ["high"]


def test_torque_softening_reports_no_unmet_row_when_the_faster_static_rows_make_room():
    def static_rows_at(gains):
        return np.array([[-1.0], [1.0]]), np.array([0.0, 0.5])  # u ≥ 0 now

    # The task wants u = 0.25 here, inside both rows once "low" runs faster.
    qp = step_qp(H1, [-0.5], [LOW[0], HIGH[0]], [LOW[1], HIGH[1]], ["low", "high"], moving=[False, True],
                 lb=[-0.1], ub=[0.1], qd=np.array([0.0]), static_rows_at=static_rows_at)
    at = fb.run_stages(fb.TORQUE_STAGES, qp)
    assert not at.solved and qp.diag.moving_softened and qp.diag.unsatisfied == []
    assert at.command[0] == pytest.approx(0.25, abs=1e-5)


# ---------------------------------------------------------------- curvature at the command


def curvature_qp(kappa: float, dt: float = 0.1, lb=(-3.0,), ub=(3.0,), moving=(False,), calls=None):
    """The task wants u = 2, the row u ≤ 1 binds; the callback's rows at q + h·u₁ have slope
    1 + h·κ (∇²D u₁ = κ) and no correction in b0."""

    def rows_at_command(u1, h):
        if calls is not None:
            calls.append((u1.copy(), h))
        return fb.CurvatureRows(np.array([1.0]), ["row"], np.array([[1.0 + h * kappa]]), ["row"])

    return step_qp(H1, F1, [[1.0]], [1.0], ["row"], moving=list(moving), lb=list(lb), ub=list(ub),
                   speed_limit=np.array([3.0]), dt=dt, rows_at_command=rows_at_command)


def test_command_that_meets_its_rows_at_its_own_curvature_stands():
    calls = []
    qp = curvature_qp(kappa=-1.0, calls=calls)
    first = fb.first_qp(qp)
    assert fb.curvature_at_command(qp, first) is None
    (u1, h), = calls
    assert u1[0] == pytest.approx(1.0, abs=1e-6) and h == pytest.approx(fb.CURVATURE_FD_STEP / abs(u1[0]))


def test_command_that_breaks_its_rows_gets_one_sqp_step():
    qp = curvature_qp(kappa=1.0)
    at = fb.run_stages(fb.VELOCITY_STAGES, qp)
    # Twin row (1 + dt·κ)u ≤ 1 + ½dt·κ·u₁ = 1.05 (curvature at the command u₁ = 1).
    assert at.solved and at.command[0] == pytest.approx(1.05 / 1.1, abs=1e-4)
    assert at.A.shape == (2, 1) and at.moving.shape == (2,)
    assert qp.diag.solver_status == "SolutionFound"


def test_command_whose_recheck_has_no_solution_fails_and_stops():
    qp = curvature_qp(kappa=1.0, lb=(1.0,), ub=(2.0,))  # the box keeps u ≥ 1: no room for the twin
    at = fb.run_stages(fb.VELOCITY_STAGES, qp)
    assert not at.solved
    assert qp.diag.solver_status.endswith("(curvature at the command)")
    assert qp.diag.unsatisfied == ["row"]
    np.testing.assert_array_equal(at.command, [0.0])


def test_moving_row_and_its_curvature_twin_are_softened_together():
    qp = curvature_qp(kappa=1.0, lb=(1.0,), ub=(2.0,), moving=(True,))
    at = fb.run_stages(fb.VELOCITY_STAGES, qp)
    assert not at.solved and qp.diag.moving_softened
    assert at.command[0] == pytest.approx(1.0, abs=1e-5)  # the box's edge, the softened rows take the slack
    assert qp.diag.unsatisfied == ["row"]  # the row and its twin: one name


def test_curvature_is_not_rechecked_without_a_period_or_at_rest():
    qp = curvature_qp(kappa=1.0, dt=0.0)
    assert fb.curvature_at_command(qp, fb.first_qp(qp)) is None
    rest = step_qp(H1, [0.0], [[1.0]], [1.0], ["row"], lb=[-3.0], ub=[3.0], dt=0.1,
                   rows_at_command=lambda u1, h: pytest.fail("no re-check of a zero command"))
    assert fb.curvature_at_command(rest, fb.first_qp(rest)) is None
    off = curvature_qp(kappa=1.0)
    off.config = ControllerConfig(curvature_at_command=False)
    assert fb.curvature_at_command(off, fb.first_qp(off)) is None


def test_curvature_recheck_uses_an_interior_point_solver_when_the_main_one_is_osqp():
    solvers = fb.StepSolvers(2, QpConfig(solver="osqp"))
    assert solvers.curvature.config.solver == "clarabel" and solvers.curvature is solvers.curvature
    assert fb.StepSolvers(2, QpConfig(solver="clarabel")).curvature.config.solver == "clarabel"


def screened_qp(kappa: float, screen_kappa: float, calls: list):
    qp = curvature_qp(kappa, calls=calls)
    qp.curvature_screen = lambda u1: fb.CurvatureScreen(np.array([screen_kappa * u1[0] * u1[0]]), np.array([1.0]))
    return qp


def test_curvature_screen_passes_a_command_without_the_finite_difference():
    calls = []
    qp = screened_qp(kappa=-1.0, screen_kappa=-1.0, calls=calls)
    assert fb.curvature_at_command(qp, fb.first_qp(qp)) is None
    assert calls == []  # no second pass of rows


def test_curvature_screen_sends_a_command_near_or_past_its_rows_to_the_recheck():
    # u₁ = 1 on its row u ≤ 1 (b0 = 1, dt = 0.1): the screen's residual is ½dt·s. Past the row
    # (s = κu₁² = 1), or within the screen's margin of the tolerance (s = 3e-5: 0.75·tol·(1+|b|)),
    # the finite-difference re-check decides, as without a screen.
    for s_row in (1.0, 3e-5):
        calls = []
        qp = curvature_qp(kappa=1.0, calls=calls)
        qp.curvature_screen = lambda u1, s_row=s_row: fb.CurvatureScreen(np.array([s_row]), np.array([1.0]))
        at = fb.run_stages(fb.VELOCITY_STAGES, qp)
        assert len(calls) == 1
        assert at.solved and at.command[0] == pytest.approx(1.05 / 1.1, abs=1e-4)
    calls = []
    qp = curvature_qp(kappa=1.0, calls=calls)
    qp.curvature_screen = lambda u1: None  # no screen (moving rows): the re-check as before
    assert fb.curvature_at_command(qp, fb.first_qp(qp)) is not None and len(calls) == 1


def test_a_row_the_bound_clears_passes_the_screen_for_every_curvature_within_the_bound():
    """fb.screen_needs_exact: where it is False, s = 0 and every s in [−bound, bound] give the
    screen's test (curvature_at_command) the same verdict, pass; inf/NaN bounds need the value."""
    rng = np.random.default_rng(3)
    dt, tol = 0.02, 1e-6
    frac = fb.CURVATURE_SCREEN_FRACTION * tol
    cleared = 0
    for _ in range(2000):
        b0 = rng.normal(size=6) * rng.choice([1e-6, 1e-3, 1.0])
        Au = b0 - np.abs(rng.normal(size=6)) * rng.choice([0.0, 1e-7, 1e-5, 1e-2]) + rng.normal(size=6) * 1e-7
        bound = np.abs(rng.normal(size=6)) * rng.choice([1e-6, 1e-3, 1.0])
        need = fb.screen_needs_exact(Au, b0, bound, dt, tol)
        for s in (bound, -bound, np.zeros(6), bound * rng.uniform(-1, 1, 6)):
            half = 0.5 * dt * s
            fails = Au + half - b0 > frac * (1.0 + np.abs(b0 + half))
            assert not np.any(fails & ~need)
        cleared += int((~need).sum())
    assert cleared > 1000
    assert fb.screen_needs_exact(np.zeros(2), np.ones(2), np.array([np.inf, np.nan]), dt, tol).all()
