"""``kind: relative_pose`` — the pose of one robot frame measured in another (bimanual work: one
hand held relative to the other, or to what it carries): ``x̃ = [p_AB − p_d; log(R_dᵀ R_AB)]``,
expressed in A, with B's spatial velocity measured in A (:mod:`vfi_drake.control.tasks.frames`;
both frames may move). Target vector ``[xyz, rpy]`` of B in A."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.control.tasks.base import check_weights
from vfi_drake.control.tasks.frames import FramePoseTask, pose_target
from vfi_drake.core.config import require
from vfi_drake.core.primitive_configs import finite_vec3
from vfi_drake.core.trajectories import TrajectoryConfig, Vec3


@dataclass
class RelativePoseTaskConfig:
    """Hold the point ``p`` of ``frame`` at ``xyz`` (m) in ``relative_to`` and ``frame`` at the
    orientation ``rpy`` (rad) relative to it; the trajectories move ``xyz`` / ``rpy``."""

    kind: Literal["relative_pose"] = "relative_pose"
    frame: str = "r_hand"
    relative_to: str = "l_hand"
    p: Vec3 = (0.0, 0.0, 0.0)
    xyz: Vec3 = (0.0, 0.0, 0.0)
    rpy: Vec3 = (0.0, 0.0, 0.0)
    position_weights: Vec3 = (1.0, 1.0, 1.0)
    orientation_weights: Vec3 = (1.0, 1.0, 1.0)
    trajectory: TrajectoryConfig | None = None
    orientation_trajectory: TrajectoryConfig | None = None

    def __post_init__(self) -> None:
        require(self.frame != self.relative_to, "relative_to", self.relative_to, "must differ from frame")
        self.p, self.xyz, self.rpy = finite_vec3("p", self.p), finite_vec3("xyz", self.xyz), finite_vec3("rpy", self.rpy)
        self.position_weights = check_weights("position_weights", self.position_weights, 3, all_zero=True)
        self.orientation_weights = check_weights("orientation_weights", self.orientation_weights, 3, all_zero=True)
        check_weights("position_weights + orientation_weights", [*self.position_weights, *self.orientation_weights], 6)

    def build(self, plant: MultibodyPlant) -> FramePoseTask:
        target = pose_target("relative_pose", self.xyz, self.rpy, self.trajectory, self.orientation_trajectory)
        return FramePoseTask("relative_pose", plant, self.frame, self.relative_to, self.p, target, True, True,
                             [*self.position_weights, *self.orientation_weights])


__all__ = ["RelativePoseTaskConfig"]
