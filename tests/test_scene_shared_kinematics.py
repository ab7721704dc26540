"""The scene-collision constraint's kinematics at the step's state copied from the controller's
(``SceneKinematics.share``, ``FrameKinematics.copy_from``): the copied arrays are its own update's
at random states (bodies welded to a covered body or to the world derived, 1e-12), a scene whose
bodies the source does not cover, a source of another plant or at another state keep its own
update, and the whole-body controller's commands do not move beyond rounding with the share."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import RevoluteJoint, SpatialInertia

from vfi_drake.constraints.scene_collision import SceneCollisionConstraintConfig
from vfi_drake.constraints.scene_geometry import SceneKinematics
from vfi_drake.core.kinematics import FrameKinematics
from vfi_drake.core.share_kernel import attached_bodies_kernel
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.scene import build_context, make_controller, make_controller_plant

TOL = 1e-12
ARRAYS = ("R", "p", "J_origin", "J", "omega", "V", "A_bias")


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("whole_body")


@pytest.fixture(scope="module")
def plant(scenario):
    return make_controller_plant(scenario)


@pytest.fixture(scope="module")
def scene(scenario, plant):
    cfg = SceneCollisionConstraintConfig(influence_distance=0.08, d_safe=0.01, tunnelling_check="off")
    return cfg.build(plant, build_context(scenario))


def _robot_source(plant, scene, drop=("cup", "table_top")) -> FrameKinematics:
    """A cache of the controller plant over the scene's bodies but ``drop`` (as the controller's
    batch, which carries no frame on the cup or the table)."""
    names = [b.name() for b in scene.kinematics.cache.bodies if b.name() not in drop]
    source = FrameKinematics(plant, [plant.GetBodyByName(n).body_frame() for n in names])
    source.track_positions()
    return source


def _state(plant, rng):
    return (rng.uniform(-0.6, 0.6, plant.num_positions()), rng.uniform(-1.5, 1.5, plant.num_velocities()))


def _arrays(kin: FrameKinematics) -> dict:
    return {name: np.array(getattr(kin, name)) for name in ARRAYS}


def _assert_close(got: dict, ref: dict) -> None:
    for name in ARRAYS:
        scale = 1.0 + float(np.max(np.abs(ref[name])))
        np.testing.assert_allclose(got[name], ref[name], rtol=0.0, atol=TOL * scale, err_msg=name)


def test_kernel_is_numpys_composition():
    rng = np.random.default_rng(0)
    src_R, src_p, src_J = rng.normal(size=(6, 3, 3)), rng.normal(size=(6, 3)), rng.normal(size=(6, 6, 5))
    slots = np.array([3, 0, 5, 5, 2], dtype=np.intp)
    R_off, p_off = rng.normal(size=(5, 3, 3)), rng.normal(size=(5, 3))
    R_off[0], p_off[0] = np.eye(3), 0.0
    R, p, J = np.zeros((6, 3, 3)), np.zeros((6, 3)), np.zeros((6, 6, 5))
    attached_bodies_kernel(src_R, src_p, src_J, slots, R_off, p_off, R, p, J)
    np.testing.assert_allclose(R[:5], src_R[slots] @ R_off, rtol=0.0, atol=1e-14)
    np.testing.assert_allclose(p[:5], src_p[slots] + np.einsum("mij,mj->mi", src_R[slots], p_off), rtol=0.0, atol=1e-14)
    assert np.array_equal(J[:5], src_J[slots])
    # An identity offset copies the source body exactly; the row past the slots is left alone.
    assert np.array_equal(R[0], src_R[3]) and np.array_equal(p[0], src_p[3])
    assert not np.any(R[5]) and not np.any(p[5]) and not np.any(J[5])


def test_shared_arrays_are_the_own_update_at_random_states(plant, scene):
    source = _robot_source(plant, scene)
    ctx = plant.CreateDefaultContext()
    kin = scene.kinematics
    names = {b.name() for b in kin.cache.bodies}
    assert {"cup", "table_top"} <= names and not {"cup", "table_top"} & {b.name() for b in source.bodies}
    rng = np.random.default_rng(7)
    for _ in range(5):
        q, v = _state(plant, rng)
        plant.SetPositionsAndVelocities(ctx, np.concatenate((q, v)))
        source.update(ctx, bias=False)
        kin.sharing = False
        scene.set_state(q, v, shared=source)
        own = _arrays(kin.cache)
        assert not kin.last_shared
        kin.sharing = True
        scene.set_state(q, v, shared=source)
        shared = _arrays(kin.cache)
        assert kin.last_shared
        _assert_close(shared, own)
        # The robot's bodies are copied bit for bit (identity offsets).
        slot = {b.name(): s for s, b in enumerate(source.bodies)}
        for s, b in enumerate(kin.cache.bodies):
            if b.name() in slot:
                assert np.array_equal(shared["R"][s], source.R[slot[b.name()]])
                assert np.array_equal(shared["J_origin"][s], source.J_origin[slot[b.name()]])
        # Another state set without a source (the drift's shifted state) updates on its own.
        scene.set_state(q + 0.01, v)
        kin.cache
        assert not kin.last_shared


def test_a_source_that_does_not_fit_keeps_the_own_update(plant, scene):
    kin = scene.kinematics
    kin.sharing = True
    ctx = plant.CreateDefaultContext()
    rng = np.random.default_rng(11)
    q, v = _state(plant, rng)
    plant.SetPositionsAndVelocities(ctx, np.concatenate((q, v)))
    # Lacking the left forearm: the cup (welded to it) has no body to come from.
    partial = _robot_source(plant, scene, drop=("cup", "table_top", "l_forearm"))
    partial.update(ctx)
    # Another copy of the controller plant: its body indices mean nothing here.
    other_plant = make_controller_plant(load_scenario("whole_body"))
    other = FrameKinematics(other_plant, [other_plant.GetBodyByName(b.name()).body_frame() for b in partial.bodies])
    other_ctx = other_plant.CreateDefaultContext()
    other_plant.SetPositionsAndVelocities(other_ctx, np.concatenate((q, v)))
    other.update(other_ctx)
    fitting = _robot_source(plant, scene)
    fitting.update(ctx)
    never_updated = _robot_source(plant, scene)
    untracked = FrameKinematics(plant, [b.body_frame() for b in fitting.bodies])
    untracked.update(ctx)
    kin.sharing = False
    scene.set_state(q, v)
    own = _arrays(kin.cache)
    kin.sharing = True
    cases = ((partial, (q, v)), (other, (q, v)), (never_updated, (q, v)), (untracked, (q, v)),
             (fitting, (q, v + 1e-9)), (fitting, (q + 1e-9, v)), (None, (q, v)))
    for source, (q1, v1) in cases:
        assert not kin.share(source, q1, v1)
        scene.set_state(q1, v1, shared=source)
        got = _arrays(kin.cache)
        assert not kin.last_shared
        if q1 is q and v1 is v:
            for name in ARRAYS:
                assert np.array_equal(got[name], own[name]), name
    scene.set_state(q, v, shared=fitting)
    kin.cache
    assert kin.last_shared


def _chain_plant(n: int) -> MultibodyPlant:
    """n revolute links in a chain, named unlike any of the scene's bodies."""
    plant = MultibodyPlant(0.0)
    parent = plant.world_body()
    for i in range(n):
        body = plant.AddRigidBody(f"link_{i}", SpatialInertia.SolidSphereWithMass(1.0, 0.1))
        plant.AddJoint(RevoluteJoint(f"joint_{i}", parent.body_frame(), body.body_frame(), [0.0, 0.0, 1.0]))
        parent = body
    plant.Finalize()
    return plant


def test_a_scene_whose_bodies_map_to_nothing_keeps_its_own_path(plant, scene):
    scene_plant = scene.plant
    bodies = list(scene.kinematics.cache.bodies)
    other = _chain_plant(plant.num_positions())
    ctx = scene_plant.CreateDefaultContext()
    unmapped = SceneKinematics(scene_plant, ctx, bodies, source_plant=other)
    source = FrameKinematics(other, [other.GetBodyByName(f"link_{i}").body_frame() for i in range(other.num_bodies() - 1)])
    rng = np.random.default_rng(5)
    q, v = _state(plant, rng)
    other_ctx = other.CreateDefaultContext()
    other.SetPositionsAndVelocities(other_ctx, np.concatenate((q, v)))
    source.update(other_ctx)
    scene_plant.SetPositionsAndVelocities(ctx, np.concatenate((q, v)))
    unmapped.invalidate()
    assert not unmapped.share(source, q, v)
    reference = SceneKinematics(scene_plant, ctx, bodies)
    reference.invalidate()
    assert not reference.share(source, q, v)  # no source plant: never shares
    got, ref = _arrays(unmapped.cache), _arrays(reference.cache)
    assert not unmapped.last_shared
    for name in ARRAYS:
        assert np.array_equal(got[name], ref[name]), name


def _commands(scenario, share: bool, steps: int):
    # DAQP: an active-set solver, whose solution moves with its input's rounding only (OSQP's
    # moves within its tolerance, far more).
    qp = dataclasses.replace(scenario.controller.qp, solver="daqp")
    s = dataclasses.replace(scenario, controller=dataclasses.replace(scenario.controller, qp=qp))
    plant = make_controller_plant(s)
    controller = make_controller(s.mode, plant, s.controller, s.controlled_joints, s)
    scene = next(c for c in controller.constraints if c.kind == "scene_collision")
    scene.kinematics.sharing = share
    context = controller.CreateDefaultContext()
    state, command = controller.GetInputPort("state"), controller.GetOutputPort("command")
    q, v = s.initial_q().astype(float), np.zeros(plant.num_velocities())
    out, shared = [], 0
    for i in range(steps):
        context.SetTime(i * s.time_step)
        state.FixValue(context, np.concatenate([q, v]))
        cmd = np.array(command.Eval(context))
        shared += scene.kinematics.last_shared
        out.append(cmd)
        q, v = q + s.time_step * cmd, cmd
    return np.array(out), shared


def test_commands_with_and_without_the_share(scenario):
    steps = 150
    with_share, hits = _commands(scenario, True, steps)
    without, misses = _commands(scenario, False, steps)
    # The scene sees the controller's cache first at step 0 (its positions recorded from then on).
    assert hits == steps - 1 and misses == 0
    assert np.max(np.abs(with_share)) > 0.0
    np.testing.assert_allclose(with_share, without, rtol=0.0, atol=1e-9)
