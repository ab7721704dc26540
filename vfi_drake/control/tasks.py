"""Tasks for the QP controllers: a task error ``x̃``, its Jacobian ``J`` and drift ``J̇ v``.

Tasks are expressed as primitive pairs so that the controller evaluates them in the same batched
kinematics pass as the constraints:

- ``point_to_plane`` — the paper's task (Sec. VI-B): ``x̃ = nᵀ(p − o) − target_distance``, the
  signed distance between the hand and the table, ``J`` its point–plane Jacobian.
- ``point_position`` — ``x̃ = p − p_d`` (3 rows), written as three point–plane distances to the
  world planes through ``p_d`` with normals e_x, e_y, e_z.

Several of them stack into one with ``kind: multi`` (:mod:`vfi_drake.control.multi_task`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.core.config import require_finite
from vfi_drake.core.primitive_configs import PlaneConfig, PointConfig
from vfi_drake.core.primitives import Plane


@dataclass
class PointToPlaneTaskConfig:
    """Drive the signed distance of ``point`` to ``plane`` to ``target_distance`` (Sec. VI-B)."""

    kind: Literal["point_to_plane"] = "point_to_plane"
    point: PointConfig = field(default_factory=lambda: PointConfig("l_hand"))
    plane: PlaneConfig = field(default_factory=PlaneConfig)
    target_distance: float = 0.0

    def __post_init__(self) -> None:
        require_finite("target_distance", self.target_distance)

    def build(self, plant: MultibodyPlant) -> "Task":
        pair = ("point_to_plane", self.point.resolve(plant, "task.point"), self.plane.resolve(plant, "task.plane"))
        return Task("point_to_plane", [pair], np.array([self.target_distance]))


@dataclass
class PointPositionTaskConfig:
    """Drive ``point`` to the world position ``target`` (metres)."""

    kind: Literal["point_position"] = "point_position"
    point: PointConfig = field(default_factory=lambda: PointConfig("l_hand"))
    target: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        for i, x in enumerate(self.target):
            require_finite(f"target[{i}]", x)

    def build(self, plant: MultibodyPlant) -> "Task":
        point = self.point.resolve(plant, "task.point")
        pairs = [("point_to_plane", point, Plane(plant.world_frame(), e, self.target)) for e in np.eye(3)]
        return Task("point_position", pairs, np.zeros(3))


class Task:
    """A task as m primitive pairs: ``x = values``, ``x̃ = x − x_d``, ``J``, ``J̇ v = biases``."""

    def __init__(self, kind: str, pairs: list, x_d: np.ndarray) -> None:
        self.kind = kind
        self._pairs = pairs
        self.x_d = np.asarray(x_d, dtype=float)

    def pairs(self) -> list:
        return self._pairs

    @property
    def size(self) -> int:
        return len(self._pairs)

    def error(self, values: np.ndarray) -> np.ndarray:
        return np.asarray(values) - self.x_d


__all__ = ["PointToPlaneTaskConfig", "PointPositionTaskConfig", "Task"]
