"""Trajectories of moving obstacles (and anything else that moves on its own), as typed configs
with position, velocity and acceleration at any time.

``linear`` (constant velocity between ``t_start`` and ``t_stop``, at rest otherwise; the
velocity steps at those instants, their impulses are not modelled), ``sinusoid``
(``start + amplitude·sin(ω(t − t_start) + phase)``) and ``piecewise`` (a pydrake
``PiecewisePolynomial`` through ``positions`` at ``times``: first-order hold or a cubic with zero
end velocities).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydrake.trajectories import PiecewisePolynomial

from vfi_drake.core.config import require, require_finite, require_positive
from vfi_drake.core.primitive_configs import finite_vec3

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


__all__ = ["LinearTrajectoryConfig", "SinusoidTrajectoryConfig", "PiecewiseTrajectoryConfig", "TrajectoryConfig", "Vec3"]
