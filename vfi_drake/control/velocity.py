"""The velocity-level controller, eq. (1): ``min ‖J q̇ + η x̃‖² + λ²‖q̇‖²`` s.t. first-order VFIs
(eqs. 5, 7, 11, 13, 14); ``command`` = joint velocities (plant velocity order). A moving target
adds its feedforward, ``min ‖J q̇ − ẋ_d + η x̃‖²``; a task with priority levels solves one such
QP per level (:mod:`vfi_drake.control.priorities`).

A step that cannot be solved follows :data:`vfi_drake.control.fallback.VELOCITY_STAGES` and
ends in zero velocity; a non-finite state commands zero velocity with status 2.
"""

from __future__ import annotations

import time

import numpy as np

from vfi_drake.constraints.base import StepState
from vfi_drake.control.base import ControlStep, VfiControllerBase
from vfi_drake.control.diagnostics import STATUS_NONFINITE, VfiDiagnostics, new_diagnostics
from vfi_drake.control.fallback import (CURVATURE_SCREEN_FRACTION, VELOCITY_STAGES, CurvatureRows, CurvatureScreen,
                                        StepQp, run_stages)
from vfi_drake.control.step_kernels import acceleration_box, take_columns, velocity_objective
from vfi_drake.core.screen_kernel import warm_up as warm_up_screen


class VfiVelocityController(VfiControllerBase):
    """Eq. (1) with first-order VFIs; ``command`` = joint velocities (plant velocity order)."""

    order = 1

    def _rebuild(self) -> None:
        super()._rebuild()
        if self._dt > 0.0 and self.config.curvature_at_command and self._batch.bounds_curvature:
            warm_up_screen()  # the screen's kernel compiled (or loaded from numba's cache) here, not in a step

    def _step(self, t, q, v) -> ControlStep:
        cfg = self.config
        t0 = time.perf_counter()
        ev = self._evaluate(q, v)
        t1 = time.perf_counter()
        task = self._task_rows(ev, t, drift=False)
        x_err = task.error
        blocks = self._rows(ev, t, q, v)
        A_full, b, names, measure, limit = self._stack(blocks)
        # Held joints have q̇ = 0, so only the controlled columns remain.
        if task.target_rate is None:
            # J_task, A, H, f of eq. (1) and x̃̇ in one compiled loop.
            arr = np.ascontiguousarray  # the kernel's compiled layout, whatever a task returns
            J_task, x_rate, c, A, H, f = velocity_objective(arr(task.jacobian, dtype=float), v, self._cols,
                                                            arr(x_err, dtype=float), arr(A_full, dtype=float),
                                                            cfg.eta, self._regularizer())
            t2 = time.perf_counter()
        else:
            J_task = take_columns(task.jacobian, self._cols)
            A = take_columns(A_full, self._cols)
            t2 = time.perf_counter()
            H = self._task_hessian(J_task)
            # A moving target: J q̇ = ẋ_d − η x̃, so that x̃̇ = −η x̃ holds while it moves.
            c = cfg.eta * x_err - task.target_rate
            f = 2.0 * J_task.T @ c
            x_rate = task.jacobian @ v - task.target_rate
        hierarchy = self._hierarchy(J_task, c)
        if hierarchy:
            H, f = hierarchy[0].H, hierarchy[0].f
        if self._lemma1 is None:
            self._lemma1 = self._check_lemma1(blocks)
        diag = new_diagnostics(t, x_err, x_rate, self._lemma1)
        lb = ub = None
        vc = v[self._cols]  # the controlled joints' velocities: the box's centre and the solver's guess
        if self.constrained:
            # The servos' speed limit, and an acceleration limit that keeps each command close to
            # the last one — which is also where the discrete-time correction's curvature term is
            # evaluated (vfi.vfi_rhs).
            step = cfg.max_joint_acceleration * self._dt if self._dt > 0.0 else np.inf
            # ub = min(speed, v + step), lb = min(max(−speed, v − step), ub), in one compiled loop.
            lb, ub = acceleration_box(self._speed, vc, float(step))

        def rows_at_command(u1: np.ndarray, h: float) -> CurvatureRows:
            return self._rows_at_command(ev, t, q, blocks, u1, h)

        def curvature_screen(u1: np.ndarray, A_u1: np.ndarray | None) -> CurvatureScreen | None:
            return self._curvature_screen(ev, t, q, blocks, u1, A, A_u1)

        qp = StepQp(H, f, A, b, names, self._moving_mask(blocks), lb, ub, cfg, self._solvers, diag,
                    constrained=self.constrained, speed_limit=self._speed, dt=self._dt,
                    rows_at_command=rows_at_command, curvature_screen=curvature_screen, hierarchy=hierarchy,
                    initial_guess=vc, screen_takes_product=True)
        attempt = run_stages(VELOCITY_STAGES, qp)
        command = np.zeros(self._nv)
        command[self._cols] = attempt.command
        return self._finish(diag, attempt, command, A, b, names, measure, limit, (t0, t1, t2))

    def _rows_at_command(self, ev, t, q, blocks, u1, h) -> CurvatureRows:
        """The rows :func:`~vfi_drake.control.fallback.curvature_at_command` needs: at ``q``
        with velocity ``u₁`` and no correction, and at ``q + h·u₁`` (Jacobians only), the rows
        of constraints that query SceneGraph kept from the first pass."""
        cmd = np.zeros(self._nv)
        cmd[self._cols] = u1
        _, b0, names0, _, _ = self._stack(self._rows(ev, t, q, cmd, dt=0.0, reuse=blocks))
        plant, ctx = self._plant, self._plant_context
        plant.SetPositions(ctx, q + h * cmd)
        plant.SetVelocities(ctx, cmd)
        ev_h = self._batch.evaluate(ctx, bias=False)
        A_h, _, names_h, _, _ = self._stack(self._rows(ev_h, t, q + h * cmd, cmd, dt=0.0, reuse=blocks))
        return CurvatureRows(b0, names0, A_h[:, self._cols], names_h)

    def _curvature_screen(self, ev, t, q, blocks, u1, A, A_u1=None) -> CurvatureScreen | None:
        """The curvature of the rows along ``u₁`` for the re-check's screen (no second
        kinematics pass). When every row is a plain VFI row of one pair and the batch bounds
        curvatures (``DistanceBatch.curvature_bounds``), every row's exact value
        (``DistanceBatch.curvature_at``, plain floats) where the bias accelerations come from the
        joints' twists (``FrameKinematics.bias_from_twists``: cheaper than the bounds), else only
        the rows the bound cannot clear, the others ``s = 0``
        (:func:`~vfi_drake.control.fallback.screen_needs_exact`: the same verdict); otherwise every
        row's, from the batch's ``vᵀ∇²D v`` per pair (``RowStack.curvature_terms``). Rows of
        moving obstacles take their Jacobians from the kinematics cache instead: with any of them
        there is no screen (``None``). ``A_u1``: ``A @ u1`` if the caller has it (the solve's
        check's product), else computed here."""
        for blk in blocks:  # (a plain loop: cheaper than any() over a generator)
            if blk.moving:
                return None
        cmd = np.zeros(self._nv)
        cmd[self._cols] = u1
        step = StepState(t, q, cmd, self.order, self.config.vfi, self._batch.kinematics, 0.0)
        terms = self._row_stack.screen_terms(ev, step, blocks) if self._batch.bounds_curvature else None
        if terms is None:
            batch = self._batch
            mixed = (self._row_stack.scene_screen_terms(ev, step, blocks)
                     if batch.num_pairs and batch.kinematics.bias_from_twists else None)
            if mixed is not None:
                # Plain rows and SceneGraph rows (s = 0): the plain rows' pairs' curvature only.
                pairs, sign, rows, b0 = mixed
                s = np.zeros(len(b0))
                if len(sign):
                    np.multiply(sign, batch.curvature_at(self._plant_context, cmd, pairs), out=s[rows])  # a view
                return CurvatureScreen(s, b0)
            # Every pair's curvature: in plain floats where the bias comes from the joints' twists
            # (curvature_at, no Drake call), else from the batch's vectorised kernels.
            if batch.num_pairs and batch.kinematics.bias_from_twists:
                kappa = batch.curvature_at(self._plant_context, cmd, range(batch.num_pairs))
            else:
                kappa = batch.curvature_along(self._plant_context, cmd)
            s, b0 = self._row_stack.curvature_terms(ev, kappa, cmd, step, blocks)
            return CurvatureScreen(s, b0)
        pairs, sign, b0 = terms
        if A_u1 is None:
            A_u1 = A @ u1
        if self._batch.kinematics.bias_from_twists:
            # Every row's exact curvature costs less than its bound here (no Drake call).
            return CurvatureScreen(sign * self._batch.curvature_at(self._plant_context, cmd, pairs), b0, A_u1)
        # Only the rows a bound on their curvature cannot clear get the exact value (the
        # others' s = 0 gives the same verdict, screen_needs_exact); usually a few of them.
        # screen_needs_exact on curvature_bounds, in one compiled loop.
        # (np.add.reduce: what ndarray.sum calls; nonzero()[0]: flatnonzero of a 1-D array.)
        need = self._batch.screen_need(float(np.add.reduce(np.abs(u1))), pairs, A_u1, b0, self._dt,
                                       self.config.qp.tolerance, CURVATURE_SCREEN_FRACTION).nonzero()[0]
        s = np.zeros(len(b0))
        if len(need):
            s[need] = sign[need] * np.array(self._batch.curvature_at(self._plant_context, cmd, pairs[need]))
        return CurvatureScreen(s, b0, A_u1)

    def _nonfinite_step(self, t, q, v) -> ControlStep:
        diag = VfiDiagnostics(time=t, status=STATUS_NONFINITE, solver_status="NonFiniteState", fallback=True,
                              command=np.zeros(self._nv), u=np.zeros(len(self._cols)))
        return ControlStep(np.zeros(self._nv), diag)


__all__ = ["VfiVelocityController"]
