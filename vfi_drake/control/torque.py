"""The acceleration/torque-level controller, eqs. (2)–(4): ``min ‖J q̈ + β‖² + λ²‖q̈‖²`` with
``β = (k_d J + J̇) q̇ + k_p x̃``, the damping bounds of eq. (3) and second-order VFIs (eqs. 6, 7,
12); ``command`` = actuator torques by computed torque, eq. (4): ``τ = n + M u_a``. A moving
target adds its feedforward to β (``−k_d ẋ_d − ẍ_d``) and centres eq. (3)'s box on the joint
motion it asks for; a task with priority levels solves one such QP per level
(:mod:`vfi_drake.control.priorities`).

A step that cannot be solved follows :data:`vfi_drake.control.fallback.TORQUE_STAGES` and ends
in the damping-only acceleration ``q̈ = −k q̇``, through eq. (4) like any other; a non-finite
state commands gravity compensation at the last finite state with status 2.
"""

from __future__ import annotations

import math
import time

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import MultibodyForces

from vfi_drake.constraints.base import BuildContext
from vfi_drake.control.base import ControlStep, VfiControllerBase
from vfi_drake.control.config import ControllerConfig
from vfi_drake.control.diagnostics import STATUS_NONFINITE, VfiDiagnostics, new_diagnostics
from vfi_drake.control.fallback import TORQUE_STAGES, StepQp, run_stages
from vfi_drake.control.step_kernels import take_columns, torque_objective
from vfi_drake.core.vfi import VfiGains


class VfiTorqueController(VfiControllerBase):
    """Eq. (2)–(4) with second-order VFIs; ``command`` = actuator torques (actuator order).
    ``hold_positions``: where the uncontrolled joints are held (default: where the first step
    finds them)."""

    order = 2

    def __init__(self, plant: MultibodyPlant, config: ControllerConfig, controlled_joints: list[str],
                 context: BuildContext | None = None, hold_positions: np.ndarray | None = None) -> None:
        if plant.num_actuators() == 0:
            raise ValueError("plant: the torque controller needs an actuated controller plant")
        super().__init__(plant, config, controlled_joints, context)
        # Actuation u maps to generalized forces by B (nv × nu); for one actuator per joint B is a
        # permutation, so u = Bᵀ τ.
        self._B = plant.MakeActuationMatrix()
        self._hold_q = None if hold_positions is None else np.asarray(hold_positions, float).copy()
        self._held_for = None  # the _hold_q that _held (its held joints' entries) was taken from
        self._forces = MultibodyForces(plant)
        self._one_pass = self._check_inverse_dynamics()

    def _command_size(self) -> int:
        return self._plant.num_actuators()

    def _computed_torque(self, qdd: np.ndarray) -> np.ndarray:
        """Eq. (4), ``τ = n + M q̈`` with ``n = C(q,v)v − τ_g`` (Drake: ``M v̇ + C v = τ_g + τ``),
        at the state of the controller's context. Where gravity is the plant's only force
        element (:meth:`_check_inverse_dynamics`) that is Drake's inverse dynamics with the force
        elements' contribution as applied forces: one pass over the tree and one for gravity
        (~13 µs) instead of the mass matrix, the bias term and gravity (~26 µs)."""
        plant, ctx = self._plant, self._plant_context
        if self._one_pass:
            plant.CalcForceElementsContribution(ctx, self._forces)
            return plant.CalcInverseDynamics(ctx, qdd, self._forces)
        M = plant.CalcMassMatrix(ctx)
        n = plant.CalcBiasTerm(ctx) - plant.CalcGravityGeneralizedForces(ctx)
        return n + M @ qdd

    def _check_inverse_dynamics(self) -> bool:
        """Whether :meth:`_computed_torque`'s one pass is eq. (4): gravity is the plant's only
        force element (a spring or bushing would be compensated too), and at a random state and
        acceleration it gives ``C v − τ_g + M q̈`` to rounding."""
        plant = self._plant
        if plant.num_force_elements() != 1:
            return False
        ctx = plant.CreateDefaultContext()
        rng = np.random.default_rng(4)
        plant.SetPositions(ctx, plant.GetPositions(ctx) + rng.uniform(-0.5, 0.5, plant.num_positions()))
        plant.SetVelocities(ctx, rng.uniform(-1.0, 1.0, plant.num_velocities()))
        qdd = rng.uniform(-1.0, 1.0, plant.num_velocities())
        ref = plant.CalcBiasTerm(ctx) - plant.CalcGravityGeneralizedForces(ctx) + plant.CalcMassMatrix(ctx) @ qdd
        plant.CalcForceElementsContribution(ctx, self._forces)
        got = plant.CalcInverseDynamics(ctx, qdd, self._forces)
        return bool(np.allclose(got, ref, rtol=1e-9, atol=1e-9 * (1.0 + float(np.max(np.abs(ref))))))

    def _hold_acceleration(self, q, v) -> np.ndarray:
        if self._hold_q is None:
            self._hold_q = q.copy()
        unc = self._unc
        if self._held_for is not self._hold_q:
            self._held, self._held_for = self._hold_q[unc], self._hold_q  # the held joints' targets
        # Position and velocity indices coincide for the revolute-only robot the station builds.
        return -self.config.hold_kp * (q[unc] - self._held) - self.config.hold_kd * v[unc]

    def _step(self, t, q, v) -> ControlStep:
        cfg = self.config
        t0 = time.perf_counter()
        ev = self._evaluate(q, v)
        t1 = time.perf_counter()
        cols, unc = self._cols, self._unc
        a_unc = self._hold_acceleration(q, v)
        task = self._task_rows(ev, t, drift=True)
        x_err = task.error
        blocks = self._rows(ev, t, q, v)
        A_full, b, names, measure, limit = self._stack(blocks)
        vc = v[cols]  # the controlled joints' velocities
        if task.target_rate is None:
            # β = (k_d J + J̇) q̇ + k_p x̃ plus the held joints' known acceleration (eq. 2), the rows
            # with that acceleration moved to b, eq. (3)'s box γ = k(±1·g − q̇), g = ‖x̃̇‖
            # (+ g_error_gain·‖x̃‖, see ControllerConfig), and H, f: one compiled loop.
            c = np.ascontiguousarray  # the kernel's compiled layout, whatever a task returns
            J_task, x_rate, beta, A, b, box_lb, box_ub, H, f = torque_objective(
                c(task.jacobian, dtype=float), v, a_unc, cols, unc, c(x_err, dtype=float), c(task.drift, dtype=float),
                c(A_full, dtype=float), c(b, dtype=float), cfg.kd, cfg.kp, cfg.k, cfg.g_error_gain, self._regularizer(), vc)
            lb, ub = (box_lb, box_ub) if self.constrained else (None, None)
        else:
            J_task, x_rate, beta, A, b, lb, ub, H, f = self._moving_target_objective(task, v, a_unc, A_full, b, vc)
        t2 = time.perf_counter()
        hierarchy = self._hierarchy(J_task, beta)
        if hierarchy:
            H, f = hierarchy[0].H, hierarchy[0].f
        if self._lemma1 is None:
            self._lemma1 = self._check_lemma1(blocks)
        diag = new_diagnostics(t, x_err, x_rate, self._lemma1)

        def static_rows_at(gains: VfiGains) -> tuple[np.ndarray, np.ndarray]:
            # The static rows at ``gains``, the moving rows as they were.
            mixed = [blk if blk.moving else fb for blk, fb in zip(blocks, self._rows(ev, t, q, v, gains=gains))]
            A_mixed, b_mixed, *_ = self._stack(mixed)
            return A_mixed[:, cols], b_mixed - A_mixed[:, unc] @ a_unc

        qp = StepQp(H, f, A, b, names, self._moving_mask(blocks), lb, ub, cfg, self._solvers, diag,
                    constrained=self.constrained, qd=vc, static_rows_at=static_rows_at, hierarchy=hierarchy)
        attempt = run_stages(TORQUE_STAGES, qp)
        qdd = np.zeros(self._nv)
        qdd[cols] = attempt.command
        qdd[unc] = a_unc
        command = self._B.T @ self._computed_torque(qdd)  # eq. (4)
        return self._finish(diag, attempt, command, A, b, names, measure, limit, (t0, t1, t2))

    def _moving_target_objective(self, task, v, a_unc, A_full, b, vc):
        """:func:`~vfi_drake.control.step_kernels.torque_objective`'s outputs for a moving target:
        ``−k_d ẋ_d`` (in ``x_rate``) and ``−ẍ_d`` in β, so that ``x̃̈ = −k_d x̃̇ − k_p x̃`` while it
        moves, and eq. (3)'s box about the joint motion it asks for."""
        cfg, cols, unc = self.config, self._cols, self._unc
        x_err, J_full = task.error, task.jacobian
        J_task = take_columns(J_full, cols)
        J_held_acc = take_columns(J_full, unc) @ a_unc  # the held joints' known acceleration, in task space
        x_rate = J_full @ v - task.target_rate
        beta = cfg.kd * x_rate + task.drift + cfg.kp * x_err + J_held_acc - task.target_acceleration
        A = take_columns(A_full, cols)
        b = b - take_columns(A_full, unc) @ a_unc if A_full.shape[0] else b
        lb = ub = None
        if self.constrained:
            # Eq. (3) about the target's damped least-squares joint motion (q̇_ff, q̈_ff), so that
            # it damps the rest and not the tracking. ‖·‖ as sqrt(x·x), without np.linalg.norm's dispatch.
            g = math.sqrt(float(x_rate @ x_rate)) + cfg.g_error_gain * math.sqrt(float(x_err @ x_err))
            qd_ff, qdd_ff = self._feedforward_motion(J_task, task, take_columns(J_full, unc) @ v[unc], J_held_acc)
            lb = qdd_ff + cfg.k * (-g - (vc - qd_ff))
            ub = qdd_ff + cfg.k * (g - (vc - qd_ff))
        H = self._task_hessian(J_task)
        f = 2.0 * J_task.T @ beta
        return J_task, x_rate, beta, A, b, lb, ub, H, f

    def _feedforward_motion(self, J: np.ndarray, task, held_rate: np.ndarray, held_acc: np.ndarray):
        """``q̇_ff = J⁺(ẋ_d − J_h q̇_h)`` and ``q̈_ff = J⁺(ẍ_d − J̇v − J_h q̈_h)`` with the damped
        pseudo-inverse ``J⁺ = Jᵀ(JJᵀ + λ²I)⁻¹`` (controlled columns; ``h``: the held joints)."""
        G = J @ J.T + self.config.damping**2 * np.eye(J.shape[0])
        rhs = np.column_stack([task.target_rate - held_rate, task.target_acceleration - task.drift - held_acc])
        sol = J.T @ np.linalg.solve(G, rhs)
        return sol[:, 0], sol[:, 1]

    def _nonfinite_step(self, t, q, v) -> ControlStep:
        # Gravity compensation at the last finite configuration: a defined, finite command.
        command = np.zeros(self._command_size())
        if self._last_finite_q is not None:
            self._plant.SetPositions(self._plant_context, self._last_finite_q)
            self._plant.SetVelocities(self._plant_context, np.zeros(self._nv))
            command = self._B.T @ (-self._plant.CalcGravityGeneralizedForces(self._plant_context))
        diag = VfiDiagnostics(time=t, status=STATUS_NONFINITE, solver_status="NonFiniteState", fallback=True,
                              command=command, u=np.zeros(len(self._cols)))
        return ControlStep(command, diag)


__all__ = ["VfiTorqueController"]
