"""Moving obstacles: spheres and planes whose pose follows a trajectory declared in the config.

The VFI of a moving obstacle (Marinho et al.'s residual, paper Sec. III with ``ζ ≠ 0``) splits
the distance rate into the robot's part and the obstacle's: ``Ḋ = J_D q̇ + ζ`` with
``ζ = ∇_c Dᵀ ċ`` (``c`` the obstacle's position), and ``D̈ = J_D q̈ + bias + ζ̇``.

- Sphere of ``radius`` around ``c(t)`` vs a robot point ``p`` (with ``point_radius``):
  ``D = ‖p − c‖²``, ``D_safe = (radius + point_radius + d_safe)²``, ``J_D = 2(p − c)ᵀ J_p``,
  ``ζ = −2(p − c)ᵀ ċ``, ``bias = 2(p − c)ᵀ a_p + 2‖ṗ‖²`` and
  ``ζ̇ = −2(p − c)ᵀ c̈ + 2‖ċ‖² − 4 ṗᵀ ċ`` (so that ``D̈ = 2(p − c)ᵀ(p̈ − c̈) + 2‖ṗ − ċ‖²``).
- Plane with fixed world ``normal`` through ``o(t)``: ``D = nᵀ(p − o)``, ``J_D = nᵀ J_p``,
  ``ζ = −nᵀ ȯ``, ``bias = nᵀ a_p``, ``ζ̇ = −nᵀ ö``.

With ``obstacle_velocity: false`` the rows drop ``ζ`` and ``ζ̇`` — the robot then reacts only
once the distance has already shrunk, which the tests show is not enough.

Trajectories (``trajectory.kind``): ``linear`` (constant velocity between ``t_start`` and
``t_stop``, at rest otherwise; the velocity steps at those instants, their impulses are not
modelled), ``sinusoid`` (``start + amplitude·sin(ω(t − t_start) + phase)``) and ``piecewise``
(a pydrake ``PiecewisePolynomial`` through ``positions`` at ``times``: first-order hold or a
cubic with zero end velocities).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.trajectories import PiecewisePolynomial

from vfi_drake.core.config import require, require_finite, require_nonnegative, require_positive
from vfi_drake.core.primitive_configs import PointConfig, finite_vec3
from vfi_drake.core.primitives import Plane, Point
from vfi_drake.core.vfi import vfi_rows

Vec3 = tuple[float, float, float]


@dataclass
class LinearTrajectoryConfig:
    """``c(t) = start + velocity·clip(t − t_start, 0, t_stop − t_start)`` (m, m/s, s)."""

    kind: Literal["linear"] = "linear"
    start: Vec3 = (0.0, 0.0, 0.0)
    velocity: Vec3 = (0.0, 0.0, 0.0)
    t_start: float = 0.0
    t_stop: float = math.inf

    def __post_init__(self) -> None:
        self.start, self.velocity = finite_vec3("start", self.start), finite_vec3("velocity", self.velocity)
        require_finite("t_start", self.t_start)
        require(self.t_stop > self.t_start, "t_stop", self.t_stop, f"must exceed t_start = {self.t_start}")

    def position(self, t: float) -> np.ndarray:
        s = min(max(t - self.t_start, 0.0), self.t_stop - self.t_start)
        return np.asarray(self.start) + s * np.asarray(self.velocity)

    def velocity_at(self, t: float) -> np.ndarray:
        moving = self.t_start <= t < self.t_stop
        return np.asarray(self.velocity) if moving else np.zeros(3)

    def acceleration(self, t: float) -> np.ndarray:
        return np.zeros(3)


@dataclass
class SinusoidTrajectoryConfig:
    """``c(t) = start + amplitude·sin(omega·(t − t_start) + phase)`` for ``t ≥ t_start``."""

    kind: Literal["sinusoid"] = "sinusoid"
    start: Vec3 = (0.0, 0.0, 0.0)
    amplitude: Vec3 = (0.0, 0.0, 0.0)
    omega: float = 1.0
    phase: float = 0.0
    t_start: float = 0.0

    def __post_init__(self) -> None:
        self.start, self.amplitude = finite_vec3("start", self.start), finite_vec3("amplitude", self.amplitude)
        require_positive("omega", self.omega)
        require_finite("phase", self.phase)
        require_finite("t_start", self.t_start)

    def _arg(self, t: float) -> float:
        return self.omega * max(t - self.t_start, 0.0) + self.phase

    def position(self, t: float) -> np.ndarray:
        return np.asarray(self.start) + np.asarray(self.amplitude) * math.sin(self._arg(t))

    def velocity_at(self, t: float) -> np.ndarray:
        if t < self.t_start:
            return np.zeros(3)
        return np.asarray(self.amplitude) * self.omega * math.cos(self._arg(t))

    def acceleration(self, t: float) -> np.ndarray:
        if t < self.t_start:
            return np.zeros(3)
        return -np.asarray(self.amplitude) * self.omega**2 * math.sin(self._arg(t))


@dataclass
class PiecewiseTrajectoryConfig:
    """Through ``positions`` at ``times`` (a pydrake PiecewisePolynomial), held outside them."""

    kind: Literal["piecewise"] = "piecewise"
    times: list[float] = field(default_factory=lambda: [0.0, 1.0])
    positions: list[Vec3] = field(default_factory=lambda: [(0.0, 0.0, 0.0), (0.0, 0.0, 0.0)])
    interpolation: Literal["linear", "cubic"] = "linear"

    def __post_init__(self) -> None:
        require(len(self.times) >= 2 and len(self.times) == len(self.positions), "times", self.times,
                f"needs ≥ 2 entries, one per position ({len(self.positions)} positions)")
        require(bool(np.all(np.diff(self.times) > 0)), "times", self.times, "must increase strictly")
        self.positions = [finite_vec3(f"positions[{i}]", p) for i, p in enumerate(self.positions)]
        t = np.asarray(self.times, float)
        P = np.asarray(self.positions, float).T
        if self.interpolation == "linear":
            self._pp = PiecewisePolynomial.FirstOrderHold(t, P)
        else:
            self._pp = PiecewisePolynomial.CubicWithContinuousSecondDerivatives(t, P, np.zeros(3), np.zeros(3))
        self._d1 = self._pp.derivative(1)
        self._d2 = self._pp.derivative(2)

    def _inside(self, t: float) -> bool:
        return self.times[0] <= t < self.times[-1]

    def position(self, t: float) -> np.ndarray:
        t = min(max(t, self.times[0]), self.times[-1])
        return self._pp.value(t).ravel()

    def velocity_at(self, t: float) -> np.ndarray:
        return self._d1.value(t).ravel() if self._inside(t) else np.zeros(3)

    def acceleration(self, t: float) -> np.ndarray:
        return self._d2.value(t).ravel() if self._inside(t) else np.zeros(3)


TrajectoryConfig = LinearTrajectoryConfig | SinusoidTrajectoryConfig | PiecewiseTrajectoryConfig


@dataclass
class MovingSphereConstraintConfig:
    """Keep robot ``point`` (radius ``point_radius``) ``d_safe`` away from a sphere of ``radius``
    whose centre follows ``trajectory``; ``obstacle_velocity: false`` drops ``ζ``, ``ζ̇``."""

    kind: Literal["moving_sphere"] = "moving_sphere"
    name: str = "moving_sphere"
    point: PointConfig = field(default_factory=lambda: PointConfig("l_hand"))
    point_radius: float = 0.0
    radius: float = 0.05
    d_safe: float = 0.01
    trajectory: TrajectoryConfig = field(default_factory=LinearTrajectoryConfig)
    obstacle_velocity: bool = True

    def __post_init__(self) -> None:
        require_nonnegative("point_radius", self.point_radius)
        require_nonnegative("radius", self.radius)
        require_nonnegative("d_safe", self.d_safe)

    def build(self, plant: MultibodyPlant, **_) -> "MovingSphereConstraint":
        return MovingSphereConstraint(self, self.point.resolve(plant, f"{self.name}.point"), plant)


@dataclass
class MovingPlaneConstraintConfig:
    """Keep robot ``point`` ``d_safe`` on the ``normal`` side of a world plane whose origin
    follows ``trajectory`` (the plane translates; its normal is fixed)."""

    kind: Literal["moving_plane"] = "moving_plane"
    name: str = "moving_plane"
    point: PointConfig = field(default_factory=lambda: PointConfig("l_hand"))
    normal: Vec3 = (0.0, 0.0, 1.0)
    d_safe: float = 0.01
    trajectory: TrajectoryConfig = field(default_factory=LinearTrajectoryConfig)
    obstacle_velocity: bool = True

    def __post_init__(self) -> None:
        self.normal = finite_vec3("normal", self.normal)
        require(float(np.linalg.norm(self.normal)) > 1e-9, "normal", self.normal, "must not be zero-length")
        require_nonnegative("d_safe", self.d_safe)

    def build(self, plant: MultibodyPlant, **_) -> "MovingPlaneConstraint":
        return MovingPlaneConstraint(self, self.point.resolve(plant, f"{self.name}.point"), plant)


# After the configs: constraints.py imports them for its ConstraintConfig union.
from vfi_drake.constraints.base import Constraint, RowBlock  # noqa: E402


class _MovingObstacle(Constraint):
    def __init__(self, config, point: Point, plant: MultibodyPlant) -> None:
        self.name = config.name
        self.config = config
        self.point = point
        # The pair only registers the point's frame with the batch, for step.kinematics.state.
        self._pairs = [("point_to_plane", point, Plane(plant.world_frame(), (0.0, 0.0, 1.0), (0.0, 0.0, 0.0)))]

    def pairs(self):
        return self._pairs

    def obstacle_state(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position, velocity and acceleration of the obstacle at ``t``."""
        tr = self.config.trajectory
        return tr.position(t), tr.velocity_at(t), tr.acceleration(t)

    def _block(self, step, D, D_safe, J, bias, zeta, zeta_dot, measure, limit) -> RowBlock:
        if not self.config.obstacle_velocity:
            zeta, zeta_dot = 0.0, 0.0
        D, D_safe, J = np.atleast_1d(D), np.atleast_1d(D_safe), np.atleast_2d(J)
        rate = J @ step.v + zeta
        keep_in = np.array([False])
        A, b = vfi_rows(step.order, keep_in, D, D_safe, J, step.gains, rate=rate, bias=np.atleast_1d(bias),
                        zeta=zeta, zeta_dot=zeta_dot, dt=step.dt)
        return RowBlock(A, b, [self.name], np.atleast_1d(measure), np.atleast_1d(limit), keep_in, rate, D, D_safe,
                        moving=True)


class MovingSphereConstraint(_MovingObstacle):
    """Squared point–moving-sphere VFI with the obstacle terms ζ, ζ̇ (module docstring)."""

    def __init__(self, config: MovingSphereConstraintConfig, point: Point, plant: MultibodyPlant) -> None:
        super().__init__(config, point, plant)
        self.radius_sum = config.radius + config.point_radius
        self._safe = self.radius_sum + config.d_safe

    def surface_distance(self, p: np.ndarray, t: float) -> float:
        """Distance between the point's ball and the sphere at ``t`` (the referee's measure)."""
        return float(np.linalg.norm(np.asarray(p) - self.config.trajectory.position(t))) - self.radius_sum

    def rows(self, data, step) -> RowBlock:
        p, J_p, a_p = step.kinematics.state(self.point)
        c, c_dot, c_ddot = self.obstacle_state(step.t)
        r = p - c
        p_dot = J_p @ step.v
        D = float(r @ r)
        J = 2.0 * r @ J_p
        zeta = float(-2.0 * r @ c_dot)
        bias = float(2.0 * r @ a_p + 2.0 * p_dot @ p_dot)
        zeta_dot = float(-2.0 * r @ c_ddot + 2.0 * c_dot @ c_dot - 4.0 * p_dot @ c_dot)
        return self._block(step, D, self._safe**2, J, bias, zeta, zeta_dot,
                           math.sqrt(D) - self.radius_sum, self.config.d_safe)


class MovingPlaneConstraint(_MovingObstacle):
    """Point vs translating plane VFI with the obstacle terms ζ, ζ̇ (module docstring)."""

    def __init__(self, config: MovingPlaneConstraintConfig, point: Point, plant: MultibodyPlant) -> None:
        super().__init__(config, point, plant)
        self.normal = np.asarray(config.normal) / np.linalg.norm(config.normal)

    def signed_distance(self, p: np.ndarray, t: float) -> float:
        return float(self.normal @ (np.asarray(p) - self.config.trajectory.position(t)))

    def rows(self, data, step) -> RowBlock:
        p, J_p, a_p = step.kinematics.state(self.point)
        o, o_dot, o_ddot = self.obstacle_state(step.t)
        n = self.normal
        D = float(n @ (p - o))
        return self._block(step, D, self.config.d_safe, n @ J_p, float(n @ a_p), float(-n @ o_dot),
                           float(-n @ o_ddot), D, self.config.d_safe)


__all__ = [
    "LinearTrajectoryConfig",
    "SinusoidTrajectoryConfig",
    "PiecewiseTrajectoryConfig",
    "TrajectoryConfig",
    "MovingSphereConstraintConfig",
    "MovingPlaneConstraintConfig",
    "MovingSphereConstraint",
    "MovingPlaneConstraint",
]
