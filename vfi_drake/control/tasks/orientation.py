"""``kind: orientation`` — the orientation of a robot frame in the world alone:
``x̃ = log(R_dᵀ R)`` (3 rows, the target's axes, :mod:`vfi_drake.control.tasks.frames`), with
per-axis weights; e.g. ``weights: [1, 1, 0]`` with ``rpy: [0, 0, 0]`` keeps the frame's z-axis
vertical and leaves its rotation about it free ("keep the cup level"). Target vector ``rpy``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.control.tasks.base import Target, check_weights
from vfi_drake.control.tasks.frames import FramePoseTask
from vfi_drake.core.primitive_configs import finite_vec3
from vfi_drake.core.trajectories import TrajectoryConfig, Vec3


@dataclass
class OrientationTaskConfig:
    """Turn ``frame`` to the world orientation ``rpy`` (rad, Drake's roll-pitch-yaw), or along
    ``trajectory`` (of the three angles); ``weights`` per axis of the target."""

    kind: Literal["orientation"] = "orientation"
    frame: str = "l_hand"
    rpy: Vec3 = (0.0, 0.0, 0.0)
    weights: Vec3 = (1.0, 1.0, 1.0)
    trajectory: TrajectoryConfig | None = None

    def __post_init__(self) -> None:
        self.rpy = finite_vec3("rpy", self.rpy)
        self.weights = check_weights("weights", self.weights, 3)

    def build(self, plant: MultibodyPlant) -> FramePoseTask:
        motions = [] if self.trajectory is None else [(0, self.trajectory)]
        x0 = self.rpy if self.trajectory is None else self.trajectory.position(0.0)
        return FramePoseTask("orientation", plant, self.frame, "world", (0.0, 0.0, 0.0),
                             Target("orientation", x0, motions), False, True, self.weights)


__all__ = ["OrientationTaskConfig"]
