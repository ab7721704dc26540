"""The fallback policy: what a control step does when its QP (eq. 1 or 2) has no solution.

A solve that fails or is inaccurate never passes through. One step's QP data
(:class:`StepQp`) goes through an ordered list of stages, one list per level; each stage is a
small function ``stage(qp, attempt) -> Attempt | None`` of that data and of the attempt so far,
which returns the next attempt, or ``None`` when it does not apply or has nothing better.
:func:`run_stages` runs a list. The QP proper decides whether the step is a fallback
(``Attempt.result.success``); a fallback stage may still give the command (``Attempt.u``).

:data:`VELOCITY_STAGES` (eq. 1, first-order VFIs):

1. :func:`first_qp` — with the acceleration box (the servos' speed limit and
   ``±max_joint_acceleration·Δt`` around the last command);
2. :func:`without_acceleration_box` — safety rows before the acceleration limit: the speed
   limit only;
3. :func:`name_unmet_rows` — the rows that cannot be met together, for the diagnostics;
4. :func:`curvature_at_command` — the discrete-time correction's curvature re-checked at the
   new command (one SQP step); a command whose re-check has no solution fails;
5. :func:`soften_moving_rows` — only the rows of moving obstacles softened;
6. :func:`zero_velocity`.

:data:`TORQUE_STAGES` (eqs. 2–4, second-order VFIs):

1. :func:`first_qp` — with eq. (3)'s damping box;
2. :func:`eq3_box_relaxed` — the box widened to ``±max_joint_acceleration``;
3. :func:`name_unmet_rows`;
4. :func:`soften_moving_rows_fast_static` — moving rows softened, the static rows at
   ``softened_static_gain_scale`` times faster gains (when the normal gains return, a state
   outside their premise meets the braking bound, ``VfiGains.braking``);
5. :func:`damping_only` — ``q̈ = −k q̇``, which the controller turns into torques by eq. (4).

Softening keeps the robot as far from a moving obstacle (beyond Lemma 1: one that keeps coming
can corner the arm) as the static rows allow, instead of stopping or only damping while it
closes in. The stages write the step's diagnostics (solver status, the rows not met,
``eq3_relaxed``, ``moving_softened``); stages that need rows the QP data does not hold get them
from the controller through the callbacks of :class:`StepQp`, so this module knows nothing of
Drake systems.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from vfi_drake.control.config import ControllerConfig
from vfi_drake.control.diagnostics import VfiDiagnostics
from vfi_drake.control.priorities import PriorityLevel, solve_hierarchy
from vfi_drake.control.qp import QpConfig, QpResult, VfiQp, solve_with_soft_rows
from vfi_drake.control.slack import SlackQp
from vfi_drake.core.vfi import VfiGains

#: Step (rad) of the finite difference that gives ``∇²D u`` from the rows' Jacobians.
CURVATURE_FD_STEP = 1e-6
#: The re-check's screen (:func:`curvature_at_command`) passes a command whose rows stay below
#: this fraction of the solver tolerance with the exact curvature; the finite-difference re-check
#: decides the rest. The two curvatures differ by the finite difference's truncation
#: (``≈ ½h·∇³D[u,u,u]``, h = CURVATURE_FD_STEP/‖u‖), orders of magnitude below this margin.
CURVATURE_SCREEN_FRACTION = 0.5


def screen_needs_exact(A_u1: np.ndarray, b0: np.ndarray, bound: np.ndarray, dt: float, tolerance: float) -> np.ndarray:
    """Per row, whether :func:`curvature_at_command`'s screen needs the row's exact curvature
    ``s``: ``False`` where every ``s`` with ``|s| ≤ bound`` passes the screen's test (``A u₁ +
    ½dt·s − b0 ≤ CURVATURE_SCREEN_FRACTION·tol·(1 + |b0 + ½dt·s|)``), so that ``s = 0`` gives
    the same verdict there. The worst case is taken (``s = bound`` on the left, ``|b0| − ½dt·bound``
    on the right), less a rounding margin; an infinite or NaN bound needs the exact value."""
    hb = 0.5 * dt * bound
    lhs = A_u1 + hb - b0
    rhs = (CURVATURE_SCREEN_FRACTION * tolerance * (1.0 + np.maximum(np.abs(b0) - hb, 0.0))
           - 1e-12 * (1.0 + np.abs(b0) + np.abs(A_u1) + hb))
    return ~(lhs <= rhs)


class StepSolvers:
    """The QP objects the stages solve with: ``main`` (``config``'s solver) and, built on first
    use, the curvature re-check's (:func:`curvature_at_command`)."""

    def __init__(self, n: int, config: QpConfig) -> None:
        self.config = config
        self.main = VfiQp(n, config)
        self._curvature: VfiQp | None = None
        self._levels: dict[tuple[str, int], VfiQp] = {}
        #: The failed steps' slack QP (:func:`name_unmet_rows`), its programs kept.
        self.slack = SlackQp()

    @property
    def curvature(self) -> VfiQp:
        if self._curvature is None:
            # A row and its twin are nearly parallel where both bind: ADMM (OSQP) converges
            # slowly there (it hits max_iter), an interior-point or active-set method does not.
            qp = self.config
            if qp.solver in ("osqp", "osqp_persistent"):
                qp = dataclasses.replace(qp, solver="clarabel")
            self._curvature = VfiQp(self.main.n, qp)
        return self._curvature

    def level(self, k: int, curvature: bool = False) -> VfiQp:
        """Priority level k's solver (level 0: ``main``, or ``curvature``'s); one object per
        level, since each level's QP has rows of its own count."""
        if k == 0:
            return self.curvature if curvature else self.main
        key = ("curvature" if curvature else "main", k)
        if key not in self._levels:
            # The higher levels' tight two-sided rows slow ADMM (OSQP) down by an order of
            # magnitude, and it hits max_iter on some of them (carry_cup_level); an
            # interior-point or active-set method does not mind them.
            qp = self.config
            if qp.solver in ("osqp", "osqp_persistent"):
                qp = dataclasses.replace(qp, solver="clarabel")
            self._levels[key] = VfiQp(self.main.n, qp)
        return self._levels[key]


@dataclass
class CurvatureRows:
    """What :func:`curvature_at_command` asks of the controller for the command ``u₁``: the
    right-hand sides ``b0`` at velocity ``u₁`` without the discrete-time correction, and the rows
    ``A_h`` (controlled columns) at ``q + h·u₁``, each with its rows' names."""

    b0: np.ndarray
    names0: list[str]
    A_h: np.ndarray
    names_h: list[str]


@dataclass
class CurvatureScreen:
    """The exact second-order term of every row along the command ``u₁``: ``s = σ·u₁ᵀ∇²D u₁``
    (what ``(A_h − A)/h · u₁`` of :class:`CurvatureRows` approximates), and the right-hand sides
    ``b0`` without the discrete-time correction. A row may carry ``s = 0`` instead where a bound
    on ``|s|`` shows that every value within it passes the screen (:func:`screen_needs_exact`):
    the verdict is the same."""

    s: np.ndarray
    b0: np.ndarray
    #: ``A u₁`` if the screen computed it (the re-check then does not again).
    A_u1: np.ndarray | None = None


@dataclass
class StepQp:
    """One step's QP ``min ½uᵀHu + fᵀu s.t. A u ≤ b, lb ≤ u ≤ ub`` and what the stages need.

    ``moving``: per row of ``A``, whether it keeps the robot from a moving obstacle.
    ``lb``/``ub``: the first QP's box (``None`` for the unconstrained baseline).
    ``speed_limit`` (velocity): the servos' speed limit. ``qd`` (torque): the controlled joints'
    velocities. ``dt``: the discrete-time correction's period (0: none).
    ``rows_at_command(u₁, h) -> CurvatureRows`` and ``curvature_screen(u₁) -> CurvatureScreen |
    None`` (velocity) and ``static_rows_at(gains) -> (A, b)`` (torque: the static rows at
    ``gains``, the moving ones as they are) are the controller's callbacks. The stages write ``diag``. ``hierarchy``: the priority levels when the task has
    more than one (``H``, ``f`` are then the first level's); every solve of the QP proper then
    solves them in turn (:func:`~vfi_drake.control.priorities.solve_hierarchy`), the fallback
    commands optimise the first level only. ``initial_guess``: where a solver that takes one
    starts the QP proper (``QpConfig.warm_start``; velocity: the controlled joints' current
    velocity, the last command in closed loop); the curvature re-check starts from ``u₁``.
    """

    H: np.ndarray
    f: np.ndarray
    A: np.ndarray
    b: np.ndarray
    names: list[str]
    moving: np.ndarray
    lb: np.ndarray | None
    ub: np.ndarray | None
    config: ControllerConfig
    solvers: StepSolvers
    diag: VfiDiagnostics
    constrained: bool = True
    speed_limit: np.ndarray | None = None
    qd: np.ndarray | None = None
    dt: float = 0.0
    rows_at_command: Callable[[np.ndarray, float], CurvatureRows] | None = None
    curvature_screen: Callable[[np.ndarray], "CurvatureScreen | None"] | None = None
    static_rows_at: Callable[[VfiGains], tuple[np.ndarray, np.ndarray]] | None = None
    hierarchy: tuple[PriorityLevel, ...] = ()
    initial_guess: np.ndarray | None = None
    #: ``curvature_screen`` takes a second argument: ``A u₁`` as the solve's check computed it
    #: (``QpResult.Au``; ``None`` where there is none), so that it need not compute it again.
    screen_takes_product: bool = False

    @property
    def n(self) -> int:
        return self.H.shape[0]


@dataclass(frozen=True)
class Attempt:
    """Where the cascade stands: the last solve of the QP proper (``result``, against rows
    ``A, b`` with per-row ``moving`` and box ``lb, ub``), the command a fallback stage gave
    (``u``, ``None`` while there is none) and the rows the diagnostics report (``reported``,
    ``None``: the step's own)."""

    result: QpResult
    A: np.ndarray
    b: np.ndarray
    moving: np.ndarray
    lb: np.ndarray | None
    ub: np.ndarray | None
    u: np.ndarray | None = None
    reported: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def solved(self) -> bool:
        """The QP proper was solved: the step is not a fallback."""
        return self.result.success

    @property
    def command(self) -> np.ndarray:
        return self.u if self.u is not None else self.result.u


Stage = Callable[[StepQp, "Attempt | None"], "Attempt | None"]


def run_stages(stages: Sequence[Stage], qp: StepQp) -> Attempt:
    """Every stage in order, each on the attempt the previous ones left."""
    attempt = None
    for stage in stages:
        nxt = stage(qp, attempt)
        if nxt is not None:
            attempt = nxt
    if attempt is None:
        raise ValueError("run_stages: no stage made an attempt (the first stage must solve the QP)")
    return attempt


def _solve_rows(qp: StepQp, A, b, lb, ub, description: str, curvature: bool = False,
                initial_guess: np.ndarray | None = None) -> QpResult:
    """The QP proper against rows ``A u ≤ b`` in ``lb ≤ u ≤ ub``: one solve, or one per priority
    level; ``initial_guess`` (default: ``qp.initial_guess``) where a solver that takes one starts."""
    if len(qp.hierarchy) > 1:
        return solve_hierarchy(qp.hierarchy, lambda k: qp.solvers.level(k, curvature), A, b, lb, ub, description,
                               qp.config.qp.tolerance)
    solver = qp.solvers.curvature if curvature else qp.solvers.main
    guess = qp.initial_guess if initial_guess is None else initial_guess
    return solver.solve(qp.H, qp.f, A, b, lb, ub, description=description, initial_guess=guess)


def _solve(qp: StepQp, lb, ub) -> QpResult:
    diag = qp.diag
    res = _solve_rows(qp, qp.A, qp.b, lb, ub, f"{len(qp.names)} VFI rows")
    diag.solver_status = res.status
    diag.solve_time_s += res.solve_time_s
    diag.max_violation = res.max_violation
    return res


# ---------------------------------------------------------------- the QP proper


def first_qp(qp: StepQp, attempt: Attempt | None = None) -> Attempt:
    """The QP with the step's own box (velocity: the acceleration box; torque: eq. 3's)."""
    res = _solve(qp, qp.lb, qp.ub)
    return Attempt(res, qp.A, qp.b, qp.moving, qp.lb, qp.ub)


def without_acceleration_box(qp: StepQp, attempt: Attempt) -> Attempt | None:
    """Velocity, after a failure: safety rows before the acceleration limit — the servos'
    speed limit is the only box."""
    if attempt.solved or not qp.constrained:
        return None
    lb, ub = -qp.speed_limit, qp.speed_limit
    return dataclasses.replace(attempt, result=_solve(qp, lb, ub), lb=lb, ub=ub)


def eq3_box_relaxed(qp: StepQp, attempt: Attempt) -> Attempt | None:
    """Torque, after a failure (``relax_eq3_on_infeasible``): eq. (3)'s box — which nearly
    closes at rest, and may allow less braking than a row asks — widened to
    ``±max_joint_acceleration``: safety rows before the task-related damping bounds."""
    cfg = qp.config
    if attempt.solved or not (qp.constrained and cfg.relax_eq3_on_infeasible):
        return None
    first = attempt.result.status
    a_max = np.full(qp.n, cfg.max_joint_acceleration)
    res = _solve(qp, -a_max, a_max)
    qp.diag.eq3_relaxed = res.success
    qp.diag.solver_status = f"{res.status} (eq. 3 box relaxed after {first})"
    return dataclasses.replace(attempt, result=res, lb=-a_max, ub=a_max)


def name_unmet_rows(qp: StepQp, attempt: Attempt) -> None:
    """After a failure: the rows that cannot be met together within the last box
    (:func:`~vfi_drake.control.slack.unsatisfiable_rows`, with the step solvers' programs; else
    the rows the failed solution breaks)."""
    if attempt.solved:
        return None
    bad = qp.solvers.slack.unsatisfiable(attempt.A, attempt.b, attempt.lb, attempt.ub) if attempt.A.shape[0] else []
    if not bad:
        bad = attempt.result.violated_rows
    qp.diag.unsatisfied = [qp.names[i] for i in bad if i < len(qp.names)]
    return None


def curvature_at_command(qp: StepQp, attempt: Attempt) -> Attempt | None:
    """The discrete-time correction (:func:`vfi_drake.core.vfi.vfi_rhs`) takes the curvature
    ``q̇ᵀ∇²D q̇`` of the held command at the *last* command. Over one period D changes by
    ``dt·J u + ½dt²·uᵀ∇²D u``; linearized at the new command ``u₁`` (exact up to
    ``½dt²(u − u₁)ᵀ∇²D(u − u₁)``) the rows ``A u ≤ b`` (A = σJ) become
    ``σ(J + dt·(∇²D u₁)ᵀ) u ≤ b₀ + ½dt·σ·u₁ᵀ∇²D u₁`` (b₀: no correction), with ``∇²D u₁`` a
    finite difference of the Jacobians along ``u₁``. If ``u₁`` meets them it stands (it is
    optimal for both row sets together); otherwise solve once more with both (one SQP step).
    If both cannot hold together, ``u₁`` is known to overshoot the rows it breaks (a big
    command: the hand thrown at the servos' speed limit), so the step fails — the later stages
    then soften the rows of moving obstacles (twins included) or stop. Scene-collision rows
    keep their first-pass form (the controller's callback reuses them).

    Screen: with the exact curvature along ``u₁`` (``curvature_screen``, no second kinematics
    pass), a command whose every row stays below ``CURVATURE_SCREEN_FRACTION`` of the tolerance
    stands at once; only a command that comes closer goes through the finite difference above,
    so the outcome is the same as without the screen."""
    cfg = qp.config
    if not (attempt.solved and qp.constrained and qp.dt > 0.0 and qp.A.shape[0] and cfg.curvature_at_command):
        return None
    u1 = attempt.result.u
    A, b, dt = qp.A, qp.b, qp.dt
    # A u₁ as the solve's check computed it (the same product), when u₁ was solved against A.
    Au = attempt.result.Au if attempt.A is A else None
    screen = None
    if qp.curvature_screen is not None:
        screen = qp.curvature_screen(u1, Au) if qp.screen_takes_product else qp.curvature_screen(u1)
    if screen is not None:
        # A_t u₁ − b_t of the re-check's rows, A_t = A + dt·dA, b_t = b0 + ½dt·dA u₁, dA u₁ ≈ s:
        # any(A u₁ + ½dt·s − b0 > fraction·tol·(1 + |b0 + ½dt·s|)), in one compiled loop.
        A_u1 = screen.A_u1
        if A_u1 is None:
            A_u1 = A @ u1 if Au is None else Au
        s, b0 = screen.s, screen.b0
        if not _screen_breaks(A_u1 if _plain(A_u1) else np.ascontiguousarray(A_u1, dtype=float),
                              s if _plain(s) else np.ascontiguousarray(s, dtype=float),
                              b0 if _plain(b0) else np.ascontiguousarray(b0, dtype=float), 0.5 * dt,
                              CURVATURE_SCREEN_FRACTION * cfg.qp.tolerance):
            return None
    # After the screen (which passes most commands): a zero command has nothing to re-check
    # (the screen's verdict on it does not matter, the outcome is the same).
    speed = math.sqrt(float(u1 @ u1))  # np.linalg.norm's arithmetic, without its dispatch
    if speed == 0.0:
        return None
    h = CURVATURE_FD_STEP / speed
    rows = qp.rows_at_command(u1, h)
    dA = (rows.A_h - A) / h  # σ·(∇²D u₁)ᵀ
    dA[[a != c for a, c in zip(rows.names0, rows.names_h)]] = 0.0  # a row that switched pairs (torso_arm)
    A_t = A + dt * dA
    b_t = rows.b0 + 0.5 * dt * (dA @ u1)
    broken = A_t @ u1 - b_t > cfg.qp.tolerance * (1.0 + np.abs(b_t))
    if not broken.any():
        return None
    # Only the rows u₁ breaks get their linearized twin (the others: inactive 0·u ≤ 1), so the
    # second QP has no near-duplicate rows (slow ADMM convergence) and a fixed size.
    A_t[~broken] = 0.0
    b_t[~broken] = 1.0
    A2, b2 = np.vstack([A, A_t]), np.concatenate([b, b_t])
    res = _solve_rows(qp, A2, b2, attempt.lb, attempt.ub, f"{2 * A.shape[0]} VFI rows (curvature at the command)",
                      curvature=True, initial_guess=u1)
    diag = qp.diag
    diag.solve_time_s += res.solve_time_s
    diag.solver_status, diag.max_violation = res.status, res.max_violation
    if not res.success:
        diag.solver_status = f"{res.status} (curvature at the command)"
        diag.unsatisfied = [qp.names[i] for i in np.flatnonzero(broken)]
    return dataclasses.replace(attempt, result=res, A=A2, b=b2, moving=np.concatenate([attempt.moving, attempt.moving]))


@njit(cache=True)
def _screen_breaks(A_u1, s, b0, half_dt, margin):
    """``any(A_u1 + h − b0 > margin·(1 + |b0 + h|))`` with ``h = half_dt·s`` (the numpy
    expression's operations, in its order)."""
    for i in range(A_u1.shape[0]):
        h = half_dt * s[i]
        if A_u1[i] + h - b0[i] > margin * (1.0 + abs(b0[i] + h)):
            return True
    return False


_F64 = np.dtype(np.float64)


def _plain(x) -> bool:
    """A 1-D, C-contiguous float64 ndarray (what the compiled loop takes as it is)."""
    return type(x) is np.ndarray and x.dtype == _F64 and x.ndim == 1 and x.flags.c_contiguous


_z = np.zeros(1)
_screen_breaks(_z, _z, _z, 0.01, 5e-7)  # compiled (or loaded from numba's cache) at import, not in a step


# ---------------------------------------------------------------- fallback commands


def _softening_applies(qp: StepQp, attempt: Attempt) -> bool:
    return (not attempt.solved and qp.constrained and qp.config.soften_moving_on_infeasible
            and bool(np.any(qp.moving)))


def _soft_solve(qp: StepQp, A, b, moving, lb, ub) -> QpResult | None:
    """The moving rows softened, every other row and the box hard
    (:func:`~vfi_drake.control.qp.solve_with_soft_rows`); ``None`` unless that solves."""
    cfg, diag = qp.config, qp.diag
    res = solve_with_soft_rows(qp.H, qp.f, A, b, moving, lb, ub, weight=cfg.moving_slack_weight, config=cfg.qp)
    diag.solve_time_s += res.solve_time_s
    if not res.success:
        return None
    diag.moving_softened = True
    diag.solver_status = f"{res.status} (moving rows softened after {diag.solver_status})"
    # The rows this command does not meet: only softened ones (the hard rows were verified).
    names = qp.names
    diag.unsatisfied = sorted({names[i % len(names)] for i in res.violated_rows}, key=names.index)
    return res


def soften_moving_rows(qp: StepQp, attempt: Attempt) -> Attempt | None:
    """Velocity, after a failure with moving obstacles among the rows: the rows the QP was
    last solved against (curvature twins included) with only the moving ones softened, in the
    last box."""
    if not _softening_applies(qp, attempt):
        return None
    res = _soft_solve(qp, attempt.A, attempt.b, attempt.moving, attempt.lb, attempt.ub)
    return None if res is None else dataclasses.replace(attempt, u=res.u)


def soften_moving_rows_fast_static(qp: StepQp, attempt: Attempt) -> Attempt | None:
    """Torque, after a failure with moving obstacles among the rows: the moving rows softened,
    the static rows at ``softened_static_gain_scale`` (c) times faster gains ``(c·η₁, c²·η₂)``
    (``ControllerConfig``), in ``±max_joint_acceleration``; the diagnostics then report those
    rows."""
    if not _softening_applies(qp, attempt):
        return None
    cfg = qp.config
    a_max = np.full(qp.n, cfg.max_joint_acceleration)
    c = cfg.softened_static_gain_scale
    A, b = qp.A, qp.b
    if c != 1.0:
        A, b = qp.static_rows_at(dataclasses.replace(cfg.vfi, eta1=c * cfg.vfi.eta1, eta2=c * c * cfg.vfi.eta2))
    res = _soft_solve(qp, A, b, qp.moving, -a_max, a_max)
    return None if res is None else dataclasses.replace(attempt, u=res.u, reported=(A, b))


def zero_velocity(qp: StepQp, attempt: Attempt) -> Attempt | None:
    """Velocity, when nothing gave a command: stop."""
    if attempt.solved or attempt.u is not None:
        return None
    return dataclasses.replace(attempt, u=np.zeros(qp.n))


def damping_only(qp: StepQp, attempt: Attempt) -> Attempt | None:
    """Torque, when nothing gave a command: the damping-only acceleration ``q̈ = −k q̇``
    (eq. 3's box with ``g = 0``)."""
    if attempt.solved or attempt.u is not None:
        return None
    return dataclasses.replace(attempt, u=-qp.config.k * qp.qd)


VELOCITY_STAGES: tuple[Stage, ...] = (first_qp, without_acceleration_box, name_unmet_rows, curvature_at_command,
                                      soften_moving_rows, zero_velocity)
TORQUE_STAGES: tuple[Stage, ...] = (first_qp, eq3_box_relaxed, name_unmet_rows, soften_moving_rows_fast_static,
                                    damping_only)


__all__ = [
    "CURVATURE_FD_STEP",
    "CURVATURE_SCREEN_FRACTION",
    "Attempt",
    "CurvatureRows",
    "CurvatureScreen",
    "Stage",
    "StepQp",
    "StepSolvers",
    "TORQUE_STAGES",
    "VELOCITY_STAGES",
    "curvature_at_command",
    "damping_only",
    "eq3_box_relaxed",
    "first_qp",
    "name_unmet_rows",
    "run_stages",
    "screen_needs_exact",
    "soften_moving_rows",
    "soften_moving_rows_fast_static",
    "without_acceleration_box",
    "zero_velocity",
]
