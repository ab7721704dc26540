"""vfi-drake: reactive whole-body QP control with (self-)collision avoidance using vector field
inequalities (Quiroz-Omaña & Adorno, RA-L 2019), on Drake.

The public API is flat: everything below is importable from ``vfi_drake``.
"""

from vfi_drake.core.config import ConfigError
from vfi_drake.constraints.base import (
    ConeConstraintConfig,
    Constraint,
    CylinderConstraintConfig,
    JointBoundsConstraintConfig,
    JointLimitsConstraintConfig,
    PlaneConstraintConfig,
    RowBlock,
    SphereConstraintConfig,
    StepState,
    TorsoArmConstraintConfig,
)
from vfi_drake.control.controllers import (
    ControllerConfig,
    VfiDiagnostics,
    VfiTorqueController,
    VfiVelocityController,
    make_controller,
)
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
from vfi_drake.robot.station import MakePoppyStation
from vfi_drake.control.tasks import PointPositionTaskConfig, PointToPlaneTaskConfig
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
    "StepState",
    "PlaneConstraintConfig",
    "SphereConstraintConfig",
    "CylinderConstraintConfig",
    "ConeConstraintConfig",
    "JointLimitsConstraintConfig",
    "JointBoundsConstraintConfig",
    "TorsoArmConstraintConfig",
    "PointToPlaneTaskConfig",
    "PointPositionTaskConfig",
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
