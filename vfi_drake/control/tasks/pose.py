"""``kind: pose`` — position and orientation of a robot frame in the world: ``x̃ = [p − p_d;
log(R_dᵀ R)]`` (6 rows, :mod:`vfi_drake.control.tasks.frames`), with per-axis weights (world axes
for the position, the target's axes for the orientation). Target vector ``[xyz, rpy]``."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.control.tasks.base import check_weights
from vfi_drake.control.tasks.frames import FramePoseTask, pose_target
from vfi_drake.core.primitive_configs import finite_vec3
from vfi_drake.core.trajectories import TrajectoryConfig, Vec3


@dataclass
class PoseTaskConfig:
    """Drive the point ``p`` of ``frame`` to the world position ``xyz`` (m) and the frame to the
    orientation ``rpy`` (rad, Drake's roll-pitch-yaw: ``R_z(y) R_y(p) R_x(r)``).
    ``trajectory`` / ``orientation_trajectory`` move ``xyz`` / ``rpy`` instead."""

    kind: Literal["pose"] = "pose"
    frame: str = "l_hand"
    p: Vec3 = (0.0, 0.0, 0.0)
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)
    position_weights: Vec3 = (1.0, 1.0, 1.0)
    orientation_weights: Vec3 = (1.0, 1.0, 1.0)
    trajectory: TrajectoryConfig | None = None
    orientation_trajectory: TrajectoryConfig | None = None

    def __post_init__(self) -> None:
        self.p, self.xyz, self.rpy = finite_vec3("p", self.p), finite_vec3("xyz", self.xyz), finite_vec3("rpy", self.rpy)
        self.position_weights = check_weights("position_weights", self.position_weights, 3, all_zero=True)
        self.orientation_weights = check_weights("orientation_weights", self.orientation_weights, 3, all_zero=True)
        check_weights("position_weights + orientation_weights", [*self.position_weights, *self.orientation_weights], 6)

    def build(self, plant: MultibodyPlant) -> FramePoseTask:
        target = pose_target("pose", self.xyz, self.rpy, self.trajectory, self.orientation_trajectory)
        return FramePoseTask("pose", plant, self.frame, "world", self.p, target, True, True,
                             [*self.position_weights, *self.orientation_weights])


__all__ = ["PoseTaskConfig"]
