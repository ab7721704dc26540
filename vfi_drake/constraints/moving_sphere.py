"""``kind: moving_sphere`` — a robot point kept away from a sphere whose centre follows a
trajectory (see :mod:`vfi_drake.constraints.moving` for the obstacle terms).

Sphere of ``radius`` around ``c(t)`` vs a robot point ``p`` (with ``point_radius``):
``D = ‖p − c‖²``, ``D_safe = (radius + point_radius + d_safe)²``, ``J_D = 2(p − c)ᵀ J_p``,
``ζ = −2(p − c)ᵀ ċ``, ``bias = 2(p − c)ᵀ a_p + 2‖ṗ‖²`` and
``ζ̇ = −2(p − c)ᵀ c̈ + 2‖ċ‖² − 4 ṗᵀ ċ`` (so that ``D̈ = 2(p − c)ᵀ(p̈ − c̈) + 2‖ṗ − ċ‖²``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
from pydrake.geometry import Sphere
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.constraints.base import BuildContext, Drawing, world_point
from vfi_drake.constraints.moving import MovingObstacleConstraint
from vfi_drake.constraints.sphere import OBSTACLE_RGBA
from vfi_drake.core.config import require_nonnegative
from vfi_drake.core.primitive_configs import PointConfig
from vfi_drake.core.primitives import Point
from vfi_drake.core.trajectories import LinearTrajectoryConfig, TrajectoryConfig


@dataclass
class MovingSphereConstraintConfig:
    """Keep robot ``point`` (radius ``point_radius``) ``d_safe`` away from a sphere of ``radius``
    whose centre follows ``trajectory``; ``obstacle_velocity: false`` drops ``ζ``, ``ζ̇``."""

    kind: Literal["moving_sphere"] = "moving_sphere"
    name: str = "moving_sphere"
    point: PointConfig = field(default_factory=lambda: PointConfig("l_hand"))
    point_radius: float = 0.0
    radius: float = 0.05
    d_safe: float = 0.01
    trajectory: TrajectoryConfig = field(default_factory=LinearTrajectoryConfig)
    obstacle_velocity: bool = True

    def __post_init__(self) -> None:
        require_nonnegative("point_radius", self.point_radius)
        require_nonnegative("radius", self.radius)
        require_nonnegative("d_safe", self.d_safe)

    def build(self, plant: MultibodyPlant, context: BuildContext | None = None) -> MovingSphereConstraint:
        return MovingSphereConstraint(self, self.point.resolve(plant, f"{self.name}.point"), plant)


class MovingSphereConstraint(MovingObstacleConstraint):
    """Squared point–moving-sphere VFI with the obstacle terms ζ, ζ̇ (module docstring)."""

    kind: ClassVar[str] = "moving_sphere"

    def __init__(self, config: MovingSphereConstraintConfig, point: Point, plant: MultibodyPlant) -> None:
        self.radius_sum = config.radius + config.point_radius
        self._safe = self.radius_sum + config.d_safe
        super().__init__(config, point, plant, self._safe**2, config.d_safe)

    def rows(self, data, step):
        p, J_p, a_p = step.kinematics.state(self.point)
        c, c_dot, c_ddot = self.obstacle_state(step.t)
        r = p - c
        p_dot = J_p @ step.v
        D = float(r @ r)
        J = 2.0 * r @ J_p
        zeta = float(-2.0 * r @ c_dot)
        bias = float(2.0 * r @ a_p + 2.0 * p_dot @ p_dot)
        zeta_dot = float(-2.0 * r @ c_ddot + 2.0 * c_dot @ c_dot - 4.0 * p_dot @ c_dot)
        return self.moving_rows(step, D, J, bias, zeta, zeta_dot, math.sqrt(D) - self.radius_sum)

    def margin(self, plant, context) -> np.ndarray:
        c = self.config.trajectory.position(context.get_time())
        return np.array([float(np.linalg.norm(world_point(plant, context, self.point) - c)) - self._safe])

    def drawings(self, plant, context) -> list[Drawing]:
        return [Drawing("", Sphere(self.config.radius), OBSTACLE_RGBA, plant.world_frame(),
                        trajectory=self.config.trajectory)]


__all__ = ["MovingSphereConstraintConfig", "MovingSphereConstraint"]
