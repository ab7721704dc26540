"""The task protocol: what every task kind declares, and the target it drives the robot to.

A task kind is one module (``vfi_drake/control/tasks/<kind>.py``) holding a typed config
(scenario ``kind`` key, validated on construction, ``build(plant) -> Task``) and, unless it
reuses one, its :class:`Task`. A built task has ``size`` rows and declares

- :meth:`Task.pairs`: primitive pairs it wants evaluated in the controller's
  :class:`~vfi_drake.core.distances.DistanceBatch`, with the constraints' (the paper's task is a
  point–plane distance); kinds computed from the plant directly declare none;
- :meth:`Task.unweighted`: at one step, the error ``x̃`` (m rows), its Jacobian ``J`` (m × nv,
  w.r.t. the plant's velocities), the drift ``J̇v`` (asked for at the torque level) and the
  target's motion in the error's coordinates, ``ẋ_d`` and ``ẍ_d``, with
  ``x̃̇ = J v − ẋ_d`` and ``x̃̈ = J v̇ + J̇v − ẍ_d``;
- its target (:class:`Target`): the vector ``x_d`` in the kind's own coordinates (a distance,
  a position, ``[xyz, rpy]`` for a pose, joint positions, …) with its first two time
  derivatives, held, moved by :meth:`Task.set_target` or following trajectories;
- ``levels``: the row ranges of its priority levels (one for every kind but ``priorities``).

:meth:`Task.evaluate` applies the kind's per-row weights (``x̃``, ``J`` and every rate scaled
alike: the weighted error obeys the same equations).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.core.config import ConfigError, require
from vfi_drake.core.trajectories import TrajectoryConfig


def check_weights(name: str, weights, size: int | None = None, all_zero: bool = False) -> tuple[float, ...]:
    """``weights`` as a tuple of finite numbers ≥ 0 (``size`` of them if given), not all zero
    unless ``all_zero`` (a part of a task whose other part has weight)."""
    arr = np.atleast_1d(np.asarray(weights, dtype=float))
    require(arr.ndim == 1 and (size is None or arr.shape == (size,)), name, weights,
            f"must be {size} numbers" if size else "must be a list of numbers")
    require(bool(np.all(np.isfinite(arr))) and bool(np.all(arr >= 0.0)), name, weights, "must be finite and >= 0")
    require(all_zero or bool(np.any(arr > 0.0)), name, weights, "must not all be zero")
    return tuple(float(w) for w in arr)


@dataclass
class TaskInput:
    """What a task reads at one control step: the controller plant's context (positions and
    velocities set), the time, the batch rows of its pairs and whether the drift is needed."""

    plant: MultibodyPlant
    context: object
    t: float
    values: np.ndarray
    jacobians: np.ndarray
    biases: np.ndarray
    drift: bool

    def part(self, rows: slice) -> "TaskInput":
        """The same step for the pairs ``rows`` of this task's (a subtask's share)."""
        return TaskInput(self.plant, self.context, self.t, self.values[rows], self.jacobians[rows],
                         self.biases[rows], self.drift)


@dataclass
class TaskEvaluation:
    """One step of a task (m rows): ``error`` x̃, ``jacobian`` J (m, nv), ``drift`` J̇v (``None``
    unless asked for), ``target_rate`` ẋ_d and ``target_acceleration`` ẍ_d in the error's
    coordinates (``None``: the target does not move), with ``x̃̇ = J v − ẋ_d`` and
    ``x̃̈ = J v̇ + J̇v − ẍ_d``."""

    error: np.ndarray
    jacobian: np.ndarray
    drift: np.ndarray | None = None
    target_rate: np.ndarray | None = None
    target_acceleration: np.ndarray | None = None

    def scaled(self, w: np.ndarray) -> "TaskEvaluation":
        """Every row multiplied by its weight ``w``."""
        s = (lambda x: None if x is None else w * x)
        return TaskEvaluation(w * self.error, w[:, None] * self.jacobian, s(self.drift), s(self.target_rate),
                              s(self.target_acceleration))

    @staticmethod
    def stack(parts: list["TaskEvaluation"], nv: int) -> "TaskEvaluation":
        """The rows of ``parts`` one after the other; a rate missing in some part is zero there."""
        if len(parts) == 1:
            return parts[0]

        def cat(name: str):
            got = [getattr(p, name) for p in parts]
            if all(g is None for g in got):
                return None
            return np.concatenate([np.zeros(p.error.shape) if g is None else g for p, g in zip(parts, got)])

        jac = np.concatenate([p.jacobian for p in parts]) if parts else np.zeros((0, nv))
        return TaskEvaluation(np.concatenate([p.error for p in parts]), jac, cat("drift"), cat("target_rate"),
                              cat("target_acceleration"))


@dataclass
class TargetState:
    """A target vector and its first two time derivatives; ``moving`` unless both are zero and
    nothing drives it."""

    x: np.ndarray
    rate: np.ndarray
    acceleration: np.ndarray
    moving: bool


class Target:
    """A task's desired value ``x_d`` (the kind's own coordinates) and its motion.

    ``motions`` are ``(start, trajectory)``: the trajectory (the moving obstacles' forms,
    :mod:`vfi_drake.core.trajectories`) drives the three entries from ``start``. :meth:`set`
    replaces the target with a held value (and given rates): the trajectories stop."""

    def __init__(self, label: str, x_d, motions: list[tuple[int, TrajectoryConfig]] | None = None) -> None:
        self.label = label
        self._x = np.asarray(x_d, dtype=float).reshape(-1).copy()
        self._rate = np.zeros_like(self._x)
        self._acc = np.zeros_like(self._x)
        self._moving = False  # any nonzero rate or acceleration (set() keeps it; at() reads it)
        self._motions = list(motions or [])
        for start, _ in self._motions:
            if not 0 <= start <= self._x.size - 3:
                raise ConfigError(f"{label}: a trajectory drives 3 entries from {start}, the target has {self._x.size}")

    @property
    def size(self) -> int:
        return self._x.size

    @property
    def x_d(self) -> np.ndarray:
        """The held value (the trajectories' starting value when they drive it)."""
        return self._x

    @property
    def follows_trajectory(self) -> bool:
        return bool(self._motions)

    def set(self, x_d, rate=None, acceleration=None) -> None:
        def vec(name, value):
            arr = np.asarray(value, dtype=float).reshape(-1)
            if arr.shape != self._x.shape or not np.all(np.isfinite(arr)):
                raise ValueError(f"task target {name} = {np.asarray(value).tolist()!r}: needs {self._x.size} "
                                 f"finite numbers ({self.label})")
            return arr.copy()

        x = vec("x_d", x_d)
        r = np.zeros_like(x) if rate is None else vec("rate", rate)
        a = np.zeros_like(x) if acceleration is None else vec("acceleration", acceleration)
        self._x, self._rate, self._acc = x, r, a
        self._moving = bool(r.any() or a.any())
        self._motions = []

    def at(self, t: float) -> TargetState:
        """The target at time ``t``."""
        if not self._motions:
            return TargetState(self._x, self._rate, self._acc, self._moving)
        x, r, a = self._x.copy(), self._rate.copy(), self._acc.copy()
        for start, traj in self._motions:
            sl = slice(start, start + 3)
            x[sl], r[sl], a[sl] = traj.position(t), traj.velocity_at(t), traj.acceleration(t)
        return TargetState(x, r, a, True)


class Task(ABC):
    """A built task (module docstring): ``size`` rows, a :class:`Target`, per-row weights."""

    def __init__(self, kind: str, size: int, target: Target, weights=None) -> None:
        self.kind = kind
        self._size = int(size)
        self.target = target
        w = None if weights is None else np.asarray(weights, dtype=float).reshape(-1)
        if w is not None and w.shape != (self._size,):
            raise ValueError(f"{kind} task: {w.size} weights for {self._size} rows")
        # Unit weights change no number: they are not applied at all.
        self.weights = None if w is None or np.all(w == 1.0) else w

    @property
    def size(self) -> int:
        """Rows of the task."""
        return self._size

    @property
    def levels(self) -> list[slice]:
        """Row ranges of the priority levels, highest first (one level: the whole task)."""
        return [slice(0, self._size)]

    @property
    def x_d(self) -> np.ndarray:
        """The target vector (the kind's own coordinates)."""
        return self.target.x_d

    def pairs(self) -> list:
        """Primitive pairs evaluated in the controller's batch (rows of :class:`TaskInput`)."""
        return []

    def set_target(self, x_d, rate=None, acceleration=None) -> None:
        """Move the target ``x_d`` (with its rates, zero if not given); takes effect at the next
        step and stops any trajectory."""
        self.target.set(x_d, rate, acceleration)

    @abstractmethod
    def unweighted(self, data: TaskInput) -> TaskEvaluation:
        """The task's rows at one step, before its weights."""

    def evaluate(self, data: TaskInput) -> TaskEvaluation:
        """The task's rows at one step, weighted."""
        ev = self.unweighted(data)
        return ev if self.weights is None else ev.scaled(self.weights)


class PairTask(Task):
    """A task whose rows are the values of primitive pairs in the controller's batch, in the
    target's coordinates: ``x̃ = D − x_d``, ``J = J_D``, ``J̇v`` = the pairs' biases."""

    def __init__(self, kind: str, pairs: list, target: Target, weights=None) -> None:
        super().__init__(kind, len(pairs), target, weights)
        if target.size != len(pairs):
            raise ValueError(f"{kind} task: {target.size} target entries for {len(pairs)} pairs")
        self._pairs = list(pairs)

    def pairs(self) -> list:
        return list(self._pairs)

    def unweighted(self, data: TaskInput) -> TaskEvaluation:
        target = self.target.at(data.t)
        ev = TaskEvaluation(data.values - target.x, data.jacobians, data.biases if data.drift else None)
        if target.moving:
            ev.target_rate, ev.target_acceleration = target.rate, target.acceleration
        return ev


__all__ = ["PairTask", "Target", "TargetState", "Task", "TaskEvaluation", "TaskInput", "check_weights"]
