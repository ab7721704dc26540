"""What the sphere and cylinder kinds share: a robot point (with a radius of its own) kept
outside or inside a round obstacle, through the squared distance to the obstacle's centre
(point or axis) with the radii folded into ``D_safe``."""

from __future__ import annotations

import numpy as np

from vfi_drake.constraints.base import MEASURE_SQRT, Constraint, RowSpec, side_is_in
from vfi_drake.core.config import require, require_nonnegative


def check_radial(cfg) -> None:
    """Validation of a sphere or cylinder config."""
    require_nonnegative("radius", cfg.radius)
    require_nonnegative("point_radius", cfg.point_radius)
    require_nonnegative("d_safe", cfg.d_safe)
    if cfg.side == "keep_in":
        require(cfg.radius - cfg.point_radius - cfg.d_safe > 0, "radius", cfg.radius,
                "keep_in needs radius > point_radius + d_safe")


def radial_safe_distance(cfg) -> float:
    """Safe distance from the centre (point or axis): radii folded into ``d_safe``."""
    if cfg.side == "keep_out":
        return cfg.radius + cfg.point_radius + cfg.d_safe
    return cfg.radius - cfg.point_radius - cfg.d_safe


class RadialConstraint(Constraint):
    """Squared point–point (sphere) or point–line (cylinder) distance VFI with ``D_safe = r²``,
    ``r`` the safe distance from the centre; subclasses give the centre distance for the margin."""

    pair_kind: str

    def __init__(self, config, point, centre) -> None:
        self.name = config.name
        self.config = config
        self.point, self.centre = point, centre
        self._pairs = [(self.pair_kind, point, centre)]
        self.safe_distance = radial_safe_distance(config)
        self.keep_in = side_is_in(config.side)
        safe_m = np.array([float(self.safe_distance)])
        self._spec = RowSpec([self.name], safe_m**2, np.array([self.keep_in]), safe_m, np.array([MEASURE_SQRT]))

    def pairs(self):
        return self._pairs

    def row_spec(self) -> RowSpec:
        return self._spec

    def centre_distance(self, plant, context) -> float:
        raise NotImplementedError

    def margin(self, plant, context) -> np.ndarray:
        gap = self.centre_distance(plant, context) - self.safe_distance
        return np.array([-gap if self.keep_in else gap])


__all__ = ["RadialConstraint", "check_radial", "radial_safe_distance"]
