"""The rows of a failed step that cannot be met together (:func:`unsatisfiable_rows`), from one
slack QP ``min ‖s‖² + 10⁻⁶‖u‖² s.t. A u ≤ b + s, s ≥ 0 (, lb ≤ u ≤ ub)`` solved with Clarabel.

:class:`SlackQp` keeps one MathematicalProgram per problem size and writes each call's ``A``,
``b`` and box into it: building the program costs more than Clarabel's solve on the paper's
problems (~0.1–0.5 ms a fallback step), and Drake converts the program for Clarabel on every
solve, so an updated program and a fresh one of the same coefficients are the same problem
(the same solution, bit for bit).
"""

from __future__ import annotations

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram


class SlackQp:
    """:func:`unsatisfiable_rows` with its programs kept between calls, one per ``(rows, n,
    box)``; not for concurrent use from several threads."""

    def __init__(self) -> None:
        self._programs: dict[tuple[int, int, bool], tuple] = {}
        self._solver = ClarabelSolver()

    def _program(self, A, b, lb, ub):
        rows, n = A.shape
        key = (rows, n, lb is not None)
        M = np.hstack([A, -np.eye(rows)])
        entry = self._programs.get(key)
        if entry is None:
            prog = MathematicalProgram()
            u = prog.NewContinuousVariables(n, "u")
            s = prog.NewContinuousVariables(rows, "s")
            prog.AddQuadraticCost(np.eye(rows), np.zeros(rows), s, is_convex=True)
            prog.AddQuadraticCost(1e-6 * np.eye(n), np.zeros(n), u, is_convex=True)
            neg_inf = np.full(rows, -np.inf)
            con = prog.AddLinearConstraint(M, neg_inf, b, np.concatenate([u, s]))
            prog.AddBoundingBoxConstraint(0.0, np.inf, s)
            box = prog.AddBoundingBoxConstraint(lb, ub, u) if lb is not None else None
            self._programs[key] = (prog, s, con, box, neg_inf)
            return prog, s
        prog, s, con, box, neg_inf = entry
        con.evaluator().UpdateCoefficients(M, neg_inf, b)
        if box is not None:
            box.evaluator().set_bounds(lb, ub)
        return prog, s

    def unsatisfiable(self, A: np.ndarray, b: np.ndarray, lb=None, ub=None, tolerance: float = 1e-6) -> list[int]:
        """:func:`unsatisfiable_rows`."""
        if A.shape[0] == 0:
            return []
        prog, s = self._program(A, b, lb, ub)
        result = self._solver.Solve(prog)
        if not result.is_success():
            return []
        slack = result.GetSolution(s)
        return [int(i) for i in np.flatnonzero(slack > max(tolerance, 1e-4 * float(np.max(slack))))]


def unsatisfiable_rows(A: np.ndarray, b: np.ndarray, lb=None, ub=None, tolerance: float = 1e-6) -> list[int]:
    """Rows that cannot be met together: those needing slack in ``min ‖s‖² s.t. A u ≤ b + s, s ≥ 0``.

    Used only after a failed solve, to name the conflicting rows. Empty if the slack QP itself
    cannot be solved (then nothing is known about which rows conflict; naming all of them, as
    this did before, made every fallback look like a conflict of every row). A controller's
    steps use one :class:`SlackQp` (its programs kept); this builds a fresh one.
    """
    return SlackQp().unsatisfiable(A, b, lb, ub, tolerance)


__all__ = ["SlackQp", "unsatisfiable_rows"]
