"""``kind: cylinder`` — a robot point (radius ``point_radius``) outside (``keep_out``) or inside
(``keep_in``) an infinite cylinder about a line fixed in any frame (eq. 14's workspace
cylinders): squared point–line distance, radii folded into ``D_safe``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
from pydrake.geometry import Cylinder
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.constraints.base import BuildContext, Drawing, world_line, world_point
from vfi_drake.constraints.plane import z_to
from vfi_drake.constraints.radial import RadialConstraint, check_radial
from vfi_drake.constraints.sphere import OBSTACLE_RGBA
from vfi_drake.core.primitive_configs import LineConfig, PointConfig
from vfi_drake.core.vfi import Side

#: Length of the drawn piece of the (infinite) cylinder (m).
DRAWN_LENGTH = 0.6


@dataclass
class CylinderConstraintConfig:
    """Point (with radius ``point_radius``) vs an infinite cylinder of ``radius`` about ``axis``."""

    kind: Literal["cylinder"] = "cylinder"
    name: str = "cylinder"
    point: PointConfig = field(default_factory=lambda: PointConfig("l_hand"))
    axis: LineConfig = field(default_factory=LineConfig)
    radius: float = 0.05
    point_radius: float = 0.0
    d_safe: float = 0.01
    side: Side = "keep_out"

    def __post_init__(self) -> None:
        check_radial(self)

    def build(self, plant: MultibodyPlant, context: BuildContext | None = None) -> CylinderConstraint:
        return CylinderConstraint(self, self.point.resolve(plant, f"{self.name}.point"),
                                  self.axis.resolve(plant, f"{self.name}.axis"))


class CylinderConstraint(RadialConstraint):
    """``D = ‖(p − o) × l‖²`` against ``(radius ± point_radius ± d_safe)²``."""

    kind: ClassVar[str] = "cylinder"
    pair_kind = "point_to_line"

    def centre_distance(self, plant, context) -> float:
        o, d = world_line(plant, context, self.centre)
        return float(np.linalg.norm(np.cross(world_point(plant, context, self.point) - o, d)))

    def drawings(self, plant, context) -> list[Drawing]:
        return [Drawing("", Cylinder(self.config.radius, DRAWN_LENGTH), OBSTACLE_RGBA, self.centre.frame,
                        RigidTransform(z_to(self.centre.direction_F), np.asarray(self.centre.p_F, float)))]


__all__ = ["CylinderConstraintConfig", "CylinderConstraint"]
