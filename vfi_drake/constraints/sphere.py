"""``kind: sphere`` — a robot point (radius ``point_radius``) outside (``keep_out``) or inside
(``keep_in``) a sphere fixed in any frame (eq. 14's workspace spheres): squared point–point
distance, radii folded into ``D_safe``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
from pydrake.geometry import Rgba, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.constraints.base import BuildContext, Drawing, world_point
from vfi_drake.constraints.radial import RadialConstraint, check_radial
from vfi_drake.core.primitive_configs import PointConfig
from vfi_drake.core.vfi import Side

OBSTACLE_RGBA = Rgba(0.85, 0.3, 0.2, 0.35)


@dataclass
class SphereConstraintConfig:
    """Point (with radius ``point_radius``) vs a sphere of ``radius`` around ``center``."""

    kind: Literal["sphere"] = "sphere"
    name: str = "sphere"
    point: PointConfig = field(default_factory=lambda: PointConfig("l_hand"))
    center: PointConfig = field(default_factory=PointConfig)
    radius: float = 0.05
    point_radius: float = 0.0
    d_safe: float = 0.01
    side: Side = "keep_out"

    def __post_init__(self) -> None:
        check_radial(self)

    def build(self, plant: MultibodyPlant, context: BuildContext | None = None) -> SphereConstraint:
        return SphereConstraint(self, self.point.resolve(plant, f"{self.name}.point"),
                                self.center.resolve(plant, f"{self.name}.center"))


class SphereConstraint(RadialConstraint):
    """``D = ‖p − c‖²`` against ``(radius ± point_radius ± d_safe)²``."""

    kind: ClassVar[str] = "sphere"
    pair_kind = "point_to_point"

    def centre_distance(self, plant, context) -> float:
        return float(np.linalg.norm(world_point(plant, context, self.point) - world_point(plant, context, self.centre)))

    def drawings(self, plant, context) -> list[Drawing]:
        return [Drawing("", Sphere(self.config.radius), OBSTACLE_RGBA, self.centre.frame,
                        RigidTransform(np.asarray(self.centre.p_F, float)))]


__all__ = ["SphereConstraintConfig", "SphereConstraint", "OBSTACLE_RGBA"]
