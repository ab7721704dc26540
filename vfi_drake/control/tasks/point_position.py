"""``kind: point_position`` — ``x̃ = p − p_d`` (3 rows): a point of the robot to a world position,
written as three point–plane distances to the world planes through the origin with normals
e_x, e_y, e_z, so that the rows come from the controller's batch and the target can move
without new pairs (``e_iᵀp − p_d,i`` is the same number as ``e_iᵀ(p − p_d)``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.control.tasks.base import PairTask, Target, check_weights
from vfi_drake.core.primitive_configs import PointConfig, finite_vec3
from vfi_drake.core.primitives import Plane
from vfi_drake.core.trajectories import TrajectoryConfig


@dataclass
class PointPositionTaskConfig:
    """Drive ``point`` to the world position ``target`` (m), or along ``trajectory`` (then
    ``target`` is unused); ``weights`` per world axis; target vector ``target``."""

    kind: Literal["point_position"] = "point_position"
    point: PointConfig = field(default_factory=lambda: PointConfig("l_hand"))
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)
    trajectory: TrajectoryConfig | None = None
    weights: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def __post_init__(self) -> None:
        self.target = finite_vec3("target", self.target)
        self.weights = check_weights("weights", self.weights, 3)

    def build(self, plant: MultibodyPlant) -> PairTask:
        point = self.point.resolve(plant, "task.point")
        pairs = [("point_to_plane", point, Plane(plant.world_frame(), e, (0.0, 0.0, 0.0))) for e in np.eye(3)]
        motions = [] if self.trajectory is None else [(0, self.trajectory)]
        x0 = self.target if self.trajectory is None else self.trajectory.position(0.0)
        return PairTask("point_position", pairs, Target("point_position", x0, motions), self.weights)


__all__ = ["PointPositionTaskConfig"]
