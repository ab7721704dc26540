"""``kind: joint_bounds`` — plain joint-space bounds as VFIs, the usual alternative to the
paper's line-angle joint limits: ``q_max − margin − q ≥ 0`` and ``q − q_min − margin ≥ 0``, two
rows a joint, no primitive pairs."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar, Literal

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint

from vfi_drake.constraints.base import (MEASURE_VALUE, BuildContext, Constraint, RowSpec, joint_names_or_controlled,
                                        revolute_joint)
from vfi_drake.core.config import require_nonnegative


@dataclass
class JointBoundsConstraintConfig:
    """Plain joint-space bounds ``q_min + margin ≤ q ≤ q_max − margin`` as VFIs (two rows a joint)."""

    kind: Literal["joint_bounds"] = "joint_bounds"
    name: str = "joint_bounds"
    joints: list[str] | None = None
    margin: float = 0.0

    def __post_init__(self) -> None:
        require_nonnegative("margin", self.margin)

    def build(self, plant: MultibodyPlant, context: BuildContext | None = None) -> JointBoundsConstraint:
        names = joint_names_or_controlled(self.joints, context)
        return JointBoundsConstraint(self.name, [revolute_joint(plant, n, f"{self.name}.joints") for n in names],
                                     self.margin, plant.num_velocities())


class JointBoundsConstraint(Constraint):
    """Rows ``D = (q_max − margin − q, q − q_min − margin) ≥ 0`` with constant Jacobians."""

    kind: ClassVar[str] = "joint_bounds"
    margin_unit = "rad"

    def __init__(self, name: str, joints: list[RevoluteJoint], margin: float, nv: int) -> None:
        self.name = name
        self._qi = np.array([j.position_start() for j in joints], dtype=int)
        vi = np.array([j.velocity_start() for j in joints], dtype=int)
        self._lo = np.array([j.position_lower_limits()[0] for j in joints]) + margin
        self._hi = np.array([j.position_upper_limits()[0] for j in joints]) - margin
        n = len(joints)
        self._J = np.zeros((2 * n, nv))
        self._J[np.arange(n), vi] = -1.0
        self._J[n + np.arange(n), vi] = 1.0
        self.joint_names = [j.name() for j in joints]
        self.row_names = [f"{name}[{j}].upper" for j in self.joint_names] + [f"{name}[{j}].lower" for j in self.joint_names]
        zeros = np.zeros(2 * n)
        self._spec = RowSpec(self.row_names, zeros, np.zeros(2 * n, bool), zeros, np.full(2 * n, MEASURE_VALUE))
        self._zeros = zeros

    def pairs(self):
        return []

    def rows(self, data, step):
        qj = step.q[self._qi]
        D = np.concatenate([self._hi - qj, qj - self._lo])
        return self._spec.rows(D, self._J, self._zeros, step)

    def margin(self, plant, context) -> np.ndarray:
        q = plant.GetPositions(context)[self._qi]
        return np.minimum(q - self._lo, self._hi - q)

    def margin_names(self) -> list[str]:
        return [f"{self.name}[{j}]" for j in self.joint_names]


__all__ = ["JointBoundsConstraintConfig", "JointBoundsConstraint"]
