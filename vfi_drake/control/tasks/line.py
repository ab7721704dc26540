"""``kind: line`` — a frame's axis aligned with a line direction, the paper's own primitive as a
task: the line-to-line-angle distance of eq. (9), ``x̃ = f = ‖l_z − l_d‖² = 2 − 2cos φ``
(1 row), with ``l_z = R_WF a`` the frame's axis ``a`` and ``l_d`` the target direction (unit,
world), and eq. (10)'s Jacobian ``J = 2(l_z − l_d)ᵀ J_lz``, ``J_lz = −[l_z]× J_ω``. Driving
``f`` to 0 aligns the axis with the line (``ḟ = −η f`` at the velocity level); the line's
position is left free.

Drift ``J̇v = 2(l̇_z − l̇_d)ᵀ l̇_z + 2(l_z − l_d)ᵀ a_lz`` (``a_lz = α_b × l_z + ω × (ω × l_z)``);
for a target direction ``d(t)`` (the target vector, normalised to ``l_d = d/‖d‖``):
``ẋ_d = 2(l_z − l_d)ᵀ l̇_d``, ``ẍ_d = 2(l̇_z − l̇_d)ᵀ l̇_d + 2(l_z − l_d)ᵀ l̈_d``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from vfi_drake.control.tasks.base import Target, Task, TaskEvaluation, TaskInput, check_weights
from vfi_drake.core.config import require
from vfi_drake.core.primitive_configs import find_frame, finite_vec3
from vfi_drake.core.trajectories import TrajectoryConfig, Vec3


def unit_motion(d: np.ndarray, d_dot: np.ndarray, d_ddot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``l = d/‖d‖`` and its first two time derivatives."""
    n = float(np.linalg.norm(d))
    if n < 1e-9:
        raise ValueError(f"line task: target direction {d.tolist()} is (nearly) zero")
    l = d / n
    P = np.eye(3) - np.outer(l, l)
    l_dot = P @ d_dot / n
    n_dot = float(l @ d_dot)
    P_dot = -(np.outer(l_dot, l) + np.outer(l, l_dot))
    l_ddot = (P_dot @ d_dot + P @ d_ddot) / n - P @ d_dot * n_dot / n**2
    return l, l_dot, l_ddot


class LineTask(Task):
    """Eq. (9)'s ``f`` between the axis ``axis`` of ``frame`` and the target direction."""

    def __init__(self, plant: MultibodyPlant, frame: str, axis, target: Target, weight: float) -> None:
        super().__init__("line", 1, target, [weight])
        self._frame = find_frame(plant, frame, "task.frame")
        self._axis = np.asarray(axis, float) / float(np.linalg.norm(axis))

    def unweighted(self, data: TaskInput) -> TaskEvaluation:
        plant, ctx, W = data.plant, data.context, data.plant.world_frame()
        F = self._frame
        target = self.target.at(data.t)
        l_d, l_d_dot, l_d_ddot = unit_motion(target.x, target.rate, target.acceleration)
        l_z = plant.CalcRelativeTransform(ctx, W, F).rotation().matrix() @ self._axis
        J_w = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, F, np.zeros(3), W, W)[:3]
        J_lz = np.cross(J_w.T, l_z).T  # −[l_z]× J_ω = J_ω × l_z, column by column
        r = l_z - l_d
        ev = TaskEvaluation(np.array([r @ r]), (2.0 * r @ J_lz)[None, :])
        if data.drift or target.moving:
            w = J_w @ plant.GetVelocities(ctx)
            l_z_dot = np.cross(w, l_z)
            r_dot = l_z_dot - l_d_dot
            if data.drift:
                alpha = plant.CalcBiasSpatialAcceleration(ctx, JacobianWrtVariable.kV, F, np.zeros(3), W, W).rotational()
                a_lz = np.cross(alpha, l_z) + np.cross(w, np.cross(w, l_z))
                ev.drift = np.array([2.0 * r_dot @ l_z_dot + 2.0 * r @ a_lz])
            if target.moving:
                ev.target_rate = np.array([2.0 * r @ l_d_dot])
                ev.target_acceleration = np.array([2.0 * r_dot @ l_d_dot + 2.0 * r @ l_d_ddot])
        return ev


@dataclass
class LineTaskConfig:
    """Align the axis ``axis`` (in ``frame``) with the world direction ``direction``, or one that
    follows ``trajectory`` (of the direction vector); target vector ``direction``."""

    kind: Literal["line"] = "line"
    frame: str = "l_cup"
    axis: Vec3 = (0.0, 0.0, 1.0)
    direction: Vec3 = (0.0, 0.0, 1.0)
    trajectory: TrajectoryConfig | None = None
    weight: float = 1.0

    def __post_init__(self) -> None:
        self.axis, self.direction = finite_vec3("axis", self.axis), finite_vec3("direction", self.direction)
        require(float(np.linalg.norm(self.axis)) > 1e-9, "axis", self.axis, "must not be zero-length")
        require(float(np.linalg.norm(self.direction)) > 1e-9, "direction", self.direction, "must not be zero-length")
        check_weights("weight", self.weight, 1)

    def build(self, plant: MultibodyPlant) -> LineTask:
        motions = [] if self.trajectory is None else [(0, self.trajectory)]
        x0 = self.direction if self.trajectory is None else self.trajectory.position(0.0)
        return LineTask(plant, self.frame, self.axis, Target("line", x0, motions), self.weight)


__all__ = ["LineTask", "LineTaskConfig", "unit_motion"]
