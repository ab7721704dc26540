"""The failed steps' slack QP (vfi_drake.control.slack): a SlackQp that keeps its programs
between calls names the same rows, from the same slack, as a program built afresh for each."""

from __future__ import annotations

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram

from vfi_drake.control.slack import SlackQp, unsatisfiable_rows


def _fresh_slack(A, b, lb, ub):
    rows, n = A.shape
    prog = MathematicalProgram()
    u = prog.NewContinuousVariables(n, "u")
    s = prog.NewContinuousVariables(rows, "s")
    prog.AddQuadraticCost(np.eye(rows), np.zeros(rows), s, is_convex=True)
    prog.AddQuadraticCost(1e-6 * np.eye(n), np.zeros(n), u, is_convex=True)
    prog.AddLinearConstraint(np.hstack([A, -np.eye(rows)]), np.full(rows, -np.inf), b, np.concatenate([u, s]))
    prog.AddBoundingBoxConstraint(0.0, np.inf, s)
    if lb is not None:
        prog.AddBoundingBoxConstraint(lb, ub, u)
    result = ClarabelSolver().Solve(prog)
    return result.GetSolution(s)


def _conflicting(rng, rows: int, n: int):
    """Rows ``a·u ≤ b`` with pairs that cannot hold together (``a u ≤ −1`` and ``−a u ≤ −1``)."""
    A = rng.normal(size=(rows, n))
    b = rng.normal(size=rows)
    k = rows // 3
    A[k:2 * k] = -A[:k]
    b[:2 * k] = -1.0
    return A, b


def test_kept_programs_name_the_rows_a_fresh_program_names() -> None:
    rng = np.random.default_rng(3)
    slack = SlackQp()
    named = 0
    for trial in range(24):
        rows, n = (6, 3) if trial % 3 else (9, 4)
        A, b = _conflicting(rng, rows, n)
        box = trial % 2 == 0
        lb, ub = (-np.full(n, 2.0), np.full(n, 2.0)) if box else (None, None)
        if trial % 4 == 0:
            A = np.asfortranarray(A)  # the controllers' rows come column-selected (Fortran order)
        kept = slack.unsatisfiable(A, b, lb, ub)
        assert kept == unsatisfiable_rows(A, b, lb, ub)
        s = _fresh_slack(A, b, lb, ub)
        assert kept == [int(i) for i in np.flatnonzero(s > max(1e-6, 1e-4 * float(np.max(s))))]
        named += bool(kept)
    assert named == 24  # every problem had rows in conflict
    assert len(slack._programs) == 4  # one program per (rows, n, box), reused


def test_no_rows_none_unmet() -> None:
    assert SlackQp().unsatisfiable(np.zeros((0, 3)), np.zeros(0)) == []
