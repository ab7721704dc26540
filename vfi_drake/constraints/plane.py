"""``kind: plane`` — a robot point against a plane (eq. 14; the four lateral planes of Fig. 2).

``D = nᵀ(p − o)``, the signed distance (positive on the normal's side). ``keep_out`` keeps
``D ≥ d_safe``; ``keep_in`` keeps ``D ≤ −d_safe``: as for every kind, ``d_safe`` shrinks the
admissible region (before this release a keep-in plane kept ``D ≤ +d_safe``, a region wider
by ``d_safe``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
from pydrake.geometry import Box, Rgba
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.constraints.base import (MEASURE_VALUE, BuildContext, Constraint, Drawing, RowSpec, side_is_in,
                                        world_plane, world_point)
from vfi_drake.core.config import require_nonnegative
from vfi_drake.core.primitive_configs import PlaneConfig, PointConfig
from vfi_drake.core.primitives import Plane, Point
from vfi_drake.core.vfi import Side

PLANE_RGBA = Rgba(0.2, 0.8, 0.3, 0.18)
#: Side of the square patch drawn where the constrained point starts (m).
PATCH_SIZE = 0.12


@dataclass
class PlaneConstraintConfig:
    """Point vs plane (eq. 14). ``keep_out`` keeps the point's signed distance ``nᵀ(p − o) ≥ d_safe``
    (on the normal's side); ``keep_in`` keeps it ``≤ −d_safe`` (``d_safe`` behind the plane)."""

    kind: Literal["plane"] = "plane"
    name: str = "plane"
    point: PointConfig = field(default_factory=lambda: PointConfig("l_hand"))
    plane: PlaneConfig = field(default_factory=PlaneConfig)
    d_safe: float = 0.01
    side: Side = "keep_out"

    def __post_init__(self) -> None:
        require_nonnegative("d_safe", self.d_safe)

    def build(self, plant: MultibodyPlant, context: BuildContext | None = None) -> PlaneConstraint:
        return PlaneConstraint(self, self.point.resolve(plant, f"{self.name}.point"),
                               self.plane.resolve(plant, f"{self.name}.plane"))


def z_to(direction: np.ndarray) -> RotationMatrix:
    """A rotation taking +z to ``direction``."""
    return RotationMatrix.MakeFromOneVector(np.asarray(direction, float), 2)


class PlaneConstraint(Constraint):
    """Point–plane VFI (eq. 14): ``D = nᵀ(p − o)``, ``D_safe = d_safe`` (keep out) or ``−d_safe`` (keep in)."""

    kind: ClassVar[str] = "plane"

    def __init__(self, config: PlaneConstraintConfig, point: Point, plane: Plane) -> None:
        self.name = config.name
        self.config = config
        self.point, self.plane = point, plane
        self._pairs = [("point_to_plane", point, plane)]
        keep_in = side_is_in(config.side)
        safe = np.array([-float(config.d_safe) if keep_in else float(config.d_safe)])
        self._spec = RowSpec([self.name], safe, np.array([keep_in]), safe.copy(), np.array([MEASURE_VALUE]))

    def pairs(self):
        return self._pairs

    def row_spec(self) -> RowSpec:
        return self._spec

    def margin(self, plant, context) -> np.ndarray:
        o, n = world_plane(plant, context, self.plane)
        d = float(n @ (world_point(plant, context, self.point) - o))
        if side_is_in(self.config.side):
            return np.array([-d - self.config.d_safe])
        return np.array([d - self.config.d_safe])

    def drawings(self, plant, context) -> list[Drawing]:
        # A patch of the plane where it matters: around the foot of the point's start position.
        X_WF = self.plane.frame.CalcPoseInWorld(context)
        p0_F = X_WF.inverse().multiply(world_point(plant, context, self.point))
        n_F = np.asarray(self.plane.normal_F, float)
        foot_F = p0_F - n_F * float(n_F @ (p0_F - np.asarray(self.plane.p_F, float)))
        return [Drawing("", Box(PATCH_SIZE, PATCH_SIZE, 0.001), PLANE_RGBA, self.plane.frame,
                        RigidTransform(z_to(n_F), foot_F))]


__all__ = ["PlaneConstraintConfig", "PlaneConstraint", "z_to"]
