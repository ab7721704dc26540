"""The Poppy station: same ports in both modes, 2 s simulations from the YAML scenarios with
Meshcat recordings, the kinematic integrator, SceneGraph as the collision referee, and the
torque backend's physics settings (same steps as Drake's defaults, same pairs as SceneGraph)."""

from __future__ import annotations

import numpy as np
import pytest
from pydrake.geometry import Meshcat, MeshcatParams
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from vfi_drake.robot.model import POPPY_JOINTS, PYPOT_ZERO_Q
from vfi_drake.robot.scenario import load_scenario
from vfi_drake.robot.station import KinematicJointIntegrator, MakePoppyStation


def port_signature(system):
    ins = [(system.get_input_port(i).get_name(), system.get_input_port(i).get_data_type(), system.get_input_port(i).size())
           for i in range(system.num_input_ports())]
    outs = [(system.get_output_port(i).get_name(), system.get_output_port(i).get_data_type(), system.get_output_port(i).size())
            for i in range(system.num_output_ports())]
    return ins, outs


def test_ports_are_the_same_in_both_modes():
    v = MakePoppyStation(load_scenario("cup_on_table"))
    t = MakePoppyStation(load_scenario("cup_on_table_torque"))
    assert port_signature(v) == port_signature(t)
    names = [n for n, _, _ in port_signature(v)[1]]
    assert names == ["state", "query_object", "collisions"]
    assert v.GetInputPort("command").size() == 15 and v.GetOutputPort("state").size() == 30


@pytest.mark.parametrize("name", ["cup_on_table", "cup_on_table_torque"])
def test_two_second_simulation_with_meshcat_recording(name, tmp_path):
    scenario = load_scenario(name).replace(duration=2.0)
    meshcat = Meshcat(MeshcatParams(host="localhost", port=0))
    station = MakePoppyStation(scenario, meshcat)
    builder = DiagramBuilder()
    builder.AddSystem(station)
    if scenario.mode == "torque":
        # Gravity compensation would need a controller; zero torque lets the body sag — still a
        # valid 2 s physics run. Hold it with a constant torque of zero.
        cmd = np.zeros(15)
    else:
        cmd = np.zeros(15)
        cmd[POPPY_JOINTS.index("l_elbow_y")] = -0.2
    src = builder.AddSystem(ConstantVectorSource(cmd))
    builder.Connect(src.get_output_port(), station.GetInputPort("command"))
    diagram = builder.Build()
    sim = Simulator(diagram)
    station.visualizer.StartRecording()
    sim.AdvanceTo(2.0)
    station.visualizer.StopRecording()
    station.visualizer.PublishRecording()
    html = tmp_path / f"{name}.html"
    html.write_text(meshcat.StaticHtml())
    assert html.stat().st_size > 100_000
    x = station.GetOutputPort("state").Eval(station.GetMyContextFromRoot(sim.get_context()))
    assert np.all(np.isfinite(x))
    if scenario.mode == "velocity":
        i = POPPY_JOINTS.index("l_elbow_y")
        assert x[i] == pytest.approx(scenario.initial_q()[i] - 0.4, abs=1e-12)
        assert x[15 + i] == pytest.approx(-0.2)


def test_kinematic_integrator_is_exact_euler():
    integ = KinematicJointIntegrator(np.zeros(3), 0.1)
    ctx = integ.CreateDefaultContext()
    integ.get_input_port(0).FixValue(ctx, [1.0, -2.0, 0.5])
    sim = Simulator(integ, ctx)
    sim.AdvanceTo(1.0)
    x = integ.get_output_port(0).Eval(ctx)
    np.testing.assert_allclose(x, [1.0, -2.0, 0.5, 1.0, -2.0, 0.5], atol=1e-12)


def test_nonfinite_command_is_rejected_with_the_joint_named():
    integ = KinematicJointIntegrator(np.zeros(15), 0.1)
    ctx = integ.CreateDefaultContext()
    cmd = np.zeros(15)
    cmd[POPPY_JOINTS.index("abs_z")] = np.nan
    integ.get_input_port(0).FixValue(ctx, cmd)
    with pytest.raises(ValueError, match="abs_z"):
        Simulator(integ, ctx).AdvanceTo(0.2)


def _collisions_at(q_dict):
    scenario = load_scenario("cup_on_table").replace(initial_positions=q_dict)
    station = MakePoppyStation(scenario)
    ctx = station.CreateDefaultContext()
    station.GetInputPort("command").FixValue(ctx, np.zeros(15))
    return station.GetOutputPort("collisions").Eval(ctx)


def test_scenegraph_referee_sees_a_forearm_through_the_torso():
    assert _collisions_at(dict(PYPOT_ZERO_Q)) == []
    bad = dict(PYPOT_ZERO_Q)
    bad.update(l_arm_z=np.pi / 2, l_elbow_y=-np.pi / 2)
    pairs = _collisions_at(bad)
    bodies = {p.body_a for p in pairs} | {p.body_b for p in pairs}
    assert "l_forearm" in bodies and all(p.depth > 0 for p in pairs)


def test_hardware_station_needs_velocity_mode():
    with pytest.raises(ValueError, match="velocity"):
        MakePoppyStation(load_scenario("cup_on_table_torque"), hardware=True)


def _torque_trajectory(make_plant, steps: int = 300):
    """States of the torque scenario's plant under zero torque (the robot slumps under gravity
    into itself and the table, so contact forces act), one row per 1 ms step; and the plant
    with its context at the end."""
    scenario = load_scenario("cup_on_table_torque")
    builder = DiagramBuilder()
    plant = make_plant(scenario, builder)
    source = builder.AddSystem(ConstantVectorSource(np.zeros(15)))
    builder.Connect(source.get_output_port(), plant.get_actuation_input_port())
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = plant.GetMyContextFromRoot(sim.get_context())
    out = []
    for k in range(1, steps + 1):
        sim.AdvanceTo(k * scenario.time_step)
        out.append(plant.GetPositionsAndVelocities(ctx).copy())
    return np.array(out), plant, plant.GetMyContextFromRoot(sim.get_context())


def parsed_plant(config):
    """A ``make_plant`` for :func:`_torque_trajectory`: the torque scenario's plant parsed afresh
    into the builder with the plant config ``config(time_step)``."""
    from pydrake.multibody.plant import AddMultibodyPlant

    from vfi_drake.robot.scene import add_scene

    def make(scenario, builder):
        plant, _ = AddMultibodyPlant(config(scenario.time_step), builder)
        add_scene(plant, scenario, joint_limits=scenario.plant_joint_limits)
        plant.Finalize()
        plant.SetDefaultPositions(scenario.initial_q())
        return plant
    return make


def test_unsampled_output_ports_and_point_contact_step_the_same_physics_as_drakes_default():
    from pydrake.multibody.plant import MultibodyPlantConfig

    from vfi_drake.robot.station import physics_config

    ours, plant, ctx = _torque_trajectory(parsed_plant(physics_config))
    default, _, _ = _torque_trajectory(parsed_plant(lambda dt: MultibodyPlantConfig(time_step=dt)))
    assert not physics_config(0.001).use_sampled_output_ports and MultibodyPlantConfig().use_sampled_output_ports
    assert physics_config(0.001).contact_model == "point" != MultibodyPlantConfig().contact_model
    # Contact acted during the fall (else the comparison would not cover the contact solver).
    assert plant.get_contact_results_output_port().Eval(ctx).num_point_pair_contacts() > 0
    np.testing.assert_array_equal(ours, default)


def _slump(scenario, steps: int = 300):
    """The torque station of ``scenario`` under zero torque, stepped ``steps`` times: yields
    the station and its context after every step."""
    station = MakePoppyStation(scenario)
    builder = DiagramBuilder()
    builder.AddSystem(station)
    src = builder.AddSystem(ConstantVectorSource(np.zeros(15)))
    builder.Connect(src.get_output_port(), station.GetInputPort("command"))
    sim = Simulator(builder.Build())
    ctx = station.GetMyContextFromRoot(sim.get_context())
    for k in range(1, steps + 1):
        sim.AdvanceTo(k * scenario.time_step)
        yield station, ctx


def test_torque_referee_reports_what_scenegraph_reports_at_every_step():
    # Under zero torque the robot slumps into itself and the table; at every step the torque
    # station's referee (which reads the plant's contact results, its step's own point-pair
    # query) must report SceneGraph's pairs and depths, in SceneGraph's order.
    seen = 0
    for station, ctx in _slump(load_scenario("cup_on_table_torque")):
        referee = station.referee
        assert referee.reads_contact_results
        ours = station.GetOutputPort("collisions").Eval(ctx)
        query = station.GetOutputPort("query_object").Eval(ctx)
        truth = [(referee.body_name(p.id_A), referee.body_name(p.id_B), float(p.depth))
                 for p in query.ComputePointPairPenetration()]
        assert [(p.body_a, p.body_b, p.depth) for p in ours] == truth
        seen += len(truth)
    assert seen > 0


def test_the_torque_stations_painter_reads_a_query_only_referee():
    # Meshcat publishes between control steps; the contact results there would evaluate the
    # controller at an extra time, so the painter's referee queries SceneGraph itself.
    from vfi_drake.robot.station import CollisionReferee

    station = MakePoppyStation(load_scenario("cup_on_table_torque"), Meshcat(MeshcatParams(host="localhost", port=0)))
    assert station.painter is not None and station.referee.reads_contact_results
    sources = {dst[0].get_name(): src[0] for dst, src in station.connection_map().items()
               if dst[0] is station.painter}
    (source,) = sources.values()
    assert isinstance(source, CollisionReferee) and source is not station.referee and not source.reads_contact_results


def test_the_referee_reads_contact_results_only_of_a_point_contact_plant():
    # A hydroelastic geometry's contacts are surfaces, not point pairs (unless the plant uses
    # point contact): a referee reading the plant's contact results would miss them, so it
    # refuses such a plant.
    from pydrake.geometry import AddCompliantHydroelasticProperties, ProximityProperties, SceneGraph, Sphere
    from pydrake.math import RigidTransform
    from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
    from pydrake.multibody.tree import SpatialInertia

    from vfi_drake.robot.station import CollisionReferee, uses_point_contact_only

    for hydro, model in ((False, "hydroelastic_with_fallback"), (True, "hydroelastic_with_fallback"), (True, "point")):
        builder = DiagramBuilder()
        plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.001, contact_model=model), builder)
        body = plant.AddRigidBody("ball", SpatialInertia.SolidSphereWithMass(1.0, 0.1))
        props = ProximityProperties()
        if hydro:
            AddCompliantHydroelasticProperties(0.1, 1e6, props)
        plant.RegisterCollisionGeometry(body, RigidTransform(), Sphere(0.1), "ball", props)
        plant.Finalize()
        point_pairs = not hydro or model == "point"
        assert uses_point_contact_only(plant, scene_graph) is point_pairs
        if not point_pairs:
            with pytest.raises(ValueError, match="hydroelastic"):
                CollisionReferee(plant, scene_graph, contact_results=True)
        else:
            assert CollisionReferee(plant, scene_graph, contact_results=True).reads_contact_results


def test_torque_station_referees_a_moving_obstacle_the_plant_does_not_own():
    # A sphere falls through the slumping robot: the plant must step on (it owns no geometry of
    # the sphere, which exerts no force) and the referee must report every pair SceneGraph sees
    # in the whole scene, the sphere's included, at every step.
    from scenes import base_data

    from vfi_drake.robot.scenario import scenario_from_dict
    from vfi_drake.robot.scene import build_scene_model

    data = base_data("torque")
    data["obstacles"] = [{"name": "drone", "shape": {"sphere": {"radius": 0.05}},
                          "trajectory": {"kind": "linear", "start": [0.105, -0.384, 0.40], "velocity": [0.0, 0.0, -1.0]}}]
    scenario = scenario_from_dict(data)
    scene = build_scene_model(scenario)
    inspector = scene.scene_graph.model_inspector()

    def name(gid):
        body = scene.plant.GetBodyFromFrameId(inspector.GetFrameId(gid))
        return body.name() if body is not None else inspector.GetName(gid)

    kinds = set()
    for station, ctx in _slump(scenario, 400):
        ours = sorted((p.body_a, p.body_b) for p in station.GetOutputPort("collisions").Eval(ctx))
        depths = sorted((p.body_a, p.body_b, p.depth) for p in station.GetOutputPort("collisions").Eval(ctx))
        scene.set_positions(station.GetOutputPort("state").Eval(ctx)[:15])
        scene.set_time(ctx.get_time())
        truth = sorted((name(p.id_A), name(p.id_B), float(p.depth)) for p in scene.query_object().ComputePointPairPenetration())
        assert ours == [(a, b) for a, b, _ in truth]
        np.testing.assert_allclose([d for *_, d in depths], [d for *_, d in truth], rtol=0, atol=1e-12)
        kinds |= {"drone" if "drone" in pair else "plant" for pair in ours}
    assert kinds == {"drone", "plant"}


def test_cloned_physics_steps_the_same_as_a_freshly_parsed_plant():
    # Stations clone a per-process prototype of the plant and SceneGraph (robot/scene.py's
    # scene_prototype); two stations in a row, each stepped under zero torque, must give the
    # states a plant parsed afresh gives, bit for bit, through contact.
    from vfi_drake.robot.station import physics_config

    expected, _, _ = _torque_trajectory(parsed_plant(physics_config), steps=150)
    scenario = load_scenario("cup_on_table_torque")
    for _ in range(2):
        states = [station.GetOutputPort("state").Eval(ctx).copy() for station, ctx in _slump(scenario, steps=150)]
        np.testing.assert_array_equal(np.array(states), expected)
