"""``kind: posture`` — joint targets: ``x̃ = q_j − q_d`` for the named 1-DOF joints (one row
each), ``J`` the rows of the identity at their velocity indices, ``J̇v = 0`` (``q̇ = v`` for
1-DOF joints). Target vector: the positions, in ``positions`` order."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.control.tasks.base import Target, Task, TaskEvaluation, TaskInput, check_weights
from vfi_drake.core.config import ConfigError, require, require_finite


class PostureTask(Task):
    """Rows ``q_j − q_d`` of the joints at position indices ``q_index``, velocity indices ``v_index``."""

    def __init__(self, plant: MultibodyPlant, joints: list[str], target: Target, weights) -> None:
        super().__init__("posture", len(joints), target, weights)
        q_index, v_index = [], []
        for name in joints:
            if not plant.HasJointNamed(name):
                known = [plant.get_joint(j).name() for j in plant.GetJointIndices() if plant.get_joint(j).num_velocities()]
                raise ConfigError(f"task.positions: joint {name!r} does not exist (known: {known})")
            joint = plant.GetJointByName(name)
            require(joint.num_positions() == 1 and joint.num_velocities() == 1, "task.positions", name,
                    "must name 1-DOF joints")
            q_index.append(joint.position_start())
            v_index.append(joint.velocity_start())
        self.q_index, self.v_index = np.array(q_index), np.array(v_index)
        self._J = np.zeros((len(joints), plant.num_velocities()))
        self._J[np.arange(len(joints)), self.v_index] = 1.0

    def unweighted(self, data: TaskInput) -> TaskEvaluation:
        target = self.target.at(data.t)
        q = data.plant.GetPositions(data.context)[self.q_index]
        ev = TaskEvaluation(q - target.x, self._J.copy(), np.zeros(self.size) if data.drift else None)
        if target.moving:
            ev.target_rate, ev.target_acceleration = target.rate, target.acceleration
        return ev


@dataclass
class PostureTaskConfig:
    """Hold each joint of ``positions`` (joint name → rad) at its value; ``weight`` scales every row."""

    kind: Literal["posture"] = "posture"
    positions: dict[str, float] = field(default_factory=dict)
    weight: float = 1.0

    def __post_init__(self) -> None:
        require(len(self.positions) > 0, "positions", self.positions, "must name at least one joint")
        for name, value in self.positions.items():
            require_finite(f"positions.{name}", value)
        check_weights("weight", self.weight, 1)

    def build(self, plant: MultibodyPlant) -> PostureTask:
        joints = list(self.positions)
        return PostureTask(plant, joints, Target("posture", [self.positions[j] for j in joints]),
                           [self.weight] * len(joints))


__all__ = ["PostureTask", "PostureTaskConfig"]
