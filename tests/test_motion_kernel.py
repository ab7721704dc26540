"""The compiled per-step kinematics (vfi_drake/core/motion_kernel.py, behind FrameKinematics.update,
J, vector_motion, motion_along, body_motion and DistanceBatch.evaluate) against their numpy references (the
implementations they replaced), at 1e-12, at random states of the whole-body plant (three branch
sources) and the chain, with random vectors and pair orders that need the unsort."""

from __future__ import annotations

import numpy as np
import pytest
from chains import chain_pairs, make_chain_plant, random_state
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex

from vfi_drake.core.distances import DistanceBatch
from vfi_drake.core.geometry import cross, vecdot
from vfi_drake.core.kinematics import FrameKinematics
from vfi_drake.core.motion_kernel import (
    body_jacobian_kernel,
    body_origins_kernel,
    body_update_kernel,
    distance_rows_kernel,
    origin_velocity_kernel,
    vector_motion_kernel,
)
from vfi_drake.core.pair_scalar import QUADRATIC_KINDS, quadratic_kernel
from vfi_drake.core.pair_scalar_kernel import KIND_CODES, scalar_group_kernel
from vfi_drake.core.primitives import Line, Plane, Point
from vfi_drake.robot import model
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import make_controller_plant

TOL = 1e-12

# v @ SKEW_3x9 is the row-major flattening of [v]×.
SKEW_3x9 = np.zeros((3, 9))
for _i, _j, _k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
    SKEW_3x9[_k, 3 * _i + _j] = -1.0
    SKEW_3x9[_k, 3 * _j + _i] = 1.0


def reference_body_update(X, src, source_of, mask, v, m1):
    """FrameKinematics.update's numpy part after the Drake calls: poses, masked Jacobians
    ``src[source_of] * mask`` ((sources, 6, nv) and (m, nv)), ``VO = J v``, ``V = [ω; v_O + ω × p]``."""
    m, nv = len(X), len(v)
    R = np.zeros((m1, 3, 3))
    R[m:] = np.eye(3)
    p = np.zeros((m1, 3))
    J = np.zeros((m1, 6, nv))
    R[:m], p[:m] = X[:, :, :3], X[:, :, 3]
    np.multiply(src[source_of], mask[:, None, :], out=J[:m])
    VO = J @ v
    V = np.concatenate((VO[:, :3], VO[:, 3:] + cross(VO[:, :3], p)), axis=1)
    return R, p, J, VO[:, :3].copy(), V


def reference_body_jacobian(J_origin, p):
    """FrameKinematics.J's numpy version: ``[J_ω; J_v^O − [p]× J_ω]``."""
    Sp = (p @ SKEW_3x9).reshape(-1, 3, 3)
    return np.concatenate((J_origin[:, :3], J_origin[:, 3:] - Sp @ J_origin[:, :3]), axis=1)


def reference_vector_motion(R, p, V, A, omega, slots, r_B, pt, rates):
    """FrameKinematics.vector_motion's numpy version: per body the 9×4 matrix T_B, per vector
    ``T_B [r_B; δ_point]``."""
    r_h = np.concatenate((r_B, pt[:, None]), axis=1)[:, :, None]
    m1 = len(R)
    if not rates:
        T = np.concatenate((R, p[:, :, None]), axis=2)
        return (T[slots] @ r_h)[:, :, 0], None, None
    S = (np.concatenate((omega, A[:, :3])) @ SKEW_3x9).reshape(2, m1, 3, 3)
    Wx = S[0]
    eye = np.broadcast_to(np.eye(3), (m1, 3, 3))
    M = np.concatenate((eye, Wx, S[1] + Wx @ Wx), axis=1) @ R
    T = np.concatenate((M, np.concatenate((p, V[:, 3:], A[:, 3:]), axis=1)[:, :, None]), axis=2)
    y = (T[slots] @ r_h)[:, :, 0]
    return y[:, 0:3], y[:, 3:6], y[:, 6:9]


def reference_distance_rows(x, grad, a, curv, slots, pt, J_origin, unsort, with_bias):
    """DistanceBatch.evaluate's numpy contraction: the wrenches ``[x × g; δ_point g]`` times the
    gathered J_origin rows, biases ``vecdot(∇g, a) + curv``, rows unsorted."""
    k, nv = grad.shape[0], J_origin.shape[2]
    g = grad.reshape(-1, 3)
    w = np.concatenate((cross(x, g), pt[:, None] * g), axis=1).reshape(k, 1, 24)
    jac = (w @ J_origin[slots].reshape(k, 24, nv))[:, 0]
    bias = vecdot(grad, a.reshape(k, 12)) + curv if with_bias else np.zeros(k)
    return (jac, bias) if unsort is None else (jac[unsort], bias[unsort])


def poppy_plant_and_pairs():
    """The paper's Poppy pairs (self-collision lines, hand points, planes, cone angles)."""
    plant = MultibodyPlant(0.0)
    model.add_poppy(plant)
    plant.Finalize()
    W = plant.world_frame()
    f = plant.GetFrameByName
    torso = Line(f("torso_line"), [0, 0, 1])
    r_forearm = Line(f("r_forearm_line"), [0, 0, 1])
    r_hand = Point(f("r_hand"))
    return plant, [
        ("line_to_line", torso, r_forearm),
        ("line_to_line", torso, Line(f("l_forearm_line"), [0, 0, 1])),
        ("point_to_line", r_hand, torso),
        ("point_to_line", Point(f("l_elbow")), torso),
        ("point_to_plane", r_hand, Plane(W, [1, 0, 0], [0.2, 0.0, 0.0])),
        ("point_to_plane", r_hand, Plane(W, [0, -1, 0.1], [0.0, 0.1, 0.3])),
        ("point_to_point", r_hand, Point(f("l_hand"))),
        ("point_to_point", r_hand, Point(W, [0.2, -0.1, 0.4])),
        ("line_to_line_angle", Line(f("l_cup"), [0, 0, 1]), Line(W, [0, 0, 1])),
        ("line_to_line_angle", r_forearm, torso),
        ("line_to_line", r_forearm, Line(W, [0, 1, 0], [0.1, 0, 0.2])),
    ]


def random_rotations(rng, n):
    out = []
    for _ in range(n):
        q, r = np.linalg.qr(rng.normal(size=(3, 3)))
        q = q * np.sign(np.diag(r))
        out.append(q if np.linalg.det(q) > 0 else -q)
    return np.array(out)


def test_body_update_kernel_is_the_numpy_reference():
    rng = np.random.default_rng(1)
    for _ in range(20):
        m, nv, n_src = int(rng.integers(1, 12)), int(rng.integers(1, 20)), int(rng.integers(1, 4))
        X = np.concatenate((random_rotations(rng, m), rng.normal(size=(m, 3, 1))), axis=2)
        src = rng.normal(size=(n_src, 6, nv))
        source_of = rng.integers(0, n_src, m).astype(np.intp)
        mask = (rng.random((m, nv)) < 0.6).astype(float)
        v = rng.normal(size=nv) * 2.0
        R, p, J = np.zeros((m + 1, 3, 3)), np.zeros((m + 1, 3)), np.zeros((m + 1, 6, nv))
        R[m] = np.eye(3)
        omega, V = np.full((m + 1, 3), np.nan), np.full((m + 1, 6), np.nan)
        src_T = np.ascontiguousarray(src.transpose(0, 2, 1))
        body_update_kernel(X, src_T, source_of, mask, v, R, p, J, omega, V)
        for got, want in zip((R, p, J, omega, V), reference_body_update(X, src, source_of, mask, v, m + 1)):
            np.testing.assert_allclose(got, want, rtol=0, atol=TOL)
        np.testing.assert_allclose(body_jacobian_kernel(J, p), reference_body_jacobian(J, p), rtol=0, atol=TOL)
        # At another velocity, the velocities alone (motion_along).
        u = rng.normal(size=nv)
        origin_velocity_kernel(J, u, p, omega, V)
        VO = J @ u
        np.testing.assert_allclose(omega, VO[:, :3], rtol=0, atol=TOL)
        np.testing.assert_allclose(V[:, 3:], VO[:, 3:] + cross(VO[:, :3], p), rtol=0, atol=TOL)


def test_body_origins_kernel_is_numpy_bit_for_bit():
    """The reference points of update's Drake Jacobians, ``-(R.T @ p)`` per source body."""
    rng = np.random.default_rng(7)
    for _ in range(200):
        m = int(rng.integers(1, 12))
        X = np.concatenate((random_rotations(rng, m), rng.normal(size=(m, 3, 1)) * rng.uniform(0.01, 10.0)), axis=2)
        bodies = rng.choice(m, int(rng.integers(1, m + 1)), replace=False).astype(np.intp)
        got = body_origins_kernel(X, bodies)
        for k, i in enumerate(bodies):
            assert np.array_equal(got[k], -(X[i, :, :3].T @ X[i, :, 3]))


def test_vector_motion_kernel_is_the_numpy_reference():
    rng = np.random.default_rng(2)
    for _ in range(20):
        m1, n = int(rng.integers(1, 15)), int(rng.integers(1, 80))
        R = random_rotations(rng, m1)
        p, omega = rng.normal(size=(m1, 3)), rng.normal(size=(m1, 3)) * 2.0
        V, A = rng.normal(size=(m1, 6)), rng.normal(size=(m1, 6)) * 3.0
        slots = rng.integers(0, m1, n).astype(np.intp)
        r_B = rng.normal(size=(n, 3)) * 0.2
        pt = (rng.random(n) < 0.5).astype(float)
        for rates in (True, False):
            got = vector_motion_kernel(R, p, V, A, omega, slots, r_B, pt, rates)
            want = reference_vector_motion(R, p, V, A, omega, slots, r_B, pt, rates)
            np.testing.assert_allclose(got[0], want[0], rtol=0, atol=TOL)
            if rates:
                np.testing.assert_allclose(got[1], want[1], rtol=0, atol=TOL)
                np.testing.assert_allclose(got[2], want[2], rtol=0, atol=TOL)


def test_distance_rows_kernel_is_the_numpy_reference():
    rng = np.random.default_rng(3)
    for _ in range(20):
        k, m1, nv = int(rng.integers(1, 25)), int(rng.integers(2, 15)), int(rng.integers(1, 20))
        world = m1 - 1
        J = rng.normal(size=(m1, 6, nv))
        J[world] = 0.0
        slots = rng.integers(0, m1, 4 * k).astype(np.intp)
        x, a = rng.normal(size=(4 * k, 3)), rng.normal(size=(4 * k, 3))
        grad, curv = rng.normal(size=(k, 12)), rng.normal(size=k)
        pt = (rng.random(4 * k) < 0.5).astype(float)
        order = rng.permutation(k).astype(np.intp)
        for with_bias in (True, False):
            got = distance_rows_kernel(x, grad, a, curv, slots, pt, J, world, order, with_bias)
            want = reference_distance_rows(x, grad, a, curv, slots, pt, J, np.argsort(order), with_bias)
            np.testing.assert_allclose(got[0], want[0], rtol=0, atol=TOL)
            np.testing.assert_allclose(got[1], want[1], rtol=0, atol=TOL)


def test_frame_kinematics_update_and_motion_are_the_numpy_reference():
    """On the whole-body plant (several branch sources): update's R, p, J_origin, ω, V from its
    Drake calls, vector_motion with the cached and motion_along's velocities, against numpy."""
    plant = make_controller_plant(load_scenario("whole_body"))
    context = plant.CreateDefaultContext()
    frames = [plant.get_body(BodyIndex(i)).body_frame() for i in range(1, plant.num_bodies())]
    kin = FrameKinematics(plant, frames + [plant.world_frame()])
    assert len(kin._sources) > 1
    rng = np.random.default_rng(4)
    m = len(kin.bodies)
    W = plant.world_frame()
    for _ in range(10):
        q, v = random_state(plant, rng)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        kin.update(context, bias=bool(rng.random() < 0.5))
        X = np.array([plant.EvalBodyPoseInWorld(context, b).GetAsMatrix34() for b in kin.bodies])
        src = np.array([plant.CalcJacobianSpatialVelocity(context, kin._jw, kin._body_frames[i],
                                                          -(X[i, :, :3].T @ X[i, :, 3]), W, W) for i in kin._sources])
        want = reference_body_update(X, src, kin._source_of, kin._mask, v, m + 1)
        for got, ref in zip((kin.R, kin.p, kin.J_origin, kin.omega, kin.V), want):
            np.testing.assert_allclose(got, ref, rtol=0, atol=TOL)
        np.testing.assert_allclose(kin.J, reference_body_jacobian(want[2], want[1]), rtol=0, atol=TOL)
        n = 40
        slots = rng.integers(0, m + 1, n)
        plan = kin.plan(slots, rng.normal(size=(n, 3)) * 0.1, rng.random(n) < 0.5)
        args = (kin.R, kin.p, kin.V, kin.A_bias, kin.omega, plan.slots, plan.r_F, plan.h)
        for rates in (True, False):
            got = kin.vector_motion(plan, rates=rates)
            ref = reference_vector_motion(*args, rates)
            for g, r in zip(got, ref):
                assert (g is None) == (r is None)
                if r is not None:
                    np.testing.assert_allclose(g, r, rtol=0, atol=TOL)
        u = rng.normal(size=plant.num_velocities())
        plant.SetVelocities(context, u)
        motion = kin.motion_along(context, u)
        VO = kin.J_origin @ u
        np.testing.assert_allclose(motion[0], np.concatenate((VO[:, :3], VO[:, 3:] + cross(VO[:, :3], kin.p)), axis=1),
                                   rtol=0, atol=TOL)
        np.testing.assert_allclose(motion[2], VO[:, :3], rtol=0, atol=TOL)
        got = kin.vector_motion(plan, motion=motion)
        ref = reference_vector_motion(kin.R, kin.p, *motion, plan.slots, plan.r_F, plan.h, True)
        for g, r in zip(got, ref):
            np.testing.assert_allclose(g, r, rtol=0, atol=TOL)
        # body_motion: a few bodies and many.
        for n_slots in (3, 7):
            chosen = [int(s) for s in rng.choice(m, n_slots, replace=False)]
            VO, A = kin.body_motion(context, u, chosen + [kin.world_slot])
            VO_ref, A_ref = np.zeros((m + 1, 6)), np.zeros((m + 1, 6))
            VO_ref[chosen] = kin.J_origin[chosen] @ u
            if n_slots <= 4:
                A_ref[chosen] = [plant.CalcBiasSpatialAcceleration(context, kin._jw, kin._body_frames[s], np.zeros(3), W,
                                                                   W).get_coeffs() for s in chosen]
            else:
                accs = plant.CalcSpatialAccelerationsFromVdot(context, np.zeros(plant.num_velocities()))
                A_ref[chosen] = [accs[int(kin.bodies[s].index())].get_coeffs() for s in chosen]
            np.testing.assert_allclose(VO, VO_ref, rtol=0, atol=TOL)
            # From the bodies' twists (FrameKinematics._check_twist_bias): Drake's to rounding.
            assert kin._twist_bias
            np.testing.assert_allclose(A, A_ref, rtol=0, atol=TOL)


@pytest.mark.parametrize("make", ["chain", "poppy", "chain_shuffled", "quadratic"])
def test_batch_evaluate_is_the_numpy_reference(make):
    """DistanceBatch.evaluate's Jacobians and biases (vectorised groups, the compiled group, the
    unsort) are the numpy contraction of its vectors' states and its kernels' gradients."""
    if make == "poppy":
        plant, pairs = poppy_plant_and_pairs()
    else:
        plant = make_chain_plant()
        pairs = chain_pairs(plant)
    rng = np.random.default_rng(5)
    if make == "chain_shuffled":  # vectorised groups out of the caller's order: the unsort
        pairs = [pairs[i] for i in rng.permutation(len(pairs) * 9) % len(pairs)]
    if make == "quadratic":  # the quadratic kinds alone, many: one compiled group, no unsort
        pairs = [pair for pair in pairs if pair[0] in ("point_to_plane", "line_to_line_angle")] * 9
    batch = DistanceBatch(plant, pairs)
    assert (batch._unsort is None) == (make != "chain_shuffled")
    assert len(batch._groups) == {"chain": 1, "poppy": 1, "chain_shuffled": 3, "quadratic": 1}[make]
    kin = batch.kinematics
    context = plant.CreateDefaultContext()
    k = batch.num_pairs
    for _ in range(5):
        q, v = random_state(plant, rng)
        plant.SetPositions(context, q)
        plant.SetVelocities(context, v)
        for bias in (True, False):
            res = batch.evaluate(context, bias=bias)
            plan = batch._plan
            x, xd, a = reference_vector_motion(kin.R, kin.p, kin.V, kin.A_bias, kin.omega, plan.slots, plan.r_F,
                                               plan.h, True)
            X, Xd = x.reshape(k, 12), xd.reshape(k, 12)
            parts = [kernel(X[r0:r1], Xd[r0:r1]) for kernel, r0, r1 in batch._groups]
            values, grad, curv = (np.concatenate([p[i] for p in parts]) for i in range(3))
            jac, biases = reference_distance_rows(x, grad, a, curv, plan.slots, plan.h, kin.J_origin,
                                                  batch._unsort, bias)
            u = np.arange(k) if batch._unsort is None else batch._unsort
            np.testing.assert_allclose(res.values, values[u], rtol=0, atol=TOL)
            np.testing.assert_allclose(res.jacobians, jac, rtol=0, atol=TOL)
            np.testing.assert_allclose(res.biases, biases, rtol=0, atol=TOL)
            np.testing.assert_allclose(res.grad_a, grad[u][:, :6], rtol=0, atol=TOL)
        # curvature_along: the same contraction at another velocity.
        w = rng.normal(size=plant.num_velocities())
        got = batch.curvature_along(context, w)
        motion = kin.motion_along(context, w)
        _, xd, a = reference_vector_motion(kin.R, kin.p, *motion, plan.slots, plan.r_F, plan.h, True)
        Xd = xd.reshape(k, 12)
        curv = np.concatenate([ck(X[r0:r1], Xd[r0:r1]) for ck, (_, r0, r1) in zip(batch._curvature_kernels,
                                                                                  batch._groups)])
        want = vecdot(grad, a.reshape(k, 12)) + curv
        np.testing.assert_allclose(got, want if batch._unsort is None else want[batch._unsort], rtol=0, atol=TOL)


def test_compiled_group_is_the_quadratic_kernel_bit_for_bit():
    """DistanceBatch evaluates the quadratic kinds' pairs, however many, in the compiled plain-float
    group: for them it is the vectorised quadratic kernel bit for bit (values, gradients,
    curvatures), on random rows of mixed kinds, at the scale of the robot's coordinates and of
    unit ones."""
    rng = np.random.default_rng(6)
    for scale in (0.1, 1.0, 10.0):
        kinds = [QUADRATIC_KINDS[i] for i in rng.integers(0, len(QUADRATIC_KINDS), 500)]
        kernel, curvature = quadratic_kernel(kinds)
        codes = np.array([KIND_CODES[kind] for kind in kinds], dtype=np.intp)
        X, Xd = rng.normal(size=(500, 12)) * scale, rng.normal(size=(500, 12))
        want, got = kernel(X, Xd), scalar_group_kernel(codes, X, Xd, True)
        for g, w in zip(got, want):
            assert np.array_equal(g, w)
        assert np.array_equal(curvature(X, Xd), got[2])
