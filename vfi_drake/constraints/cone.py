"""``kind: cone`` — the line-to-line-angle cone (eqs. 9–12): keep the angle between a robot
line (e.g. the cup axis) and a reference line below ``phi_safe`` through
``f = ‖l − l_ref‖² = 2 − 2 cos φ ≤ 2 − 2 cos φ_safe`` (keep in), never taking arccos."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
from pydrake.geometry import Cylinder, MeshcatCone, Rgba
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.constraints.base import MEASURE_ANGLE, BuildContext, Constraint, Drawing, RowSpec, world_line
from vfi_drake.constraints.plane import z_to
from vfi_drake.core.config import require, require_positive
from vfi_drake.core.primitive_configs import LineConfig
from vfi_drake.core.primitives import Line

BLUE = Rgba(0.1, 0.3, 1.0, 1.0)
CONE_RGBA = Rgba(1.0, 0.1, 0.1, 0.25)
#: Height of the drawn cone and axis (m).
DRAWN_HEIGHT = 0.12


def require_angle(name: str, value: float) -> None:
    """``value`` must be an angle in (0, π]."""
    require_positive(name, value)
    require(value <= np.pi, name, value, "must be in (0, π]")


@dataclass
class ConeConstraintConfig:
    """Keep the angle between ``line`` (e.g. the cup axis) and ``reference`` below ``phi_safe``
    (eqs. 11–12), through ``f = ‖l − l_ref‖² ≤ 2 − 2 cos φ_safe``."""

    kind: Literal["cone"] = "cone"
    name: str = "cup_cone"
    line: LineConfig = field(default_factory=lambda: LineConfig("l_cup"))
    reference: LineConfig = field(default_factory=LineConfig)
    phi_safe: float = 0.1

    def __post_init__(self) -> None:
        require_angle("phi_safe", self.phi_safe)

    def build(self, plant: MultibodyPlant, context: BuildContext | None = None) -> ConeConstraint:
        return ConeConstraint(self.name, self.line.resolve(plant, f"{self.name}.line"),
                              self.reference.resolve(plant, f"{self.name}.reference"), self.phi_safe)


class ConeConstraint(Constraint):
    """Line-to-line-angle cone (eqs. 9–12): ``f = ‖l − l_ref‖² ≤ 2 − 2cos φ_safe``, keep in."""

    kind: ClassVar[str] = "cone"
    margin_unit = "rad"

    def __init__(self, name: str, line: Line, reference: Line, phi_safe: float) -> None:
        self.name = name
        self.phi_safe = phi_safe
        self.line, self.reference = line, reference
        self._pairs = [("line_to_line_angle", line, reference)]
        self._spec = RowSpec([name], np.array([2.0 - 2.0 * np.cos(phi_safe)]), np.array([True]),
                             np.array([float(phi_safe)]), np.array([MEASURE_ANGLE]))

    def pairs(self):
        return self._pairs

    def row_spec(self) -> RowSpec:
        return self._spec

    def margin(self, plant, context) -> np.ndarray:
        _, a = world_line(plant, context, self.line)
        _, b = world_line(plant, context, self.reference)
        return np.array([self.phi_safe - float(np.arccos(np.clip(a @ b, -1.0, 1.0)))])

    def drawings(self, plant, context) -> list[Drawing]:
        h = DRAWN_HEIGHT
        r = h * np.tan(min(self.phi_safe, 1.5))
        d = np.asarray(self.line.direction_F, float)
        p = np.asarray(self.line.p_F, float)
        return [Drawing("cone", MeshcatCone(h, r, r), CONE_RGBA, self.line.frame, RigidTransform(p), world_aligned=True),
                Drawing("axis", Cylinder(0.003, h), BLUE, self.line.frame, RigidTransform(z_to(d), p + h / 2 * d))]


__all__ = ["ConeConstraintConfig", "ConeConstraint", "require_angle"]
