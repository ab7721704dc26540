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
        # Planes through the origin: the error e_iᵀp − target_i is then the same number as
        # e_iᵀ(p − target), and the target can move without new pairs.
        pairs = [("point_to_plane", point, Plane(plant.world_frame(), e, (0.0, 0.0, 0.0))) for e in np.eye(3)]
        return Task("point_position", pairs, np.asarray(self.target, float))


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

    def set_target(self, x_d) -> None:
        """Move the desired value ``x_d`` (one entry per task row: a distance for
        ``point_to_plane``, a world position for ``point_position``, the subtasks' stacked for
        ``multi``); takes effect at the next step."""
        x_d = np.asarray(x_d, dtype=float).reshape(-1)
        if x_d.shape != self.x_d.shape or not np.all(np.isfinite(x_d)):
            raise ValueError(f"task target = {x_d.tolist()!r}: needs {self.x_d.size} finite numbers ({self.kind})")
        self.x_d = x_d


__all__ = ["PointToPlaneTaskConfig", "PointPositionTaskConfig", "Task"]
