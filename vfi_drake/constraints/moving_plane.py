"""``kind: moving_plane`` — a robot point kept on the normal side of a world plane whose origin
follows a trajectory (the plane translates; its normal is fixed; see
:mod:`vfi_drake.constraints.moving` for the obstacle terms).

``D = nᵀ(p − o)``, ``J_D = nᵀ J_p``, ``ζ = −nᵀ ȯ``, ``bias = nᵀ a_p``, ``ζ̇ = −nᵀ ö``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
from pydrake.geometry import Box
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.constraints.base import BuildContext, Drawing, world_point
from vfi_drake.constraints.moving import MovingObstacleConstraint
from vfi_drake.constraints.plane import PATCH_SIZE, PLANE_RGBA, z_to
from vfi_drake.core.config import require, require_nonnegative
from vfi_drake.core.primitive_configs import PointConfig, finite_vec3
from vfi_drake.core.primitives import Point
from vfi_drake.core.trajectories import LinearTrajectoryConfig, TrajectoryConfig, Vec3


@dataclass
class MovingPlaneConstraintConfig:
    """Keep robot ``point`` ``d_safe`` on the ``normal`` side of a world plane whose origin
    follows ``trajectory`` (the plane translates; its normal is fixed)."""

    kind: Literal["moving_plane"] = "moving_plane"
    name: str = "moving_plane"
    point: PointConfig = field(default_factory=lambda: PointConfig("l_hand"))
    normal: Vec3 = (0.0, 0.0, 1.0)
    d_safe: float = 0.01
    trajectory: TrajectoryConfig = field(default_factory=LinearTrajectoryConfig)
    obstacle_velocity: bool = True

    def __post_init__(self) -> None:
        self.normal = finite_vec3("normal", self.normal)
        require(float(np.linalg.norm(self.normal)) > 1e-9, "normal", self.normal, "must not be zero-length")
        require_nonnegative("d_safe", self.d_safe)

    def build(self, plant: MultibodyPlant, context: BuildContext | None = None) -> MovingPlaneConstraint:
        return MovingPlaneConstraint(self, self.point.resolve(plant, f"{self.name}.point"), plant)


class MovingPlaneConstraint(MovingObstacleConstraint):
    """Point vs translating plane VFI with the obstacle terms ζ, ζ̇ (module docstring)."""

    kind: ClassVar[str] = "moving_plane"

    def __init__(self, config: MovingPlaneConstraintConfig, point: Point, plant: MultibodyPlant) -> None:
        super().__init__(config, point, plant, config.d_safe, config.d_safe)
        self.normal = np.asarray(config.normal) / np.linalg.norm(config.normal)

    def rows(self, data, step):
        p, J_p, a_p = step.kinematics.state(self.point)
        o, o_dot, o_ddot = self.obstacle_state(step.t)
        n = self.normal
        D = float(n @ (p - o))
        return self.moving_rows(step, D, n @ J_p, float(n @ a_p), float(-n @ o_dot), float(-n @ o_ddot), D)

    def margin(self, plant, context) -> np.ndarray:
        o = self.config.trajectory.position(context.get_time())
        return np.array([float(self.normal @ (world_point(plant, context, self.point) - o)) - self.config.d_safe])

    def drawings(self, plant, context) -> list[Drawing]:
        return [Drawing("", Box(PATCH_SIZE, PATCH_SIZE, 0.001), PLANE_RGBA, plant.world_frame(),
                        RigidTransform(z_to(self.normal)), trajectory=self.config.trajectory)]


__all__ = ["MovingPlaneConstraintConfig", "MovingPlaneConstraint"]
