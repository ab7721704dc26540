"""The pose of a robot frame measured in another frame, the rows the ``pose``, ``orientation`` and
``relative_pose`` kinds share.

A point ``Bp`` of frame B (``p_B`` in B) and B's orientation, measured in frame A (the world for
``pose``) and expressed in A: position rows ``x̃_p = p_ABp − p_d`` and orientation rows
``x̃_R = log(R_dᵀ R_AB)`` (:mod:`vfi_drake.control.tasks.so3`; the rotation vector of the error,
in the target's axes, so per-axis weights act on the target's axes: weights ``(1, 1, 0)`` leave
the rotation about the target's z free and still drive ``R_AB`` to a pure z-rotation of
``R_d``). With ``[ω; v] = J v`` B's spatial velocity in A (Drake, ``kV``), ``A_b`` its bias
acceleration, ``M = J_l⁻¹(x̃_R) R_dᵀ`` and the target turning at ``ω_d``, ``α_d``:

- position: ``J_p = J_v``, ``J̇v = a_b``, ``ẋ_d = ṗ_d``, ``ẍ_d = p̈_d``;
- orientation: ``J_R = M J_ω``, ``x̃̇_R = M(ω − ω_d)``,
  ``J̇v = Ṁ_l R_dᵀ ω − M(ω_d × ω) + M α_b``, ``ẋ_d = M ω_d``, ``ẍ_d = Ṁ_l R_dᵀ ω_d + M α_d``
  (``Ṁ_l = d/dt J_l⁻¹`` along ``x̃̇_R``; ``R_d`` turns as ``Ṙ_d = [ω_d]× R_d``).

The target vector is ``[xyz, rpy]`` (position rows first) or the part a kind uses; its rates are
the rates of those numbers, turned into ``ω_d``, ``α_d`` by
:func:`~vfi_drake.control.tasks.so3.rpy_angular_motion`.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from vfi_drake.control.tasks.base import Target, Task, TaskEvaluation, TaskInput
from vfi_drake.control.tasks.so3 import (left_jacobian_inverse, left_jacobian_inverse_rate, log_so3,
                                         rpy_angular_motion, rpy_matrix)
from vfi_drake.core.primitive_configs import find_frame


class FramePoseTask(Task):
    """Position and/or orientation rows of frame ``frame`` (point ``p_B``) measured in
    ``measured_in`` (module docstring). The target vector is ``[xyz, rpy]`` when both row sets
    are used, else ``xyz`` or ``rpy``."""

    def __init__(self, kind: str, plant: MultibodyPlant, frame: str, measured_in: str, p_B, target: Target,
                 position: bool, orientation: bool, weights=None, field_name: str = "task") -> None:
        size = 3 * (int(position) + int(orientation))
        super().__init__(kind, size, target, weights)
        if target.size != size:
            raise ValueError(f"{kind} task: {target.size} target entries for {size} rows")
        self._frame_B = find_frame(plant, frame, f"{field_name}.frame")
        self._frame_A = find_frame(plant, measured_in, f"{field_name}.relative_to")
        self._p_B = np.asarray(p_B, dtype=float)
        self._position, self._orientation = position, orientation
        self._nv = plant.num_velocities()

    def unweighted(self, data: TaskInput) -> TaskEvaluation:
        plant, ctx = data.plant, data.context
        B, A = self._frame_B, self._frame_A
        target = self.target.at(data.t)
        J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, B, self._p_B, A, A)
        bias = plant.CalcBiasSpatialAcceleration(ctx, JacobianWrtVariable.kV, B, self._p_B, A, A) if data.drift else None
        X_AB = plant.CalcRelativeTransform(ctx, A, B)
        parts = []
        offset = 0
        if self._position:
            sl = slice(0, 3)
            p = X_AB.translation() + X_AB.rotation().matrix() @ self._p_B
            ev = TaskEvaluation(p - target.x[sl], J[3:], None if bias is None else bias.translational())
            if target.moving:
                ev.target_rate, ev.target_acceleration = target.rate[sl], target.acceleration[sl]
            parts.append(ev)
            offset = 3
        if self._orientation:
            sl = slice(offset, offset + 3)
            parts.append(self._orientation_rows(X_AB.rotation().matrix(), J[:3], bias, data, target, sl))
        return TaskEvaluation.stack(parts, self._nv)

    @staticmethod
    def _orientation_rows(R: np.ndarray, J_w: np.ndarray, bias, data: TaskInput, target, sl: slice) -> TaskEvaluation:
        R_d = rpy_matrix(target.x[sl])
        e = log_so3(R_d.T @ R)
        M = left_jacobian_inverse(e) @ R_d.T
        ev = TaskEvaluation(e, M @ J_w)
        if not (target.moving or bias is not None):
            return ev
        w = J_w @ data.plant.GetVelocities(data.context)
        if target.moving:
            w_d, a_d = rpy_angular_motion(target.x[sl], target.rate[sl], target.acceleration[sl])
        else:
            w_d = a_d = np.zeros(3)
        dA = left_jacobian_inverse_rate(e, M @ (w - w_d))
        if bias is not None:
            ev.drift = dA @ (R_d.T @ w) - M @ np.cross(w_d, w) + M @ bias.rotational()
        if target.moving:
            ev.target_rate = M @ w_d
            ev.target_acceleration = dA @ (R_d.T @ w_d) + M @ a_d
        return ev


def pose_target(label: str, xyz, rpy, trajectory, orientation_trajectory) -> Target:
    """The ``[xyz, rpy]`` target of a pose task, its parts driven by the trajectories if given."""
    motions = [(start, traj) for start, traj in ((0, trajectory), (3, orientation_trajectory)) if traj is not None]
    x0 = [*(xyz if trajectory is None else trajectory.position(0.0)),
          *(rpy if orientation_trajectory is None else orientation_trajectory.position(0.0))]
    return Target(label, x0, motions)


__all__ = ["FramePoseTask", "pose_target"]
