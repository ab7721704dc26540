"""Tests for vfi_drake.core.kinematics.FrameKinematics against Drake and AutoDiff."""

from __future__ import annotations

import numpy as np
import pytest
from chains import ad_gradient, autodiff_world_coordinates, chain_link_frame, make_chain_plant, random_state
from pydrake.autodiffutils import ExtractValue, InitializeAutoDiff
from pydrake.math import RigidTransform
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import JacobianWrtVariable

from vfi_drake.core.kinematics import FrameKinematics
from vfi_drake.core.primitives import Line, Plane, Point


@pytest.fixture(scope="module")
def chain():
    plant = make_chain_plant()
    return plant, plant.ToAutoDiffXd()


def _primitives(plant):
    f3, f5, f7 = (chain_link_frame(plant, i) for i in (3, 5, 7))
    return [
        Point(f7, [0.05, -0.02, 0.12]),
        Point(f3, [0.0, 0.1, 0.0]),
        Line(f5, [0.3, 1.0, -0.2], [0.02, 0.0, 0.05]),
        Plane(f7, [1.0, 0.0, 1.0], [0.0, 0.03, 0.0]),
        Line(plant.world_frame(), [0, 0, 1], [0.3, 0.0, 0.0]),
    ]


def test_state_matches_autodiff_and_drake(chain) -> None:
    plant, plant_ad = chain
    ctx = plant.CreateDefaultContext()
    ctx_ad = plant_ad.CreateDefaultContext()
    prims = _primitives(plant)
    kin = FrameKinematics(plant, [p.frame for p in prims])
    assert len(kin.bodies) == 3  # world and repeated frames are not recomputed
    rng = np.random.default_rng(0)
    W = plant.world_frame()
    for _ in range(4):
        q, v = random_state(plant, rng)
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        kin.update(ctx)
        plant_ad.SetPositions(ctx_ad, InitializeAutoDiff(q).ravel())
        for prim in prims:
            x, J, a = kin.state(prim)
            x_ad = autodiff_world_coordinates(plant_ad, ctx_ad, prim)
            np.testing.assert_allclose(x, ExtractValue(x_ad).ravel(), atol=1e-14)
            # v = q̇ for revolute joints, so d x/d q is the velocity Jacobian.
            np.testing.assert_allclose(J, ad_gradient(x_ad, plant.num_velocities()), atol=1e-12)
            if isinstance(prim, Point):
                J_drake = plant.CalcJacobianTranslationalVelocity(
                    ctx, JacobianWrtVariable.kV, prim.frame, prim.p_F, W, W
                )
                a_drake = plant.CalcBiasTranslationalAcceleration(
                    ctx, JacobianWrtVariable.kV, prim.frame, prim.p_F, W, W
                ).ravel()
                np.testing.assert_allclose(J, J_drake, atol=1e-13)
                np.testing.assert_allclose(a, a_drake, atol=1e-12)
            else:
                assert np.linalg.norm(x[3:]) == pytest.approx(1.0, abs=1e-14)
            # Bias = d/dt(J) v along q(t) = q + t v (v̇ = 0).
            h = 1e-5
            Js = []
            for s in (h, -h):
                plant.SetPositions(ctx, q + s * v)
                kin.update(ctx)
                Js.append(kin.state(prim)[1])
            plant.SetPositions(ctx, q)
            kin.update(ctx)
            np.testing.assert_allclose(a, (Js[0] - Js[1]) @ v / (2 * h), atol=1e-7)
        world_line = prims[-1]
        x, J, a = kin.state(world_line)
        assert not J.any() and not a.any()
        np.testing.assert_array_equal(x, np.r_[world_line.p_F, world_line.direction_F])


def test_frame_from_another_plant_raises(chain) -> None:
    plant, _ = chain
    other = make_chain_plant()
    foreign = chain_link_frame(other, 4)
    with pytest.raises(ValueError, match="chain_link4"):
        FrameKinematics(plant, [chain_link_frame(plant, 1), foreign])
    kin = FrameKinematics(plant, [chain_link_frame(plant, 4)])
    with pytest.raises(ValueError, match="different MultibodyPlant"):
        kin.slot(foreign)
    with pytest.raises(ValueError, match="not registered"):
        kin.slot(chain_link_frame(plant, 2))


def test_unfinalized_plant_and_missing_update() -> None:
    with pytest.raises(ValueError, match="finalized"):
        FrameKinematics(MultibodyPlant(0.0), [])
    plant = make_chain_plant()
    kin = FrameKinematics(plant, [chain_link_frame(plant, 1)])
    with pytest.raises(RuntimeError, match="update"):
        kin.state(Point(chain_link_frame(plant, 1)))


def test_body_jacobians_from_one_call_per_branch() -> None:
    """update() takes one Drake Jacobian per branch and masks it per body
    (FrameKinematics._plan_jacobians): every body's J, J_origin, velocity and bias acceleration
    equal Drake's own, on a robot with several branches (both arms, head, torso)."""
    from vfi_drake.robot.model import add_poppy

    plant = MultibodyPlant(0.0)
    add_poppy(plant)
    plant.Finalize()
    names = ["l_forearm", "r_forearm", "head", "chest", "l_upper_arm", "abs_motors"]
    frames = [plant.GetBodyByName(n).body_frame() for n in names if plant.HasBodyNamed(n)]
    assert len(frames) >= 4
    kin = FrameKinematics(plant, frames)
    assert 1 < len(kin._sources) < len(kin.bodies)
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(2)
    W = plant.world_frame()
    for _ in range(3):
        q = rng.uniform(-1.0, 1.0, plant.num_positions())
        v = rng.normal(size=plant.num_velocities())
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        kin.update(ctx)
        for i, body in enumerate(kin.bodies):
            J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, body.body_frame(), np.zeros(3), W, W)
            X = body.body_frame().CalcPoseInWorld(ctx)
            J_O = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, body.body_frame(),
                                                    X.inverse().multiply(np.zeros(3)), W, W)
            np.testing.assert_allclose(kin.J[i], J, atol=1e-13)
            np.testing.assert_allclose(kin.J_origin[i], J_O, atol=1e-13)
            np.testing.assert_allclose(kin.V[i], J @ v, atol=1e-12)
        np.testing.assert_array_equal(kin.J[kin.world_slot], 0.0)
        accs = plant.CalcSpatialAccelerationsFromVdot(ctx, np.zeros(plant.num_velocities()))
        for i, body in enumerate(kin.bodies):
            np.testing.assert_allclose(kin.A_bias[i], accs[int(body.index())].get_coeffs(), atol=1e-12)
        # motion_along: body velocities and bias accelerations at another velocity.
        u = rng.normal(size=plant.num_velocities())
        plant.SetVelocities(ctx, u)
        V, A, omega = kin.motion_along(ctx, u)
        accs = plant.CalcSpatialAccelerationsFromVdot(ctx, np.zeros(plant.num_velocities()))
        for i, body in enumerate(kin.bodies):
            np.testing.assert_allclose(V[i], kin.J[i] @ u, atol=1e-12)
            np.testing.assert_allclose(A[i], accs[int(body.index())].get_coeffs(), atol=1e-12)
        np.testing.assert_allclose(omega, V[:, :3])


def test_bodies_welded_to_the_world_cost_no_jacobian_or_bias_call() -> None:
    """A body welded to the world (Poppy's pelvis) takes the slots after the moving bodies and no
    Jacobian or bias call per update: its pose, zero Jacobian and zero bias equal Drake's own bit
    for bit, as do the moving bodies' poses; its pose follows the weld's offset, a parameter of
    the context that a caller may change between updates."""
    from vfi_drake.robot.model import add_poppy

    plant = MultibodyPlant(0.0)
    add_poppy(plant)
    plant.Finalize()
    names = ["pelvis", "l_forearm", "chest"]
    kin = FrameKinematics(plant, [plant.GetBodyByName(n).body_frame() for n in names])
    assert [b.name() for b in kin.bodies] == ["l_forearm", "chest", "pelvis"]
    assert [b.name() for b in kin._static_bodies] == ["pelvis"]
    rng = np.random.default_rng(3)
    W = plant.world_frame()
    for ctx in (plant.CreateDefaultContext(), plant.CreateDefaultContext()):
        for _ in range(2):
            plant.SetPositions(ctx, rng.uniform(-1.0, 1.0, plant.num_positions()))
            plant.SetVelocities(ctx, rng.normal(size=plant.num_velocities()))
            kin.update(ctx)
            accs = plant.CalcSpatialAccelerationsFromVdot(ctx, np.zeros(plant.num_velocities()))
            for i, body in enumerate(kin.bodies):
                X = plant.EvalBodyPoseInWorld(ctx, body).GetAsMatrix34()
                np.testing.assert_array_equal(kin.R[i], X[:, :3])
                np.testing.assert_array_equal(kin.p[i], X[:, 3])
                # The moving bodies' bias comes from their twists (test_twist_bias_*): Drake's to rounding.
                np.testing.assert_allclose(kin.A_bias[i], accs[int(body.index())].get_coeffs(), rtol=0.0, atol=1e-12)
            J = plant.CalcJacobianSpatialVelocity(ctx, JacobianWrtVariable.kV, plant.GetBodyByName("pelvis").body_frame(),
                                                  np.zeros(3), W, W)
            np.testing.assert_array_equal(J, 0.0)
            np.testing.assert_array_equal(kin.J_origin[2], 0.0)
            np.testing.assert_array_equal(kin.V[2], 0.0)
    ctx = plant.CreateDefaultContext()
    kin.update(ctx)
    plant.GetJointByName("world_to_pelvis").frame_on_child().SetPoseInParentFrame(ctx, RigidTransform([0.1, 0.0, 0.0]))
    kin.update(ctx)
    X = plant.EvalBodyPoseInWorld(ctx, plant.GetBodyByName("pelvis")).GetAsMatrix34()
    assert X[0, 3] == pytest.approx(-0.1)
    np.testing.assert_array_equal(kin.p[2], X[:, 3])


def test_twist_bias_is_drakes_bias_acceleration() -> None:
    """On Poppy (revolute joints and welds) the bodies' bias accelerations come from their joints'
    twists (motion_kernel.twist_bias_kernel): Drake's CalcBiasSpatialAcceleration of every body,
    to rounding, at random states; likewise ``body_motion`` at another velocity and
    ``motion_along``; a deferred bias (``update(bias=False)``) is that of the update's velocity
    even when the caller's array changes afterwards."""
    from vfi_drake.robot.model import add_poppy

    plant = MultibodyPlant(0.0)
    add_poppy(plant)
    plant.Finalize()
    from pydrake.multibody.tree import BodyIndex

    bodies = [plant.get_body(BodyIndex(i)) for i in range(1, plant.num_bodies())]  # every body but the world
    kin = FrameKinematics(plant, [b.body_frame() for b in bodies])
    assert kin._twist_bias
    W, jw = plant.world_frame(), JacobianWrtVariable.kV
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(11)

    def drake_bias(v):
        plant.SetVelocities(ctx, v)
        return np.array([plant.CalcBiasSpatialAcceleration(ctx, jw, b.body_frame(), np.zeros(3), W, W).get_coeffs()
                         for b in kin.bodies])

    for _ in range(10):
        plant.SetPositions(ctx, rng.uniform(-1.5, 1.5, plant.num_positions()))
        v = rng.uniform(-3.0, 3.0, plant.num_velocities())
        ref = drake_bias(v)
        scale = 1e-12 * (1.0 + np.max(np.abs(ref)))
        plant.SetVelocities(ctx, v)
        kin.update(ctx, bias=True)
        np.testing.assert_allclose(kin.A_bias[:-1], ref, rtol=0.0, atol=scale)
        np.testing.assert_array_equal(kin.A_bias[-1], 0.0)  # the world slot
        v_own = v.copy()
        kin.update(ctx, bias=False, v=v_own)
        v_own[:] = 0.0  # the caller's array changes before the bias is asked for
        np.testing.assert_allclose(kin.A_bias[:-1], ref, rtol=0.0, atol=scale)
        u = rng.uniform(-3.0, 3.0, plant.num_velocities())
        ref_u = drake_bias(u)
        slots = [0, 2, len(kin.bodies) - 1]
        VO, A = kin.body_motion(ctx, u, slots)
        for s in range(len(kin.bodies)):
            expect = ref_u[s] if s in slots else np.zeros(6)
            np.testing.assert_allclose(A[s], expect, rtol=0.0, atol=1e-12 * (1.0 + np.max(np.abs(ref_u))))
        _, A_along, _ = kin.motion_along(ctx, u)
        np.testing.assert_allclose(A_along[:-1], ref_u, rtol=0.0, atol=1e-12 * (1.0 + np.max(np.abs(ref_u))))


def test_twist_bias_falls_back_to_drake_where_it_does_not_hold() -> None:
    """A floating body (quaternion joint: its rotation's twist moves with its own translation)
    breaks the twist identity, so the construction-time check keeps Drake's call: the bias is
    Drake's bit for bit, where the twist formula would be wrong."""
    from pydrake.multibody.tree import RevoluteJoint, SpatialInertia, UnitInertia

    from vfi_drake.core.motion_kernel import twist_bias_kernel

    plant = MultibodyPlant(0.0)
    inertia = SpatialInertia(1.0, np.zeros(3), UnitInertia.SolidSphere(0.1))
    base = plant.AddRigidBody("base", inertia)  # floating: a quaternion joint at Finalize
    arm = plant.AddRigidBody("arm", inertia)
    plant.AddJoint(RevoluteJoint("elbow", base.body_frame(), arm.body_frame(), [0.0, 1.0, 0.0]))
    plant.Finalize()
    kin = FrameKinematics(plant, [arm.body_frame(), base.body_frame()])
    assert not kin._twist_bias
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(5)
    q = plant.GetPositions(ctx)
    q[4:] = rng.uniform(-1.0, 1.0, len(q) - 4)
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, rng.uniform(-2.0, 2.0, plant.num_velocities()))
    kin.update(ctx, bias=True)
    accs = plant.CalcSpatialAccelerationsFromVdot(ctx, np.zeros(plant.num_velocities()))
    for i, body in enumerate(kin.bodies):
        np.testing.assert_array_equal(kin.A_bias[i], accs[int(body.index())].get_coeffs())
    wrong = np.zeros_like(kin.A_bias)
    twist_bias_kernel(kin.J_origin, kin.v, kin.p, len(kin.bodies), wrong)
    assert np.max(np.abs(wrong[:-1] - kin.A_bias[:-1])) > 1e-3
