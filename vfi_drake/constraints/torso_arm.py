"""``kind: torso_arm`` — torso–forearm self-collision (eq. 13) with both lines moving.

The primary row is the squared line–line distance ``≥ d_safe²``. The lines are infinite, so
when their common perpendicular meets the forearm line outside the segment [elbow, hand] (or
the lines are parallel), the row switches to the squared point–line distance of whichever of
hand or elbow is closer to the torso line. At the segment ends the two distances and their
gradients coincide (the point–line distance bounds the line–line one from above and touches it
there), so the switch itself does not make the command jump.

Its margin is the distance from the forearm *segment* [elbow, hand] to the torso line, minus
``d_safe``, computed directly from the frame poses (not by the switch above).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np
from numba import njit
from pydrake.geometry import Cylinder, Rgba
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.constraints.base import (MEASURE_SQRT, BuildContext, Constraint, Drawing, RowSpec, world_line,
                                        world_point)
from vfi_drake.constraints.plane import z_to
from vfi_drake.core.config import require_positive
from vfi_drake.core.geometry import PARALLEL_EPS
from vfi_drake.core.primitive_configs import LineConfig, PointConfig
from vfi_drake.core.primitives import Line, Point

LINE_RGBA = Rgba(0.95, 0.6, 0.1, 0.6)
MODES = ("line_to_line", "point_to_line[hand]", "point_to_line[elbow]")


@dataclass
class TorsoArmConstraintConfig:
    """Torso line vs forearm line with ``d_safe`` (eq. 13), falling back to point–line with the
    hand or elbow (whichever is closer) when the lines' closest point lies off the forearm."""

    kind: Literal["torso_arm"] = "torso_arm"
    name: str = "torso_arm"
    torso_line: LineConfig = field(default_factory=lambda: LineConfig("torso_line"))
    forearm_line: LineConfig = field(default_factory=lambda: LineConfig("l_forearm_line"))
    elbow: PointConfig = field(default_factory=lambda: PointConfig("l_elbow"))
    hand: PointConfig = field(default_factory=lambda: PointConfig("l_hand"))
    d_safe: float = 0.07

    def __post_init__(self) -> None:
        require_positive("d_safe", self.d_safe)

    def build(self, plant: MultibodyPlant, context: BuildContext | None = None) -> TorsoArmConstraint:
        n = self.name
        return TorsoArmConstraint(n, self.torso_line.resolve(plant, f"{n}.torso_line"),
                                  self.forearm_line.resolve(plant, f"{n}.forearm_line"),
                                  self.elbow.resolve(plant, f"{n}.elbow"), self.hand.resolve(plant, f"{n}.hand"), self.d_safe)


def segment_line_distance(a: np.ndarray, b: np.ndarray, o: np.ndarray, d: np.ndarray) -> float:
    """Distance from the segment [a, b] to the infinite line through ``o`` along unit ``d``."""
    P = np.eye(3) - np.outer(d, d)
    wa, wab = P @ (a - o), P @ (b - a)
    den = float(wab @ wab)
    s = 0.0 if den < 1e-15 else float(np.clip(-(wa @ wab) / den, 0.0, 1.0))
    return float(np.linalg.norm(wa + s * wab))


@njit(cache=True)
def _select(xa, xb, values):
    """:meth:`TorsoArmConstraint.select` on the pairs' world coordinates (rows: line–line, hand,
    elbow); sums left to right."""
    oa0, oa1, oa2, la0, la1, la2 = xa[0, 0], xa[0, 1], xa[0, 2], xa[0, 3], xa[0, 4], xa[0, 5]
    ob0, ob1, ob2, lb0, lb1, lb2 = xb[0, 0], xb[0, 1], xb[0, 2], xb[0, 3], xb[0, 4], xb[0, 5]
    c0, c1, c2 = la1 * lb2 - la2 * lb1, la2 * lb0 - la0 * lb2, la0 * lb1 - la1 * lb0
    cc = c0 * c0 + c1 * c1 + c2 * c2
    if not cc < _PARALLEL_EPS2:
        w0, w1, w2 = oa0 - ob0, oa1 - ob1, oa2 - ob2
        b = la0 * lb0 + la1 * lb1 + la2 * lb2
        delta = la0 * w0 + la1 * w1 + la2 * w2
        eps_ = lb0 * w0 + lb1 * w1 + lb2 * w2
        A = la0 * la0 + la1 * la1 + la2 * la2
        C = lb0 * lb0 + lb1 * lb1 + lb2 * lb2
        s_forearm = (b * eps_ - C * delta) / (A * C - b * b)
        s_hand = la0 * (xa[1, 0] - oa0) + la1 * (xa[1, 1] - oa1) + la2 * (xa[1, 2] - oa2)
        s_elbow = la0 * (xa[2, 0] - oa0) + la1 * (xa[2, 1] - oa1) + la2 * (xa[2, 2] - oa2)
        if min(s_hand, s_elbow) <= s_forearm <= max(s_hand, s_elbow):
            return 0
    return 1 if values[1] <= values[2] else 2


_PARALLEL_EPS2 = PARALLEL_EPS**2


class TorsoArmConstraint(Constraint):
    """Torso–forearm self-collision VFI (module docstring)."""

    kind: ClassVar[str] = "torso_arm"

    def __init__(self, name: str, torso: Line, forearm: Line, elbow: Point, hand: Point, d_safe: float) -> None:
        self.name = name
        self.d_safe = d_safe
        self.torso, self.forearm, self.elbow, self.hand = torso, forearm, elbow, hand
        self._pairs = [
            ("line_to_line", forearm, torso),
            ("point_to_line", hand, torso),
            ("point_to_line", elbow, torso),
        ]
        safe = np.array([float(d_safe)])
        self._specs = [RowSpec([f"{name}:{m}"], safe**2, np.array([False]), safe, np.array([MEASURE_SQRT]))
                       for m in MODES]
        self.mode = MODES[0]
        X = np.zeros((3, 12))  # the kernel compiled (or loaded from cache) for the batch's views, here
        X[:, 3], X[:, 9] = 1.0, 0.0
        X[0, 10] = 1.0
        _select(X[:, :6], X[:, 6:], np.zeros(3))

    def pairs(self):
        return self._pairs

    def row_spec(self) -> RowSpec:
        # The three modes' rows differ only in their names (choose).
        return self._specs[0]

    def select(self, data) -> int:
        """Index of the pair that defines the row now (0 line–line, 1 hand, 2 elbow)."""
        # Compiled plain-float arithmetic on 3-vectors (this runs every control step). Same rules
        # as line_to_line_closest_parameters.
        return int(_select(data.xa, data.xb, data.values))

    def choose(self, data) -> tuple[tuple[int, ...], list[str]]:
        i = self.select(data)
        self.mode = MODES[i]
        return (i,), self._specs[i].names

    def rows(self, data, step):
        (i,), _ = self.choose(data)
        sl = slice(i, i + 1)
        return self._specs[i].rows(data.values[sl], data.jacobians[sl], data.biases[sl], step)

    def margin(self, plant, context) -> np.ndarray:
        o, d = world_line(plant, context, self.torso)
        dist = segment_line_distance(world_point(plant, context, self.elbow), world_point(plant, context, self.hand), o, d)
        return np.array([dist - self.d_safe])

    def drawings(self, plant, context) -> list[Drawing]:
        out = []
        for key, line, length, offset in (("torso", self.torso, 0.5, 0.0), ("forearm", self.forearm, 0.21, 0.105)):
            d = np.asarray(line.direction_F, float)
            out.append(Drawing(key, Cylinder(0.004, length), LINE_RGBA, line.frame,
                               RigidTransform(z_to(d), np.asarray(line.p_F, float) + offset * d)))
        return out


__all__ = ["TorsoArmConstraintConfig", "TorsoArmConstraint", "segment_line_distance"]
