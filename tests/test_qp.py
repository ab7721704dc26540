"""VfiQp: every solver backend agrees with Drake's OSQP, detects infeasibility, respects bounds."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from vfi_drake.core.config import ConfigError
from vfi_drake.control.qp import SOLVERS, QpConfig, VfiQp, solve_with_soft_rows

AVAILABLE = [s for s in SOLVERS
             if s in ("osqp", "clarabel") or importlib.util.find_spec({"osqp_persistent": "osqp"}.get(s, s))]
N = 9


def random_feasible_qp(rng: np.random.Generator, rows: int, bounds: bool):
    """A strictly convex QP whose rows are feasible at a known point, with some rows active."""
    J = rng.standard_normal((3, N))
    H = 2.0 * (J.T @ J + 0.3 * np.eye(N))
    f = rng.standard_normal(N)
    A = rng.standard_normal((rows, N))
    u0 = rng.standard_normal(N) * 0.1
    b = A @ u0 + rng.uniform(0.0, 0.5, rows)  # u0 is feasible
    lb = ub = None
    if bounds:
        lb = u0 - rng.uniform(0.2, 1.0, N)
        ub = u0 + rng.uniform(0.2, 1.0, N)
    return H, f, A, b, lb, ub


def test_config_rejects_unknown_solver():
    with pytest.raises(ConfigError, match="solver"):
        QpConfig(solver="gurobi")


@pytest.mark.parametrize("solver", AVAILABLE)
@pytest.mark.parametrize("bounds", [False, True])
def test_solvers_match_drake_osqp(solver, bounds):
    rng = np.random.default_rng(7 + bounds)
    ref = VfiQp(N, QpConfig(solver="osqp", eps=1e-9))
    qp = VfiQp(N, QpConfig(solver=solver, eps=1e-9))
    active = 0
    for _ in range(20):  # repeated solves also exercise the in-place updates
        H, f, A, b, lb, ub = random_feasible_qp(rng, 15, bounds)
        r_ref = ref.solve(H, f, A, b, lb, ub)
        r = qp.solve(H, f, A, b, lb, ub)
        assert r_ref.success and r.success, (r_ref.status, r.status)
        np.testing.assert_allclose(r.u, r_ref.u, atol=1e-6)
        assert r.max_violation <= 1e-6
        if bounds:
            assert np.all(r.u >= lb - 1e-6) and np.all(r.u <= ub + 1e-6)
        active += int(np.any(A @ r.u - b > -1e-6))
    assert active > 0  # the comparison covered solutions with active rows


@pytest.mark.parametrize("solver", AVAILABLE)
def test_solvers_detect_infeasible(solver):
    qp = VfiQp(N, QpConfig(solver=solver))
    H = 2.0 * np.eye(N)
    A = np.zeros((2, N))
    A[0, 0], A[1, 0] = 1.0, -1.0
    b = np.array([-1.0, -1.0])  # u0 ≤ −1 and u0 ≥ 1
    r = qp.solve(H, np.zeros(N), A, b)
    assert not r.success
    assert r.max_violation > qp.config.tolerance
    assert not np.any(r.u)  # a failed solve never hands out a candidate


@pytest.mark.parametrize("solver", AVAILABLE)
def test_bounds_are_respected(solver):
    qp = VfiQp(N, QpConfig(solver=solver))
    H = 2.0 * np.eye(N)
    f = -2.0 * np.full(N, 5.0)  # unconstrained optimum u = 5
    lb, ub = -np.ones(N), np.linspace(0.5, 2.0, N)
    r = qp.solve(H, f, np.zeros((0, N)), np.zeros(0), lb, ub)
    assert r.success
    np.testing.assert_allclose(r.u, ub, atol=1e-6)


@pytest.mark.parametrize("solver", AVAILABLE)
def test_resize_and_program_stays_in_sync(solver):
    """Changing the row count rebuilds; program() holds the last solve's coefficients."""
    rng = np.random.default_rng(3)
    qp = VfiQp(N, QpConfig(solver=solver, eps=1e-9))
    for rows in (5, 12, 5):
        H, f, A, b, lb, ub = random_feasible_qp(rng, rows, False)
        r = qp.solve(H, f, A, b)
        assert r.success
    from pydrake.solvers import ClarabelSolver

    res = ClarabelSolver().Solve(qp.program())
    assert res.is_success()
    np.testing.assert_allclose(res.GetSolution(qp.decision_variables), r.u, atol=1e-5)


def test_inaccurate_solution_is_reported():
    # A loose OSQP cannot meet an extreme verification tolerance on an active row.
    qp = VfiQp(N, QpConfig(solver="osqp", eps=1e-3, max_iter=30, tolerance=1e-15, retry_solver="none"))
    rng = np.random.default_rng(0)
    for _ in range(10):
        H, f, A, b, _, _ = random_feasible_qp(rng, 15, False)
        r = qp.solve(H, f, 1e3 * A, 1e3 * b)
        if r.status.startswith("Inaccurate"):
            break
    assert not r.success and r.status.startswith("Inaccurate")
    assert r.violated_rows


def test_missing_package_gives_clear_error(monkeypatch):
    import vfi_drake.control.qp as qpmod

    def fail(name):
        raise ImportError(name)

    monkeypatch.setattr(qpmod.importlib, "import_module", fail)
    with pytest.raises(ImportError, match=r"vfi-drake\[daqp\]"):
        VfiQp(N, QpConfig(solver="daqp"))


def test_failed_first_solve_is_retried_with_clarabel():
    rng = np.random.default_rng(5)
    H, f, A, b, lb, ub = random_feasible_qp(rng, 15, True)
    alone = VfiQp(N, QpConfig(max_iter=1, retry_solver="none")).solve(H, f, A, b, lb, ub)
    assert not alone.success  # one OSQP iteration does not verify
    r = VfiQp(N, QpConfig(max_iter=1)).solve(H, f, A, b, lb, ub)
    assert r.success and r.max_violation <= 1e-6
    assert r.status.startswith("SolutionFound (after osqp")
    ref = VfiQp(N, QpConfig(solver="clarabel", eps=1e-9)).solve(H, f, A, b, lb, ub)
    np.testing.assert_allclose(r.u, ref.u, atol=1e-5)
    # Both failing (an infeasible QP): no candidate is handed out, both statuses are named.
    A2 = np.zeros((2, N))
    A2[0, 0], A2[1, 0] = 1.0, -1.0
    bad = VfiQp(N, QpConfig()).solve(H, f, A2, np.array([-1.0, -1.0]))
    assert not bad.success and not np.any(bad.u) and "after osqp" in bad.status


def test_config_rejects_unknown_retry_solver():
    with pytest.raises(ConfigError, match="retry_solver"):
        QpConfig(retry_solver="gurobi")


def test_soft_rows_give_way_and_hard_rows_hold():
    # u ≤ 1 (hard) and u ≥ 3 (soft, written −u ≤ −3, scaled ×2) cannot hold together; the task
    # wants u = 0.5. The hard row and the bound hold exactly; the soft row takes the slack.
    H, f = np.eye(1), np.array([-0.5])
    A, b = np.array([[1.0], [-2.0]]), np.array([1.0, -6.0])
    res = solve_with_soft_rows(H, f, A, b, np.array([False, True]), np.array([-5.0]), np.array([5.0]))
    assert res.success and res.violated_rows == [1]
    assert res.u[0] == pytest.approx(1.0, abs=1e-6)  # as close to the soft row as the hard row allows
    # Nothing soft: the ordinary QP, infeasible hard rows are a failure, not a silent answer.
    res = solve_with_soft_rows(H, f, A, b, np.array([False, False]))
    assert not res.success
    res = solve_with_soft_rows(H, f, A[:1], b[:1], np.array([False]))
    assert res.success and res.u[0] == pytest.approx(0.5, abs=1e-6) and res.violated_rows == []
    # The weight trades the task against the soft rows' violation (in the rows' own units).
    loose = solve_with_soft_rows(H, f, A[1:], b[1:], np.array([True]), weight=1e-3)
    tight = solve_with_soft_rows(H, f, A[1:], b[1:], np.array([True]), weight=1e6)
    assert loose.u[0] < 1.0 and tight.u[0] == pytest.approx(3.0, abs=1e-4)
    with pytest.raises(ConfigError, match="soft"):
        solve_with_soft_rows(H, f, A, b, np.array([True]))
    with pytest.raises(ConfigError, match="weight = 0"):
        solve_with_soft_rows(H, f, A, b, np.array([False, True]), weight=0.0)


def test_violation_compiled_loop_gives_the_numpy_residual():
    """VfiQp.violation (a compiled loop for contiguous float arrays) gives the numpy expression's
    largest residual bit for bit, and the rows beyond tolerance, with and without the box."""
    qp = VfiQp(4, QpConfig(solver="clarabel"))
    rng = np.random.default_rng(2)
    tol = qp.config.tolerance
    for trial in range(300):
        rows = int(rng.integers(0, 6))
        A, u = rng.normal(size=(rows, 4)), rng.normal(size=4)
        b = A @ u + rng.normal(size=rows) * (1e-6 if trial % 2 else 1.0)
        lb, ub = u - np.abs(rng.normal(size=4)), u + np.abs(rng.normal(size=4))
        if trial % 3 == 0:
            lb[0] = u[0] + 1e-7 * rng.random()  # the box itself broken
        res = (A @ u - b) / (1.0 + np.abs(b))
        want = float(res.max()) if rows else 0.0
        for box in (False, True):
            got, violated = qp.violation(u, A, b, lb if box else None, ub if box else None)
            expect = max(want, float(np.maximum(lb - u, u - ub).max())) if box else want
            assert got == expect
            assert violated == ([int(i) for i in np.flatnonzero(res > tol)] if want > tol else [])


class _SpySolver:
    """Drake's OSQP behind a recorder of the guess it gets and the iterations it takes."""

    def __init__(self, solver):
        self._solver, self.calls = solver, []

    def Solve(self, prog, guess, options):
        result = self._solver.Solve(prog, guess, options)
        self.calls.append((None if guess is None else np.array(guess), result.get_solver_details().iter))
        return result


def test_warm_start_starts_osqp_at_the_guess_and_gives_the_same_solution():
    # Consecutive control steps: each QP a small change of the last, the guess the last solution,
    # the rows inactive near it (as a control step's rows mostly are).
    rng = np.random.default_rng(3)
    H, f, A, b, lb, ub = random_feasible_qp(rng, 15, True)
    u0 = np.linalg.solve(H, -f)
    b, lb, ub = A @ u0 + 2.0, u0 - 1.0, u0 + 1.0
    cold, warm = VfiQp(N, QpConfig(warm_start=False)), VfiQp(N, QpConfig())
    cold._solver, warm._solver = _SpySolver(cold._solver), _SpySolver(warm._solver)
    last, given = np.zeros(N), []
    for _ in range(20):
        given.append(last)
        f = f + 0.02 * rng.standard_normal(N)
        r_cold = cold.solve(H, f, A, b, lb, ub, initial_guess=last)
        r_warm = warm.solve(H, f, A, b, lb, ub, initial_guess=last)
        assert r_cold.success and r_warm.success
        np.testing.assert_allclose(r_warm.u, r_cold.u, atol=1e-6)
        last = r_warm.u
    assert all(g is None for g, _ in cold._solver.calls)  # warm_start=False: OSQP starts at zero
    assert all(np.array_equal(g, u) for (g, _), u in zip(warm._solver.calls, given, strict=True))
    iters_cold = sum(i for _, i in cold._solver.calls)
    iters_warm = sum(i for _, i in warm._solver.calls)
    assert iters_warm < iters_cold, (iters_warm, iters_cold)
    assert all(w <= c for (_, w), (_, c) in zip(warm._solver.calls, cold._solver.calls))


def test_bad_initial_guess_is_a_clear_error():
    rng = np.random.default_rng(3)
    H, f, A, b, lb, ub = random_feasible_qp(rng, 15, True)
    qp = VfiQp(N)
    with pytest.raises(ValueError, match="initial_guess"):
        qp.solve(H, f, A, b, lb, ub, initial_guess=np.full(N, np.nan))
    with pytest.raises(ValueError, match="initial_guess"):
        qp.solve(H, f, A, b, lb, ub, initial_guess=np.zeros(N + 1))
    with pytest.raises(ConfigError, match="warm_start"):
        QpConfig(warm_start="yes")
