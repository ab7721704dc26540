"""Test utility: a non-planar 7-revolute-joint serial chain for kinematics tests.

Not a test module. ``make_chain_plant()`` returns a finalized continuous ``MultibodyPlant``
whose joints have assorted (non-parallel, non-orthogonal) axes and link offsets, so that every
Jacobian column and every bias term is generically non-zero.
"""

from __future__ import annotations

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame, RevoluteJoint, SpatialInertia, UnitInertia

from vfi_drake.core.primitives import Line, Plane, Point

#: Joint axes (in each joint frame); deliberately skewed so the chain is not planar.
CHAIN_AXES: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 1.0),
    (0.0, 1.0, 0.0),
    (1.0, 0.0, 0.3),
    (0.0, 1.0, 0.0),
    (0.2, -0.4, 1.0),
    (1.0, 0.0, 0.0),
    (0.3, 1.0, 0.5),
)
#: Offsets of each joint's parent frame from the previous link origin.
CHAIN_OFFSETS: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.10),
    (0.02, 0.0, 0.25),
    (0.0, 0.05, 0.30),
    (0.04, -0.02, 0.22),
    (0.0, 0.0, 0.18),
    (-0.03, 0.02, 0.15),
    (0.0, 0.01, 0.08),
)
#: Small fixed rotations of each joint's parent frame (roll, pitch, yaw).
CHAIN_RPYS: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.0),
    (0.1, 0.0, 0.2),
    (0.0, -0.3, 0.0),
    (0.2, 0.1, -0.1),
    (0.0, 0.0, 0.4),
    (-0.2, 0.3, 0.0),
    (0.1, -0.1, 0.1),
)

N_CHAIN_JOINTS = 7


def add_chain(plant: MultibodyPlant, prefix: str = "chain") -> list[RevoluteJoint]:
    """Add the 7-link chain (first joint attached to the world) to an unfinalized ``plant``.

    Links are ``{prefix}_link1`` … ``{prefix}_link7``, joints ``{prefix}_joint1`` … ; each
    joint's parent frame is a ``FixedOffsetFrame`` (offset + small rotation) so the chain has
    real lever arms and skewed axes.
    """
    inertia = SpatialInertia.MakeFromCentralInertia(
        0.5, np.array([0.0, 0.0, 0.05]), UnitInertia.SolidBox(0.05, 0.05, 0.2) * 0.5
    )
    parent = plant.world_body()
    joints: list[RevoluteJoint] = []
    for i in range(N_CHAIN_JOINTS):
        body = plant.AddRigidBody(f"{prefix}_link{i + 1}", inertia)
        X_PJ = RigidTransform(RollPitchYaw(*CHAIN_RPYS[i]), np.array(CHAIN_OFFSETS[i]))
        frame_on_parent = plant.AddFrame(
            FixedOffsetFrame(f"{prefix}_joint{i + 1}_parent", parent.body_frame(), X_PJ)
        )
        axis = np.array(CHAIN_AXES[i], dtype=float)
        joints.append(
            plant.AddJoint(
                RevoluteJoint(
                    f"{prefix}_joint{i + 1}",
                    frame_on_parent,
                    body.body_frame(),
                    axis / np.linalg.norm(axis),
                )
            )
        )
        parent = body
    return joints


def make_chain_plant(time_step: float = 0.0) -> MultibodyPlant:
    """A finalized plant containing only the 7-joint chain (nq = nv = 7)."""
    plant = MultibodyPlant(time_step)
    add_chain(plant)
    plant.Finalize()
    return plant


def chain_link_frame(plant: MultibodyPlant, i: int, prefix: str = "chain"):
    """Body frame of link ``i`` (1-based)."""
    return plant.GetBodyByName(f"{prefix}_link{i}").body_frame()


def chain_pairs(plant: MultibodyPlant) -> list[tuple]:
    """``(kind, a, b)`` of every pair kind on the chain, each once against the world and once
    between two moving links."""
    W = plant.world_frame()
    f2, f4, f5, f7 = (chain_link_frame(plant, i) for i in (2, 4, 5, 7))
    tip = Point(f7, [0.03, 0.02, 0.1])
    elbow_line = Line(f4, [0.2, 1.0, 0.1], [0.0, 0.02, 0.04])
    return [
        # static vs moving
        ("point_to_point", tip, Point(W, [0.3, -0.2, 0.8])),
        ("point_to_line", tip, Line(W, [0.1, 0.3, 1.0], [0.2, 0.1, 0.0])),
        ("point_to_plane", tip, Plane(W, [0.2, -0.1, 1.0], [0.0, 0.0, 0.5])),
        ("line_to_line", Line(f7, [1.0, 0.2, 0.1]), Line(W, [0.0, 1.0, 0.3], [0.5, 0.0, 0.6])),
        ("line_to_line_angle", Line(f7, [0.0, 0.3, 1.0]), Line(W, [0, 0, 1])),
        # moving vs moving
        ("point_to_point", tip, Point(f2, [0.05, 0.0, 0.1])),
        ("point_to_line", tip, elbow_line),
        ("point_to_plane", Point(f5, [0.1, 0.0, 0.0]), Plane(f2, [1.0, 1.0, 0.0], [0.0, 0.0, 0.1])),
        ("line_to_line", Line(f7, [1.0, 0.2, 0.1], [0.0, 0.0, 0.05]), elbow_line),
        ("line_to_line_angle", Line(f7, [0.0, 0.3, 1.0]), elbow_line),
    ]


def random_state(plant: MultibodyPlant, rng: np.random.Generator, scale: float = 1.5):
    """Random (q, v) with |q| ≤ scale and |v| ≤ 2."""
    q = rng.uniform(-scale, scale, plant.num_positions())
    v = rng.uniform(-2.0, 2.0, plant.num_velocities())
    return q, v


def autodiff_world_coordinates(plant_ad, context_ad, primitive) -> np.ndarray:
    """World coordinates of ``primitive`` (Point ``p``; Line/Plane ``(o, l|n)``) as an object
    array of AutoDiffXd, evaluated on ``plant_ad = plant.ToAutoDiffXd()``.

    Frame indices are preserved by ``ToAutoDiffXd``, so the primitive's (float) frame is
    looked up by index. Used to check analytic Jacobians against Drake's AutoDiff.
    """
    from vfi_drake.core.primitives import Line, Plane

    frame = plant_ad.get_frame(primitive.frame.index())
    X = frame.CalcPoseInWorld(context_ad)
    R = X.rotation().matrix()
    p = X.translation()
    o = p + R @ primitive.p_F
    if isinstance(primitive, Line):
        return np.concatenate((o, R @ primitive.direction_F))
    if isinstance(primitive, Plane):
        return np.concatenate((o, R @ primitive.normal_F))
    return o


def ad_gradient(values, n: int) -> np.ndarray:
    """Gradient (m, n) of AutoDiffXd ``values`` (any shape, m entries); constants (which carry
    no derivative vector) give zero rows."""
    flat = np.asarray(values, dtype=object).reshape(-1)
    out = np.zeros((flat.size, n))
    for i, a in enumerate(flat):
        d = a.derivatives()
        if d.size:
            out[i] = d
    return out
