"""What the paper's two QP controllers share as Drake LeafSystems (Sec. II–V).

Both own a *controller plant* (a MultibodyPlant of the same model, Drake's convention) and take
the robot state ``[q, v]`` on the ``state`` input port, and optionally the task's target on
``task_target`` (``x_d``, the task's target vector) and ``task_target_derivatives``
(``[ẋ_d; ẍ_d]``; zero when not connected): a connected ``task_target`` replaces the target every
step. They decide the velocities/accelerations
of the ``controlled_joints`` only; the others are held (zero velocity, or a PD hold in torque
mode) and their known motion enters the rows' right-hand sides. Outputs: ``command``,
``diagnostics`` (a :class:`~vfi_drake.control.diagnostics.VfiDiagnostics` per step: task error,
every row's measure and slack, active rows, solver status and timing, the fallback and the rows
that could not be met) and ``status`` (0 ok, 1 fallback, 2 non-finite state).

:class:`VfiControllerBase` holds the ports and the per-step cache, the constraint set (added
and removed between steps), the rows of every constraint (:class:`~vfi_drake.control.rows.RowStack`)
and Lemma 1's check at the first step. A failed solve follows :mod:`vfi_drake.control.fallback`;
a non-finite state yields the level's defined command and status 2, never an exception inside
the simulator.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from vfi_drake.constraints.base import BuildContext, Constraint, RowBlock, StepState
from vfi_drake.constraints.registry import ConstraintConfig
from vfi_drake.control.config import ControllerConfig
from vfi_drake.control.diagnostics import STATUS_FALLBACK, STATUS_OK, VfiDiagnostics
from vfi_drake.control.fallback import Attempt, StepSolvers
from vfi_drake.control.priorities import PriorityLevel, least_squares_level
from vfi_drake.control.rows import RowStack
from vfi_drake.control.step_kernels import active, is_finite
from vfi_drake.control.tasks.base import TaskEvaluation, TaskInput
from vfi_drake.core.config import ConfigError, require
from vfi_drake.core.rhs_kernel import warm_up as warm_up_rhs
from vfi_drake.core.vfi import VfiGains, lemma1_condition


@dataclass
class ControlStep:
    """One step's output: the command port's value and the diagnostics."""

    command: np.ndarray
    diagnostics: VfiDiagnostics


class VfiControllerBase(LeafSystem):
    """The ports, cache, constraint set, rows and Lemma 1 check of both controllers (module
    docstring). ``order``: 1 for first-order VFIs (velocity), 2 for second-order (torque)."""

    order = 1

    def __init__(self, plant: MultibodyPlant, config: ControllerConfig, controlled_joints: list[str],
                 context: BuildContext | None = None) -> None:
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
        # Constraints that need more than the plant (e.g. the scene's SceneGraph model) get it here.
        if context is None:
            context = BuildContext(controlled_joints=tuple(self.controlled_joints))
        elif not context.controlled_joints:
            context = dataclasses.replace(context, controlled_joints=tuple(self.controlled_joints))
        self._build_context = context
        self._constraints: list[Constraint] = [c.build(plant, context) for c in config.constraints]
        self.constrained = config.constrained
        self._solvers = StepSolvers(len(cols), config.qp)
        self._dirty = True
        self._lemma1: dict[str, bool] | None = None
        period = config.control_period if config.control_period is not None else context.time_step
        self._dt = float(period) if (config.discrete_correction and self.order == 1) else 0.0
        self._last_finite_q = None
        self._state_x = None

        self._state_port = self.DeclareVectorInputPort("state", nq + nv)
        m = self._task.target.size
        self._target_port = self.DeclareVectorInputPort("task_target", m)
        self._target_rates_port = self.DeclareVectorInputPort("task_target_derivatives", 2 * m)
        cache = self.DeclareCacheEntry(
            "vfi step",
            ValueProducer(allocate=lambda: AbstractValue.Make(ControlStep(np.zeros(self._command_size()),
                                                                          VfiDiagnostics())),
                          calc=self._calc_step),
            {self.input_port_ticket(p.get_index()) for p in (self._state_port, self._target_port,
                                                             self._target_rates_port)},
        )
        self._cache = cache
        self.DeclareVectorOutputPort("command", self._command_size(), self._calc_command, {cache.ticket()})
        self.DeclareAbstractOutputPort("diagnostics", lambda: AbstractValue.Make(VfiDiagnostics()),
                                       self._calc_diagnostics, {cache.ticket()})
        self.DeclareVectorOutputPort("status", 1, self._calc_status, {cache.ticket()})
        # The rows' batch (and its compiled kernels, numba's cache loaded) built here, not in the
        # first control step.
        self._rebuild()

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
            constraint = constraint.build(self._plant, self._build_context)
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

    @property
    def lemma1_at_start(self) -> dict[str, bool] | None:
        """Per row, whether Lemma 1's premise held at the first step (``None`` before it)."""
        return self._lemma1

    @property
    def task_target(self) -> np.ndarray:
        """The task's desired value ``x_d`` (see :meth:`set_task_target`)."""
        return self._task.x_d.copy()

    def set_task_target(self, target, rate=None, acceleration=None) -> None:
        """Move the task's target vector ``x_d`` (and its rates ``ẋ_d``, ``ẍ_d``, zero if not
        given, which enter the QP as feedforward) without rebuilding the system (sliders,
        moving targets); stops a trajectory the scenario gave the target."""
        self._task.set_target(target, rate, acceleration)

    def set_constrained(self, constrained: bool) -> None:
        """CQP (True) or the paper's unconstrained QP baseline (False), same code path."""
        self.constrained = bool(constrained)
        self._dirty = True

    def rows_at(self, q: np.ndarray, v: np.ndarray, t: float = 0.0) -> list[RowBlock]:
        """Every constraint's rows at the state ``(q, v)`` and time ``t`` (for analysis, e.g.
        Lemma 1's premise before a run; the controller's own steps do not use this)."""
        q, v = np.asarray(q, float), np.asarray(v, float)
        if q.shape != (self._nq,) or v.shape != (self._nv,):
            raise ValueError(f"rows_at: q has shape {q.shape} and v {v.shape}; expected ({self._nq},) and ({self._nv},)")
        if self._dirty:
            self._rebuild()
        return self._rows(self._evaluate(q, v), t, q, v)

    # ---------------------------------------------------------------- what the levels define

    def _command_size(self) -> int:
        return self._nv

    def _step(self, t: float, q: np.ndarray, v: np.ndarray) -> ControlStep:
        raise NotImplementedError

    def _nonfinite_step(self, t: float, q: np.ndarray, v: np.ndarray) -> ControlStep:
        raise NotImplementedError

    # ---------------------------------------------------------------- ports and cache

    def _calc_command(self, context, output: BasicVector) -> None:
        output.SetFromVector(self._cache.Eval(context).command)

    def _calc_diagnostics(self, context, output) -> None:
        output.set_value(self._cache.Eval(context).diagnostics)

    def _calc_status(self, context, output) -> None:
        output.SetFromVector([float(self._cache.Eval(context).diagnostics.status)])

    def _calc_step(self, context, value) -> None:
        start = time.perf_counter()
        x = self._state_port.Eval(context)
        q, v = x[: self._nq], x[self._nq:]
        if self._target_port.HasValue(context):
            rates = (self._target_rates_port.Eval(context) if self._target_rates_port.HasValue(context)
                     else np.zeros(2 * self._target_port.size()))
            m = self._target_port.size()
            self._task.set_target(self._target_port.Eval(context), rates[:m], rates[m:])
        if self._dirty:
            self._rebuild()
        if not is_finite(x):
            step = self._nonfinite_step(context.get_time(), q, v)
        else:
            self._last_finite_q = q.copy()
            self._state_x = x  # [q; v]: _evaluate sets both in one call
            try:
                step = self._step(context.get_time(), q, v)
            finally:
                self._state_x = None
        step.diagnostics.step_time_s = time.perf_counter() - start
        value.set_value(step)

    # ---------------------------------------------------------------- rows

    def _rebuild(self) -> None:
        self._row_stack = RowStack(self._plant, list(self._task.pairs()),
                                   self._constraints if self.constrained else [])
        self._batch = self._row_stack.batch
        warm_up_rhs()  # the rows' compiled right-hand sides (vfi_rhs), numba's cache loaded here
        self._task_slice = slice(0, self._task.size)
        self._eye = np.eye(len(self._cols))
        self._reg_damping = None  # the λ of _reg = λ²I (_task_hessian)
        self._mask_key: list | None = None
        self._dirty = False

    def _evaluate(self, q: np.ndarray, v: np.ndarray):
        plant, ctx = self._plant, self._plant_context
        if self._state_x is not None:
            plant.SetPositionsAndVelocities(ctx, self._state_x)  # the step's state port value, [q; v]
        else:
            plant.SetPositions(ctx, q)
            plant.SetVelocities(ctx, v)
        # First-order rows need bias terms only for the discrete-time correction.
        return self._batch.evaluate(ctx, bias=self.order != 1 or self._dt > 0.0, v=v)

    def _rows(self, ev, t, q, v, dt: float | None = None, reuse: list[RowBlock] | None = None,
              gains: VfiGains | None = None) -> list[RowBlock]:
        """The rows of every constraint. ``dt`` overrides the discrete-time correction's period
        (0 = none); with ``reuse`` (the blocks of a first pass at the same ``q``), constraints that
        query SceneGraph (``queries_scene``) keep those blocks; ``gains`` overrides
        ``config.vfi``."""
        step = StepState(t, q, v, self.order, self.config.vfi if gains is None else gains, self._batch.kinematics,
                         self._dt if dt is None else dt)
        return self._row_stack.rows(ev, step, reuse)

    def _task_rows(self, ev, t: float, drift: bool) -> TaskEvaluation:
        """The task at this step (its pairs are the batch's first rows, ``_task_slice``)."""
        ts = self._task_slice
        data = TaskInput(self._plant, self._plant_context, t, ev.values[ts], ev.jacobians[ts], ev.biases[ts], drift)
        return self._task.evaluate(data)

    def _hierarchy(self, J: np.ndarray, c: np.ndarray) -> tuple[PriorityLevel, ...]:
        """The priority levels ``min ‖J_k u + c_k‖² + λ²‖u‖²`` of a task with more than one
        level (:mod:`vfi_drake.control.priorities`), else none."""
        levels = self._task.levels
        if len(levels) < 2:
            return ()
        return tuple(least_squares_level(J[sl], c[sl], self.config.damping) for sl in levels)

    def _stack(self, blocks: list[RowBlock]):
        st = self._row_stack.stack(blocks)
        return st.A, st.b, st.names, st.measure, st.limit

    def _regularizer(self) -> np.ndarray:
        """``λ²I`` of eqs. (1)/(2), λ = ``config.damping`` (kept between steps while λ stays)."""
        damping = self.config.damping
        if damping != self._reg_damping:
            self._reg, self._reg_damping = damping**2 * self._eye, damping
        return self._reg

    def _task_hessian(self, J: np.ndarray) -> np.ndarray:
        """``H = 2(JᵀJ + λ²I)`` of eqs. (1)/(2)."""
        return 2.0 * (J.T @ J + self._regularizer())

    def _moving_mask(self, blocks: list[RowBlock]) -> np.ndarray:
        """Per stacked row, whether its block keeps the robot from a moving obstacle (the
        array kept between steps while the blocks' sizes and kinds stay; nothing writes to it)."""
        key = [(len(blk.names), blk.moving) for blk in blocks]
        if key != self._mask_key:
            self._mask = (np.concatenate([np.full(len(blk.names), blk.moving) for blk in blocks]) if blocks
                          else np.zeros(0, bool))
            self._mask_key = key
        return self._mask

    def _check_lemma1(self, blocks: list[RowBlock]) -> dict[str, bool]:
        out: dict[str, bool] = {}
        for blk in blocks:
            ok = lemma1_condition(blk.D, blk.D_safe, blk.rate, self.config.vfi.eta1, blk.keep_in)
            out.update({n: bool(o) for n, o in zip(blk.names, ok)})
        return out

    # ---------------------------------------------------------------- the step's end

    def _finish(self, diag: VfiDiagnostics, attempt: Attempt, command, A, b, names, measure, limit,
                marks) -> ControlStep:
        """Status, command, row diagnostics and the timing breakdown of one step; the rows are
        those the policy reports (``attempt.reported``), else the step's ``A, b``."""
        t0, t1, t2 = marks
        success = attempt.solved
        u = attempt.command
        res = attempt.result
        # A u as the solve's check computed it, when these are its rows and its command.
        Au = res.Au if (attempt.reported is None and attempt.u is None and attempt.A is A) else None
        if attempt.reported is not None:
            A, b = attempt.reported
        diag.fallback = not success
        diag.status = STATUS_OK if success else STATUS_FALLBACK
        diag.u, diag.command = u, command
        slack = b - (A @ u if Au is None else Au)
        diag.row_names, diag.row_measure, diag.row_limit = names, measure, limit
        diag.row_slack = slack
        diag.active = active(slack, b)
        diag.timings_s = {"kinematics": t1 - t0, "rows": t2 - t1, "solve": diag.solve_time_s,
                          "post": time.perf_counter() - t2 - diag.solve_time_s}
        return ControlStep(command, diag)


__all__ = ["ControlStep", "VfiControllerBase"]
