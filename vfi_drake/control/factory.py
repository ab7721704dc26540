"""The controller of a control level: velocity (eq. 1) or torque (eqs. 2–4)."""

from __future__ import annotations

from typing import Literal

from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.constraints.base import BuildContext
from vfi_drake.control.base import VfiControllerBase
from vfi_drake.control.config import ControllerConfig
from vfi_drake.control.torque import VfiTorqueController
from vfi_drake.control.velocity import VfiVelocityController
from vfi_drake.core.config import ConfigError

ControllerLevel = Literal["velocity", "torque"]


def controller_for_level(level: ControllerLevel, plant: MultibodyPlant, config: ControllerConfig,
                         controlled_joints: list[str], context: BuildContext | None = None) -> VfiControllerBase:
    """The velocity (eq. 1) or torque (eqs. 2–4) controller for ``level``."""
    if level == "velocity":
        return VfiVelocityController(plant, config, controlled_joints, context)
    if level == "torque":
        return VfiTorqueController(plant, config, controlled_joints, context)
    raise ConfigError(f"mode = {level!r}: must be 'velocity' or 'torque'")


__all__ = ["ControllerLevel", "controller_for_level"]
