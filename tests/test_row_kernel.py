"""The compiled point-row kernel (vfi_drake/core/row_kernel.py, behind
SceneKinematics.normal_rows) against its numpy reference (the implementation it replaced:
FrameKinematics.vector_states and an incidence-matrix sum), at random states of the whole-body
scene's bodies and random points, directions and row assignments."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.multibody.tree import BodyIndex

from vfi_drake.constraints.scene_geometry import SceneKinematics
from vfi_drake.core.kinematics import FrameKinematics
from vfi_drake.core.row_kernel import NO_BIAS, normal_rows_kernel, witness_rows_kernel
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import make_controller_plant

TOL = 1e-12


def reference_normal_rows(kin: FrameKinematics, rows, slots, p_B, n, k, with_bias):
    """The numpy version: point Jacobians and bias accelerations of FrameKinematics.vector_states,
    each row's entries summed by one product with the (k, m) incidence matrix."""
    _, Jp, ap = kin.vector_states(slots, p_B, np.ones(len(slots), bool))
    S = np.zeros((k, len(rows)))
    S[rows, np.arange(len(rows))] = 1.0
    J = S @ np.einsum("mk,mkv->mv", n, Jp)
    bias = S @ np.einsum("mk,mk->m", n, ap) if with_bias else np.zeros(k)
    return J, bias


@pytest.fixture(scope="module")
def bodies():
    plant = make_controller_plant(load_scenario("whole_body"))
    context = plant.CreateDefaultContext()
    frames = [plant.get_body(BodyIndex(i)).body_frame() for i in range(1, plant.num_bodies())]
    return plant, context, FrameKinematics(plant, frames)


def test_kernel_is_the_numpy_reference_at_random_states(bodies):
    plant, context, kin = bodies
    rng = np.random.default_rng(3)
    slots_all = np.arange(len(kin.R))  # the world slot included
    checked = 0
    for _ in range(20):
        plant.SetPositions(context, rng.uniform(-1.0, 1.0, plant.num_positions()))
        plant.SetVelocities(context, rng.uniform(-2.0, 2.0, plant.num_velocities()))
        kin.update(context, bias=False)
        m = int(rng.integers(1, 40))
        k = int(rng.integers(1, m + 1))
        rows = np.concatenate([np.arange(k), rng.integers(0, k, m - k)]).astype(np.int64)
        slots = rng.choice(slots_all, m).astype(np.int64)
        p_B = rng.normal(size=(m, 3)) * 0.1
        n = rng.normal(size=(m, 3))
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        for with_bias in (True, False):
            want = reference_normal_rows(kin, rows, slots, p_B, n, k, with_bias)
            got = normal_rows_kernel(rows, slots, p_B, n, kin.R, kin.J, kin.A_bias if with_bias else NO_BIAS,
                                     kin.omega, k, with_bias)
            np.testing.assert_allclose(got[0], want[0], rtol=0, atol=TOL)
            np.testing.assert_allclose(got[1], want[1], rtol=0, atol=TOL)
            checked += k
    assert checked > 100


def test_scene_kinematics_rows_through_the_kernel(bodies):
    """SceneKinematics.normal_rows (any index and point arrays it is given) is the reference, and
    gives zero rows for no entries."""
    plant, context, _ = bodies
    scene = SceneKinematics(plant, context, [plant.get_body(BodyIndex(i)) for i in range(1, plant.num_bodies())])
    rng = np.random.default_rng(4)
    plant.SetPositions(context, rng.uniform(-1.0, 1.0, plant.num_positions()))
    plant.SetVelocities(context, rng.uniform(-2.0, 2.0, plant.num_velocities()))
    scene.invalidate()
    rows = np.array([0, 1, 0, 1])  # two rows of two entries each, as a pair's A and B points
    slots = np.array([scene.slot(plant.get_body(BodyIndex(i))) for i in (2, 5, 7, 9)])
    p_B = rng.normal(size=(4, 3))[:, ::-1] * 0.05  # not C-ordered
    n = rng.normal(size=(4, 3))
    J, bias = scene.normal_rows(rows, slots, p_B, n, 2, with_bias=True)
    kin = FrameKinematics(plant, [plant.get_body(BodyIndex(i)).body_frame() for i in range(1, plant.num_bodies())])
    kin.update(context, bias=False)
    want = reference_normal_rows(kin, rows, slots, np.ascontiguousarray(p_B), n, 2, True)
    np.testing.assert_allclose(J, want[0], rtol=0, atol=TOL)
    np.testing.assert_allclose(bias, want[1], rtol=0, atol=TOL)
    J0, b0 = scene.normal_rows(np.zeros(0, int), np.zeros(0, int), np.zeros((0, 3)), np.zeros((0, 3)), 3)
    assert J0.shape == (3, plant.num_velocities()) and not J0.any() and not b0.any()


def test_witness_kernel_is_the_numpy_reference(bodies):
    """witness_rows_kernel (SceneGraph's witness pairs: points in geometry frames, A's then B's,
    one normal per pair, some points a moving obstacle's) is the numpy reference on the points
    placed in their bodies, the normals of the B points negated, the obstacle's points dropped."""
    plant, context, kin = bodies
    rng = np.random.default_rng(5)
    G = 12  # geometries: body slot and pose in the body
    g_slot = rng.integers(0, len(kin.R), G).astype(np.int64)
    g_R = np.array([random_rotation(rng) for _ in range(G)])
    g_p = rng.normal(size=(G, 3)) * 0.05
    for _ in range(20):
        plant.SetPositions(context, rng.uniform(-1.0, 1.0, plant.num_positions()))
        plant.SetVelocities(context, rng.uniform(-2.0, 2.0, plant.num_velocities()))
        kin.update(context, bias=False)
        m = int(rng.integers(1, 16))
        g = rng.integers(-1, G, 2 * m).astype(np.int64)  # -1: a moving obstacle's point
        p_G = rng.normal(size=(2 * m, 3)) * 0.03
        n = rng.normal(size=(m, 3))
        ok = g >= 0
        rows = np.concatenate([np.arange(m), np.arange(m)])[ok]
        points = np.einsum("mij,mj->mi", g_R[g[ok]], p_G[ok]) + g_p[g[ok]]
        want = reference_normal_rows(kin, rows, g_slot[g[ok]], points, np.concatenate([n, -n])[ok], m, True)
        got = witness_rows_kernel(g, p_G, n, g_slot, g_R, g_p, kin.R, kin.J, kin.A_bias, kin.omega, True)
        np.testing.assert_allclose(got[0], want[0], rtol=0, atol=TOL)
        np.testing.assert_allclose(got[1], want[1], rtol=0, atol=TOL)


def random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q
