"""Facts of a plant's kinematic tree that :class:`~vfi_drake.core.kinematics.FrameKinematics`
relies on, worked out once at construction: which bodies are welded to the world, and a bound on
how fast one joint can move each body's origin."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable

_ZERO3 = np.zeros(3)


def inboard_joints(plant: Any) -> dict[int, Any]:
    """Body index -> the joint whose child it is (every body but the world's has one)."""
    out = {}
    for j in plant.GetJointIndices():
        joint = plant.get_joint(j)
        out[int(joint.child_body().index())] = joint
    return out


def welded_to_world(plant: Any, bodies: list[Any]) -> set[int]:
    """Indices of those of ``bodies`` joined to the world by welds only (constant pose, zero
    Jacobian and zero bias acceleration, checked against Drake at a random state)."""
    inboard = inboard_joints(plant)
    world = int(plant.world_body().index())
    out = set()
    for body in bodies:
        b = int(body.index())
        while b != world and b in inboard and inboard[b].type_name() == "weld":
            b = int(inboard[b].parent_body().index())
        if b == world:
            out.add(int(body.index()))
    if out:
        ctx = plant.CreateDefaultContext()
        rng = np.random.default_rng(1)
        plant.SetPositions(ctx, plant.GetPositions(ctx) + rng.uniform(-0.5, 0.5, plant.num_positions()))
        plant.SetVelocities(ctx, rng.uniform(-1.0, 1.0, plant.num_velocities()))
        accs = plant.CalcSpatialAccelerationsFromVdot(ctx, np.zeros(plant.num_velocities()))
        W = plant.world_frame()
        for body in bodies:
            b = int(body.index())
            if b in out and (np.any(accs[b].get_coeffs() != 0.0) or np.any(plant.CalcJacobianSpatialVelocity(
                    ctx, JacobianWrtVariable.kV, body.body_frame(), _ZERO3, W, W) != 0.0)):
                out.discard(b)
    return out


def reach_bounds(plant: Any, bodies: list[Any]) -> np.ndarray:
    """Per body of ``bodies`` and then the world (len + 1,), a bound on ``max_j ‖∂p_B/∂q_j‖`` at
    every configuration (see ``FrameKinematics.reach_bound``): the sum of the fixed offsets along
    the tree from the body's origin up to each revolute joint; ``inf`` below a joint that is
    neither revolute nor a weld; 0 for the world."""
    inboard = inboard_joints(plant)
    world = int(plant.world_body().index())
    out = np.zeros(len(bodies) + 1)
    for slot, body in enumerate(bodies):
        d, tau, b = 0.0, 0.0, int(body.index())
        while b != world:
            joint = inboard.get(b)
            if joint is None:
                tau = np.inf
                break
            to_joint = float(np.linalg.norm(joint.frame_on_child().GetFixedPoseInBodyFrame().translation()))
            if joint.type_name() == "revolute":
                tau = max(tau, d + to_joint)
                across = 0.0
            elif joint.type_name() == "weld":
                across = float(np.linalg.norm(joint.X_FM().translation()))
            else:
                tau = np.inf
                break
            d += to_joint + across + float(np.linalg.norm(
                joint.frame_on_parent().GetFixedPoseInBodyFrame().translation()))
            b = int(joint.parent_body().index())
        out[slot] = tau
    return out


__all__ = ["inboard_joints", "reach_bounds", "welded_to_world"]
