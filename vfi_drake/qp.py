"""The controllers' quadratic program, formulated once in a MathematicalProgram.

``min ½ uᵀ H u + fᵀ u  s.t.  A u ≤ b,  lb ≤ u ≤ ub`` — the common form of eqs. (1) and (2).
The program is built once for a given problem size and its coefficients are updated in place
every step; it is rebuilt only when the number of rows changes. Every solve is checked: the
solution must be finite and satisfy ``A u ≤ b`` (and the bounds) to ``tolerance`` — a failed or
inaccurate solve is reported as such, never passed on silently.
"""

from __future__ import annotations

import ctypes
import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver, SolverOptions

from vfi_drake.config import require, require_positive

SolverName = Literal["osqp", "clarabel"]

_LIBC = ctypes.CDLL(None)


@contextmanager
def _quiet_c_stdout():
    """Silence C-level stdout for one call: Drake 1.51's OSQP prints "Polishing not needed…"
    whatever ``verbose`` says. Costs two dup2 calls and an fflush (~2 µs)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # e.g. captured by pytest or a notebook
        fd = 1
    sys.stdout.flush()
    saved = os.dup(fd)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        _LIBC.fflush(None)
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


@dataclass
class QpConfig:
    """Solver choice and accuracy. OSQP's defaults leave violations up to ~5e-3, hence the tight
    ``eps`` and polishing (Drake 1.51 names: ``polishing``, ``warm_starting``)."""

    solver: SolverName = "osqp"
    eps: float = 1e-7
    max_iter: int = 20000
    tolerance: float = 1e-6

    def __post_init__(self) -> None:
        require_positive("eps", self.eps)
        require(isinstance(self.max_iter, int) and self.max_iter > 0, "max_iter", self.max_iter, "must be a positive integer")
        require_positive("tolerance", self.tolerance)


@dataclass
class QpResult:
    """Outcome of one solve. ``success`` means solved *and* verified to ``tolerance``."""

    u: np.ndarray
    success: bool
    status: str
    max_violation: float
    solve_time_s: float
    violated_rows: list[int] = field(default_factory=list)


class VfiQp:
    """A persistent QP over ``n`` decision variables."""

    def __init__(self, n: int, config: QpConfig | None = None) -> None:
        self.n = n
        self.config = config or QpConfig()
        self._rows = -1
        self._has_bounds = False
        if self.config.solver == "osqp":
            self._solver = OsqpSolver()
            self._options = SolverOptions()
            sid = OsqpSolver.id()
            for key, value in dict(eps_abs=self.config.eps, eps_rel=self.config.eps, polishing=1,
                                   max_iter=int(self.config.max_iter), verbose=0).items():
                self._options.SetOption(sid, key, value)
        else:
            self._solver = ClarabelSolver()
            self._options = SolverOptions()
        if not self._solver.available():
            raise RuntimeError(f"solver {self.config.solver!r} is not available in this Drake build")

    def _build(self, rows: int, bounds: bool, row_descriptions: str) -> None:
        prog = MathematicalProgram()
        x = prog.NewContinuousVariables(self.n, "u")
        self._cost = prog.AddQuadraticCost(np.eye(self.n), np.zeros(self.n), x, is_convex=True)
        self._cost.evaluator().set_description("task (eq. 1 / 2)")
        self._con = None
        if rows > 0:
            self._con = prog.AddLinearConstraint(np.zeros((rows, self.n)), np.full(rows, -np.inf), np.zeros(rows), x)
            self._con.evaluator().set_description(row_descriptions)
        self._bb = None
        if bounds:
            self._bb = prog.AddBoundingBoxConstraint(np.full(self.n, -np.inf), np.full(self.n, np.inf), x)
            self._bb.evaluator().set_description("acceleration bounds (eq. 3)")
        self._prog, self._x = prog, x
        self._rows, self._has_bounds = rows, bounds

    def solve(self, H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray,
              lb: np.ndarray | None = None, ub: np.ndarray | None = None, description: str = "VFI rows") -> QpResult:
        rows = A.shape[0]
        bounds = lb is not None
        if rows != self._rows or bounds != self._has_bounds:
            self._build(rows, bounds, description)
        start = time.perf_counter()
        self._cost.evaluator().UpdateCoefficients(H, f)
        if self._con is not None:
            self._con.evaluator().UpdateCoefficients(A, np.full(rows, -np.inf), b)
        if self._bb is not None:
            self._bb.evaluator().set_bounds(lb, ub)
        if self.config.solver == "osqp":
            with _quiet_c_stdout():
                result = self._solver.Solve(self._prog, None, self._options)
        else:
            result = self._solver.Solve(self._prog, None, self._options)
        u = result.GetSolution(self._x)
        elapsed = time.perf_counter() - start
        status = result.get_solution_result().name.removeprefix("k")
        if not result.is_success() or not np.all(np.isfinite(u)):
            return QpResult(np.zeros(self.n), False, status, np.inf, elapsed)
        violation, violated = self.violation(u, A, b, lb, ub)
        ok = violation <= self.config.tolerance
        return QpResult(u, ok, status if ok else f"Inaccurate({violation:.2e})", violation, elapsed, violated)

    def violation(self, u, A, b, lb=None, ub=None) -> tuple[float, list[int]]:
        """Largest constraint residual of ``u`` (scaled by ``1 + |b|``) and the rows beyond tolerance."""
        worst = 0.0
        violated: list[int] = []
        if A.shape[0]:
            res = (A @ u - b) / (1.0 + np.abs(b))
            worst = float(np.max(res))
            violated = [int(i) for i in np.flatnonzero(res > self.config.tolerance)]
        if lb is not None:
            worst = max(worst, float(np.max(lb - u)), float(np.max(u - ub)))
        return worst, violated


def unsatisfiable_rows(A: np.ndarray, b: np.ndarray, lb=None, ub=None, tolerance: float = 1e-6) -> list[int]:
    """Rows that cannot be met together: those needing slack in ``min ‖s‖² s.t. A u ≤ b + s, s ≥ 0``.

    Used only after a failed solve, to name the conflicting rows.
    """
    rows, n = A.shape
    if rows == 0:
        return []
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
    if not result.is_success():
        return list(range(rows))
    slack = result.GetSolution(s)
    return [int(i) for i in np.flatnonzero(slack > max(tolerance, 1e-4 * float(np.max(slack))))]


__all__ = ["QpConfig", "QpResult", "VfiQp", "unsatisfiable_rows", "SolverName"]
