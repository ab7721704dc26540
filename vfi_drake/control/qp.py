"""The controllers' quadratic program, formulated once in a MathematicalProgram.

``min ½ uᵀ H u + fᵀ u  s.t.  A u ≤ b,  lb ≤ u ≤ ub`` — the common form of eqs. (1) and (2).
The program is built once for a given problem size and its coefficients are updated in place
every step; it is rebuilt only when the number of rows changes. Every solve is checked: the
solution must be finite and satisfy ``A u ≤ b`` (and the bounds) to ``tolerance`` — a failed or
inaccurate solve is reported as such, never passed on silently.
"""

from __future__ import annotations

import dataclasses

import ctypes
import importlib
import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numba import njit
from pydrake.solvers import ClarabelSolver, MathematicalProgram, OsqpSolver, SolverOptions

from vfi_drake.control.slack import unsatisfiable_rows
from vfi_drake.control.step_kernels import is_finite
from vfi_drake.core.config import require, require_positive

SolverName = Literal["osqp", "clarabel", "osqp_persistent", "daqp"]
SOLVERS: tuple[str, ...] = ("osqp", "clarabel", "osqp_persistent", "daqp")
#: Solvers reached through a Drake ``SolverInterface`` (the program is their input).
_DRAKE_SOLVERS = ("osqp", "clarabel")
#: Optional packages behind the non-Drake backends, and the extra that installs them.
_EXTRA_PACKAGES = {"osqp_persistent": ("osqp", "osqp"), "daqp": ("daqp", "daqp")}
#: What "no lower bound" means to daqp (its DAQP_INF).
_DAQP_INF = 1e30

_LIBC = ctypes.CDLL(None)
_DEVNULL: list[int] = []  # one descriptor on os.devnull, opened on first use and kept


@contextmanager
def _quiet_c_stdout():
    """Silence C-level stdout for one call: Drake 1.51's OSQP prints "Polishing not needed…"
    whatever ``verbose`` says. Costs two dup2 calls and an fflush (~2 µs); the descriptor on
    ``os.devnull`` is opened once per process. C writes to file descriptor 1 whatever Python's
    ``sys.stdout`` is (pytest and notebooks replace it)."""
    fd = 1
    sys.stdout.flush()
    if not _DEVNULL:
        _DEVNULL.append(os.open(os.devnull, os.O_WRONLY))
    saved = os.dup(fd)
    try:
        os.dup2(_DEVNULL[0], fd)
        yield
    finally:
        _LIBC.fflush(None)
        os.dup2(saved, fd)
        os.close(saved)


def _import_optional(solver: str):
    module, extra = _EXTRA_PACKAGES[solver]
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise ImportError(
            f"QpConfig.solver = {solver!r} needs the {module!r} package, which is not installed; "
            f"install it with `pip install vfi-drake[{extra}]` (or `pip install {module}`), "
            "or use solver 'osqp' (Drake's OSQP, always available)"
        ) from exc


@dataclass
class QpConfig:
    """Solver choice and accuracy.

    ``solver``:

    - ``"osqp"`` (default) — Drake's ``OsqpSolver`` on the MathematicalProgram. OSQP's defaults
      leave violations up to ~5e-3, hence the tight ``eps`` and polishing (Drake 1.51 names:
      ``polishing``, ``warm_starting``). Drake 1.51's wrapper sets OSQP up on every solve
      (~150 µs for the paper's 9×15 QP).
    - ``"clarabel"`` — Drake's ``ClarabelSolver`` (interior point, ~10× slower here).
    - ``"osqp_persistent"`` — the ``osqp`` package (extra ``[osqp]``) with one workspace,
      set up once per problem size and updated in place every step (warm started).
    - ``"daqp"`` — the ``daqp`` package (extra ``[daqp]``, MIT): a dual active-set method
      for small dense QPs; exact up to rounding and the fastest by far (~10 µs here).

    Whatever the solver, every solution is checked against ``A u ≤ b`` and the bounds to
    ``tolerance`` (see :meth:`VfiQp.solve`).

    ``retry_solver``: a second solver tried when the first fails or its solution does not
    verify, before the controller falls back (``"none"``: no retry). OSQP (first-order ADMM)
    can stall short of ``eps`` when several nearly parallel rows are nearly active — the
    feature rows of ``scene_collision`` on a box resting against a box, for example: in one
    campaign episode 103 of 251 steps hit ``max_iter`` — while Clarabel (interior point) solved
    each of those QPs in under a millisecond. ``max_iter`` bounds what a stalled first attempt
    costs.

    ``warm_start``: Drake's OSQP starts from the caller's guess (:meth:`VfiQp.solve`'s
    ``initial_guess``; the velocity controller's is its current velocity, which is the last
    command in closed loop, and the curvature re-check's the first solution) instead of zero:
    ADMM then needs fewer iterations when consecutive steps' solutions lie close together
    (``tests/test_qp.py::test_warm_start_starts_osqp_at_the_guess_and_gives_the_same_solution``),
    and the solution moves within OSQP's accuracy (``eps``), never beyond ``tolerance``. The
    other backends take no guess (daqp is exact; ``osqp_persistent`` warm starts from its own
    workspace).
    """

    solver: SolverName = "osqp"
    eps: float = 1e-7
    max_iter: int = 20000
    tolerance: float = 1e-6
    retry_solver: Literal["clarabel", "none"] = "clarabel"
    warm_start: bool = True

    def __post_init__(self) -> None:
        require(self.solver in SOLVERS, "solver", self.solver, f"must be one of {SOLVERS}")
        require_positive("eps", self.eps)
        require(isinstance(self.max_iter, int) and self.max_iter > 0, "max_iter", self.max_iter, "must be a positive integer")
        require_positive("tolerance", self.tolerance)
        require(self.retry_solver in ("clarabel", "none"), "retry_solver", self.retry_solver,
                "must be one of ['clarabel', 'none']")
        require(isinstance(self.warm_start, bool), "warm_start", self.warm_start, "must be True or False")


@dataclass
class QpResult:
    """Outcome of one solve. ``success`` means solved *and* verified to ``tolerance``."""

    u: np.ndarray
    success: bool
    status: str
    max_violation: float
    solve_time_s: float
    violated_rows: list[int] = field(default_factory=list)
    #: ``A @ u`` of the rows solved against, as the check computed it (``None`` if it did not).
    Au: np.ndarray | None = None


class VfiQp:
    """A persistent QP over ``n`` decision variables.

    The MathematicalProgram built by :meth:`_build` is the one formulation of the problem.
    Drake solvers read it directly (its coefficients are updated in place every solve); the
    ``osqp_persistent`` and ``daqp`` backends are handed the very arrays that would be written
    into it, and the program itself is only brought up to date on request (:meth:`program`),
    because writing it costs ~10 µs a step that those backends do not need.
    """

    def __init__(self, n: int, config: QpConfig | None = None) -> None:
        self.n = n
        self.config = config or QpConfig()
        self._rows = -1
        self._has_bounds = False
        self._last: tuple | None = None
        self._synced = True
        name = self.config.solver
        self._solver = None
        self._options = SolverOptions()
        if name == "osqp":
            self._solver = OsqpSolver()
            sid = OsqpSolver.id()
            for key, value in dict(eps_abs=self.config.eps, eps_rel=self.config.eps, polishing=1,
                                   max_iter=int(self.config.max_iter), verbose=0).items():
                self._options.SetOption(sid, key, value)
        elif name == "clarabel":
            self._solver = ClarabelSolver()
            sid = ClarabelSolver.id()
            # Clarabel's default gaps (1e-8) leave ~1e-5 errors in u on ill-conditioned QPs.
            for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
                self._options.SetOption(sid, key, float(self.config.eps))
        else:
            self._module = _import_optional(name)
        if self._solver is not None and not self._solver.available():
            raise RuntimeError(f"solver {name!r} is not available in this Drake build")
        z = np.zeros(1)
        _largest_residual(z, z, z, z, z, True)  # compiled or loaded from numba's cache here, not in a solve
        retry = self.config.retry_solver
        self._retry = (VfiQp(n, dataclasses.replace(self.config, solver=retry, retry_solver="none"))
                       if retry != "none" and retry != name else None)

    # ------------------------------------------------------------ the formulation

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
        # The bindings' evaluators, looked up once (_sync writes into them every Drake solve).
        self._evaluators = (self._cost.evaluator(), None if self._con is None else self._con.evaluator(),
                            None if self._bb is None else self._bb.evaluator())
        self._rows, self._has_bounds = rows, bounds
        self._neg_inf = np.full(rows, -np.inf)
        self._osqp = None  # the persistent workspace is tied to the problem size
        if self.config.solver == "daqp":
            # Simple bounds first (daqp's convention), then the rows; lower bounds of rows = −∞.
            nb = self.n if bounds else 0
            self._daqp_upper = np.empty(nb + rows)
            self._daqp_lower = np.full(nb + rows, -_DAQP_INF)
            self._daqp_nb = nb

    def _sync(self, H, f, A, b, lb, ub) -> None:
        cost, con, bb = self._evaluators
        cost.UpdateCoefficients(H, f)
        if con is not None:
            con.UpdateCoefficients(A, self._neg_inf, b)
        if bb is not None:
            bb.set_bounds(lb, ub)

    def program(self) -> MathematicalProgram:
        """The MathematicalProgram of the last solve, coefficients up to date."""
        if self._rows < 0:
            raise RuntimeError("program(): nothing has been solved yet, so the problem size is unknown")
        if not self._synced and self._last is not None:
            self._sync(*self._last)
            self._synced = True
        return self._prog

    @property
    def decision_variables(self):
        """The program's decision variables ``u``."""
        return self._x

    # ------------------------------------------------------------ solving

    def solve(self, H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray,
              lb: np.ndarray | None = None, ub: np.ndarray | None = None, description: str = "VFI rows",
              initial_guess: np.ndarray | None = None) -> QpResult:
        """Solve ``min ½uᵀHu + fᵀu s.t. A u ≤ b (, lb ≤ u ≤ ub)`` and verify the solution;
        on failure try ``retry_solver`` (the status then reads ``"<retry status> (after <first
        status>)"``). ``initial_guess`` (``n`` values): where Drake's OSQP starts when
        ``QpConfig.warm_start`` (the other backends take no guess)."""
        first = self._solve_once(H, f, A, b, lb, ub, description, initial_guess)
        if first.success or self._retry is None:
            return first
        second = self._retry.solve(H, f, A, b, lb, ub, description)
        out = second if second.success else first
        out.status = f"{second.status} (after {self.config.solver} {first.status})"
        out.solve_time_s = first.solve_time_s + second.solve_time_s
        return out

    def _solve_once(self, H, f, A, b, lb, ub, description, initial_guess=None) -> QpResult:
        rows = A.shape[0]
        bounds = lb is not None
        if rows != self._rows or bounds != self._has_bounds:
            self._build(rows, bounds, description)
        start = time.perf_counter()
        solver = self.config.solver
        if solver in _DRAKE_SOLVERS:
            self._sync(H, f, A, b, lb, ub)
            self._synced = True
            if solver == "osqp":
                guess = None
                if initial_guess is not None and self.config.warm_start:
                    guess = np.asarray(initial_guess, dtype=float)
                    if guess.shape != (self.n,) or not is_finite(guess):
                        raise ValueError(f"VfiQp.solve: initial_guess must be {self.n} finite values, got {guess!r}")
                with _quiet_c_stdout():
                    result = self._solver.Solve(self._prog, guess, self._options)
            else:
                result = self._solver.Solve(self._prog, None, self._options)
            # The program's only variables are u, in order: its x is u (GetSolution's lookup
            # by variable costs ~3 µs more).
            u = result.get_x_val()
            ok = result.is_success()
            status = result.get_solution_result().name.removeprefix("k")
        else:
            self._last = (H, f, A, b, lb, ub)
            self._synced = False
            if solver == "daqp":
                u, ok, status = self._solve_daqp(H, f, A, b, lb, ub)
            else:
                u, ok, status = self._solve_osqp(H, f, A, b, lb, ub)
        elapsed = time.perf_counter() - start
        if not ok or not is_finite(u):
            return QpResult(np.zeros(self.n), False, status, np.inf, elapsed)
        Au = A @ u
        violation, violated = _violation(u, A, b, lb, ub, self.config.tolerance, Au)
        ok = violation <= self.config.tolerance
        return QpResult(u, ok, status if ok else f"Inaccurate({violation:.2e})", violation, elapsed, violated, Au)

    _DAQP_STATUS = {1: "SolutionFound", 2: "SolutionFound", -1: "InfeasibleConstraints",
                    -2: "Cycling", -3: "Unbounded", -4: "IterationLimit", -5: "NonConvex",
                    -6: "InitialInfeasible"}

    def _solve_daqp(self, H, f, A, b, lb, ub):
        nb = self._daqp_nb
        upper, lower = self._daqp_upper, self._daqp_lower
        upper[nb:] = b
        if nb:
            upper[:nb] = ub
            lower[:nb] = lb
        if not A.flags.c_contiguous:
            # daqp reads A row by row: its own conversion of the controllers' column-selected
            # (Fortran-order) rows costs ~2 µs more than this copy (the same values either way).
            A = np.ascontiguousarray(A)
        x, _, flag, _ = self._module.solve(
            H, f, A, upper, lower, primal_tol=self.config.eps, iter_limit=int(self.config.max_iter))
        status = self._DAQP_STATUS.get(int(flag))
        # A copy, not a view: a view keeps daqp's buffer chain alive in every logged step (more
        # objects for the garbage collector to walk in a long run).
        return np.array(x), flag in (1, 2), f"daqp exitflag {flag}" if status is None else status

    def _setup_osqp(self, H, f, A, b, lb, ub) -> None:
        import scipy.sparse as sp  # scipy comes with the osqp package

        n, rows = self.n, self._rows
        # Full dense sparsity patterns (data set to 1, then updated) so that later in-place
        # updates can write any value, zeros included, without a new setup.
        iu, ju = np.triu_indices(n)
        order = np.lexsort((iu, ju))  # CSC: column-major, rows ascending
        iu, ju = iu[order], ju[order]
        self._P_index = iu * n + ju
        P = sp.csc_matrix((np.ones(len(iu)), (iu, ju)), shape=(n, n))
        m = rows + (n if self._has_bounds else 0)
        Afull = sp.csc_matrix(np.ones((m, n)))
        self._osqp_A = np.zeros((m, n))
        if self._has_bounds:
            self._osqp_A[rows:] = np.eye(n)
        self._osqp_l = np.full(m, -np.inf)
        self._osqp_u = np.full(m, np.inf)
        solver = self._module.OSQP()
        solver.setup(P, np.zeros(n), Afull, self._osqp_l, self._osqp_u, verbose=False,
                     eps_abs=self.config.eps, eps_rel=self.config.eps, max_iter=int(self.config.max_iter),
                     polishing=False, warm_starting=True, eps_prim_inf=1e-6, eps_dual_inf=1e-6)
        self._osqp = solver

    def _solve_osqp(self, H, f, A, b, lb, ub):
        if self._osqp is None:
            self._setup_osqp(H, f, A, b, lb, ub)
        rows = self._rows
        Am, l, u_ = self._osqp_A, self._osqp_l, self._osqp_u
        Am[:rows] = A
        u_[:rows] = b
        if self._has_bounds:
            l[rows:] = lb
            u_[rows:] = ub
        self._osqp.update(Px=H.ravel()[self._P_index], q=f, Ax=Am.ravel(order="F"), l=l, u=u_)
        res = self._osqp.solve(raise_error=False)
        status = str(res.info.status).replace("_", " ").title().replace(" ", "")
        # 1 = solved; "solved inaccurate" is left to the residual check.
        return np.array(res.x), res.info.status_val in (1, 2), status

    def violation(self, u, A, b, lb=None, ub=None) -> tuple[float, list[int]]:
        """Largest constraint residual of ``u`` (scaled by ``1 + |b|``) and the rows beyond tolerance."""
        return _violation(u, A, b, lb, ub, self.config.tolerance)


def _violation(u, A, b, lb, ub, tolerance: float, Au=None) -> tuple[float, list[int]]:
    if Au is None:
        Au = A @ u
    if _plain(Au) and _plain(b) and _plain(u) and (lb is None or (_plain(lb) and _plain(ub))):
        # One compiled loop (_largest_residual: the numpy expression below, its values).
        worst = _largest_residual(Au, b, u, u if lb is None else lb, u if ub is None else ub, lb is not None)
        if not worst > tolerance:
            return worst, []
    worst = 0.0
    violated: list[int] = []
    if A.shape[0]:
        res = (Au - b) / (1.0 + np.abs(b))
        worst = float(res.max())
        if worst > tolerance:
            violated = [int(i) for i in np.flatnonzero(res > tolerance)]
    if lb is not None:
        # One reduction for both sides of the box (max is exact: the same value).
        worst = max(worst, float(np.maximum(lb - u, u - ub).max()))
    return worst, violated


_F64 = np.dtype(np.float64)


def _plain(x) -> bool:
    """A 1-D, C-contiguous float64 ndarray (what the compiled loops take)."""
    return x.dtype == _F64 and x.ndim == 1 and x.flags.c_contiguous


@njit(cache=True)
def _largest_residual(Au, b, u, lb, ub, has_box):
    """:func:`_violation`'s ``worst``: ``max((A u − b)/(1 + |b|))`` (0 without rows), then
    Python's ``max`` of that and ``max(maximum(lb − u, u − ub))``, with numpy's NaN propagation."""
    worst = 0.0
    if Au.shape[0]:
        w, nan = -np.inf, False
        for i in range(Au.shape[0]):
            r = (Au[i] - b[i]) / (1.0 + abs(b[i]))
            if r != r:
                nan = True
            elif r > w:
                w = r
        worst = np.nan if nan else w
    if has_box:
        m, nan = -np.inf, False
        for i in range(u.shape[0]):
            x, y = lb[i] - u[i], u[i] - ub[i]
            z = x if x != x else (y if y != y else (x if x >= y else y))  # np.maximum(x, y)
            if z != z:
                nan = True
            elif z > m:
                m = z
        box = np.nan if nan else m
        if box > worst:
            worst = box
    return worst


def solve_with_soft_rows(H: np.ndarray, f: np.ndarray, A: np.ndarray, b: np.ndarray, soft: np.ndarray,
                         lb: np.ndarray | None = None, ub: np.ndarray | None = None, *, weight: float = 1e6,
                         config: QpConfig | None = None) -> QpResult:
    """``min ½uᵀHu + fᵀu + ½·weight·Σ (s_i/‖A_i‖)²`` s.t. the hard rows ``A_i u ≤ b_i``, the soft
    rows ``A_i u ≤ b_i + s_i`` (``s ≥ 0``) and ``lb ≤ u ≤ ub``: the command that keeps every hard
    row and violates the ``soft`` ones least (their slack measured in the rows' own units, hence
    the ``‖A_i‖`` scaling). Solved with Clarabel (used rarely, after an infeasible QP).

    ``success`` means solved and the hard rows and bounds verified to ``config.tolerance``;
    ``violated_rows`` lists the soft rows that needed slack.
    """
    config = config or QpConfig()
    soft = np.asarray(soft, dtype=bool)
    rows, n = A.shape
    require(soft.shape == (rows,), "soft", soft.shape, f"must have one entry per row ({rows})")
    require_positive("weight", weight)
    start = time.perf_counter()
    k = int(soft.sum())
    norms = np.linalg.norm(A[soft], axis=1)
    norms[norms < 1e-12] = 1.0
    prog = MathematicalProgram()
    u = prog.NewContinuousVariables(n, "u")
    s = prog.NewContinuousVariables(k, "s")
    prog.AddQuadraticCost(H, f, u, is_convex=True)
    if k:
        prog.AddQuadraticCost(weight * np.diag(1.0 / norms**2), np.zeros(k), s, is_convex=True)
        prog.AddLinearConstraint(np.hstack([A[soft], -np.eye(k)]), np.full(k, -np.inf), b[soft],
                                 np.concatenate([u, s])).evaluator().set_description("softened rows")
        prog.AddBoundingBoxConstraint(0.0, np.inf, s)
    hard = ~soft
    if hard.any():
        prog.AddLinearConstraint(A[hard], np.full(int(hard.sum()), -np.inf), b[hard], u).evaluator().set_description(
            "hard rows")
    if lb is not None:
        prog.AddBoundingBoxConstraint(lb, ub, u)
    options = SolverOptions()
    for key in ("tol_gap_abs", "tol_gap_rel", "tol_feas"):
        options.SetOption(ClarabelSolver.id(), key, float(config.eps))
    result = ClarabelSolver().Solve(prog, None, options)
    elapsed = time.perf_counter() - start
    status = result.get_solution_result().name.removeprefix("k")
    x = result.GetSolution(u)
    if not result.is_success() or not np.all(np.isfinite(x)):
        return QpResult(np.zeros(n), False, status, np.inf, elapsed)
    worst, _ = _violation(x, A[hard], b[hard], lb, ub, config.tolerance)
    ok = worst <= config.tolerance
    slack_rows = np.flatnonzero(soft)[(A[soft] @ x - b[soft]) > config.tolerance * (1.0 + np.abs(b[soft]))]
    return QpResult(x, ok, status if ok else f"Inaccurate({worst:.2e})", worst, elapsed,
                    [int(i) for i in slack_rows])


__all__ = ["QpConfig", "QpResult", "VfiQp", "unsatisfiable_rows", "solve_with_soft_rows", "SolverName", "SOLVERS"]
