"""The Poppy upper body's Dynamixel servos (data only) and the pypot configuration built from them.

``angle_limit_deg`` is in RAW motor degrees (pypot writes it to the servo EEPROM); ``offset_deg``
and ``orientation`` define pypot's user degrees: user = dir·raw − offset, dir = +1 direct /
−1 indirect.
"""

# The numbers come from the Poppy Humanoid pypot configuration (poppy-project/poppy-humanoid,
# software/poppy_humanoid/configuration/poppy_humanoid.json at commit d66c8fbd, the same bytes as
# the poppy-humanoid==3.0.0 wheel; joints[].motor_config). Numbers only: no pypot / poppy code is
# copied.

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from vfi_drake.core.config import ConfigError
from vfi_drake.robot.mapping import JOINT_MAPS
from vfi_drake.robot.model import POPPY_JOINTS


@dataclass(frozen=True)
class MotorSpec:
    """One Dynamixel servo of the upper body, as pypot's configuration describes it."""

    dxl_id: int
    model: str  # "MX-64", "MX-28", "AX-12"
    orientation: Literal["direct", "indirect"]
    offset_deg: float
    angle_limit_deg: tuple[float, float]  # raw motor degrees (EEPROM CW/CCW limits)


def _motor(name: str, dxl_id: int, model: str, angle_limit_deg: tuple[float, float]) -> MotorSpec:
    # Orientation and offset come from the joint-angle mapping, the one place they are written,
    # so the configuration sent to pypot and the angle conversion cannot disagree.
    m = JOINT_MAPS[name]
    return MotorSpec(dxl_id, model, "direct" if m.dir > 0 else "indirect", m.offset_deg, angle_limit_deg)


POPPY_UPPER_BODY_MOTORS: dict[str, MotorSpec] = {
    "abs_y": _motor("abs_y", 31, "MX-64", (-50.0, 12.0)),
    "abs_x": _motor("abs_x", 32, "MX-64", (-45.0, 45.0)),
    "abs_z": _motor("abs_z", 33, "MX-28", (-90.0, 90.0)),
    "bust_y": _motor("bust_y", 34, "MX-28", (-67.0, 27.0)),
    "bust_x": _motor("bust_x", 35, "MX-28", (-40.0, 40.0)),
    "head_z": _motor("head_z", 36, "AX-12", (-90.0, 90.0)),
    "head_y": _motor("head_y", 37, "AX-12", (-45.0, 6.0)),
    "l_shoulder_y": _motor("l_shoulder_y", 41, "MX-28", (-120.0, 155.0)),
    "l_shoulder_x": _motor("l_shoulder_x", 42, "MX-28", (-105.0, 110.0)),
    "l_arm_z": _motor("l_arm_z", 43, "MX-28", (-105.0, 105.0)),
    "l_elbow_y": _motor("l_elbow_y", 44, "MX-28", (-148.0, 1.0)),
    "r_shoulder_y": _motor("r_shoulder_y", 51, "MX-28", (-155.0, 120.0)),
    "r_shoulder_x": _motor("r_shoulder_x", 52, "MX-28", (-110.0, 105.0)),
    "r_arm_z": _motor("r_arm_z", 53, "MX-28", (-105.0, 105.0)),
    "r_elbow_y": _motor("r_elbow_y", 54, "MX-28", (-1.0, 148.0)),
}

# URDF <limit velocity> per servo model, rad/s (Poppy URDF; MX values = 14.8 V no-load speed, the
# AX-12 value 10 rad/s exceeds the AX-12A datasheet's 59 rpm = 6.2 rad/s, so 6.2 is used here).
SERVO_MAX_SPEED_RAD_S: dict[str, float] = {"MX-64": 8.2, "MX-28": 7.0, "AX-12": 6.2}


def servo_speed_limits(joint_names: Sequence[str]) -> np.ndarray:
    """Per-joint servo no-load speed (rad/s) for ``joint_names``, from :data:`SERVO_MAX_SPEED_RAD_S`."""
    return np.array([SERVO_MAX_SPEED_RAD_S[POPPY_UPPER_BODY_MOTORS[n].model] for n in joint_names])


def pypot_config(
    joint_names: Sequence[str] | None = None,
    port: str = "auto",
    sync_read: bool | str = True,
) -> dict[str, Any]:
    """The pypot ``from_config`` dictionary for the upper-body motors (one controller, one bus);
    ``joint_names`` defaults to :data:`~vfi_drake.robot.model.POPPY_JOINTS`."""
    names = list(POPPY_JOINTS if joint_names is None else joint_names)
    unknown = [n for n in names if n not in POPPY_UPPER_BODY_MOTORS]
    if unknown:
        raise ConfigError(f"joint_names = {unknown!r}: not upper-body Poppy motors (known: {sorted(POPPY_UPPER_BODY_MOTORS)})")
    motors = {}
    for n in names:
        s = POPPY_UPPER_BODY_MOTORS[n]
        motors[n] = {
            "id": s.dxl_id,
            "type": s.model,
            "orientation": s.orientation,
            "offset": s.offset_deg,
            "angle_limit": list(s.angle_limit_deg),
        }
    return {
        "controllers": {
            "upper_body_controller": {"port": port, "sync_read": sync_read, "attached_motors": ["upper_body"]}
        },
        "motorgroups": {"upper_body": names},
        "motors": motors,
    }


__all__ = ["POPPY_UPPER_BODY_MOTORS", "SERVO_MAX_SPEED_RAD_S", "MotorSpec", "pypot_config", "servo_speed_limits"]
