"""The paper's QP controllers as Drake LeafSystems (Sec. II–V).

- :class:`VfiVelocityController` — eq. (1): ``min ‖J q̇ + η x̃‖² + λ²‖q̇‖²`` s.t. first-order VFIs
  (eqs. 5, 7, 11, 13, 14); outputs joint velocities.
- :class:`VfiTorqueController` — eq. (2): ``min ‖J q̈ + β‖² + λ²‖q̈‖²`` with
  ``β = (k_d J + J̇) q̇ + k_p x̃``, the damping bounds of eq. (3) and second-order VFIs (eqs. 6, 7,
  12); outputs torques by computed torque, eq. (4): ``τ = n + M u_a``.

Both own a *controller plant* (a MultibodyPlant of the same model, Drake's convention) and take
the robot state ``[q, v]`` on the ``state`` input port. They decide the velocities/accelerations
of the ``controlled_joints`` only; the others are held (zero velocity, or a PD hold in torque
mode) and their known motion enters the rows' right-hand sides. Outputs: ``command``,
``diagnostics`` (a :class:`VfiDiagnostics` per step: task error, every row's measure and slack,
active rows, solver status and timing, the fallback and the rows that could not be met) and
``status`` (0 ok, 1 fallback, 2 non-finite state).

A solve that fails or is inaccurate never passes through: the velocity controller then commands
zero velocity; the torque controller commands the damping-only acceleration ``q̈ = −k q̇``
through eq. (4) — unless rows of moving obstacles stand in the way, which are then softened
(``ControllerConfig.soften_moving_on_infeasible``). A non-finite state yields the same fallback
(gravity compensation at the last finite state for torques) and status 2, never an exception
inside the simulator.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from vfi_drake.core.config import ConfigError, require, require_nonnegative, require_positive
from vfi_drake.constraints.base import (MEASURE_ANGLE, MEASURE_SQRT, Constraint, ConstraintConfig, PairData, RowBlock,
                                   StepState)
from vfi_drake.core.distances import DistanceBatch
from vfi_drake.control.qp import QpConfig, VfiQp, solve_with_soft_rows, unsatisfiable_rows
from vfi_drake.control.tasks import PointToPlaneTaskConfig, TaskConfig
from vfi_drake.core.vfi import VfiGains, lemma1_condition, vfi_rhs

STATUS_OK, STATUS_FALLBACK, STATUS_NONFINITE = 0, 1, 2


@dataclass
class ControllerConfig:
    """Everything a user tunes in a VFI controller (scenario key ``controller``).

    ``eta``/``damping`` are eq. (1)'s η and λ; ``kd``/``kp`` eq. (2)'s gains (``kd² − 4kp > 0``);
    ``k`` scales eq. (3)'s acceleration bounds. The paper's ``g(x̃̇) = ‖x̃̇‖`` is zero when the
    robot starts at rest, which would pin it there (``γ_l = γ_u = 0``); ``g_error_gain`` adds
    ``g_error_gain·‖x̃‖``, which also vanishes at convergence so eq. (3)'s stopping effect stays
    (0 reproduces the paper's g exactly). ``constrained: false`` is the paper's "QP" baseline: no
    VFI rows and no eq. (3) bounds. ``hold_kp``/``hold_kd`` hold the uncontrolled joints in
    torque mode.

    ``discrete_correction`` (velocity level) accounts for the command being held over a control
    period ``control_period`` (default: the scenario's ``time_step``), see
    :func:`vfi_drake.core.vfi.vfi_rhs`; the correction's curvature is evaluated at the last command,
    and the constrained velocity QP keeps the new command within ``max_joint_acceleration·Δt``
    of it and within ``max_joint_speed`` (rad/s; default the model's velocity limits), as the
    servos do. The curvature is then checked at the new command itself: rows the command breaks
    once linearised there get that linearisation as extra rows and the QP is solved once more
    (one SQP step, ``VfiVelocityController._curvature_at_command``) — the command can differ
    from the last one by a whole acceleration-box step, and the curvature with it. When no
    command meets both row sets, the step fails (a command known to overshoot is never sent).
    ``curvature_at_command: false`` skips that check (≈ 0.3 ms a step on the paper's workload).
    ``relax_eq3_on_infeasible`` (torque level): when the VFI rows and eq. (3)'s acceleration box
    cannot hold together (the box nearly closes at rest, or a row asks for stronger braking than
    the box allows), solve again with the box widened to ``±max_joint_acceleration`` (rad/s²) —
    safety rows come before the task-related damping bounds — before falling back.
    ``soften_moving_on_infeasible``: when the rows still have no solution and some of them keep
    the robot from a moving obstacle (beyond Lemma 1: an obstacle that keeps coming can corner
    the arm), solve once more with only those rows softened — every other row and the joint
    bounds stay hard — at a cost of ``½·moving_slack_weight·Σ(s_i/‖A_i‖)²``
    (:func:`vfi_drake.control.qp.solve_with_soft_rows`): the robot keeps as far from the obstacle as the
    static rows allow, instead of stopping (velocity) or only damping (torque) while it closes in.
    Such a step still counts as a fallback (``VfiDiagnostics.moving_softened``). At the torque
    level the static rows of that QP run ``softened_static_gain_scale`` (c) times faster, with
    gains ``(c·η₁, c²·η₂)``: the same VFIs (``η₁² > 4η₂`` is kept and Lemma 1's premise only gets
    weaker), which let the arm accelerate away from the obstacle toward a static boundary at
    c² times the rate a resting row allows (``η₂ D̃``) instead of being hemmed in. When the
    normal gains return, a state outside their premise meets the braking bound
    (``VfiGains.braking``). Scene-collision constraints with gains of their own keep them.
    ``VfiDiagnostics.unsatisfied`` then lists the moving rows the command does not meet — none
    when the faster static rows alone made room.
    """

    constrained: bool = True
    eta: float = 0.36
    damping: float = 0.01
    kd: float = 1.5
    kp: float = 0.3
    k: float = 10.0
    g_error_gain: float = 0.3
    vfi: VfiGains = field(default_factory=VfiGains)
    hold_kp: float = 400.0
    hold_kd: float = 40.0
    qp: QpConfig = field(default_factory=QpConfig)
    discrete_correction: bool = True
    curvature_at_command: bool = True
    control_period: float | None = None
    max_joint_speed: float | None = None
    relax_eq3_on_infeasible: bool = True
    max_joint_acceleration: float = 50.0
    soften_moving_on_infeasible: bool = True
    moving_slack_weight: float = 1e6
    softened_static_gain_scale: float = 2.0
    task: TaskConfig = field(default_factory=PointToPlaneTaskConfig)
    constraints: list[ConstraintConfig] = field(default_factory=list)

    def __post_init__(self) -> None:
        require_positive("eta", self.eta)
        require_nonnegative("damping", self.damping)
        require_positive("kd", self.kd)
        require_positive("kp", self.kp)
        require(self.kd**2 - 4 * self.kp > 0, "kd", self.kd, f"kd² − 4·kp must be > 0 (kp = {self.kp})")
        require_positive("k", self.k)
        require_nonnegative("g_error_gain", self.g_error_gain)
        require_nonnegative("hold_kp", self.hold_kp)
        require_nonnegative("hold_kd", self.hold_kd)
        if self.control_period is not None:
            require_positive("control_period", self.control_period)
        if self.max_joint_speed is not None:
            require_positive("max_joint_speed", self.max_joint_speed)
        require_positive("max_joint_acceleration", self.max_joint_acceleration)
        require_positive("moving_slack_weight", self.moving_slack_weight)
        require(self.softened_static_gain_scale >= 1.0, "softened_static_gain_scale", self.softened_static_gain_scale,
                "must be >= 1 (1: the static rows keep their gains)")
        names = [c.name for c in self.constraints]
        dup = sorted({n for n in names if names.count(n) > 1})
        require(not dup, "constraints", dup, "constraint names must be unique")


@dataclass
class VfiDiagnostics:
    """One control step, enough to redraw the paper's Figs. 3–5."""

    time: float = 0.0
    status: int = STATUS_OK
    solver_status: str = ""
    fallback: bool = False
    task_error: np.ndarray = field(default_factory=lambda: np.zeros(0))
    task_rate: np.ndarray = field(default_factory=lambda: np.zeros(0))
    command: np.ndarray = field(default_factory=lambda: np.zeros(0))
    u: np.ndarray = field(default_factory=lambda: np.zeros(0))
    row_names: list[str] = field(default_factory=list)
    row_measure: np.ndarray = field(default_factory=lambda: np.zeros(0))
    row_limit: np.ndarray = field(default_factory=lambda: np.zeros(0))
    row_slack: np.ndarray = field(default_factory=lambda: np.zeros(0))
    active: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    unsatisfied: list[str] = field(default_factory=list)
    lemma1: dict[str, bool] = field(default_factory=dict)
    max_violation: float = 0.0
    solve_time_s: float = 0.0
    step_time_s: float = 0.0
    timings_s: dict[str, float] = field(default_factory=dict)
    eq3_relaxed: bool = False
    moving_softened: bool = False


_EMPTY = np.zeros(0)
_EMPTY_BOOL = np.zeros(0, bool)


def _new_diagnostics(t, task_error, task_rate, lemma1) -> VfiDiagnostics:
    # All fields given: the dataclass's default factories (a dozen small allocations) are
    # skipped. The row fields, command and u are overwritten by the step.
    return VfiDiagnostics(t, STATUS_OK, "", False, task_error, task_rate, _EMPTY, _EMPTY, [], _EMPTY, _EMPTY,
                          _EMPTY, _EMPTY_BOOL, [], lemma1, 0.0, 0.0, 0.0, {})


@dataclass
class _Step:
    command: np.ndarray
    diagnostics: VfiDiagnostics


class _VfiControllerBase(LeafSystem):
    order = 1

    def __init__(self, plant: MultibodyPlant, config: ControllerConfig, controlled_joints: list[str],
                 scenario=None) -> None:
        super().__init__()
        if not plant.is_finalized():
            raise ValueError("plant: the controller plant must be finalized")
        self._plant = plant
        self._plant_context = plant.CreateDefaultContext()
        self.config = config
        nq, nv = plant.num_positions(), plant.num_velocities()
        self._nq, self._nv = nq, nv
        self.controlled_joints = list(controlled_joints)
        cols = []
        for name in self.controlled_joints:
            if not plant.HasJointNamed(name):
                known = [plant.get_joint(j).name() for j in plant.GetJointIndices() if plant.get_joint(j).num_velocities()]
                raise ConfigError(f"controlled_joints: joint {name!r} does not exist (known: {known})")
            joint = plant.GetJointByName(name)
            require(joint.num_velocities() == 1, "controlled_joints", name, "must name 1-DOF joints")
            cols.append(joint.velocity_start())
        require(len(set(cols)) == len(cols), "controlled_joints", controlled_joints, "has duplicates")
        require(len(cols) > 0, "controlled_joints", controlled_joints, "must name at least one joint")
        self._cols = np.array(cols, dtype=int)
        speed = np.asarray(plant.GetVelocityUpperLimits(), float)[self._cols]
        if config.max_joint_speed is not None:
            speed = np.minimum(speed, config.max_joint_speed)
        self._speed = speed
        self._unc = np.array([i for i in range(nv) if i not in set(cols)], dtype=int)
        self._task = config.task.build(plant)
        # Constraints that need more than the plant (e.g. its scene geometry) get the scenario.
        self._build_kwargs = dict(controlled_joints=self.controlled_joints, scenario=scenario)
        self._constraints: list[Constraint] = [c.build(plant, **self._build_kwargs) for c in config.constraints]
        self.constrained = config.constrained
        self._qp = VfiQp(len(cols), config.qp)
        self._dirty = True
        self._lemma1: dict[str, bool] | None = None
        period = config.control_period if config.control_period is not None else (
            scenario.time_step if scenario is not None else 0.0)
        self._dt = float(period) if (config.discrete_correction and self.order == 1) else 0.0
        self._last_finite_q = None

        self._state_port = self.DeclareVectorInputPort("state", nq + nv)
        cache = self.DeclareCacheEntry(
            "vfi step",
            ValueProducer(allocate=lambda: AbstractValue.Make(_Step(np.zeros(self._command_size()), VfiDiagnostics())),
                          calc=self._calc_step),
            {self.input_port_ticket(self._state_port.get_index())},
        )
        self._cache = cache
        self.DeclareVectorOutputPort("command", self._command_size(), self._calc_command, {cache.ticket()})
        self.DeclareAbstractOutputPort("diagnostics", lambda: AbstractValue.Make(VfiDiagnostics()),
                                       self._calc_diagnostics, {cache.ticket()})
        self.DeclareVectorOutputPort("status", 1, self._calc_status, {cache.ticket()})

    # ---------------------------------------------------------------- public API

    @property
    def plant(self) -> MultibodyPlant:
        return self._plant

    @property
    def constraints(self) -> list[Constraint]:
        return list(self._constraints)

    def add_constraint(self, constraint: Constraint | ConstraintConfig) -> Constraint:
        """Add a constraint (a built one or a config); takes effect at the next step."""
        if not isinstance(constraint, Constraint):
            constraint = constraint.build(self._plant, **self._build_kwargs)
        if any(c.name == constraint.name for c in self._constraints):
            raise ValueError(f"constraint name {constraint.name!r} is already in use")
        self._constraints.append(constraint)
        self._dirty = True
        return constraint

    def remove_constraint(self, name: str) -> None:
        """Remove the constraint called ``name``; takes effect at the next step."""
        names = [c.name for c in self._constraints]
        if name not in names:
            raise ValueError(f"no constraint named {name!r} (have {names})")
        self._constraints = [c for c in self._constraints if c.name != name]
        self._dirty = True

    def set_constrained(self, constrained: bool) -> None:
        """CQP (True) or the paper's unconstrained QP baseline (False), same code path."""
        self.constrained = bool(constrained)
        self._dirty = True

    # ---------------------------------------------------------------- internals

    def _command_size(self) -> int:
        return self._nv

    def _calc_command(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._cache.Eval(context).command)

    def _calc_diagnostics(self, context, output) -> None:
        output.set_value(self._cache.Eval(context).diagnostics)

    def _calc_status(self, context, output) -> None:
        output.SetFromVector([float(self._cache.Eval(context).diagnostics.status)])

    def _rebuild(self) -> None:
        pairs = list(self._task.pairs())
        # Segments in constraint order: a run of consecutive constraints with a vector_spec()
        # becomes one _FusedRows (all its rows in a few numpy operations); any other constraint
        # keeps its per-step rows() call. Row order is the constraint order either way.
        self._slices = []
        self._segments: list = []
        run: list = []

        def close_run() -> None:
            if run:
                self._segments.append(_FusedRows(run))
                run.clear()

        active = self._constraints if self.constrained else []
        for c in active:
            start = len(pairs)
            pairs.extend(c.pairs())
            sl = slice(start, len(pairs))
            self._slices.append((c, sl))
            spec = c.vector_spec()
            if spec is not None and len(spec.names) == sl.stop - sl.start:
                run.append((sl, spec))
            else:
                close_run()
                self._segments.append((c, sl))
        close_run()
        self._batch = DistanceBatch(self._plant, pairs)
        self._task_slice = slice(0, self._task.size)
        self._eye = np.eye(len(self._cols))
        self._dirty = False

    def _evaluate(self, q: np.ndarray, v: np.ndarray):
        plant, ctx = self._plant, self._plant_context
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        # First-order rows need bias terms only for the discrete-time correction.
        return self._batch.evaluate(ctx, bias=self.order != 1 or self._dt > 0.0)

    def _rows(self, ev, t, q, v, dt: float | None = None, reuse: list[RowBlock] | None = None,
              gains: VfiGains | None = None) -> list[RowBlock]:
        """The rows of every constraint. ``dt`` overrides the discrete-time correction's period
        (0 = none); with ``reuse`` (the blocks of a first pass at the same ``q``), constraints that
        query SceneGraph (``reuse_rows_for_curvature``) keep those blocks; ``gains`` overrides
        ``config.vfi``."""
        step = StepState(t, q, v, self.order, self.config.vfi if gains is None else gains, self._batch.kinematics,
                         self._dt if dt is None else dt)
        blocks = []
        for i, seg in enumerate(self._segments):
            if type(seg) is _FusedRows:
                blocks.append(seg.rows(ev, step))
            else:
                c, sl = seg
                if reuse is not None and getattr(c, "reuse_rows_for_curvature", False):
                    blocks.append(reuse[i])
                    continue
                data = PairData(ev.values[sl], ev.jacobians[sl], ev.biases[sl], ev.xa[sl], ev.xb[sl])
                blocks.append(c.rows(data, step))
        return blocks

    def _calc_step(self, context, value) -> None:
        start = time.perf_counter()
        x = self._state_port.Eval(context)
        q, v = x[: self._nq], x[self._nq:]
        if self._dirty:
            self._rebuild()
        if not np.all(np.isfinite(x)):
            step = self._nonfinite_step(context.get_time(), q, v)
        else:
            self._last_finite_q = q.copy()
            step = self._step(context.get_time(), q, v)
        step.diagnostics.step_time_s = time.perf_counter() - start
        value.set_value(step)

    def _stack(self, blocks: list[RowBlock]):
        if not blocks:
            return (np.zeros((0, self._nv)), np.zeros(0), [], np.zeros(0), np.zeros(0))
        if len(blocks) == 1:
            blk = blocks[0]
            return blk.A, blk.b, list(blk.names), blk.measure, blk.limit
        A = np.concatenate([b.A for b in blocks])
        b = np.concatenate([b.b for b in blocks])
        names = [n for blk in blocks for n in blk.names]
        measure = np.concatenate([blk.measure for blk in blocks])
        limit = np.concatenate([blk.limit for blk in blocks])
        return A, b, names, measure, limit

    def rows_at(self, q: np.ndarray, v: np.ndarray, t: float = 0.0) -> list[RowBlock]:
        """Every constraint's rows at the state ``(q, v)`` and time ``t`` (for analysis, e.g.
        Lemma 1's premise before a run; the controller's own steps do not use this)."""
        q, v = np.asarray(q, float), np.asarray(v, float)
        if q.shape != (self._nq,) or v.shape != (self._nv,):
            raise ValueError(f"rows_at: q has shape {q.shape} and v {v.shape}; expected ({self._nq},) and ({self._nv},)")
        if self._dirty:
            self._rebuild()
        return self._rows(self._evaluate(q, v), t, q, v)

    def _check_lemma1(self, blocks: list[RowBlock]) -> dict[str, bool]:
        out: dict[str, bool] = {}
        for blk in blocks:
            ok = lemma1_condition(blk.D, blk.D_safe, blk.rate, self.config.vfi.eta1, blk.keep_in)
            out.update({n: bool(o) for n, o in zip(blk.names, ok)})
        return out

    def _solve(self, diag: VfiDiagnostics, H, f, A, b, names, lb=None, ub=None, name_unsatisfied: bool = True):
        res = self._qp.solve(H, f, A, b, lb, ub, description=f"{len(names)} VFI rows")
        diag.solver_status = res.status
        diag.solve_time_s += res.solve_time_s
        diag.max_violation = res.max_violation
        if not res.success and name_unsatisfied:
            bad = unsatisfiable_rows(A, b, lb, ub) if A.shape[0] else []
            if not bad:
                bad = res.violated_rows
            diag.unsatisfied = [names[i] for i in bad if i < len(names)]
        return res

    def _soften_moving(self, diag: VfiDiagnostics, blocks: list[RowBlock], H, f, A, b, lb, ub, failed):
        """After an infeasible QP: the rows of moving obstacles softened, the rest hard (see
        ``ControllerConfig.soften_moving_on_infeasible``). Returns ``failed`` unless that solves."""
        if not (self.config.soften_moving_on_infeasible and any(blk.moving for blk in blocks)):
            return failed
        soft = np.concatenate([np.full(len(blk.names), blk.moving) for blk in blocks])
        soft = np.tile(soft, A.shape[0] // len(soft))  # the curvature twins follow their rows
        res = solve_with_soft_rows(H, f, A, b, soft, lb, ub, weight=self.config.moving_slack_weight,
                                   config=self.config.qp)
        diag.solve_time_s += res.solve_time_s
        if not res.success:
            return failed
        diag.moving_softened = True
        diag.solver_status = f"{res.status} (moving rows softened after {diag.solver_status})"
        # The rows this command does not meet: only softened ones (the hard rows were verified).
        names = [n for blk in blocks for n in blk.names]
        diag.unsatisfied = sorted({names[i % len(names)] for i in res.violated_rows}, key=names.index)
        return res

    def _finish(self, diag, success, u, command, A, b, names, measure, limit, marks) -> "_Step":
        """Status, command, row diagnostics and the timing breakdown of one step."""
        t0, t1, t2 = marks
        diag.fallback = not success
        diag.status = STATUS_OK if success else STATUS_FALLBACK
        diag.u, diag.command = u, command
        self._fill_rows(diag, A, b, u, names, measure, limit)
        diag.timings_s = {"kinematics": t1 - t0, "rows": t2 - t1, "solve": diag.solve_time_s,
                          "post": time.perf_counter() - t2 - diag.solve_time_s}
        return _Step(command, diag)

    def _fill_rows(self, diag, A, b, u, names, measure, limit):
        slack = b - A @ u
        diag.row_names, diag.row_measure, diag.row_limit = names, measure, limit
        diag.row_slack = slack
        diag.active = slack <= 1e-6 * (1.0 + np.abs(b))


class _FusedRows:
    """The rows of consecutive constraints that expose a :class:`~vfi_drake.constraints.base.VectorSpec`
    (plane, sphere, cylinder, cone, joint limits), built together: eqs. (5)–(7) with
    ``A = σ J``, ``b = −σ·rhs`` (σ = +1 keep in, −1 keep out) on the whole pair slice at once —
    the same arithmetic as ``constraints._block``, a handful of numpy calls for all rows."""

    def __init__(self, members: list) -> None:
        self.slice = slice(members[0][0].start, members[-1][0].stop)
        specs = [spec for _, spec in members]
        self.names = [n for spec in specs for n in spec.names]
        self.D_safe = np.concatenate([spec.D_safe for spec in specs]).astype(float)
        self.keep_in = np.concatenate([spec.keep_in for spec in specs]).astype(bool)
        self.limit = np.concatenate([spec.limit for spec in specs]).astype(float)
        kind = np.concatenate([spec.measure_kind for spec in specs])
        self.sign = np.where(self.keep_in, 1.0, -1.0)
        self.sign_col = self.sign[:, None]
        self._sqrt = np.flatnonzero(kind == MEASURE_SQRT)
        self._angle = np.flatnonzero(kind == MEASURE_ANGLE)
        self._all_angle = len(self._angle) == len(kind)

    def rows(self, ev, step: StepState) -> RowBlock:
        sl = self.slice
        D = ev.values[sl]
        J = ev.jacobians[sl]
        rate = J @ step.v
        b = vfi_rhs(step.order, self.keep_in, D - self.D_safe, step.gains, rate=rate,
                    bias=ev.biases[sl] if ev.biases is not None else None, dt=step.dt)
        # Only for reporting: the constraint itself never takes arccos (eq. 9's point).
        if self._all_angle:
            measure = np.arccos(np.clip(1.0 - 0.5 * D, -1.0, 1.0))
        else:
            measure = D.copy()
            if len(self._sqrt):
                measure[self._sqrt] = np.sqrt(np.maximum(D[self._sqrt], 0.0))
            if len(self._angle):
                measure[self._angle] = np.arccos(np.clip(1.0 - 0.5 * D[self._angle], -1.0, 1.0))
        return RowBlock(self.sign_col * J, b, self.names, measure, self.limit,
                        self.keep_in, rate, D, self.D_safe)


class VfiVelocityController(_VfiControllerBase):
    """Eq. (1) with first-order VFIs; ``command`` = joint velocities (plant velocity order)."""

    order = 1

    def _step(self, t, q, v) -> _Step:
        cfg = self.config
        t0 = time.perf_counter()
        ev = self._evaluate(q, v)
        t1 = time.perf_counter()
        ts = self._task_slice
        x_err = self._task.error(ev.values[ts])
        J_task = ev.jacobians[ts][:, self._cols]
        blocks = self._rows(ev, t, q, v)
        A_full, b, names, measure, limit = self._stack(blocks)
        # Held joints have q̇ = 0, so only the controlled columns remain.
        A = A_full[:, self._cols]
        t2 = time.perf_counter()
        n = len(self._cols)
        H = 2.0 * (J_task.T @ J_task + cfg.damping**2 * self._eye)
        f = 2.0 * cfg.eta * J_task.T @ x_err
        if self._lemma1 is None:
            self._lemma1 = self._check_lemma1(blocks)
        diag = _new_diagnostics(t, x_err, ev.jacobians[ts] @ v, self._lemma1)
        lb = ub = None
        if self.constrained:
            # The servos' speed limit, and an acceleration limit that keeps each command close to
            # the last one — which is also where the discrete-time correction's curvature term is
            # evaluated (vfi.vfi_rhs).
            step = cfg.max_joint_acceleration * self._dt if self._dt > 0.0 else np.inf
            vc = v[self._cols]
            ub = np.minimum(self._speed, vc + step)
            lb = np.minimum(np.maximum(-self._speed, vc - step), ub)
        res = self._solve(diag, H, f, A, b, names, lb, ub, name_unsatisfied=not self.constrained)
        if not res.success and self.constrained:
            # Safety rows before the acceleration limit: keep only the servos' speed limit.
            lb, ub = -self._speed, self._speed
            res = self._solve(diag, H, f, A, b, names, lb, ub)
        A_used, b_used = A, b
        if res.success and self.constrained and self._dt > 0.0 and A.shape[0] and self.config.curvature_at_command:
            res, A_used, b_used = self._curvature_at_command(diag, t, q, ev, blocks, names, H, f, A, b, lb, ub, res)
        u = res.u if res.success else np.zeros(n)
        if not res.success and self.constrained:
            soft = self._soften_moving(diag, blocks, H, f, A_used, b_used, lb, ub, res)
            if soft.success:
                u = soft.u
        command = np.zeros(self._nv)
        command[self._cols] = u
        return self._finish(diag, res.success, u, command, A, b, names, measure, limit, (t0, t1, t2))

    #: Step (rad) of the finite difference that gives ``∇²D u`` from the rows' Jacobians.
    CURVATURE_FD_STEP = 1e-6

    def _curvature_at_command(self, diag, t, q, ev, blocks, names, H, f, A, b, lb, ub, res):
        """The discrete-time correction (vfi.vfi_rhs) takes the curvature ``q̇ᵀ∇²D q̇`` of the
        held command at the *last* command. Over one period D changes by
        ``dt·J u + ½dt²·uᵀ∇²D u``; linearized at the new command ``u₁`` (exact up to
        ``½dt²(u − u₁)ᵀ∇²D(u − u₁)``) the rows ``A u ≤ b`` (A = σJ) become
        ``σ(J + dt·(∇²D u₁)ᵀ) u ≤ b₀ + ½dt·σ·u₁ᵀ∇²D u₁`` (b₀: no correction), with ``∇²D u₁`` a
        finite difference of the Jacobians along ``u₁``. If ``u₁`` meets them it stands (it is
        optimal for both row sets together); otherwise solve once more with both (one SQP step).
        If both cannot hold together, ``u₁`` is known to overshoot the rows it breaks (a big
        command: the hand thrown at the servos' speed limit), so the step fails — the caller then
        softens the rows of moving obstacles (twins included) or stops. Scene-collision rows keep
        their first-pass form. Returns the result and the rows it was solved against."""
        n_rows = A.shape[0]
        cmd = np.zeros(self._nv)
        cmd[self._cols] = res.u
        speed = float(np.linalg.norm(res.u))
        if speed == 0.0:
            return res, A, b
        h = self.CURVATURE_FD_STEP / speed
        _, b0, names0, _, _ = self._stack(self._rows(ev, t, q, cmd, dt=0.0, reuse=blocks))
        plant, ctx = self._plant, self._plant_context
        plant.SetPositions(ctx, q + h * cmd)
        plant.SetVelocities(ctx, cmd)
        ev_h = self._batch.evaluate(ctx, bias=False)
        A_h, _, names_h, _, _ = self._stack(self._rows(ev_h, t, q + h * cmd, cmd, dt=0.0, reuse=blocks))
        dA = (A_h[:, self._cols] - A) / h  # σ·(∇²D u₁)ᵀ
        dA[[a != c for a, c in zip(names0, names_h)]] = 0.0  # a row that switched pairs (torso_arm)
        A_t = A + self._dt * dA
        b_t = b0 + 0.5 * self._dt * (dA @ res.u)
        broken = A_t @ res.u - b_t > self.config.qp.tolerance * (1.0 + np.abs(b_t))
        if not broken.any():
            return res, A, b
        # Only the rows u₁ breaks get their linearized twin (the others: inactive 0·u ≤ 1), so the
        # second QP has no near-duplicate rows (slow ADMM convergence) and a fixed size.
        A_t[~broken] = 0.0
        b_t[~broken] = 1.0
        if getattr(self, "_qp_curvature", None) is None or self._qp_curvature.n != len(self._cols):
            # A row and its twin are nearly parallel where both bind: ADMM (OSQP) converges slowly
            # there (it hits max_iter), an interior-point or active-set method does not.
            qp = self.config.qp
            if qp.solver in ("osqp", "osqp_persistent"):
                qp = dataclasses.replace(qp, solver="clarabel")
            self._qp_curvature = VfiQp(len(self._cols), qp)
        A2, b2 = np.vstack([A, A_t]), np.concatenate([b, b_t])
        res2 = self._qp_curvature.solve(H, f, A2, b2, lb, ub,
                                        description=f"{2 * n_rows} VFI rows (curvature at the command)")
        diag.solve_time_s += res2.solve_time_s
        diag.solver_status, diag.max_violation = res2.status, res2.max_violation
        if not res2.success:
            diag.solver_status = f"{res2.status} (curvature at the command)"
            diag.unsatisfied = [names[i] for i in np.flatnonzero(broken)]
        return res2, A2, b2

    def _nonfinite_step(self, t, q, v) -> _Step:
        diag = VfiDiagnostics(time=t, status=STATUS_NONFINITE, solver_status="NonFiniteState", fallback=True,
                              command=np.zeros(self._nv), u=np.zeros(len(self._cols)))
        return _Step(np.zeros(self._nv), diag)


class VfiTorqueController(VfiVelocityController):
    """Eq. (2)–(4) with second-order VFIs; ``command`` = actuator torques (actuator order)."""

    order = 2

    def __init__(self, plant: MultibodyPlant, config: ControllerConfig, controlled_joints: list[str],
                 scenario=None, hold_positions: np.ndarray | None = None) -> None:
        if plant.num_actuators() == 0:
            raise ValueError("plant: the torque controller needs an actuated controller plant")
        super().__init__(plant, config, controlled_joints, scenario)
        # Actuation u maps to generalized forces by B (nv × nu); for one actuator per joint B is a
        # permutation, so u = Bᵀ τ.
        self._B = plant.MakeActuationMatrix()
        self._hold_q = None if hold_positions is None else np.asarray(hold_positions, float).copy()

    def _command_size(self) -> int:
        return self._plant.num_actuators()

    def _dynamics(self, q, v):
        """Mass matrix and ``n = C(q,v)v − τ_g`` of eq. (4) (Drake: ``M v̇ + C v = τ_g + τ``)."""
        ctx = self._plant_context
        M = self._plant.CalcMassMatrix(ctx)
        n = self._plant.CalcBiasTerm(ctx) - self._plant.CalcGravityGeneralizedForces(ctx)
        return M, n

    def _hold_acceleration(self, q, v) -> np.ndarray:
        if self._hold_q is None:
            self._hold_q = q.copy()
        unc = self._unc
        # Position and velocity indices coincide for the revolute-only robot the station builds.
        return -self.config.hold_kp * (q[unc] - self._hold_q[unc]) - self.config.hold_kd * v[unc]

    def _step(self, t, q, v) -> _Step:
        cfg = self.config
        t0 = time.perf_counter()
        ev = self._evaluate(q, v)
        M, n_bias = self._dynamics(q, v)
        t1 = time.perf_counter()
        ts = self._task_slice
        cols, unc = self._cols, self._unc
        a_unc = self._hold_acceleration(q, v)
        x_err = self._task.error(ev.values[ts])
        J_full = ev.jacobians[ts]
        x_rate = J_full @ v
        J_task = J_full[:, cols]
        # β = (k_d J + J̇) q̇ + k_p x̃, plus the held joints' known acceleration (eq. 2).
        beta = cfg.kd * x_rate + ev.biases[ts] + cfg.kp * x_err + J_full[:, unc] @ a_unc
        blocks = self._rows(ev, t, q, v)
        A_full, b, names, measure, limit = self._stack(blocks)
        A = A_full[:, cols]
        b = b - A_full[:, unc] @ a_unc if A_full.shape[0] else b
        n = len(cols)
        lb = ub = None
        if self.constrained:
            # Eq. (3): γ = k(±1·g − q̇), g = ‖x̃̇‖ (+ g_error_gain·‖x̃‖, see ControllerConfig).
            g = float(np.linalg.norm(x_rate)) + cfg.g_error_gain * float(np.linalg.norm(x_err))
            lb = cfg.k * (-g - v[cols])
            ub = cfg.k * (g - v[cols])
        t2 = time.perf_counter()
        H = 2.0 * (J_task.T @ J_task + cfg.damping**2 * self._eye)
        f = 2.0 * J_task.T @ beta
        if self._lemma1 is None:
            self._lemma1 = self._check_lemma1(blocks)
        diag = _new_diagnostics(t, x_err, x_rate, self._lemma1)
        relax = lb is not None and cfg.relax_eq3_on_infeasible
        res = self._solve(diag, H, f, A, b, names, lb, ub, name_unsatisfied=not relax)
        if not res.success and relax:
            first = res.status
            a_max = np.full(n, cfg.max_joint_acceleration)
            res = self._solve(diag, H, f, A, b, names, -a_max, a_max)
            diag.eq3_relaxed = res.success
            diag.solver_status = f"{res.status} (eq. 3 box relaxed after {first})"
        u_a = res.u if res.success else -cfg.k * v[cols]  # else: the damping-only fallback
        if not res.success and self.constrained and cfg.soften_moving_on_infeasible and any(
                blk.moving for blk in blocks):
            a_max = np.full(n, cfg.max_joint_acceleration)
            c = cfg.softened_static_gain_scale
            A_s, b_s = A, b
            if c != 1.0:
                # The static rows at c-times-faster gains, the moving rows as they were.
                fast = dataclasses.replace(cfg.vfi, eta1=c * cfg.vfi.eta1, eta2=c * c * cfg.vfi.eta2)
                blocks = [blk if blk.moving else fb for blk, fb in zip(blocks, self._rows(ev, t, q, v, gains=fast))]
                A_full, b_s, *_ = self._stack(blocks)
                A_s = A_full[:, cols]
                b_s = b_s - A_full[:, unc] @ a_unc
            soft = self._soften_moving(diag, blocks, H, f, A_s, b_s, -a_max, a_max, res)
            if soft.success:
                u_a = soft.u
                A, b = A_s, b_s  # the diagnostics report the rows the command was solved against
        qdd = np.zeros(self._nv)
        qdd[cols] = u_a
        qdd[unc] = a_unc
        tau = n_bias + M @ qdd  # eq. (4)
        command = self._B.T @ tau
        return self._finish(diag, res.success, u_a, command, A, b, names, measure, limit, (t0, t1, t2))

    def _nonfinite_step(self, t, q, v) -> _Step:
        # Gravity compensation at the last finite configuration: a defined, finite command.
        command = np.zeros(self._command_size())
        if self._last_finite_q is not None:
            self._plant.SetPositions(self._plant_context, self._last_finite_q)
            self._plant.SetVelocities(self._plant_context, np.zeros(self._nv))
            command = self._B.T @ (-self._plant.CalcGravityGeneralizedForces(self._plant_context))
        diag = VfiDiagnostics(time=t, status=STATUS_NONFINITE, solver_status="NonFiniteState", fallback=True,
                              command=command, u=np.zeros(len(self._cols)))
        return _Step(command, diag)


ControllerLevel = Literal["velocity", "torque"]


def make_controller(level: ControllerLevel, plant: MultibodyPlant, config: ControllerConfig,
                    controlled_joints: list[str], scenario=None) -> _VfiControllerBase:
    """The velocity (eq. 1) or torque (eqs. 2–4) controller for ``level``."""
    if level == "velocity":
        return VfiVelocityController(plant, config, controlled_joints, scenario)
    if level == "torque":
        return VfiTorqueController(plant, config, controlled_joints, scenario)
    raise ConfigError(f"mode = {level!r}: must be 'velocity' or 'torque'")


__all__ = [
    "ControllerConfig",
    "VfiDiagnostics",
    "VfiVelocityController",
    "VfiTorqueController",
    "make_controller",
    "STATUS_OK",
    "STATUS_FALLBACK",
    "STATUS_NONFINITE",
]
