"""What the moving-obstacle kinds share (``moving_sphere``, ``moving_plane``).

The VFI of a moving obstacle (Marinho et al.'s residual, paper Sec. III with ``ζ ≠ 0``) splits
the distance rate into the robot's part and the obstacle's: ``Ḋ = J_D q̇ + ζ`` with
``ζ = ∇_c Dᵀ ċ`` (``c`` the obstacle's position), and ``D̈ = J_D q̈ + bias + ζ̇``. With
``obstacle_velocity: false`` the rows drop ``ζ`` and ``ζ̇`` — the robot then reacts only once the
distance has already shrunk, which the tests show is not enough. Lemma 1 covers static
obstacles only, so these rows are ``moving``: the referee reports them apart and the
controllers may soften them (never the others) when the QP has no solution.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.constraints.base import MEASURE_VALUE, Constraint, RowSpec
from vfi_drake.core.primitives import Plane, Point


class MovingObstacleConstraint(Constraint):
    """A robot point against an obstacle following ``config.trajectory``; one keep-out row."""

    moving: ClassVar[bool] = True

    def __init__(self, config, point: Point, plant: MultibodyPlant, D_safe: float, limit: float) -> None:
        self.name = config.name
        self.config = config
        self.point = point
        # The pair only registers the point's frame with the batch, for step.kinematics.state.
        self._pairs = [("point_to_plane", point, Plane(plant.world_frame(), (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)))]
        self._spec = RowSpec([self.name], np.array([D_safe]), np.array([False]), np.array([limit]),
                             np.array([MEASURE_VALUE]))

    def pairs(self):
        return self._pairs

    def obstacle_state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration of the obstacle at ``t``."""
        tr = self.config.trajectory
        return tr.position(t), tr.velocity_at(t), tr.acceleration(t)

    def moving_rows(self, step, D, J, bias, zeta, zeta_dot, measure):
        if not self.config.obstacle_velocity:
            zeta, zeta_dot = 0.0, 0.0
        return self._spec.rows(np.atleast_1d(D), np.atleast_2d(J), np.atleast_1d(bias), step, zeta=zeta,
                               zeta_dot=zeta_dot, measure=np.atleast_1d(measure), moving=True)


__all__ = ["MovingObstacleConstraint"]
