"""Joint-angle mapping between the model's radians (URDF convention) and pypot user degrees.

pypot reports and commands ``present_position`` / ``goal_position`` in "user" degrees; the model
(``models/poppy_upper_body.sdf``, built from the Poppy Humanoid URDF) uses the URDF joint
coordinate, which is the raw motor angle in radians. Per joint::

    q_urdf_rad = extra_sign * deg2rad(dir * (pypot_deg + offset_deg))
    pypot_deg  = dir * rad2deg(extra_sign * q_urdf_rad) - offset_deg

``dir`` is +1 for a "direct" motor and -1 for an "indirect" one, ``offset_deg`` is the motor's
configured offset, and ``extra_sign`` is -1 only for ``r_shoulder_x``, whose URDF axis is
flipped relative to its motor (without the flip the right arm points up at the pypot zero pose
and the arms are not mirror images). The signs of ``abs_x`` and ``bust_x`` are NOT verified
against hardware (poppy-humanoid flips them in its V-REP setup); check them on the robot.

The table below is data taken from ``joints[*].urdf_from_pypot`` of the extracted Poppy data
file (``tests/data/poppy_upper_body.json``, field ``joint_angle_mapping.formula``); the numbers
come from the Poppy Humanoid motor configuration (CC BY-SA / see models/README.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import NamedTuple


class JointMap(NamedTuple):
    """Mapping parameters of one joint (see the module docstring for the formula)."""

    dir: int  # +1 direct motor, -1 indirect motor
    offset_deg: float  # pypot motor offset in degrees
    extra_sign: int  # -1 where the URDF axis is flipped relative to the motor (r_shoulder_x)


# From poppy_upper_body.json joints[*].urdf_from_pypot, in upper_body_joint_order.
JOINT_MAPS: dict[str, JointMap] = {
    "abs_y": JointMap(-1, 0.0, 1),
    "abs_x": JointMap(-1, 0.0, 1),  # sign unverified on hardware
    "abs_z": JointMap(1, 0.0, 1),
    "bust_y": JointMap(-1, 0.0, 1),
    "bust_x": JointMap(-1, 0.0, 1),  # sign unverified on hardware
    "head_z": JointMap(1, 0.0, 1),
    "head_y": JointMap(-1, 20.0, 1),
    "l_shoulder_y": JointMap(1, 90.0, 1),
    "l_shoulder_x": JointMap(-1, -90.0, 1),
    "l_arm_z": JointMap(-1, 0.0, 1),
    "l_elbow_y": JointMap(1, 0.0, 1),
    "r_shoulder_y": JointMap(-1, 90.0, 1),
    "r_shoulder_x": JointMap(-1, 90.0, -1),  # URDF axis flipped: q = deg2rad(pypot + 90)
    "r_arm_z": JointMap(-1, 0.0, 1),
    "r_elbow_y": JointMap(-1, 0.0, 1),
}


def _joint_map(name: str) -> JointMap:
    try:
        return JOINT_MAPS[name]
    except KeyError:
        raise ValueError(f"unknown Poppy joint {name!r}; known joints: {', '.join(JOINT_MAPS)}") from None


def _finite(name: str, value: float, unit: str) -> float:
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"joint {name!r}: angle {value!r} {unit} is not finite")
    return x


def urdf_from_pypot(name: str, deg: float) -> float:
    """Model (URDF) joint angle in radians from a pypot user angle in degrees."""
    m = _joint_map(name)
    return m.extra_sign * math.radians(m.dir * (_finite(name, deg, "deg") + m.offset_deg))


def pypot_from_urdf(name: str, rad: float) -> float:
    """pypot user angle in degrees from a model (URDF) joint angle in radians."""
    m = _joint_map(name)
    return m.dir * math.degrees(m.extra_sign * _finite(name, rad, "rad")) - m.offset_deg


def urdf_from_pypot_all(degs: Mapping[str, float]) -> dict[str, float]:
    """Vectorised :func:`urdf_from_pypot` over a ``{joint: deg}`` mapping."""
    return {name: urdf_from_pypot(name, deg) for name, deg in degs.items()}


def pypot_from_urdf_all(rads: Mapping[str, float]) -> dict[str, float]:
    """Vectorised :func:`pypot_from_urdf` over a ``{joint: rad}`` mapping."""
    return {name: pypot_from_urdf(name, rad) for name, rad in rads.items()}
