"""VFI constraints: each a small typed config that yields named linear rows ``A u ≤ b``.

A constraint declares the primitive pairs it needs (evaluated for all constraints at once by the
controller's :class:`~vfi_drake.DistanceBatch`) and turns their values, Jacobians and drifts into
rows with :func:`~vfi_drake.core.vfi.vfi_rows`. Rows are in terms of the plant's full velocity vector;
the controller keeps the columns of the joints it controls.

Constraint kinds (``kind`` key in scenario files):

- ``plane`` — point vs plane, signed distance (eq. 14; the four lateral planes of Fig. 2).
- ``sphere`` — point vs sphere centre, squared distance, radius folded into ``d_safe``.
- ``cylinder`` — point vs infinite cylinder axis, squared distance.
- ``cone`` — line-to-line angle between a robot line and a reference line (eqs. 9–12).
- ``joint_limits`` — one line-angle row per joint, reference fixed in the parent frame (Sec. V).
- ``joint_bounds`` — plain joint-space bounds, two rows per joint (the usual alternative).
- ``torso_arm`` — torso line vs forearm line with the point–line fallback (eq. 13).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint

from vfi_drake.core.config import ConfigError, require, require_nonnegative, require_positive
from vfi_drake.core.geometry import PARALLEL_EPS
from vfi_drake.core.primitive_configs import LineConfig, PlaneConfig, PointConfig
from vfi_drake.core.primitives import Line, Point
from vfi_drake.core.vfi import Side, VfiGains, vfi_rhs

Pair = tuple[str, object, object]


@dataclass
class RowBlock:
    """Rows ``A u ≤ b`` of one constraint, with a name and a human-readable measure per row.

    ``measure`` is the row's distance in metres or angle in radians; ``limit`` the safe value in
    the same unit; ``A`` is (r, nv) over the plant's full velocity vector. ``moving``: the rows
    keep the robot from an obstacle that moves on its own (``obstacles``), which Lemma 1 does not
    cover; when the QP is infeasible the controllers may soften these rows, never the others
    (``ControllerConfig.soften_moving_on_infeasible``).
    """

    A: np.ndarray
    b: np.ndarray
    names: list[str]
    measure: np.ndarray
    limit: np.ndarray
    keep_in: np.ndarray
    rate: np.ndarray
    D: np.ndarray
    D_safe: np.ndarray
    moving: bool = False


@dataclass
class PairData:
    """The slice of a batch evaluation belonging to one constraint (k pairs)."""

    values: np.ndarray
    jacobians: np.ndarray
    biases: np.ndarray
    xa: np.ndarray
    xb: np.ndarray


@dataclass
class StepState:
    """What a constraint may use besides its pairs: the time, the robot state, the VFI order and
    gains, and the step's kinematics cache (``kinematics.state(primitive)`` gives world
    coordinates, Jacobian and bias of any primitive on a frame of the batch)."""

    t: float
    q: np.ndarray
    v: np.ndarray
    order: int
    gains: VfiGains
    kinematics: object = None
    dt: float = 0.0  # control period for the first-order discrete-time correction (vfi.vfi_rhs)


class Constraint(ABC):
    """Base class: build once against a plant, then produce rows every step."""

    name: str

    @abstractmethod
    def pairs(self) -> list[Pair]:
        """Primitive pairs to evaluate each step (kind, a, b)."""

    @abstractmethod
    def rows(self, data: PairData, step: StepState) -> RowBlock:
        """Rows for the current step."""

    def vector_spec(self) -> "VectorSpec | None":
        """Static per-row data if this constraint's rows are the plain VFI rows of its pairs
        (one row per pair, ``D`` = pair value, fixed ``D_safe``/side/limit), so the controller
        can assemble them together with other such constraints in a few vectorised operations;
        ``None`` (the default) means: call :meth:`rows` every step."""
        return None


#: :attr:`VectorSpec.measure_kind` codes: the measure is ``D`` itself, ``√D`` (squared
#: distances) or the angle ``arccos(1 − D/2)`` (line-to-line angle rows).
MEASURE_VALUE, MEASURE_SQRT, MEASURE_ANGLE = 0, 1, 2


@dataclass
class VectorSpec:
    """What :meth:`Constraint.vector_spec` returns: one entry per row (= per pair), in pair order."""

    names: list[str]
    D_safe: np.ndarray
    keep_in: np.ndarray
    limit: np.ndarray
    measure_kind: np.ndarray


def _own_rows(obj, cls) -> bool:
    # A subclass that overrides rows() may build anything: it must not take the vectorised path.
    return type(obj).rows is cls.rows


def _block(row_names, D, D_safe, J, bias, step: StepState, keep_in, measure, limit) -> RowBlock:
    # A = sign·J, b from vfi_rhs (eqs. 5–7), sign = +1 for keep-in rows, −1 for keep-out rows.
    D = np.asarray(D, dtype=float)
    D_safe = np.asarray(D_safe, dtype=float)
    keep_in = np.asarray(keep_in, dtype=bool)
    rate = J @ step.v
    b = vfi_rhs(step.order, keep_in, D - D_safe, step.gains, rate=rate, bias=bias, dt=step.dt)
    sign = np.where(keep_in, 1.0, -1.0)
    return RowBlock(sign[:, None] * J, b, row_names if isinstance(row_names, list) else list(row_names),
                    np.asarray(measure, float), np.asarray(limit, float), keep_in, rate, D, D_safe)


def _side_is_in(side: Side) -> bool:
    return side == "keep_in"


def _angle_from_f(f: np.ndarray) -> np.ndarray:
    # Only for reporting: the constraint itself never takes arccos (eq. 9's point).
    return np.arccos(np.clip(1.0 - np.asarray(f) / 2.0, -1.0, 1.0))


# --------------------------------------------------------------------------- configs


@dataclass
class PlaneConstraintConfig:
    """Point vs plane (eq. 14). ``keep_out`` keeps the point's signed distance ``nᵀ(p − o) ≥ d_safe``
    (on the normal's side); ``keep_in`` keeps it ``≤ d_safe``."""

    kind: Literal["plane"] = "plane"
    name: str = "plane"
    point: PointConfig = field(default_factory=lambda: PointConfig("l_hand"))
    plane: PlaneConfig = field(default_factory=PlaneConfig)
    d_safe: float = 0.01
    side: Side = "keep_out"

    def __post_init__(self) -> None:
        require_nonnegative("d_safe", self.d_safe)

    def build(self, plant: MultibodyPlant, **_) -> "PlaneConstraint":
        return PlaneConstraint(self, self.point.resolve(plant, f"{self.name}.point"), self.plane.resolve(plant, f"{self.name}.plane"))


def _check_radial(cfg) -> None:
    """Validation shared by the sphere and cylinder configs."""
    require_nonnegative("radius", cfg.radius)
    require_nonnegative("point_radius", cfg.point_radius)
    require_nonnegative("d_safe", cfg.d_safe)
    if cfg.side == "keep_in":
        require(cfg.radius - cfg.point_radius - cfg.d_safe > 0, "radius", cfg.radius,
                "keep_in needs radius > point_radius + d_safe")


def _radial_safe(cfg) -> float:
    """Safe distance from the centre (point or axis): radii folded into ``d_safe``."""
    if cfg.side == "keep_out":
        return cfg.radius + cfg.point_radius + cfg.d_safe
    return cfg.radius - cfg.point_radius - cfg.d_safe


@dataclass
class SphereConstraintConfig:
    """Point (with radius ``point_radius``) vs a sphere of ``radius`` around ``center``."""

    kind: Literal["sphere"] = "sphere"
    name: str = "sphere"
    point: PointConfig = field(default_factory=lambda: PointConfig("l_hand"))
    center: PointConfig = field(default_factory=PointConfig)
    radius: float = 0.05
    point_radius: float = 0.0
    d_safe: float = 0.01
    side: Side = "keep_out"

    def __post_init__(self) -> None:
        _check_radial(self)

    def build(self, plant: MultibodyPlant, **_) -> "PointDistanceConstraint":
        return PointDistanceConstraint(self.name, "point_to_point", self.point.resolve(plant, f"{self.name}.point"),
                                       self.center.resolve(plant, f"{self.name}.center"), _radial_safe(self), self.side)


@dataclass
class CylinderConstraintConfig:
    """Point (with radius ``point_radius``) vs an infinite cylinder of ``radius`` about ``axis``."""

    kind: Literal["cylinder"] = "cylinder"
    name: str = "cylinder"
    point: PointConfig = field(default_factory=lambda: PointConfig("l_hand"))
    axis: LineConfig = field(default_factory=LineConfig)
    radius: float = 0.05
    point_radius: float = 0.0
    d_safe: float = 0.01
    side: Side = "keep_out"

    def __post_init__(self) -> None:
        _check_radial(self)

    def build(self, plant: MultibodyPlant, **_) -> "PointDistanceConstraint":
        return PointDistanceConstraint(self.name, "point_to_line", self.point.resolve(plant, f"{self.name}.point"),
                                       self.axis.resolve(plant, f"{self.name}.axis"), _radial_safe(self), self.side)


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
        require_finite_angle("phi_safe", self.phi_safe)

    def build(self, plant: MultibodyPlant, **_) -> "ConeConstraint":
        return ConeConstraint(self.name, self.line.resolve(plant, f"{self.name}.line"),
                              self.reference.resolve(plant, f"{self.name}.reference"), self.phi_safe)


def require_finite_angle(name: str, value: float) -> None:
    require_positive(name, value)
    require(value <= np.pi, name, value, "must be in (0, π]")


@dataclass
class JointLimitsConstraintConfig:
    """One line-angle row per revolute joint (Sec. V); ``joints`` defaults to the controlled ones.

    ``margin`` (rad) shrinks each range symmetrically.
    """

    kind: Literal["joint_limits"] = "joint_limits"
    name: str = "joint_limits"
    joints: list[str] | None = None
    margin: float = 0.0

    def __post_init__(self) -> None:
        require_nonnegative("margin", self.margin)

    def build(self, plant: MultibodyPlant, *, controlled_joints: list[str], **_) -> "JointLimitsConstraint":
        names = list(self.joints) if self.joints is not None else list(controlled_joints)
        return JointLimitsConstraint(self.name, [_revolute(plant, n, f"{self.name}.joints") for n in names], self.margin)


@dataclass
class JointBoundsConstraintConfig:
    """Plain joint-space bounds ``q_min + margin ≤ q ≤ q_max − margin`` as VFIs (two rows a joint)."""

    kind: Literal["joint_bounds"] = "joint_bounds"
    name: str = "joint_bounds"
    joints: list[str] | None = None
    margin: float = 0.0

    def __post_init__(self) -> None:
        require_nonnegative("margin", self.margin)

    def build(self, plant: MultibodyPlant, *, controlled_joints: list[str], **_) -> "JointBoundsConstraint":
        names = list(self.joints) if self.joints is not None else list(controlled_joints)
        return JointBoundsConstraint(self.name, [_revolute(plant, n, f"{self.name}.joints") for n in names], self.margin, plant.num_velocities())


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

    def build(self, plant: MultibodyPlant, **_) -> "TorsoArmConstraint":
        n = self.name
        return TorsoArmConstraint(n, self.torso_line.resolve(plant, f"{n}.torso_line"),
                                  self.forearm_line.resolve(plant, f"{n}.forearm_line"),
                                  self.elbow.resolve(plant, f"{n}.elbow"), self.hand.resolve(plant, f"{n}.hand"), self.d_safe)


from vfi_drake.constraints.scene_collision import SceneCollisionConstraintConfig  # noqa: E402 - needs the base classes above
from vfi_drake.constraints.obstacles import MovingPlaneConstraintConfig, MovingSphereConstraintConfig  # noqa: E402

ConstraintConfig = (
    PlaneConstraintConfig
    | SphereConstraintConfig
    | CylinderConstraintConfig
    | ConeConstraintConfig
    | JointLimitsConstraintConfig
    | JointBoundsConstraintConfig
    | TorsoArmConstraintConfig
    | SceneCollisionConstraintConfig
    | MovingSphereConstraintConfig
    | MovingPlaneConstraintConfig
)


def _revolute(plant: MultibodyPlant, name: str, field_name: str) -> RevoluteJoint:
    if not plant.HasJointNamed(name):
        known = [plant.get_joint(j).name() for j in plant.GetJointIndices()]
        raise ConfigError(f"{field_name}: joint {name!r} does not exist (known: {known})")
    joint = plant.GetJointByName(name)
    if not isinstance(joint, RevoluteJoint):
        raise ConfigError(f"{field_name}: joint {name!r} is a {type(joint).__name__}, not revolute")
    return joint


# --------------------------------------------------------------------------- constraints


class PlaneConstraint(Constraint):
    """Point–plane VFI (eq. 14): ``D = nᵀ(p − o)``, ``D_safe = d_safe``."""

    def __init__(self, config: PlaneConstraintConfig, point: Point, plane) -> None:
        self.name = config.name
        self.config = config
        self._pairs = [("point_to_plane", point, plane)]

    def pairs(self) -> list[Pair]:
        return self._pairs

    def rows(self, data, step):
        keep_in = np.array([_side_is_in(self.config.side)])
        safe = np.array([self.config.d_safe])
        return _block([self.name], data.values, safe, data.jacobians, data.biases, step,
                      keep_in, data.values, safe)

    def vector_spec(self):
        if not _own_rows(self, PlaneConstraint):
            return None
        safe = np.array([float(self.config.d_safe)])
        return VectorSpec([self.name], safe, np.array([_side_is_in(self.config.side)]), safe.copy(),
                          np.array([MEASURE_VALUE]))


class PointDistanceConstraint(Constraint):
    """Squared point–point (sphere) or point–line (cylinder) distance VFI with ``D_safe = r²``."""

    def __init__(self, name: str, pair_kind: str, a, b, safe_distance: float, side: Side) -> None:
        self.name = name
        self._pairs = [(pair_kind, a, b)]
        self._safe = safe_distance
        self._keep_in = _side_is_in(side)

    def pairs(self) -> list[Pair]:
        return self._pairs

    def rows(self, data, step):
        safe_m = np.array([self._safe])
        return _block([self.name], data.values, safe_m**2, data.jacobians, data.biases, step,
                      np.array([self._keep_in]), np.sqrt(np.maximum(data.values, 0.0)), safe_m)

    def vector_spec(self):
        if not _own_rows(self, PointDistanceConstraint):
            return None
        safe_m = np.array([float(self._safe)])
        return VectorSpec([self.name], safe_m**2, np.array([self._keep_in]), safe_m, np.array([MEASURE_SQRT]))


class ConeConstraint(Constraint):
    """Line-to-line-angle cone (eqs. 9–12): ``f = ‖l − l_ref‖² ≤ 2 − 2cos φ_safe``, keep in."""

    def __init__(self, name: str, line: Line, reference: Line, phi_safe: float) -> None:
        self.name = name
        self.phi_safe = phi_safe
        self._pairs = [("line_to_line_angle", line, reference)]
        self._f_safe = np.array([2.0 - 2.0 * np.cos(phi_safe)])

    def pairs(self) -> list[Pair]:
        return self._pairs

    def rows(self, data, step):
        return _block([self.name], data.values, self._f_safe, data.jacobians, data.biases, step,
                      np.array([True]), _angle_from_f(data.values), np.array([self.phi_safe]))

    def vector_spec(self):
        if not _own_rows(self, ConeConstraint):
            return None
        return VectorSpec([self.name], np.array(self._f_safe, float), np.array([True]),
                          np.array([float(self.phi_safe)]), np.array([MEASURE_ANGLE]))


def _perpendicular(k: np.ndarray) -> np.ndarray:
    e = np.zeros(3)
    e[int(np.argmin(np.abs(k)))] = 1.0
    u = np.cross(k, e)
    return u / np.linalg.norm(u)


class JointLimitsConstraint(Constraint):
    """Joint limits as line-angle keep-in rows, one per joint (Sec. V, Fig. 1 right).

    For a revolute joint with axis ``k`` and range ``[q_min, q_max]``, a unit ``u ⊥ k`` fixed in
    the child frame (the moving line) and the same ``u`` rotated by ``q_mid = (q_min+q_max)/2``
    about ``k`` fixed in the *parent* frame (the reference) are at angle ``|q − q_mid|``; keeping
    it below ``φ_safe = (q_max − q_min)/2 − margin`` keeps q in range. Fixing the reference in the
    parent frame, not the world, keeps the row right when earlier joints move. Ranges up to 2π
    are representable; near ``|q − q_mid| = π`` the row's Jacobian ``2 sin(q − q_mid)`` vanishes.
    """

    def __init__(self, name: str, joints: list[RevoluteJoint], margin: float) -> None:
        self.name = name
        self._pairs: list[Pair] = []
        self.row_names: list[str] = []
        phis = []
        for joint in joints:
            lo, hi = float(joint.position_lower_limits()[0]), float(joint.position_upper_limits()[0])
            if not (np.isfinite(lo) and np.isfinite(hi)):
                raise ConfigError(f"{name}.joints: joint {joint.name()!r} has no finite limits ({lo}, {hi})")
            phi = (hi - lo) / 2.0 - margin
            if not 0 < phi <= np.pi:
                raise ConfigError(f"{name}.margin = {margin!r}: leaves joint {joint.name()!r} a half-range of {phi:.4g} rad, not in (0, π]")
            k = np.asarray(joint.revolute_axis(), dtype=float)
            u = _perpendicular(k)
            u_ref = AngleAxis((lo + hi) / 2.0, k).rotation() @ u
            self._pairs.append(("line_to_line_angle", Line(joint.frame_on_child(), u), Line(joint.frame_on_parent(), u_ref)))
            self.row_names.append(f"{name}[{joint.name()}]")
            phis.append(phi)
        self.phi_safe = np.array(phis)
        self._f_safe = 2.0 - 2.0 * np.cos(self.phi_safe)

    def pairs(self) -> list[Pair]:
        return self._pairs

    def rows(self, data, step):
        k = len(self._pairs)
        return _block(self.row_names, data.values, self._f_safe, data.jacobians, data.biases, step,
                      np.ones(k, bool), _angle_from_f(data.values), self.phi_safe)

    def vector_spec(self):
        if not _own_rows(self, JointLimitsConstraint):
            return None
        k = len(self._pairs)
        return VectorSpec(list(self.row_names), np.array(self._f_safe, float), np.ones(k, bool),
                          np.array(self.phi_safe, float), np.full(k, MEASURE_ANGLE))


class JointBoundsConstraint(Constraint):
    """Plain bounds as VFIs on ``q_max − q ≥ margin`` and ``q − q_min ≥ margin`` (no pairs needed)."""

    def __init__(self, name: str, joints: list[RevoluteJoint], margin: float, nv: int) -> None:
        self.name = name
        self._qi = np.array([j.position_start() for j in joints])
        vi = np.array([j.velocity_start() for j in joints])
        self._lo = np.array([j.position_lower_limits()[0] for j in joints]) + margin
        self._hi = np.array([j.position_upper_limits()[0] for j in joints]) - margin
        n = len(joints)
        self._J = np.zeros((2 * n, nv))
        self._J[np.arange(n), vi] = -1.0
        self._J[n + np.arange(n), vi] = 1.0
        self.row_names = [f"{name}[{j.name()}].upper" for j in joints] + [f"{name}[{j.name()}].lower" for j in joints]

    def pairs(self) -> list[Pair]:
        return []

    def rows(self, data, step):
        qj = step.q[self._qi]
        D = np.concatenate([self._hi - qj, qj - self._lo])
        zeros = np.zeros_like(D)
        return _block(self.row_names, D, zeros, self._J, zeros, step, np.zeros(len(D), bool), D, zeros)


class TorsoArmConstraint(Constraint):
    """Torso–forearm self-collision VFI (eq. 13) with both lines moving.

    The primary row is the squared line–line distance ``≥ d_safe²``. The lines are infinite, so
    when their common perpendicular meets the forearm line outside the segment [elbow, hand]
    (or the lines are parallel), the row switches to the squared point–line distance of whichever
    of hand or elbow is closer to the torso line. At the segment ends the two distances and their
    gradients coincide (the point–line distance bounds the line–line one from above and touches
    it there), so the switch itself does not make the command jump.
    """

    def __init__(self, name: str, torso: Line, forearm: Line, elbow: Point, hand: Point, d_safe: float) -> None:
        self.name = name
        self.d_safe = d_safe
        self._pairs = [
            ("line_to_line", forearm, torso),
            ("point_to_line", hand, torso),
            ("point_to_line", elbow, torso),
        ]
        self.mode = "line_to_line"

    def pairs(self) -> list[Pair]:
        return self._pairs

    def select(self, data: PairData) -> int:
        """Index of the pair that defines the row now (0 line–line, 1 hand, 2 elbow)."""
        # Plain-float arithmetic on 3-vectors: ~10× cheaper than numpy at this size, and this
        # runs every control step. Same rules as line_to_line_closest_parameters.
        oa = data.xa[0, :3].tolist()
        la = data.xa[0, 3:6].tolist()
        ob = data.xb[0, :3].tolist()
        lb = data.xb[0, 3:6].tolist()
        c = (la[1] * lb[2] - la[2] * lb[1], la[2] * lb[0] - la[0] * lb[2], la[0] * lb[1] - la[1] * lb[0])
        cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
        parallel = cc < PARALLEL_EPS**2
        if not parallel:
            w = [oa[i] - ob[i] for i in range(3)]
            b = sum(la[i] * lb[i] for i in range(3))
            delta = sum(la[i] * w[i] for i in range(3))
            eps_ = sum(lb[i] * w[i] for i in range(3))
            A = sum(x * x for x in la)
            C = sum(x * x for x in lb)
            s_forearm = (b * eps_ - C * delta) / (A * C - b * b)
            hand, elbow = data.xa[1, :3].tolist(), data.xa[2, :3].tolist()
            s_hand = sum(la[i] * (hand[i] - oa[i]) for i in range(3))
            s_elbow = sum(la[i] * (elbow[i] - oa[i]) for i in range(3))
            if min(s_hand, s_elbow) <= s_forearm <= max(s_hand, s_elbow):
                return 0
        return 1 if data.values[1] <= data.values[2] else 2

    def rows(self, data, step):
        i = self.select(data)
        self.mode = ("line_to_line", "point_to_line[hand]", "point_to_line[elbow]")[i]
        sl = slice(i, i + 1)
        safe = np.array([self.d_safe])
        return _block([f"{self.name}:{self.mode}"], data.values[sl], safe**2, data.jacobians[sl],
                      data.biases[sl], step, np.array([False]), np.sqrt(np.maximum(data.values[sl], 0)), safe)


__all__ = [
    "Constraint",
    "RowBlock",
    "PairData",
    "VectorSpec",
    "StepState",
    "ConstraintConfig",
    "PlaneConstraintConfig",
    "SphereConstraintConfig",
    "CylinderConstraintConfig",
    "ConeConstraintConfig",
    "JointLimitsConstraintConfig",
    "JointBoundsConstraintConfig",
    "TorsoArmConstraintConfig",
    "PlaneConstraint",
    "PointDistanceConstraint",
    "ConeConstraint",
    "JointLimitsConstraint",
    "JointBoundsConstraint",
    "TorsoArmConstraint",
]
