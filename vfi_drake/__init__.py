"""vfi-drake: reactive whole-body QP control with (self-)collision avoidance using vector field
inequalities (Quiroz-Omaña & Adorno, RA-L 2019), on Drake.

The public API is flat: everything below is importable from ``vfi_drake``.
"""

from vfi_drake.core.config import ConfigError
from vfi_drake.constraints.base import BuildContext, Constraint, RowBlock, RowSpec, StepState
from vfi_drake.constraints.cone import ConeConstraintConfig
from vfi_drake.constraints.cylinder import CylinderConstraintConfig
from vfi_drake.constraints.joint_bounds import JointBoundsConstraintConfig
from vfi_drake.constraints.joint_limits import JointLimitsConstraintConfig
from vfi_drake.constraints.moving_plane import MovingPlaneConstraintConfig
from vfi_drake.constraints.moving_sphere import MovingSphereConstraintConfig
from vfi_drake.constraints.plane import PlaneConstraintConfig
from vfi_drake.constraints.registry import KINDS as CONSTRAINT_KINDS
from vfi_drake.constraints.moving_scene_collision import MovingSceneCollisionConstraintConfig
from vfi_drake.constraints.scene_collision import SceneCollisionConstraintConfig
from vfi_drake.constraints.sphere import SphereConstraintConfig
from vfi_drake.constraints.torso_arm import TorsoArmConstraintConfig
from vfi_drake.control.config import ControllerConfig
from vfi_drake.control.diagnostics import VfiDiagnostics
from vfi_drake.control.torque import VfiTorqueController
from vfi_drake.control.velocity import VfiVelocityController
from vfi_drake.core.distances import (
    BatchEvaluation,
    DistanceBatch,
    DistanceEvaluation,
    line_to_line,
    line_to_line_angle,
    point_to_line,
    point_to_plane,
    point_to_point,
)
from vfi_drake.robot.mapping import pypot_from_urdf, urdf_from_pypot
from vfi_drake.robot.model import POPPY_JOINTS, add_cup, add_poppy, add_table
from vfi_drake.core.primitive_configs import LineConfig, PlaneConfig, PointConfig
from vfi_drake.core.primitives import Line, Plane, Point
from vfi_drake.control.qp import QpConfig, VfiQp
from vfi_drake.robot.scenario import Scenario, load_scenario, scenario_from_dict
from vfi_drake.robot.scene import make_controller_plant
from vfi_drake.robot.obstacles import ObstacleConfig
from vfi_drake.robot.scene import make_controller
from vfi_drake.robot.station import MakePoppyStation
from vfi_drake.control.config import TASK_KINDS
from vfi_drake.control.tasks.com import ComTaskConfig
from vfi_drake.control.tasks.line import LineTaskConfig
from vfi_drake.control.tasks.multi import MultiTaskConfig
from vfi_drake.control.tasks.orientation import OrientationTaskConfig
from vfi_drake.control.tasks.point_position import PointPositionTaskConfig
from vfi_drake.control.tasks.point_to_plane import PointToPlaneTaskConfig
from vfi_drake.control.tasks.pose import PoseTaskConfig
from vfi_drake.control.tasks.posture import PostureTaskConfig
from vfi_drake.control.tasks.priorities import PrioritiesTaskConfig
from vfi_drake.control.tasks.relative_pose import RelativePoseTaskConfig
from vfi_drake.core.vfi import VfiGains, vfi_rows

__version__ = "0.1.0"

__all__ = [
    "ConfigError",
    "Point",
    "Line",
    "Plane",
    "PointConfig",
    "LineConfig",
    "PlaneConfig",
    "DistanceEvaluation",
    "BatchEvaluation",
    "DistanceBatch",
    "point_to_point",
    "point_to_line",
    "point_to_plane",
    "line_to_line",
    "line_to_line_angle",
    "VfiGains",
    "vfi_rows",
    "Constraint",
    "RowBlock",
    "RowSpec",
    "StepState",
    "BuildContext",
    "CONSTRAINT_KINDS",
    "PlaneConstraintConfig",
    "SphereConstraintConfig",
    "CylinderConstraintConfig",
    "ConeConstraintConfig",
    "JointLimitsConstraintConfig",
    "JointBoundsConstraintConfig",
    "TorsoArmConstraintConfig",
    "SceneCollisionConstraintConfig",
    "MovingSceneCollisionConstraintConfig",
    "ObstacleConfig",
    "MovingSphereConstraintConfig",
    "MovingPlaneConstraintConfig",
    "TASK_KINDS",
    "PointToPlaneTaskConfig",
    "PointPositionTaskConfig",
    "PoseTaskConfig",
    "OrientationTaskConfig",
    "RelativePoseTaskConfig",
    "PostureTaskConfig",
    "ComTaskConfig",
    "LineTaskConfig",
    "MultiTaskConfig",
    "PrioritiesTaskConfig",
    "QpConfig",
    "VfiQp",
    "ControllerConfig",
    "VfiDiagnostics",
    "VfiVelocityController",
    "VfiTorqueController",
    "make_controller",
    "Scenario",
    "load_scenario",
    "scenario_from_dict",
    "MakePoppyStation",
    "make_controller_plant",
    "POPPY_JOINTS",
    "add_poppy",
    "add_table",
    "add_cup",
    "urdf_from_pypot",
    "pypot_from_urdf",
]
