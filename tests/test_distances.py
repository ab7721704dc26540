"""Tests for vfi_drake.core.distances: Jacobians vs AutoDiff, biases vs finite differences, batch."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from chains import ad_gradient, autodiff_world_coordinates, chain_link_frame, chain_pairs, make_chain_plant, random_state
from pydrake.autodiffutils import InitializeAutoDiff
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RotationMatrix
from pydrake.multibody.plant import MultibodyPlant

from vfi_drake.core import distances as D
from vfi_drake.core import geometry as G
from vfi_drake.core.primitives import Line, Plane, Point


def _poppy():
    from vfi_drake.robot import model

    plant = MultibodyPlant(0.0)
    model.add_poppy(plant)
    plant.Finalize()
    return plant


def _poppy_pairs(plant):
    W = plant.world_frame()
    f = plant.GetFrameByName
    torso = Line(f("torso_line"), [0, 0, 1])
    r_forearm = Line(f("r_forearm_line"), [0, 0, 1])
    l_forearm = Line(f("l_forearm_line"), [0, 0, 1])
    r_hand, l_hand = Point(f("r_hand")), Point(f("l_hand"))
    return [
        ("line_to_line", torso, r_forearm),  # eq. 13, moving vs moving
        ("line_to_line", torso, l_forearm),
        ("point_to_line", r_hand, torso),  # eq. 13 fallback
        ("point_to_line", Point(f("l_elbow")), torso),
        ("point_to_plane", r_hand, Plane(W, [1, 0, 0], [0.2, 0.0, 0.0])),  # eq. 14
        ("point_to_plane", r_hand, Plane(W, [0, -1, 0.1], [0.0, 0.1, 0.3])),
        ("point_to_point", r_hand, l_hand),
        ("point_to_point", r_hand, Point(W, [0.2, -0.1, 0.4])),
        ("line_to_line_angle", Line(f("l_cup"), [0, 0, 1]), Line(W, [0, 0, 1])),  # cone, eq. 11
        ("line_to_line_angle", r_forearm, torso),
        ("line_to_line", r_forearm, Line(W, [0, 1, 0], [0.1, 0, 0.2])),
    ]


def _check_against_autodiff(plant, pairs, n_configs: int, seed: int) -> None:
    plant_ad = plant.ToAutoDiffXd()
    ctx = plant.CreateDefaultContext()
    ctx_ad = plant_ad.CreateDefaultContext()
    batch = D.DistanceBatch(plant, pairs)
    nv = plant.num_velocities()
    assert plant.num_positions() == nv  # all revolute: v = q̇, so d/dq is the v-Jacobian
    rng = np.random.default_rng(seed)
    for _ in range(n_configs):
        q, v = random_state(plant, rng, scale=1.0)
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        res = batch.evaluate(ctx)
        plant_ad.SetPositions(ctx_ad, InitializeAutoDiff(q).ravel())
        for i, (kind, a, b) in enumerate(pairs):
            val = G.value(
                kind,
                autodiff_world_coordinates(plant_ad, ctx_ad, a),
                autodiff_world_coordinates(plant_ad, ctx_ad, b),
            )
            grad = ad_gradient(val, nv)[0]
            value = np.asarray(val, dtype=object).reshape(-1)[0].value()
            assert res.values[i] == pytest.approx(value, rel=1e-12, abs=1e-14), (i, kind)
            np.testing.assert_allclose(res.jacobians[i], grad, rtol=0, atol=1e-9, err_msg=f"pair {i} {kind}")
        # bias = d/dt (J(q(t)) v) along q(t) = q + t v, i.e. J̇ v with v̇ = 0; central
        # differences with one Richardson step (error O(h⁴)) to resolve large biases to 1e-6.
        def jdot_v(h: float) -> np.ndarray:
            plant.SetPositions(ctx, q + h * v)
            jp = batch.evaluate(ctx).jacobians
            plant.SetPositions(ctx, q - h * v)
            jm = batch.evaluate(ctx).jacobians
            return (jp - jm) @ v / (2 * h)

        h = 2e-4
        fd = (4 * jdot_v(h / 2) - jdot_v(h)) / 3
        np.testing.assert_allclose(res.biases, fd, rtol=0, atol=1e-6)
        # Rate consistency: Ḋ = J v = ∇_a g · ẋ_a + ∇_b g · ẋ_b.
        plant.SetPositions(ctx, q)
        kin = batch.kinematics
        kin.update(ctx)
        for i, (kind, a, b) in enumerate(pairs):
            xa_dot = kin.state(a)[1] @ v
            xb_dot = kin.state(b)[1] @ v
            rate = res.grad_a[i, : len(xa_dot)] @ xa_dot + res.grad_b[i, : len(xb_dot)] @ xb_dot
            assert rate == pytest.approx(res.jacobians[i] @ v, rel=1e-10, abs=1e-12)


def test_chain_jacobians_and_biases() -> None:
    plant = make_chain_plant()
    _check_against_autodiff(plant, chain_pairs(plant), n_configs=5, seed=0)


def test_poppy_jacobians_and_biases() -> None:
    plant = _poppy()
    _check_against_autodiff(plant, _poppy_pairs(plant), n_configs=4, seed=1)


@pytest.mark.parametrize("q0", [0.0, 0.4, -1.1])
def test_joint_angle_distance_is_exact(q0: float) -> None:
    """Paper Sec. V joint limits: u ⊥ axis in the child frame vs u rotated by q0 in the parent."""
    plant = make_chain_plant()
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(7)
    for i in range(1, 8):
        joint = plant.GetJointByName(f"chain_joint{i}")
        k = joint.revolute_axis()
        u = np.cross(k, [0.3, 0.5, 0.7])
        u /= np.linalg.norm(u)
        u_ref = RotationMatrix(AngleAxis(q0, k)).matrix() @ u
        moving = Line(joint.frame_on_child(), u)
        reference = Line(joint.frame_on_parent(), u_ref)
        for _ in range(3):
            q = rng.uniform(-2.5, 2.5, 7)
            plant.SetPositions(ctx, q)
            ev = D.line_to_line_angle(plant, ctx, moving, reference)
            assert ev.value == pytest.approx(2 - 2 * np.cos(q[i - 1] - q0), abs=1e-12)


def test_batch_identical_to_one_pair_functions() -> None:
    plant = make_chain_plant()
    pairs = chain_pairs(plant)
    shuffled = [pairs[j] for j in np.random.default_rng(3).permutation(len(pairs))]
    ctx = plant.CreateDefaultContext()
    q, v = random_state(plant, np.random.default_rng(4))
    plant.SetPositions(ctx, q)
    plant.SetVelocities(ctx, v)
    for batch_pairs in (pairs, shuffled):
        res = D.DistanceBatch(plant, batch_pairs).evaluate(ctx)
        for i, (kind, a, b) in enumerate(batch_pairs):
            one = D.PAIR_EVALUATORS[kind](plant, ctx, a, b)
            assert isinstance(one, D.DistanceEvaluation)
            np.testing.assert_allclose(one.value, res.values[i], rtol=1e-15, atol=1e-16)
            np.testing.assert_allclose(one.jacobian, res.jacobians[i], rtol=1e-14, atol=1e-15)
            np.testing.assert_allclose(one.bias, res.biases[i], rtol=1e-14, atol=1e-15)


def test_batch_padding_and_shapes() -> None:
    plant = make_chain_plant()
    pairs = chain_pairs(plant)
    ctx = plant.CreateDefaultContext()
    res = D.DistanceBatch(plant, pairs).evaluate(ctx)
    k = len(pairs)
    assert res.values.shape == (k,) and res.jacobians.shape == (k, 7) and res.biases.shape == (k,)
    for arr in (res.xa, res.xb, res.grad_a, res.grad_b):
        assert arr.shape == (k, 6)
    assert not res.xa[0, 3:].any() and not res.xb[0, 3:].any()  # point-point padded
    np.testing.assert_array_equal(res.xb[1, :3], pairs[1][2].p_F)  # static line anchor
    empty = D.DistanceBatch(plant, []).evaluate(ctx)
    assert empty.values.shape == (0,) and empty.jacobians.shape == (0, 7)


def test_argument_errors() -> None:
    plant = make_chain_plant()
    ctx = plant.CreateDefaultContext()
    W = plant.world_frame()
    p, line = Point(chain_link_frame(plant, 7)), Line(W, [0, 0, 1])
    with pytest.raises(TypeError, match="b must be a Line"):
        D.point_to_line(plant, ctx, p, p)
    with pytest.raises(TypeError, match="a must be a Point"):
        D.point_to_plane(plant, ctx, line, Plane(W, [0, 0, 1]))
    with pytest.raises(TypeError, match="plant"):
        D.point_to_point("plant", ctx, p, p)
    foreign = Point(chain_link_frame(make_chain_plant(), 3))
    with pytest.raises(ValueError, match=r"b\.frame.*chain_link3"):
        D.point_to_point(plant, ctx, p, foreign)
    with pytest.raises(ValueError, match=r"pairs\[1\]\[2\]"):
        D.DistanceBatch(plant, [("point_to_point", p, p), ("point_to_point", p, foreign)])
    with pytest.raises(ValueError, match="kind"):
        D.DistanceBatch(plant, [("sphere_to_sphere", p, p)])
    with pytest.raises(TypeError, match=r"pairs\[0\]\[1\] \(a\)"):
        D.DistanceBatch(plant, [("line_to_line", p, line)])
    with pytest.raises(TypeError, match=r"pairs\[0\]"):
        D.DistanceBatch(plant, [("point_to_point", p)])


def test_large_groups_take_the_vectorised_kernels() -> None:
    """Groups of the line kinds beyond pair_scalar.SCALAR_MAX_PAIRS (here every kind ×9) go
    through the vectorised kernels (the quadratic kinds' through the compiled group, bit for bit
    theirs: test_motion_kernel): same checks against AutoDiff and finite differences."""
    from vfi_drake.core.pair_scalar import SCALAR_MAX_PAIRS

    plant = make_chain_plant()
    pairs = chain_pairs(plant) * 9
    batch = D.DistanceBatch(plant, pairs)
    assert sum(not isinstance(kernel, functools.partial) for kernel, _, _ in batch._groups) == 2
    assert max(SCALAR_MAX_PAIRS.values()) < 9
    _check_against_autodiff(plant, pairs, n_configs=2, seed=3)


@pytest.mark.parametrize("make", ["chain", "poppy"])
def test_curvature_along_a_velocity(make) -> None:
    """DistanceBatch.curvature_along(ctx, u) = uᵀ∇²D u at the last evaluation's q (the
    curvature re-check's screen): the biases of a fresh evaluation with velocity u, and the
    derivative of J(q + εu)·u."""
    plant = make_chain_plant() if make == "chain" else _poppy()
    pairs = chain_pairs(plant) if make == "chain" else _poppy_pairs(plant)
    batch = D.DistanceBatch(plant, pairs)
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(5)
    for _ in range(3):
        q, v = random_state(plant, rng, scale=1.0)
        u = rng.normal(size=plant.num_velocities())
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        batch.evaluate(ctx)
        kappa = batch.curvature_along(ctx, u)
        np.testing.assert_array_equal(plant.GetVelocities(ctx), u)
        fresh = batch.evaluate(ctx).biases  # velocities are u now
        np.testing.assert_allclose(kappa, fresh, rtol=1e-12, atol=1e-12)
        h = 1e-5
        plant.SetPositions(ctx, q + h * u)
        jp = batch.evaluate(ctx).jacobians
        plant.SetPositions(ctx, q - h * u)
        jm = batch.evaluate(ctx).jacobians
        np.testing.assert_allclose(kappa, (jp - jm) @ u / (2 * h), rtol=0, atol=1e-6 * (1 + np.abs(kappa).max()))


@pytest.mark.parametrize("make", ["chain", "poppy"])
def test_curvature_bounds_hold_and_curvature_at_is_curvature_along(make) -> None:
    """DistanceBatch.curvature_bounds(‖u‖₁, pairs) bounds |uᵀ∇²D u| for every bounded kind (the
    screen skips rows it clears), tight for a single joint, at random states and at velocities of
    every shape — one joint, sign patterns, all joints; curvature_at (plain floats, a few pairs)
    gives curvature_along's values to rounding."""
    plant = make_chain_plant() if make == "chain" else _poppy()
    pairs = chain_pairs(plant) if make == "chain" else _poppy_pairs(plant)
    batch = D.DistanceBatch(plant, pairs)
    assert batch.bounds_curvature
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(11)
    every = np.arange(len(pairs))
    kinds = [kind for kind, _, _ in pairs]
    worst = 0.0
    for trial in range(60):
        q, v = random_state(plant, rng, scale=1.5)
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        batch.evaluate(ctx)
        nv = plant.num_velocities()
        u = np.zeros(nv)
        if trial % 3 == 0:
            u[rng.integers(nv)] = rng.normal()
        elif trial % 3 == 1:
            u[:] = np.sign(rng.normal(size=nv)) * rng.uniform(0.1, 2.0)
        else:
            u[:] = rng.normal(size=nv)
        bound = batch.curvature_bounds(float(np.abs(u).sum()), every)
        exact = batch.curvature_along(ctx, u)
        np.testing.assert_allclose(batch.curvature_at(ctx, u, every), exact, rtol=1e-12, atol=1e-12 * (1 + np.abs(exact).max()))
        sub = every[::-2]
        np.testing.assert_allclose(batch.curvature_at(ctx, u, sub), exact[sub], rtol=1e-12, atol=1e-12 * (1 + np.abs(exact).max()))
        np.testing.assert_array_equal(batch.curvature_bounds(float(np.abs(u).sum()), sub), bound[sub])
        for i, kind in enumerate(kinds):
            if kind == "line_to_line":
                assert bound[i] == np.inf
            else:
                assert abs(exact[i]) <= bound[i]
                worst = max(worst, abs(exact[i]) / bound[i])
    assert worst > 0.05  # a bound, not a blanket


def test_curvature_bounds_are_infinite_below_a_joint_without_one():
    """A prismatic joint (v = q̇, but an unbounded reach) leaves the bodies below it unbounded."""
    from pydrake.multibody.tree import PrismaticJoint, SpatialInertia, UnitInertia

    plant = MultibodyPlant(0.0)
    body = plant.AddRigidBody("slider", SpatialInertia(1.0, np.zeros(3), UnitInertia(0.1, 0.1, 0.1)))
    plant.AddJoint(PrismaticJoint("slide", plant.world_frame(), body.body_frame(), [1.0, 0.0, 0.0]))
    plant.Finalize()
    batch = D.DistanceBatch(plant, [("point_to_plane", Point(body.body_frame()), Plane(plant.world_frame(), [1, 0, 0]))])
    assert not batch.bounds_curvature
    ctx = plant.CreateDefaultContext()
    batch.evaluate(ctx)
    assert batch.curvature_bounds(1.0, np.arange(1))[0] == np.inf


@pytest.mark.parametrize("make", ["chain", "poppy"])
def test_screen_need_is_screen_needs_exact_on_curvature_bounds(make) -> None:
    """DistanceBatch.screen_need (the compiled screen) gives fallback.screen_needs_exact's verdict on
    curvature_bounds, row by row, for rows on both sides of the test and unbounded ones."""
    from vfi_drake.control.fallback import CURVATURE_SCREEN_FRACTION, screen_needs_exact

    plant = make_chain_plant() if make == "chain" else _poppy()
    pairs = chain_pairs(plant) if make == "chain" else _poppy_pairs(plant)
    batch = D.DistanceBatch(plant, pairs)
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(5)
    dt, tol = 0.02, 1e-6
    every = np.arange(len(pairs))
    both = 0
    for _ in range(40):
        q, v = random_state(plant, rng, scale=1.5)
        plant.SetPositions(ctx, q)
        plant.SetVelocities(ctx, v)
        batch.evaluate(ctx)
        u = rng.normal(size=plant.num_velocities())
        l1 = float(np.abs(u).sum())
        for sub in (every, every[::-2]):
            bound = batch.curvature_bounds(l1, sub)
            hb = 0.5 * dt * np.where(np.isfinite(bound), bound, 1.0)
            b0 = rng.normal(size=len(sub)) * 0.1
            # A u1 around the test's threshold: a few well inside, a few beyond.
            A_u1 = b0 - hb + rng.choice([-1.0, 1.0], len(sub)) * rng.uniform(0.0, 2.0, len(sub)) * CURVATURE_SCREEN_FRACTION * tol
            want = screen_needs_exact(A_u1, b0, bound, dt, tol)
            got = batch.screen_need(l1, sub, A_u1, b0, dt, tol, CURVATURE_SCREEN_FRACTION)
            np.testing.assert_array_equal(got, want)
            both += int(want.any() and not want.all())
    assert both > 10  # both verdicts met, not one of them throughout


def test_every_evaluation_owns_its_arrays() -> None:
    """Fresh arrays per evaluate (the fused step writes into them): callers keep one evaluation while
    taking another (e.g. the velocity controller's second pass)."""
    plant = _poppy()
    batch = D.DistanceBatch(plant, _poppy_pairs(plant))
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(5)
    evs, kept = [], []
    for bias in (True, False, True):
        plant.SetPositions(ctx, rng.uniform(-0.5, 0.5, plant.num_positions()))
        plant.SetVelocities(ctx, rng.normal(size=plant.num_velocities()))
        ev = batch.evaluate(ctx, bias=bias)
        evs.append(ev)
        kept.append([np.array(getattr(ev, f)) for f in ("values", "jacobians", "biases", "xa", "xb", "grad_a", "grad_b")])
    for ev, copy in zip(evs, kept):  # the later evaluations left the earlier ones' arrays alone
        for f, c in zip(("values", "jacobians", "biases", "xa", "xb", "grad_a", "grad_b"), copy):
            assert np.array_equal(getattr(ev, f), c), f
    assert not np.array_equal(evs[0].values, evs[2].values)
    assert not evs[1].biases.any()
