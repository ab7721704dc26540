"""The constraint protocol: what every constraint kind declares and the one place its rows are
assembled.

A constraint kind is one module (``vfi_drake/constraints/<kind>.py``) holding a typed config
(scenario ``kind`` key, validated on construction, ``build(plant, context)``) and the built
:class:`Constraint`, which declares

- :meth:`~Constraint.pairs`: the primitive pairs it needs, evaluated for all constraints at once
  by the controller's :class:`~vfi_drake.core.distances.DistanceBatch`;
- one row specification: either :meth:`~Constraint.row_spec` (one plain VFI row per pair, with
  fixed ``D_safe``, side and limit — the controller then assembles the rows of consecutive such
  constraints together; a kind whose row switches between its pairs adds
  :meth:`~Constraint.choose`, which names the pair each row takes now) or its own
  :meth:`~Constraint.rows` for rows that change otherwise with the state (rows computed from
  SceneGraph queries, moving obstacles). Both paths end in :func:`assemble_rows` (spec rows of a
  batch: :func:`assemble_spec_rows`, the same rows bit for bit from one compiled loop), the only
  code that turns distances into ``A u ≤ b`` (eqs. 5–7);
- :meth:`~Constraint.margin`: its true distance to its boundary recomputed from the plant state
  with its own geometry (numpy from frame poses, or SceneGraph), never from the controller's
  rows — the referee scores every constraint by it;
- :meth:`~Constraint.drawings`: what Meshcat shows of it.

Typed class attributes carry what the controller and the referee must know about a kind:
``moving`` (its rows keep the robot from an obstacle that moves on its own, beyond Lemma 1),
``queries_scene`` (its rows come from SceneGraph queries at the configuration) and
``margin_unit`` (``"m"`` or ``"rad"``).

Rows are in terms of the plant's full velocity vector; the controller keeps the columns of the
joints it controls.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint

from vfi_drake.constraints.row_kernels import fill_measures, fused_spec_rows, pack_params, pack_rows, signed_rows
from vfi_drake.core.config import ConfigError
from vfi_drake.core.primitives import Line, Plane, Point
from vfi_drake.core.vfi import Side, VfiGains, vfi_rhs

Pair = tuple[str, object, object]
MarginUnit = Literal["m", "rad"]


@dataclass
class RowBlock:
    """Rows ``A u ≤ b`` of one constraint, with a name and a human-readable measure per row.

    ``measure`` is the row's distance in metres or angle in radians; ``limit`` the safe value in
    the same unit; ``A`` is (r, nv) over the plant's full velocity vector. ``moving``: the rows
    keep the robot from an obstacle that moves on its own, which Lemma 1 does not cover; when
    the QP is infeasible the controllers may soften these rows, never the others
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


@dataclass(frozen=True)
class BuildContext:
    """What a constraint may need besides the plant when it is built.

    ``controlled_joints``: the joints the controller drives (default joint set of joint-limit
    kinds); ``time_step``: the control period (tunnelling checks); ``scene_model``: a factory
    returning a fresh plant + SceneGraph model of the same scene (an object with ``plant``,
    ``plant_context``, ``scene_graph``, ``scene_graph_context``, ``set_positions(q)`` and
    ``query_object()``), for kinds that query SceneGraph; ``robot_model``: the model instance
    name of the robot in that scene.
    """

    controlled_joints: tuple[str, ...] = ()
    time_step: float = 0.0
    scene_model: Callable[[], Any] | None = None
    robot_model: str = "poppy"


#: :attr:`RowSpec.measure_kind` codes: the measure is ``D`` itself, ``√D`` (squared
#: distances) or the angle ``arccos(1 − D/2)`` (line-to-line angle rows).
MEASURE_VALUE, MEASURE_SQRT, MEASURE_ANGLE = 0, 1, 2


@dataclass
class RowSpec:
    """Per-row data of plain VFI rows, one entry per row: its name, ``D_safe``, side
    (``keep_in``), the safe value in the measure's unit (``limit``) and how the measure follows
    from ``D`` (``measure_kind``)."""

    names: list[str]
    D_safe: np.ndarray
    keep_in: np.ndarray
    limit: np.ndarray
    measure_kind: np.ndarray
    sign: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        self.names = list(self.names)
        self.D_safe = np.asarray(self.D_safe, float)
        self.keep_in = np.asarray(self.keep_in, bool)
        self.limit = np.asarray(self.limit, float)
        self.measure_kind = np.asarray(self.measure_kind, int)
        self.sign = np.where(self.keep_in, 1.0, -1.0)  # A = sign·J
        self._sqrt = np.flatnonzero(self.measure_kind == MEASURE_SQRT)
        self._angle = np.flatnonzero(self.measure_kind == MEASURE_ANGLE)
        self._all_angle = len(self._angle) == len(self.measure_kind) > 0
        self._packed = pack_rows(self.D_safe, self.keep_in, self.sign, self.measure_kind)  # assemble_spec_rows
        self._params_key: tuple | None = None
        self._params = None

    @staticmethod
    def concatenate(specs: list[RowSpec]) -> RowSpec:
        """The rows of several specs, in order."""
        return RowSpec([n for s in specs for n in s.names],
                       np.concatenate([s.D_safe for s in specs]), np.concatenate([s.keep_in for s in specs]),
                       np.concatenate([s.limit for s in specs]), np.concatenate([s.measure_kind for s in specs]))

    def measure(self, D: np.ndarray) -> np.ndarray:
        """The rows' measures (m or rad) from their distances; only for reporting: the rows
        themselves never take arccos (eq. 9's point)."""
        if self._all_angle:
            return np.arccos(np.minimum(np.maximum(1.0 - 0.5 * D, -1.0), 1.0))  # np.clip's result, without its wrapper
        measure = np.array(D, dtype=float)
        if len(self._sqrt):
            measure[self._sqrt] = np.sqrt(np.maximum(D[self._sqrt], 0.0))
        if len(self._angle):
            measure[self._angle] = np.arccos(np.minimum(np.maximum(1.0 - 0.5 * D[self._angle], -1.0), 1.0))
        return measure

    def rows(self, D: np.ndarray, J: np.ndarray, bias: np.ndarray | None, step: StepState, **extra) -> RowBlock:
        """The rows of distances ``D`` with Jacobians ``J`` and drifts ``bias`` (``extra``: the
        keyword arguments of :func:`assemble_rows`)."""
        return assemble_rows(D, J, bias, step, names=self.names, D_safe=self.D_safe, keep_in=self.keep_in,
                             sign=self.sign, limit=self.limit, spec=self, **extra)


def assemble_rows(D: np.ndarray, J: np.ndarray, bias: np.ndarray | None, step: StepState, *, names: list[str],
                  D_safe: np.ndarray, keep_in: np.ndarray, limit: np.ndarray, measure: np.ndarray | None = None,
                  sign: np.ndarray | None = None, zeta: np.ndarray | float = 0.0,
                  zeta_dot: np.ndarray | float = 0.0, gains: VfiGains | None = None, moving: bool = False,
                  spec: RowSpec | None = None) -> RowBlock:
    """The one place distances become rows: ``A = σ J`` (σ = +1 keep in, −1 keep out) and ``b``
    from :func:`~vfi_drake.core.vfi.vfi_rhs` (eqs. 5–7), with ``Ḋ = J v + ζ``.

    ``zeta``/``zeta_dot``: the obstacle-motion terms of moving obstacles; ``gains`` overrides
    the step's gains (rows with gains of their own); ``measure`` defaults to ``spec.measure(D)``
    or ``D``.
    """
    rate = J @ step.v
    if not (isinstance(zeta, float) and zeta == 0.0):
        rate = rate + zeta
    if sign is None:
        sign = np.where(keep_in, 1.0, -1.0)
    b = vfi_rhs(step.order, keep_in, D - D_safe, step.gains if gains is None else gains, rate=rate, bias=bias,
                zeta=zeta, zeta_dot=zeta_dot, dt=step.dt)
    if measure is None and spec is not None and _compiled_rows(spec, sign, J, D):
        # σJ and the measures in two compiled loops around one np.arccos (row_kernels).
        A, x = signed_rows(sign, J, D, spec.measure_kind, len(spec._angle))
        return RowBlock(A, b, names, fill_measures(D, spec.measure_kind, np.arccos(x)), limit, keep_in, rate, D,
                        D_safe, moving)
    if measure is None:
        measure = spec.measure(D) if spec is not None else D
    return RowBlock(sign[:, None] * J, b, names, measure, limit, keep_in, rate, D, D_safe, moving)


_F64 = np.dtype(np.float64)


def assemble_spec_rows(values: np.ndarray, J: np.ndarray, biases: np.ndarray | None, idx: np.ndarray,
                       step: StepState, spec: RowSpec, names: list[str]) -> tuple[RowBlock, np.ndarray] | None:
    """:func:`assemble_rows` of a spec's rows (``spec.rows``) whose pairs are ``idx`` in a batch
    evaluation (``values``, ``biases``: the batch's; ``J``: the rows' gathered Jacobians), with
    ``D``, the drifts, ``b``, ``A = σJ`` and the measures from one compiled loop
    (``row_kernels.fused_spec_rows``) instead of gathered copies and a dozen array calls: the same values
    bit for bit. Returns ``(block, b0)``, ``b0`` (first order; else empty) the right-hand sides
    without the discrete-time correction, ``vfi_rhs(1, keep_in, D − D_safe, gains)``; ``None``
    for layouts the loop does not take (the caller then gathers and calls :func:`assemble_rows`)."""
    order = step.order
    with_bias = step.dt > 0.0 and biases is not None
    r = idx.shape[0]
    if not ((order == 1 or (order == 2 and biases is not None)) and type(values) is np.ndarray
            and values.dtype == _F64 and values.ndim == 1 and type(J) is np.ndarray and J.dtype == _F64
            and J.ndim == 2 and J.flags.c_contiguous and J.shape[0] == r == spec.measure_kind.shape[0]
            and (biases is None or (type(biases) is np.ndarray and biases.dtype == _F64 and biases.ndim == 1))):
        return None
    rate = J @ step.v  # numpy's product (a loop's sum differs in the last bit)
    if not (rate.dtype == _F64 and rate.shape == (r,)):
        return None
    g = step.gains
    key = (order, g.eta, g.eta1, g.eta2, g.braking, step.dt, with_bias)
    if key != spec._params_key:
        spec._params, spec._params_key = pack_params(order, g, step.dt, with_bias, len(spec._angle)), key
    A, b, D, measure, x, b0 = fused_spec_rows(values, values if biases is None else biases, J, rate, idx, spec._packed,
                                          spec._params)
    if len(x):
        measure[spec._angle] = np.arccos(x)
    return RowBlock(A, b, names, measure, spec.limit, spec.keep_in, rate, D, spec.D_safe), b0


def _compiled_rows(spec: RowSpec, sign, J, D) -> bool:
    """Whether :func:`assemble_rows` may take the compiled loops: C-contiguous float64 rows of
    the spec's size (other layouts keep numpy's, whose result layout follows them)."""
    return (type(J) is np.ndarray and type(D) is np.ndarray and type(sign) is np.ndarray and J.dtype == _F64
            and D.dtype == _F64 and sign.dtype == _F64 and J.ndim == 2 and D.ndim == 1 and sign.ndim == 1
            and J.flags.c_contiguous and D.flags.c_contiguous and sign.flags.c_contiguous
            and D.shape[0] == J.shape[0] == sign.shape[0] == spec.measure_kind.shape[0])


@dataclass
class Drawing:
    """One Meshcat object of a constraint: ``shape`` (a pydrake Shape or MeshcatCone) in colour
    ``rgba``, fixed at ``X_FG`` in ``frame``; ``world_aligned`` keeps the world orientation
    (cones about a world axis); ``trajectory`` (an object with ``position(t)``) moves it with a
    moving obstacle instead."""

    path: str
    shape: object
    rgba: object
    frame: object
    X_FG: RigidTransform = field(default_factory=RigidTransform)
    world_aligned: bool = False
    trajectory: object | None = None


class Constraint(ABC):
    """A built constraint (module docstring): build once against a plant, then produce rows every
    step; its margin and drawings are computed from the plant it was built on."""

    kind: ClassVar[str]
    moving: ClassVar[bool] = False
    queries_scene: ClassVar[bool] = False
    margin_unit: ClassVar[MarginUnit] = "m"
    #: Whether the rows come from :meth:`row_spec` alone (set per class: a class that defines
    #: its own :meth:`rows` builds them itself, even if it inherits a spec).
    spec_rows: ClassVar[bool] = True
    name: str

    #: Whether the rows are the :meth:`row_spec` rows of pairs chosen every step (:meth:`choose`).
    chooses_pairs: ClassVar[bool] = False

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        cls.spec_rows = cls.rows is Constraint.rows
        cls.chooses_pairs = cls.choose is not Constraint.choose

    @abstractmethod
    def pairs(self) -> list[Pair]:
        """Primitive pairs to evaluate each step (kind, a, b)."""

    def row_spec(self) -> RowSpec | None:
        """The rows' fixed data if they are the plain VFI rows of :meth:`pairs` (one row per
        pair); ``None`` for kinds that build their rows in :meth:`rows`."""
        return None

    def choose(self, data: PairData) -> tuple[tuple[int, ...], list[str]]:
        """For a kind whose rows are plain VFI rows of pairs it picks every step (a switching
        pair): per :meth:`row_spec` row, the index (into :meth:`pairs`) of the pair that defines
        it now, and the rows' names. Its :meth:`row_spec` then gives the rows' fixed data, and
        the controller assembles them with those of the neighbouring spec kinds."""
        raise NotImplementedError(f"{type(self).__name__} does not choose its pairs")

    def rows(self, data: PairData, step: StepState) -> RowBlock:
        """Rows for the current step (default: :meth:`row_spec` applied to the pairs)."""
        spec = self.row_spec()
        if spec is None:
            raise NotImplementedError(f"{type(self).__name__}: a constraint without row_spec() must define rows()")
        return spec.rows(data.values, data.jacobians, data.biases, step)

    @abstractmethod
    def margin(self, plant: MultibodyPlant, context) -> np.ndarray:
        """Signed margins to the boundary (``margin_unit``; > 0 safe), one per
        :meth:`margin_names` entry, at the positions (and time) of ``context`` — a context of the
        plant this constraint was built on."""

    def margin_names(self) -> list[str]:
        """Names of the :meth:`margin` entries (default: the constraint's name)."""
        return [self.name]

    def closest(self) -> str:
        """What the last :meth:`margin` call found closest (e.g. a body pair), for reports."""
        return ""

    def drawings(self, plant: MultibodyPlant, context) -> list[Drawing]:
        """What Meshcat shows of this constraint; ``context`` holds the start positions."""
        return []

    def draw(self, meshcat, plant: MultibodyPlant, context, root: str = "/constraints") -> list[Drawing]:
        """Add the :meth:`drawings` to ``meshcat`` below ``root/<name>`` and return them (the
        caller moves them with the robot)."""
        out = self.drawings(plant, context)
        for d in out:
            d.path = f"{root}/{self.name}/{d.path}" if d.path else f"{root}/{self.name}"
            meshcat.SetObject(d.path, d.shape, d.rgba)
        return out


# --------------------------------------------------------------------------- shared helpers


def side_is_in(side: Side) -> bool:
    return side == "keep_in"


def angle_from_f(f: np.ndarray) -> np.ndarray:
    """The angle of line-to-line-angle distances ``f = 2 − 2 cos φ`` (for reporting only)."""
    return np.arccos(np.clip(1.0 - np.asarray(f) / 2.0, -1.0, 1.0))


def world_point(plant: MultibodyPlant, context, point: Point) -> np.ndarray:
    """World coordinates of ``point`` at ``context``."""
    return point.frame.CalcPoseInWorld(context).multiply(np.asarray(point.p_F, float))


def world_line(plant: MultibodyPlant, context, line: Line) -> tuple[np.ndarray, np.ndarray]:
    """A point and the unit direction of ``line`` in world coordinates."""
    X = line.frame.CalcPoseInWorld(context)
    return X.multiply(np.asarray(line.p_F, float)), X.rotation().multiply(np.asarray(line.direction_F, float))


def world_plane(plant: MultibodyPlant, context, plane: Plane) -> tuple[np.ndarray, np.ndarray]:
    """A point and the unit normal of ``plane`` in world coordinates."""
    X = plane.frame.CalcPoseInWorld(context)
    return X.multiply(np.asarray(plane.p_F, float)), X.rotation().multiply(np.asarray(plane.normal_F, float))


def revolute_joint(plant: MultibodyPlant, name: str, field_name: str) -> RevoluteJoint:
    """The revolute joint called ``name``, or a ConfigError naming ``field_name``."""
    if not plant.HasJointNamed(name):
        known = [plant.get_joint(j).name() for j in plant.GetJointIndices()]
        raise ConfigError(f"{field_name}: joint {name!r} does not exist (known: {known})")
    joint = plant.GetJointByName(name)
    if not isinstance(joint, RevoluteJoint):
        raise ConfigError(f"{field_name}: joint {name!r} is a {type(joint).__name__}, not revolute")
    return joint


def joint_names_or_controlled(joints: list[str] | None, context: BuildContext | None) -> list[str]:
    """``joints`` if given, else the controlled joints of the build context."""
    if joints is not None:
        return list(joints)
    return list(context.controlled_joints) if context is not None else []


__all__ = [
    "Pair",
    "RowBlock",
    "PairData",
    "StepState",
    "BuildContext",
    "RowSpec",
    "Drawing",
    "Constraint",
    "assemble_rows",
    "assemble_spec_rows",
    "MEASURE_VALUE",
    "MEASURE_SQRT",
    "MEASURE_ANGLE",
    "side_is_in",
    "angle_from_f",
    "world_point",
    "world_line",
    "world_plane",
    "revolute_joint",
    "joint_names_or_controlled",
]
