"""``kind: point_to_plane`` — the paper's task (Sec. VI-B): ``x̃ = nᵀ(p − o) − target_distance``,
the signed distance of a point to a plane (the cup's base to the table top) minus its target,
``J`` its point–plane Jacobian and ``J̇v`` its bias, from the controller's batch."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.control.tasks.base import PairTask, Target, check_weights
from vfi_drake.core.config import require_finite
from vfi_drake.core.primitive_configs import PlaneConfig, PointConfig


@dataclass
class PointToPlaneTaskConfig:
    """Drive the signed distance of ``point`` to ``plane`` to ``target_distance`` (m); target
    vector ``[target_distance]``."""

    kind: Literal["point_to_plane"] = "point_to_plane"
    point: PointConfig = field(default_factory=lambda: PointConfig("l_hand"))
    plane: PlaneConfig = field(default_factory=PlaneConfig)
    target_distance: float = 0.0
    weight: float = 1.0

    def __post_init__(self) -> None:
        require_finite("target_distance", self.target_distance)
        check_weights("weight", self.weight, 1)

    def build(self, plant: MultibodyPlant) -> PairTask:
        pair = ("point_to_plane", self.point.resolve(plant, "task.point"), self.plane.resolve(plant, "task.plane"))
        return PairTask("point_to_plane", [pair], Target("point_to_plane", [self.target_distance]), [self.weight])


__all__ = ["PointToPlaneTaskConfig"]
