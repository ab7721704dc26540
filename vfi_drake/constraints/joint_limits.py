"""``kind: joint_limits`` — joint limits as line-angle keep-in rows, one per joint (Sec. V,
Fig. 1 right).

For a revolute joint with axis ``k`` and range ``[q_min, q_max]``, a unit ``u ⊥ k`` fixed in the
child frame (the moving line) and the same ``u`` rotated by ``q_mid = (q_min+q_max)/2`` about
``k`` fixed in the *parent* frame (the reference) are at angle ``|q − q_mid|``; keeping it below
``φ_safe = (q_max − q_min)/2 − margin`` keeps q in range. Fixing the reference in the parent
frame, not the world, keeps the row right when earlier joints move. Ranges up to 2π are
representable; near ``|q − q_mid| = π`` the row's Jacobian ``2 sin(q − q_mid)`` vanishes.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint

from vfi_drake.constraints.base import (MEASURE_ANGLE, BuildContext, Constraint, Pair, RowSpec,
                                        joint_names_or_controlled, revolute_joint)
from vfi_drake.core.config import ConfigError, require_nonnegative
from vfi_drake.core.primitives import Line


@dataclass
class JointLimitsConstraintConfig:
    """One line-angle row per revolute joint (Sec. V); ``joints`` defaults to the controlled ones.

    ``margin`` (rad) shrinks each range symmetrically; ``margins`` (``{joint: rad}``) gives
    joints margins of their own (the others keep ``margin``).
    """

    kind: Literal["joint_limits"] = "joint_limits"
    name: str = "joint_limits"
    joints: list[str] | None = None
    margin: float = 0.0
    margins: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        require_nonnegative("margin", self.margin)
        for joint, value in self.margins.items():
            require_nonnegative(f"margins.{joint}", value)

    def build(self, plant: MultibodyPlant, context: BuildContext | None = None) -> JointLimitsConstraint:
        names = joint_names_or_controlled(self.joints, context)
        for joint in self.margins:
            if joint not in names:
                raise ConfigError(f"{self.name}.margins: joint {joint!r} is not one of this constraint's joints {names}")
        return JointLimitsConstraint(self.name, [revolute_joint(plant, n, f"{self.name}.joints") for n in names],
                                     [self.margins.get(n, self.margin) for n in names],
                                     [f"margins.{n}" if n in self.margins else "margin" for n in names])


def perpendicular(k: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to ``k``."""
    e = np.zeros(3)
    e[int(np.argmin(np.abs(k)))] = 1.0
    u = np.cross(k, e)
    return u / np.linalg.norm(u)


class JointLimitsConstraint(Constraint):
    """The rows of the module docstring; its margin is each joint's distance (rad) to its
    shrunk range, from the joint positions themselves."""

    kind: ClassVar[str] = "joint_limits"
    margin_unit = "rad"

    def __init__(self, name: str, joints: list[RevoluteJoint], margins: list[float], margin_fields: list[str]) -> None:
        """``margins[i]`` (rad) shrinks joint i's range; ``margin_fields[i]`` names its config field."""
        self.name = name
        self.joints = list(joints)
        self._pairs: list[Pair] = []
        self.row_names: list[str] = []
        phis, lows, highs = [], [], []
        for joint, margin, margin_field in zip(joints, margins, margin_fields):
            lo, hi = float(joint.position_lower_limits()[0]), float(joint.position_upper_limits()[0])
            if not (np.isfinite(lo) and np.isfinite(hi)):
                raise ConfigError(f"{name}.joints: joint {joint.name()!r} has no finite limits ({lo}, {hi})")
            phi = (hi - lo) / 2.0 - margin
            if not 0 < phi <= np.pi:
                raise ConfigError(f"{name}.{margin_field} = {margin!r}: leaves joint {joint.name()!r} a half-range of {phi:.4g} rad, not in (0, π]")
            k = np.asarray(joint.revolute_axis(), dtype=float)
            u = perpendicular(k)
            u_ref = AngleAxis((lo + hi) / 2.0, k).rotation() @ u
            self._pairs.append(("line_to_line_angle", Line(joint.frame_on_child(), u), Line(joint.frame_on_parent(), u_ref)))
            self.row_names.append(f"{name}[{joint.name()}]")
            phis.append(phi)
            lows.append(lo + margin)
            highs.append(hi - margin)
        self.phi_safe = np.array(phis)
        self._lo, self._hi = np.array(lows), np.array(highs)
        self._qi = np.array([j.position_start() for j in joints], dtype=int)
        k = len(joints)
        self._spec = RowSpec(self.row_names, 2.0 - 2.0 * np.cos(self.phi_safe), np.ones(k, bool),
                             self.phi_safe.copy(), np.full(k, MEASURE_ANGLE))

    def pairs(self):
        return self._pairs

    def row_spec(self) -> RowSpec:
        return self._spec

    def margin(self, plant, context) -> np.ndarray:
        q = plant.GetPositions(context)[self._qi]
        return np.minimum(q - self._lo, self._hi - q)

    def margin_names(self) -> list[str]:
        return list(self.row_names)


__all__ = ["JointLimitsConstraintConfig", "JointLimitsConstraint", "perpendicular"]
