"""Several tasks stacked into one (``kind: multi``), e.g. one per hand for whole-body control.

The controllers take one task (eqs. 1–2: ``min ‖J u + η x̃‖² + λ²‖u‖²``); stacking the subtasks'
rows ``x̃ = [x̃₁; x̃₂; …]``, ``J = [J₁; J₂; …]`` makes that one least-squares objective over all
of them with equal weights, without touching the controllers: a :class:`~vfi_drake.control.tasks.Task`
is just a list of primitive pairs and their desired values.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.control.tasks import PointPositionTaskConfig, PointToPlaneTaskConfig, Task
from vfi_drake.core.config import require


@dataclass
class MultiTaskConfig:
    """Stack ``tasks`` (``point_to_plane`` / ``point_position`` configs) into one task."""

    kind: Literal["multi"] = "multi"
    tasks: list[PointToPlaneTaskConfig | PointPositionTaskConfig] = field(default_factory=list)

    def __post_init__(self) -> None:
        require(len(self.tasks) > 0, "tasks", self.tasks, "must hold at least one task")

    def build(self, plant: MultibodyPlant):
        built = [t.build(plant) for t in self.tasks]
        pairs = [p for t in built for p in t.pairs()]
        x_d = np.concatenate([t.x_d for t in built])
        task = Task("multi", pairs, x_d)
        #: Row slices of each subtask in the stacked error, in ``tasks`` order.
        task.slices = []
        start = 0
        for t in built:
            task.slices.append(slice(start, start + t.size))
            start += t.size
        return task


__all__ = ["MultiTaskConfig"]
